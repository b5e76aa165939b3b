"""Camera timing as a phone delivers it: the frame clock, the delay learnt online,
starting while moving. Pure pieces on synthetic data; the rest on seeded lockstep scenarios."""

import math
import os

import numpy as np
import pytest

from pi.filters import registry
from pi.filters.ekf import Ekf
from pi.filters.runner import feed, run
from pi.logs import read_log
from pi.settings import filter_settings
from sim import lockstep, scenario
from sim.trajectory import Segment, events, generate
from vision_server.frameclock import FrameClock

DATA = os.path.join(os.path.dirname(__file__), "data", "scenarios")
PERIOD = 1.0 / 30.0 * (1.0 + 300e-6)  # s: a phone's 30 fps, 300 ppm slow


def _phone(seed, n=900, lat=0.23, jit=0.01, drop=0.0, burst_every=0.0, hold=0.12):
    """Capture and arrival times (s) of n frames: steady clock, jitter, holds, drops, in order."""
    rng = np.random.default_rng(seed)
    caps, arr, last, h = [], [], -1.0, (-1.0, -1.0)
    for k in range(n):
        t = k * PERIOD
        if rng.random() < drop:
            continue
        a = t + max(0.0, lat + jit * rng.standard_normal())
        if burst_every and a >= h[1] and rng.random() < PERIOD / burst_every:
            h = (a, a + hold)
        if h[0] <= a < h[1]:
            a = h[1]
        a = max(a, last + 0.0005)
        last = a
        caps.append(t)
        arr.append(a)
    return np.array(caps), np.array(arr)


def _stamps(arr):
    fc = FrameClock()
    return fc, np.array([fc.arrive(a) for a in arr])


@pytest.mark.parametrize("seed", [1, 2])
def test_frame_clock_finds_the_period_and_takes_the_jitter_out(seed):
    caps, arr = _phone(seed)
    fc, st = _stamps(arr)
    raw, fit = (arr - caps)[200:], (st - caps)[200:]
    assert abs(fc.period - PERIOD) < 0.02e-3
    assert fit.std() < 0.4 * raw.std()
    assert np.all(st <= arr)  # a stamp never after the frame's arrival: ages stay >= 0
    assert abs(fc.status()["jitter_ms"] - 10.0) < 3.0
    assert fc.dropped == 0


def test_frame_clock_counts_drops_and_is_not_bent_by_bursts():
    caps, arr = _phone(3, drop=0.03, burst_every=2.0)
    fc, st = _stamps(arr)
    drops = 900 - len(caps)
    assert abs(fc.period - PERIOD) < 0.05e-3
    assert abs(fc.dropped - drops) <= max(3, drops // 4)
    fit, raw = (st - caps)[200:], (arr - caps)[200:]
    # Frames right after a drop are stamped a period off until the CUSUM sees it: half the noise.
    assert np.median(np.abs(fit - np.median(fit))) < 0.5 * np.median(np.abs(raw - np.median(raw)))
    assert "dropped %d" % fc.dropped in fc.text()


def _busy_server(arr, seed, work=(0.03, 0.12)):
    """The frames a server takes when each costs work s (uniform) and it takes the newest that
    arrived meanwhile: (taken positions, frames skipped before each)."""
    rng = np.random.default_rng(seed)
    taken, skips, free, last = [], [], 0.0, -1
    for i in range(len(arr)):
        newest = i if i + 1 == len(arr) or arr[i + 1] > free else None
        if newest is None:
            continue  # a newer frame is there by the time the server is free
        taken.append(i)
        skips.append(i - last - 1 if last >= 0 else 0)
        last = i
        free = max(free, arr[i]) + rng.uniform(*work)
    return np.array(taken), skips


def test_a_busy_server_that_skips_frames_keeps_the_capture_clock_when_it_counts_them():
    """A laptop slower than the phone takes the newest frame and skips the rest: told how many it
    skipped, the clock stamps as if it saw them all; guessing them as drops, it does not."""
    caps, arr = _phone(6, jit=0.02)
    taken, skips = _busy_server(arr, 6)
    assert sum(skips) > 0.5 * len(taken)  # the server really is behind
    told, guessed = FrameClock(), FrameClock()
    st_told = np.array([told.arrive(arr[i], k) for i, k in zip(taken, skips)])
    st_guess = np.array([guessed.arrive(arr[i]) for i in taken])
    c, raw = caps[taken], arr[taken] - caps[taken]
    fit, bad = (st_told - c)[100:], (st_guess - c)[100:]
    assert abs(told.period - PERIOD) < 0.05e-3
    assert fit.std() < 0.5 * raw[100:].std()
    assert told.skipped == sum(skips) and told.dropped == 0
    assert "skipped %d" % told.skipped in told.text()
    assert bad.std() > 2.0 * fit.std()  # what the count buys (the test would see it lost)


def test_frame_clock_with_45ms_jitter_halves_the_timing_noise():
    caps, arr = _phone(4, jit=0.045)
    _fc, st = _stamps(arr)
    assert (st - caps)[200:].std() < 0.5 * (arr - caps)[200:].std()


def test_standing_still_never_moves_the_learnt_delay():
    d = generate([Segment(t=20.0)], seed=3, cam_delay=0.2)
    f = Ekf(filter_settings({"cam_delay": 0.15, "delay_learn": 1}))
    seen = []
    run(f, events(d), on_output=lambda t, pose: seen.append(f.delay()[0]))
    assert max(abs(v - 0.15) for v in seen) < 1e-4  # no information, no change


def test_a_constant_twist_teaches_nothing_about_the_delay():
    # On a circle a delay error is an accelerometer bias or a yaw offset to the filter: a delay
    # already known (sigma 5 ms) is learnt at the twist's change, then held (it moves only through
    # its correlation with the pose); learning from every pose (delay_excite 0) it wanders.
    segs = [Segment(t=1.0), Segment(300, 100, math.radians(60), 1.0),
            Segment(300, 100, math.radians(60), 5.0)]  # fmt: skip
    d = generate(segs, seed=4, cam_delay=0.2)
    s = {"cam_delay": 0.2, "delay_learn": 1, "delay_sigma": 0.005, "delay_hold": 0}
    wander = {}
    for excite in (200.0, 0.0):
        f = Ekf(filter_settings(dict(s, delay_excite=excite)))
        seen = []
        run(f, events(d), on_output=lambda t, pose, f=f, seen=seen: seen.append((t, f.delay()[0])))
        circle = [v for t, v in seen if t > 3.0]  # 1 s into the constant twist, to the end
        wander[excite] = max(circle) - min(circle)
    assert wander[200.0] < 0.001 and wander[200.0] < 0.5 * wander[0.0], wander


def test_a_learnt_delay_that_jumps_never_makes_the_output_predict_blind():
    # A camera update can move the horizon (the learnt delay jumps by tens of ms); the EKF's advance
    # used to look for the present at t_h + the new horizon, past the newest IMU sample, and took
    # that for an IMU blackout: the output went constant-velocity for a sample (100-150 mm off in
    # a phone_230_step run after a declared step). imu_timeout 5 ms makes a 20-40 ms jump show it.
    segs = [Segment(t=0.5), Segment(400, 0, 0, 1.5), Segment(-300, 300, 0, 1.0),
            Segment(0, -400, math.radians(40), 1.0), Segment(350, 0, 0, 1.0)]  # fmt: skip
    d = generate(segs, seed=1, cam_delay=0.3)
    f = Ekf(filter_settings({"cam_delay": 0.15, "delay_learn": 1, "delay_sigma": 0.1,
                             "imu_timeout": 0.005}))  # fmt: skip
    blind, now, horizons = [], [0.0], []
    real = f._out.blind
    f._out.blind = lambda *a: (blind.append(now[0] - f._last_imu_t), real(*a))
    for t, kind, row in events(d):
        now[0] = t
        if feed(f, kind, row) is not None:
            horizons.append(f.horizon)
    assert max(np.abs(np.diff(horizons))) > 0.01  # the horizon did jump
    assert all(gap > 0.005 for gap in blind), blind  # blind only once the IMU had stopped


def test_delay_learning_off_keeps_cam_delay():
    d = generate([Segment(t=0.5), Segment(400, 0, 0, 2.0), Segment(t=1.0)], seed=2, cam_delay=0.2)
    f = Ekf(filter_settings({"cam_delay": 0.15, "delay_learn": 0}))
    run(f, events(d))
    assert f.delay() == (0.15, 0.0) and abs(f.horizon - (0.15 + f.s.horizon_margin)) < 1e-12


def _lockstep(name, tmp_path, **filt):
    sc = scenario.load(os.path.join(DATA, name + ".json"))
    sc["filter"] = {"delay_learn": 1, **filt}
    truth, log_path, camera, _wall, _targets = lockstep.run(sc, str(tmp_path), progress=None)
    log = read_log(log_path)
    est = np.array(log.estimates)
    err, moving = _errors(est, truth)
    # The delay cam_delay must be: capture to arrival at the supervisor less the datagram's age.
    eff = np.array([(r[7], r[7] - r[8] - r[0]) for r in camera.log if r[7] is not None])
    return sc, log, est, err, moving, eff, camera, truth


def _errors(est, truth):
    """Position error (mm) of estimate rows (t, x, y, ...) against the truth, and where the robot
    moved faster than 50 mm/s."""
    t = truth[:, 0]
    speed = np.hypot(np.gradient(truth[:, 1], t), np.gradient(truth[:, 2], t))
    err = np.hypot(est[:, 1] - np.interp(est[:, 0], t, truth[:, 1]),
                   est[:, 2] - np.interp(est[:, 0], t, truth[:, 2]))  # fmt: skip
    return err, np.interp(est[:, 0], t, speed) > 50.0


def _learnt_vs_truth(log, eff, t):
    """Learnt delay at t and the true one (median over the poses arriving in the 4 s before: one
    pose's is as noisy as its stamp, and the frame clock's envelope wanders by some ms)."""
    d = np.array(log.delays)
    i = min(np.searchsorted(d[:, 0], t), len(d) - 1)
    m = (eff[:, 0] > t - 4.0) & (eff[:, 0] <= t)
    return d[i, 1], float(np.median(eff[m, 1]))


@pytest.mark.parametrize("cam_delay", [0.13, 0.29])  # the truth is ~0.21: 80 ms short or long
def test_a_phone_230ms_45ms_jitter_delay_80ms_off_is_learnt(tmp_path, cam_delay):
    # The frame clock puts the jitter into the age: cam_delay's truth is the envelope, ~210 ms
    # (235 ms glass-to-glass + network, less the lateness above the clock's lower envelope).
    _sc, log, est, err, moving, eff, camera, truth_xy = _lockstep(
        "phone_230", tmp_path, cam_delay=cam_delay
    )
    assert camera.clock is not None and camera.clock.status()["jitter_ms"] > 25.0
    truth = float(np.median(eff[:, 1]))
    assert 0.19 < truth < 0.23
    # Bounds that hold over seeds, not only this one (docs/timing.md "Over seeds": seeds 1-10 and
    # 14, both starts: worst 18.7 ms, median 5.1; the first CUSUM 18.9, and its 10 ms and no step
    # held on 14 of those 22).
    for t in (11.0, 12.0, 13.0):  # 10 s after the start, while moving
        learnt, true = _learnt_vs_truth(log, eff, t)
        assert abs(learnt - true) <= 0.020, (t, learnt, true)
    # Learning costs little against knowing the delay: the same run replayed with the true delay
    # fixed. An absolute bound does not hold over seeds, as the run's own noise moves both (over
    # seeds 1-10 and 14: learnt 3.4-11.4 mm, learnt / known 0.76-1.88, median 1.14; 22 mm before
    # the delay was learnt at all).
    rmse = float(np.sqrt(np.mean(err[moving] ** 2)))
    known = registry.make(log.model or "ekf", dict(log.settings, delay_learn=0, cam_delay=truth))
    err0, moving0 = _errors(run(known, log.inputs), truth_xy)
    rmse0 = float(np.sqrt(np.mean(err0[moving0] ** 2)))
    assert rmse <= 2.0 * rmse0, (rmse, rmse0)
    # The delay never stepped: the CUSUM may fire while an 80 ms error is learnt (the doubt is
    # raised, as it should be) or once more, but never chatter (over seeds: 0-2).
    assert _replayed(log).delay_steps <= 4


def _replayed(log):
    """The supervisor's filter, replayed on its log (pi.replay reproduces it exactly)."""
    f = registry.make(log.model or "ekf", log.settings)
    run(f, log.inputs)
    return f


@pytest.mark.parametrize("cam_delay", [0.29, 0.17])  # 40 ms long, 80 ms short of the first 250
def test_a_delay_that_steps_by_40ms_is_followed_within_10s(tmp_path, cam_delay):
    # No frame clock here: the stamps carry the phone's whole 45 ms jitter, and R must say so.
    sc, log, est, err, moving, eff, _camera, _truth = _lockstep(
        "phone_230_step", tmp_path, cam_delay=cam_delay, cam_time_sigma=0.045
    )
    t_step = sc["camera"]["latency_steps"][0][0]
    # Followed: within half the step 8 s after it (the poses end at +7.9 s). Over seeds 1-10 and
    # 14, both starts, the worst is 15.8 ms, the median 6.0 (the first CUSUM: 31.3, and its 10 ms
    # and a declared step held on 5 of those 22 runs; docs/timing.md "Over seeds").
    for t in (t_step + 8.0, t_step + 9.0):
        learnt, true = _learnt_vs_truth(log, eff, t)
        assert abs(learnt - true) <= 0.020, (t, learnt, true)
    assert _replayed(log).delay_steps >= 1  # the step was declared, not walked to


def test_the_first_fix_while_driving_at_400mm_s_converges_in_half_a_second(tmp_path):
    _sc, log, est, err, _moving, _eff, _camera, _truth = _lockstep("moving_start", tmp_path)
    first = [r for _t, k, r in log.inputs if k == "camera"][0][0]
    late = est[:, 0] >= first + 0.5
    assert err[late].max() <= 10.0, err[late].max()
    assert err[est[:, 0] >= first].max() <= 20.0  # and never far off in between
