"""The filter's small pieces: input buffers, IMU accumulator, standstill peak decay (CPython)."""

import math

import pytest

from pi.filters.ekf import Ekf
from pi.filters.horizon import Accumulator, Buffers
from pi.settings import filter_settings


def test_camera_poses_come_out_in_capture_order_ties_in_arrival_order():
    b = Buffers()
    for t, tag in ((0.30, "c"), (0.10, "a"), (0.30, "d"), (0.20, "b"), (0.50, "e")):
        b.add_camera(t, tag)
    assert [z for _t, z in b.cameras_until(0.30)] == ["a", "b", "c", "d"]
    assert [z for _t, z in b.cameras_until(1.0)] == ["e"] and not b.cam


def test_waiting_commands_that_ask_for_motion_are_seen():
    b = Buffers()
    b.cmd.append((0.1, 0.0, 0.0, 0.0))
    assert b.commands_zero()
    b.cmd.append((0.2, 0.0, 0.0, 0.3))
    assert not b.commands_zero()
    assert [c[0] for c in b.commands_until(0.15)] == [0.1]


def test_accumulator_means_the_held_acceleration_and_skips_a_gap():
    a = Accumulator()
    a.add(100.0, 0.0, 0.0, 0.01, gap=0.05)
    a.add(300.0, 0.0, 0.0, 0.02, gap=0.05)
    ax, ay, yaw = a.take(None)
    assert ax == pytest.approx(200.0) and ay == 0.0 and yaw == 0.0 and a.dt == 0.0
    a.add(500.0, 0.0, 0.1, 1.02, gap=0.05)  # first sample after a 1 s gap: not stretched over it
    assert a.take(None)[0] == 0.0
    # later samples are rotated into the step's first frame (+90 deg yaw turns +x into +y)
    a.add(0.0, 0.0, 0.0, 1.03, gap=0.05)
    a.add(100.0, 0.0, math.pi / 2, 1.04, gap=0.05)
    ax, ay, _yaw = a.take(None)
    assert ax == pytest.approx(0.0, abs=1e-9) and ay == pytest.approx(50.0)


@pytest.mark.parametrize("hz", [100.0, 200.0, 400.0, 1000.0])
def test_the_standstill_peak_decays_in_time_not_in_samples(hz):
    f = Ekf(filter_settings())
    f._track_accel_peak(0.0, 1000.0)
    t = 0.0
    for _ in range(int(round(0.5 * hz))):
        t += 1.0 / hz
        f._track_accel_peak(t, 0.0)
    assert f._accel_peak == pytest.approx(1000.0 * math.exp(-0.5 / f.s.zupt_accel_tau), rel=1e-9)


def test_the_decay_is_the_old_098_per_sample_at_400_hz():
    f = Ekf(filter_settings())
    f._track_accel_peak(0.0, 1000.0)
    f._track_accel_peak(0.0025, 0.0)
    assert f._accel_peak == pytest.approx(980.0, abs=1e-3)
