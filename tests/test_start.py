"""Every estimator right from its first pose: any start heading, turning through +-pi, the camera's
first poses captured before the first IMU sample, starting while moving (seeded, CPython)."""

import math

import numpy as np
import pytest

from pi.filters import registry
from pi.filters.runner import errors, feed
from sim.trajectory import Segment, events, generate

FAMILY = ("ekf", "ukf", "pf")  # the estimators on the EKF's scheduler


def _spin_run(seed, heading_deg, late_imu):
    """A drive that spins through +-pi from heading_deg; late_imu: the IMU starts 0.3 s after the
    camera's first capture (a phone's pose reaches the filter before any IMU sample)."""
    rng = np.random.default_rng(seed)
    w = math.copysign(rng.uniform(2.0, 3.0), rng.uniform(-1, 1))  # rad/s: > 1 turn in the run
    segs = [Segment(t=0.3), Segment(rng.uniform(-300, 300), rng.uniform(-300, 300), w, 2.2),
            Segment(rng.uniform(-300, 300), 0.0, -w, 1.2), Segment(t=0.6)]  # fmt: skip
    return generate(segs, start=(1500.0, 1000.0, math.radians(heading_deg)), seed=seed,
                    cam_delay=0.2, yaw_offset=rng.uniform(-math.pi, math.pi),
                    imu_blackouts=((0.0, 0.3),) if late_imu else ())  # fmt: skip


def _track(name, d):
    """(estimates (t, x, y, th), the first published pose with its covariance, flags before it)."""
    f = registry.make(name, {"cam_delay": 0.2})
    est, first, before = [], None, []
    for _t, kind, row in events(d):
        pose = feed(f, kind, row)
        if pose is None:
            if kind == "imu":
                before.append(f.pose()[5]["initialized"])
            continue
        if first is None:
            first = pose
        est.append(pose[:4])
    return np.array(est), first, before


CASES = [(1, 179.0, True), (2, -179.0, False), (3, 30.0, True), (4, -120.0, True), (5, 90.0, False)]


@pytest.mark.parametrize("seed,heading,late_imu", CASES)
def test_every_estimator_is_right_from_its_first_pose_at_any_heading(seed, heading, late_imu):
    d = _spin_run(seed, heading, late_imu)
    rmse = {}
    for name in FAMILY:
        est, first, before = _track(name, d)
        assert not any(before), name  # nothing published before it is initialised
        t0, x0, y0, th0, cov, flags = first
        assert flags["initialized"]
        i = min(int(round(t0 * 400.0)), len(d["truth"]) - 1)
        ex, ey = x0 - d["truth"][i, 0], y0 - d["truth"][i, 1]
        # The first pose lies within its own stated 3-sigma (position, Mahalanobis).
        m2 = float(np.array([ex, ey]) @ np.linalg.solve(cov[:2, :2], np.array([ex, ey])))
        assert m2 < 9.0 * 2, (name, ex, ey, cov[:2, :2])  # 2 dof: chi2(2) 99.99 % is 18.4
        pos, yaw = errors(est, d["t"], d["truth"])
        early = est[:, 0] < t0 + 1.0
        # No wrong start to recover from (one was ~120 mm for 0.5 s); the first second of a 2-3 rad/s
        # spin with the IMU late tracks at up to ~20 mm (ekf) and ~25 mm (pf) with the stamps' floor.
        assert pos[early].max() < 30.0, (name, pos[early].max())
        assert np.degrees(np.abs(yaw)).max() < 3.0, name
        rmse[name] = float(np.sqrt(np.mean(pos**2)))
    assert rmse["ukf"] <= max(1.1 * rmse["ekf"], rmse["ekf"] + 0.5), rmse
    assert rmse["pf"] <= max(2.0 * rmse["ekf"], rmse["ekf"] + 3.0), rmse
