"""Right out of the box (CPython): the camera delay learnt by default at no cost where the setting
is right, the stamps' jitter learnt from the innovations, the gate's NIS in the log and status,
poses that come too late named as such, every estimator in its own colour."""

import math
import os
import types

import numpy as np
import pytest

from pi.client import pose_line
from pi.filters import registry
from pi.filters.ekf import Ekf
from pi.filters.runner import errors, feed, run
from pi.logs import read_log
from pi.logs.eventlog import EventLog
from pi.plots import COLORS
from pi.settings import filter_settings
from pi.supervisor import Supervisor
from sim import lockstep, scenario
from sim.trajectory import Segment, events, generate

DATA = os.path.join(os.path.dirname(__file__), "data", "scenarios")
# A straight drive: one start and one stop are all the delay can be learnt from (the thesis' run).
FORWARD = [Segment(t=1.0), Segment(400, 0, 0, 4.475), Segment(t=2.0)]
BUSY = [Segment(t=1.0), Segment(350, 0, 0, 1.2), Segment(0, 300, 1.0, 1.0),
        Segment(-300, 150, 0, 1.2), Segment(t=0.5), Segment(250, -250, -1.5, 1.2),
        Segment(0, 350, 0, 1.0), Segment(t=0.8)]  # fmt: skip


def _rmse(d, overrides, name="ekf"):
    f = registry.make(name, overrides)
    est = run(f, events(d))
    pos, _yaw = errors(est, d["t"], d["truth"])
    return float(np.sqrt(np.mean(pos**2))), f, est


@pytest.mark.parametrize("seed", [3, 4, 5])
def test_learning_by_default_costs_nothing_where_the_delay_is_right(seed):
    d = generate(FORWARD, seed=seed, cam_delay=0.15)
    _r, f, est = _rmse(d, {"cam_delay": 0.15})
    _r0, _f0, est0 = _rmse(d, {"cam_delay": 0.15, "delay_learn": 0})
    assert f.s.delay_learn == 1  # the default
    assert np.array_equal(est, est0)  # the setting held: the very same estimates
    assert f.delay()[0] == 0.15 and not f.delay_adopted


@pytest.mark.parametrize("seed,guess", [(3, 0.19), (4, 0.11), (5, 0.20), (6, 0.09)])
def test_a_delay_guessed_40_to_60_ms_off_is_learnt_from_one_start_and_stop(seed, guess):
    d = generate(FORWARD, seed=seed, cam_delay=0.15)
    known, _f, _e = _rmse(d, {"cam_delay": 0.15, "delay_learn": 0})
    fixed, _f, _e = _rmse(d, {"cam_delay": guess, "delay_learn": 0})
    learnt, f, _e = _rmse(d, {"cam_delay": guess})
    assert f.delay_adopted and abs(f.delay()[0] - 0.15) < 0.015, f.delay()
    # The stamps' 25 ms floor (a phone's jitter) makes this clean camera's first poses teach the
    # delay more slowly than their real 0 ms would: up to ~2.3x the known delay's RMSE here.
    assert learnt < 0.5 * fixed and learnt < 2.5 * known, (learnt, fixed, known)


def test_the_stamp_jitter_is_learnt_from_the_innovations():
    d = generate(BUSY, seed=7, cam_delay=0.2, cam_jitter=0.045)
    learnt, f, _e = _rmse(d, {"cam_delay": 0.2})
    setting, _f, _e = _rmse(d, {"cam_delay": 0.2, "stamp_learn": 0})
    assert 0.03 < f.time_sigma < 0.08, f.time_sigma
    assert learnt < 0.8 * setting, (learnt, setting)
    _r, f0, _e = _rmse(generate(BUSY, seed=7, cam_delay=0.2), {"cam_delay": 0.2})
    assert f0.time_sigma == f0.s.cam_time_sigma  # a steady camera keeps the setting's floor


def test_every_camera_pose_s_nis_is_logged_and_an_outlier_is_gated_in_the_open(tmp_path):
    d = generate(BUSY, seed=2, cam_delay=0.2, outliers=((3.0, 300.0, 0.0),))
    f = Ekf(filter_settings({"cam_delay": 0.2}))
    log = EventLog(str(tmp_path / "run.csv"), "ekf", {}, 1.0)
    for _t, kind, row in events(d):
        feed(f, kind, row, log)
    log.close()
    got = read_log(str(tmp_path / "run.csv"))
    nis = np.array(got.nis)
    assert len(nis) == f.accepted + f.rejected and not got.problems
    gated = nis[nis[:, 3] == 0]
    assert len(gated) == 1 and abs(gated[0, 1] - 3.0) < 0.05 and gated[0, 2] > f.s.gate**2
    ok = nis[nis[:, 3] == 1, 2]
    assert 1.0 < np.mean(ok) < 6.0  # chi-square of 3 dof: mean 3 when the filter's doubt is right
    g = f.gate_status()
    assert g["gate_nis"] == 25.0 and g["gated_share"] == pytest.approx(1.0 / len(nis))
    assert len(run(Ekf(filter_settings({"cam_delay": 0.2})), events(d))) == len(got.estimates)


def test_the_horizon_makes_room_for_old_datagrams_and_names_those_it_cannot_take():
    # Datagrams 120 ms old (a frame clock's lateness, a slow vision server): the margin follows.
    d = generate(BUSY, seed=3, cam_delay=0.2, cam_age=0.12)
    f = Ekf(filter_settings({"cam_delay": 0.2}))
    run(f, events(d))
    assert f.too_old == 0 and 0.12 < f.margin() < 0.15 and f.accepted > 100
    # 360 ms old: beyond the largest margin (0.3 s), every pose is late; said with the numbers.
    d = generate(BUSY, seed=3, cam_delay=0.2, cam_age=0.36)
    f = Ekf(filter_settings({"cam_delay": 0.2}))
    sup = types.SimpleNamespace(filter=f)
    texts, flags = [], []
    for t, kind, row in events(d):
        pose = feed(f, kind, row)
        if pose is not None and t > 3.0:
            flags.append(pose[5])
            texts.append(Supervisor.camera_late(sup, t))
    assert f.too_old > 0 and all(fl["degraded"] and fl["camera_late"] for fl in flags[-100:])
    text = texts[-1]
    assert "camera poses arrive" in text and "later than the horizon allows" in text, text
    late_ms = float(text.split("arrive ")[1].split(" ms")[0])
    assert 40.0 < late_ms < 80.0, text  # 360 ms old, 300 ms of margin
    assert "their age 360 ms" in text and "raise horizon_margin to 0.3" in text, text
    assert "too late" in pose_line({"x_mm": 0, "y_mm": 0, "theta_rad": 0, "flags": flags[-1]})
    assert "no camera pose" in pose_line({"x_mm": 0, "y_mm": 0, "theta_rad": 0,
                                          "flags": {"degraded": True}})  # fmt: skip


def test_every_estimator_has_a_colour_of_its_own():
    shown = [COLORS.get(n) for n in registry.MODELS]
    assert None not in shown and len(set(shown)) == len(shown), dict(zip(registry.MODELS, shown))
    assert not set(shown) & {COLORS["camera"], COLORS["truth"], "tab:purple"}


@pytest.mark.slow
def test_a_phone_with_the_delay_guessed_80_ms_short_or_90_ms_long_tracks_with_the_shipped_defaults(
        tmp_path):  # fmt: skip
    sc = scenario.load(os.path.join(DATA, "phone_guess.json"))
    assert set(sc["filter"]) == {"cam_delay"}  # the guess; everything else as shipped
    truth, log_path, _camera, _wall, _targets = lockstep.run(sc, str(tmp_path), progress=None)
    log = read_log(log_path)
    t = truth[:, 0]
    speed = np.hypot(np.gradient(truth[:, 1], t), np.gradient(truth[:, 2], t))

    def moving_rmse(est):
        est = np.asarray(est)
        err = np.hypot(est[:, 1] - np.interp(est[:, 0], t, truth[:, 1]),
                       est[:, 2] - np.interp(est[:, 0], t, truth[:, 2]))  # fmt: skip
        moving = np.interp(est[:, 0], t, speed) > 50.0
        return math.sqrt(np.mean(err[moving] ** 2))

    short = moving_rmse(log.estimates)  # the true delay is ~0.245 s: 0.15 is ~95 ms short
    # The same inputs with the delay guessed ~90 ms long (the run is open loop: a replay is exact).
    long = moving_rmse(run(registry.make("ekf", dict(log.settings, cam_delay=0.335)), log.inputs))
    assert short <= 10.0 and long <= 10.0, (short, long)
