"""The simulator plays a match: bodies that hide markers, opponents, a bumped mast, a robot moved by
hand, a sensor that resets itself, motion blur (lockstep, seeded, short)."""

import math

import numpy as np
import pytest

from sim import scenario
from sim.camera import bumped, lens_for
from vision_server.field import Field, Robot
from vision_server.locator import Locator
from vision_server.render import Body, Renderer, look_at

CAM = scenario.DEFAULTS["camera"]


def _rig():
    field = Field.load("eurobot2025", [Robot(1, 360.0, 70.0)])
    calib = lens_for(CAM)
    return field, calib, Renderer(field, calib, look_at(CAM["position_mm"], CAM["look_at_mm"]))


@pytest.mark.parametrize("table_check", [True, False])
def test_a_bumped_mast_is_seen_at_the_next_frame_not_the_next_recheck(table_check):
    field, calib, r = _rig()
    loc = Locator(field, calib, table_check=table_check)
    rng = np.random.default_rng(3)
    robot = [Body(1, 1400.0, 900.0, 0.4, 360.0)]
    for k in range(12):
        loc.process(r.frame(bodies=robot, blur_px=0.6, noise=2.0, rng=rng), t=k / 30.0)
    assert loc.camera_moves == 0
    r.move_camera(bumped(r.camera, dx_mm=30.0, yaw_deg=0.5))
    res = loc.process(r.frame(bodies=robot, blur_px=0.6, noise=2.0, rng=rng), t=12 / 30.0)
    (p,) = res.robots
    err = math.hypot(p.x - 1400.0, p.y - 900.0)
    if table_check:  # the product: the move is seen in this very frame, the pose stays right
        assert loc.camera_moves == 1 and res.full_frame
        assert err < 3.0, err
    else:  # without the check the robot is located from the old camera pose until a full frame
        assert loc.camera_moves == 0 and err > 10.0, err


@pytest.mark.parametrize("step", [1.2, -2.5])
def test_an_imu_yaw_reference_reset_does_not_move_the_estimate(step):
    from pi.ekf import Ekf
    from pi.runner import errors, run
    from pi.settings import filter_settings
    from sim.trajectory import Segment, events, generate

    d = generate([Segment(t=1.0), Segment(300, 0, 0.5, 3.0), Segment(t=1.0)], seed=2)
    imu = d["imu"].copy()
    imu[imu[:, 0] >= 2.5, 3] = (imu[imu[:, 0] >= 2.5, 3] + step + np.pi) % (2 * np.pi) - np.pi
    d["imu"] = imu  # the sensor reset itself at 2.5 s: its yaw starts again elsewhere
    f = Ekf(filter_settings())
    est = run(f, events(d))
    pos, yaw = errors(est, d["t"], d["truth"])
    late = est[:, 0] > 2.0
    assert f.yaw_resets == 1 and f.reinits == 0
    assert pos[late].max() < 5.0 and np.abs(yaw[late]).max() < 0.02, (
        pos[late].max(),
        yaw[late].max(),
    )
