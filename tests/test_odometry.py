"""Odometry through the whole stack: the simulated encoders on the real chassis firmware, the
supervisor's differencing, the event log, the filters (lockstep, seeded, short)."""

import json
import math

import numpy as np
import pytest

from pi.filters.runner import errors
from pi.logs import read_log
from pi.replay import compare, complete_steps, replay
from sim import lockstep, scenario

# Drive, turn, reverse, 2 s of camera blackout in the middle of it (tracking wheels).
SHORT = {"seed": 4, "start": {"x": 700, "y": 700, "theta_deg": 0}, "settle_s": 1.0,
         "segments": [{"vx": 300, "t": 1.5}, {"vy": 200, "wz_deg": 30, "t": 1.5},
                      {"vx": -250, "t": 1.0}, {"stop": 0.5}],
         "camera": {"blackouts": [[1.8, 3.8]]}}  # fmt: skip


def _play(tmp_path_factory, name, **extra):
    """(scenario, truth, log) of SHORT with extra keys, played in lockstep."""
    path = tmp_path_factory.mktemp(name) / (name + ".json")
    path.write_text(json.dumps(dict(SHORT, **extra)))
    sc = scenario.load(str(path))
    rec = {}
    truth, log_path = lockstep.run(sc, str(path.parent / "out"), progress=None, record=rec)[:2]
    _play.status[name] = rec["status"]
    return sc, truth, read_log(log_path)


_play.status = {}  # name -> the supervisor's status at the end of its run


@pytest.fixture(scope="module")
def tracking(tmp_path_factory):
    return _play(tmp_path_factory, "odo_tracking", odometry={"kind": "tracking"})


def _rmse(log, truth, t0, t1, overrides=None):
    est = replay(log, overrides=overrides)
    est = est[(est[:, 0] >= t0) & (est[:, 0] < t1)]
    pos, _yaw = errors(est, truth[:, 0], truth[:, 1:4])
    return float(np.sqrt(np.mean(pos**2)))


def test_the_encoders_reach_the_filter_and_the_log_replays_exactly(tracking):
    _sc, _truth, log = tracking
    odo = [row for _t, kind, row in log.inputs if kind == "odo"]
    assert len(odo) > 300  # 100 Hz for ~5 s
    dts = np.array([row[1] for row in odo])
    assert np.all(np.abs(dts - 0.01) < 1e-3)  # the board's own interval, on its clock
    assert max(abs(row[2]) for row in odo) > 0 and all(row[5] == 0.0 for row in odo)
    est = replay(log)
    n = complete_steps(log, est)
    assert compare(log.estimates[:n], est[:n]) == 0.0
    st = _play.status["odo_tracking"]["odometry"]  # the status shows the counts
    assert len(st["counts"]) == 3 and st["counts_per_rev"] == 8192 and st["bad"] == 0
    assert max(abs(c) for c in st["counts"]) > 1000 and st["readings"] == len(odo)


def test_tracking_wheels_bridge_a_blackout_far_better_than_the_imu(tracking):
    _sc, truth, log = tracking
    blind = _rmse(log, truth, 1.8, 4.3)
    without = _rmse(log, truth, 1.8, 4.3, dict(log.settings, odo_kind="none"))
    assert blind < 0.8 * without, (blind, without)  # measured 3.4 against 5.5 mm
    assert blind < 5.0


def test_a_push_on_slipping_drive_wheels_is_not_believed(tmp_path_factory):
    push = {"t": 2.0, "push": {"dx_mm": 0.0, "dy_mm": 80.0, "duration_s": 0.5}}
    sc, truth, log = _play(tmp_path_factory, "odo_push", odometry={"kind": "wheels"},
                           camera={"blackouts": [[1.8, 3.3]]}, events=[push])  # fmt: skip
    # Blind from just before the push to 0.8 s after it: the wheels say nothing happened.
    blind = _rmse(log, truth, 2.0, 3.3)
    trusting = _rmse(log, truth, 2.0, 3.3, dict(log.settings, odo_gate=100.0, odo_slip_dv=10000.0,
                                                 odo_slip_dw=100.0))  # fmt: skip
    assert blind < 0.8 * trusting, (blind, trusting)  # measured 45.0 against 70.6 mm


@pytest.mark.slow  # its own 9 s drive (~23 s)
def test_the_calibration_finds_each_tracking_wheels_diameter(tmp_path_factory):
    from pi.odo_cal import fit

    odo = {"kind": "tracking", "diameter_error": 0.02}  # 2 %: well above the fit's ~1 % error
    segs = [{"vx": 300, "t": 2.0}, {"vx": -300, "t": 2.0}, {"vy": 250, "t": 1.5},
            {"vy": -250, "t": 1.5}, {"stop": 0.3}]  # fmt: skip
    sc, _truth, log = _play(tmp_path_factory, "odo_cal", odometry=odo, segments=segs,
                            camera={"blackouts": []})  # fmt: skip
    _lay, _s, scale, used = fit(log)
    rng = np.random.default_rng(sc["seed"] + 7919)  # sim.rig: the encoders' own draws
    true = [1.0 + 0.02 * (1.0 if rng.random() < 0.5 else -1.0) for _ in range(3)]
    assert all(n >= 5 for n in used), used
    # Each wheel's scale within 1.5 % of its true one (measured: 1.06, 1.06 and 0.57 %), so on the
    # right side of 1: a 2 % error is found, the simulator's 0.2 % is not.
    assert np.all(np.abs(scale - np.array(true)) < 0.015), (scale, true)
    assert np.all(np.sign(scale - 1.0) == np.sign(np.array(true) - 1.0)), (scale, true)


def test_the_imu_yaw_drift_is_learnt_against_the_wheels_and_not_while_they_slip():
    from pi.filters.odometry import YawDrift
    from pi.settings import filter_settings
    from portable.angles import wrap

    rng = np.random.default_rng(7)
    drift = YawDrift(filter_settings({"odo_drift_tau": 30.0}))
    dt, rate, th = 0.01, 0.0007, 0.0
    for k in range(4000):  # 40 s turning back and forth; the IMU's yaw drifts at rate
        t = k * dt
        w = 0.5 * math.sin(0.4 * t)
        th += w * dt
        slipping = 20.0 < t < 22.0
        imu = (
            th + rate * t + (1.0 if slipping else 0.0) + rng.normal(0, 0.003)
        )  # a jump while slipping
        w_odo = (round(th / 1e-4) - round((th - w * dt) / 1e-4)) * 1e-4 / dt  # quantised counts
        drift.learn(t, dt, w_odo, wrap(imu - drift.correction(t)), slipping)
        if k == 500:
            assert drift.rate == 0.0  # not before it spans MIN_SPAN
    assert drift.rate == pytest.approx(rate, abs=1e-4)
    assert YawDrift(filter_settings({"odo_drift_tau": 0.0})).correction(5.0) == 0.0
