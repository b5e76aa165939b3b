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
