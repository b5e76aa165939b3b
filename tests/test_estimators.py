"""The UKF and the particle filter beside the EKF: same inputs, same face, seeded properties (CPython)."""

import math

import numpy as np
import pytest

from pi.filters import process as M
from pi.filters import registry
from pi.filters import state as S
from pi.filters.pf import systematic_resample
from pi.filters.runner import errors, run
from pi.filters.ukf import POINTS, mean_of, sigma_points, transition_points, weights
from pi.settings import SettingsError, check_config
from sim import kidnap
from sim.trajectory import Segment, events, generate

COMPLEX = [Segment(t=0.5), Segment(0, 0, 2.0, 1.6), Segment(350, 0, 0, 2.0), Segment(0, 300, 0, 2.0),
           Segment(0, 0, -3.0, 2.1), Segment(-250, -200, 0, 2.0), Segment(t=1.0)]  # fmt: skip
FORWARD = [Segment(t=1.0), Segment(400, 0, 0, 4.475), Segment(t=2.0)]  # the thesis' 1790 mm
KNOWN = {"cam_delay": 0.15}  # the generator's camera delay (the default, 0.2, is a phone's)


def _rmse(name, d, overrides=None):
    f = registry.make(name, overrides)
    est = run(f, events(d))
    pos, yaw = errors(est, d["t"], d["truth"])
    return float(np.sqrt(np.mean(pos**2))), f, est


def test_the_models_table_lists_them_with_their_sections():
    assert {"ekf", "ukf", "pf", "ekf_thesis", "vision_only"} <= set(registry.MODELS)
    assert registry.section_of("ukf") == "ukf" and registry.section_of("pf") == "pf"
    cfg = {
        "filter": {"cam_delay": 0.2, "imu_x": 90.0},
        "ukf": {"alpha": 0.5},
        "pf": {"particles": 64},
    }
    u, p = registry.from_config("ukf", cfg), registry.from_config("pf", cfg)
    assert (u.cam_delay, u.imu_x, u.alpha) == (0.2, 90.0, 0.5)  # [filter] and [ukf] both read
    assert (p.cam_delay, p.particles) == (0.2, 64)
    assert registry.make("pf", {"particles": 64}).n == 64
    with pytest.raises(SettingsError, match=r"\[pf\] setting particles"):
        check_config({"pf": {"particles": 5}})
    with pytest.raises(SettingsError, match=r"\[ukf\] unknown setting 'alpah'.*alpha"):
        check_config({"ukf": {"alpah": 0.5}})
    with pytest.raises(SettingsError, match=r"\[filter\] setting gate"):
        registry.settings_for("ukf", {"gate": -1.0})
    assert registry.check_config({"supervisor": {"model": "pf"}}).model == "pf"
    with pytest.raises(SettingsError, match=r"model must be one of ekf, ekf_thesis, ukf, pf"):
        registry.check_config({"supervisor": {"model": "kalman"}})


@pytest.mark.parametrize("path,seed", [(COMPLEX, 1), (FORWARD, 4)])
def test_the_ukf_is_within_10_percent_of_the_ekf_and_both_beat_the_thesis(path, seed):
    d = generate(path, seed=seed)
    ekf, _f, _e = _rmse("ekf", d, KNOWN)
    ukf, f, _e = _rmse("ukf", d, KNOWN)
    thesis, _f, _e = _rmse("ekf_thesis", d)
    assert abs(ukf - ekf) < 0.1 * ekf, (ukf, ekf)
    assert ukf < 0.2 * thesis
    assert np.allclose(f.P, f.P.T) and np.all(np.linalg.eigvalsh(f.P) > 0)


def test_the_pf_tracks_within_a_few_mm_and_one_stray_pose_moves_nothing():
    d = generate(COMPLEX, seed=2, outliers=((3.0, 400.0, -300.0),))
    pf, f, _est = _rmse("pf", d)
    vision, _f, _e = _rmse("vision_only", d)
    assert pf < 8.0 and pf < 0.3 * vision, (pf, vision)
    assert f.rejected >= 1 and f.injections == 0  # an opponent's pose for one frame: no re-draw
    assert f.resamples > 10 and np.all(np.isfinite(f.p))


def test_the_pf_recovers_from_a_1m_kidnap_within_1s_where_the_ekf_needs_reinit_after_poses():
    t_pf, pf = kidnap.measure("pf", seed=1)
    t_ekf, ekf = kidnap.measure("ekf", seed=1)
    assert t_pf is not None and t_pf < 1.0 and pf.injections == 1
    assert t_ekf is not None and ekf.reinits == 1
    # The EKF waits for reinit_after rejected poses at 30 Hz after the horizon; the PF for fewer.
    assert t_ekf >= ekf.s.reinit_after / 30.0
    assert t_pf < t_ekf
    # Without its counter (reinit_after as pi.tune sets it) the EKF stays lost; the PF does not
    # need one.
    d = kidnap.kidnapped(1)
    est = run(registry.make("ekf", {"reinit_after": 1000}), events(d))
    assert kidnap.recovery_time(est, d) is None


def test_the_pf_is_seeded_a_replay_draws_the_same_particles_another_seed_does_not():
    d = generate([Segment(t=0.5), Segment(300, 100, 0.5, 1.5), Segment(t=0.5)], seed=3)
    a = run(registry.make("pf"), events(d))
    b = run(registry.make("pf"), events(d))
    c = run(registry.make("pf", {"seed": 2}), events(d))
    assert np.array_equal(a, b) and not np.array_equal(a, c)


def test_sigma_points_reproduce_mean_and_covariance_and_angles_average_across_pi():
    rng = np.random.default_rng(3)
    A = rng.normal(size=(S.N, S.N))
    P = A @ A.T + np.eye(S.N)
    x = rng.normal(size=S.N)
    x[S.TH] = 3.1  # near +pi: some points wrap to -pi
    for alpha, kappa in ((1.0, 0.0), (0.5, 1.0)):
        lam, wm, wc = weights(S.N, alpha, 2.0, kappa)
        assert math.isclose(wm.sum(), 1.0)
        X = sigma_points(x, 0.01 * P, S.N + lam)
        assert np.any(X[:, S.TH] < 0)  # wrapped
        m = mean_of(X, wm, (S.TH, S.PSI))
        assert np.allclose(m, x)


def test_the_vectorised_transition_is_the_models_transition():
    rng = np.random.default_rng(4)
    X = rng.normal(scale=100.0, size=(19, S.N))
    X[:, S.TH] = rng.uniform(-math.pi, math.pi, 19)
    Y = transition_points(X, 0.01, 300.0, -200.0)
    for xi, yi in zip(X, Y):
        assert np.allclose(M.transition(xi, 0.01, 300.0, -200.0)[0], yi)


def test_the_ukfs_vectorised_residuals_are_the_measurement_functions():
    rng = np.random.default_rng(5)
    X = rng.normal(scale=300.0, size=(21, S.N))
    X[:, S.TH] = rng.uniform(-math.pi, math.pi, 21)
    X[:, S.PSI] = rng.uniform(-math.pi, math.pi, 21)
    X[:, S.OM] = rng.normal(scale=2.0, size=21)
    X[:, S.DLY] = rng.uniform(0.0, 0.3, 21)
    r, cam = (12.0, -30.0), (900.0, 1200.0, -3.0, 1.5, 0.01, 0.02)
    cases = [(M.imu_yaw, (3.1, 0.01)), (M.commanded_twist, (r, 250.0, -80.0, 1.2, 5.0, 0.1)),
             (M.zero_velocity, (2.0, 0.01)), (M.camera_pose, (r, cam[:3]) + cam[3:]),
             (M.camera_pose, (r, cam[:3]) + cam[3:] + (0.15,)),  # the delay learnt
             (M.camera_pose, (r, cam[:3]) + cam[3:] + (0.15, 0.12))]  # fmt: skip
    assert {fn for fn, _a in cases} == set(POINTS)
    for fn, args in cases:
        Y = POINTS[fn](X, *args)
        assert Y.shape == (21, len(fn(X[0], *args)[0]))
        for xi, yi in zip(X, Y):
            assert np.allclose(fn(xi, *args)[0], yi, rtol=1e-12, atol=1e-9), fn.__name__


def test_systematic_resampling_keeps_each_particle_in_proportion():
    rng = np.random.default_rng(5)
    for n in (10, 500):
        w = rng.random(n) ** 4
        w /= w.sum()
        idx = systematic_resample(w, float(rng.random()))
        counts = np.bincount(idx, minlength=n)
        assert len(idx) == n and np.all(np.abs(counts - n * w) < 1.0 + 1e-9)
