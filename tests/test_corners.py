"""Marker corners from the black border's edges, on rendered frames with known truth (CPython, OpenCV)."""

import math

import numpy as np
import pytest

from sim import camera_map, scenario
from vision_server import corners
from vision_server import geometry as G


@pytest.fixture(scope="module")
def mapper():
    """The default scenario camera (motion_thesis has it), its CameraRig and the real Locator."""
    return camera_map.Mapper(scenario.load("motion_thesis"))


def _wrap_deg(a):
    return (a + 180.0) % 360.0 - 180.0


def test_standing_robot_yaw_and_position_unbiased_over_the_table(mapper):
    # Issue 16: at (2390, 1391) the camera's yaw was 1.7 deg off at yaw 0, and 0.5-2.4 deg over the
    # far half of the table (sim.camera_map, docs/vision.md): point-sampled edges in the
    # renderer, and OpenCV's sub-pixel corners on small far markers. Random standing poses over the
    # table, 200 mm from its edges: the figures are RMS 0.05 deg, max 0.25, position 0.06 mm.
    rng = np.random.default_rng(16)
    rows = [mapper.measure(2390.0, 1391.0, 0.0, frames=1)]  # a goto target near the table's edge
    for _ in range(40):
        x, y = rng.uniform(200, 2800), rng.uniform(200, 1800)
        rows.append(mapper.measure(x, y, float(rng.uniform(-180, 180)), frames=1))
    s = camera_map.summary(rows)
    assert s["missed"] == 0
    assert abs(rows[0]["yaw_deg"]) < 0.3, rows[0]
    assert abs(s["yaw_mean_deg"]) < 0.05 and s["yaw_rms_deg"] < 0.15, s
    assert s["yaw_abs_max_deg"] < 0.5, s
    assert s["pos_mean_mm"] < 0.3 and s["pos_max_mm"] < 1.0, s
    cam_mm, cam_deg = mapper.camera_error()
    assert cam_mm < 1.0 and cam_deg < 0.02


def test_far_marker_corners_within_a_tenth_of_a_pixel(mapper):
    # The corners the Locator measures, against the true corners projected by the lens the frames
    # were rendered with; OpenCV's own corners are 0.6 px off here.
    rig, w = mapper.rig, mapper.world
    for x, y, yaw in ((2390, 1391, 0.0), (2700, 1700, 70.0), (300, 1700, 20.0), (1500, 600, 45.0)):
        w.x, w.y, w.th = x, y, math.radians(yaw)
        img = rig.render(0.0, w)
        found, ids = rig.locator.detect_full(img)
        c = [np.asarray(c).reshape(4, 2) for c, i in zip(found, ids) if i == 1]
        assert len(c) == 1
        true = rig.calib.project(
            G.marker_corners(x, y, 70.0, w.th, 360.0), rig.pose.rvec, rig.pose.tvec
        )
        rms = float(np.sqrt(np.mean(np.sum((c[0] - true) ** 2, axis=1))))
        assert rms < 0.1, (x, y, yaw, rms)
    assert rig.locator.counts["edge_fallback"] == 0


def test_unmeasurable_edges_keep_the_detector_corners():
    # Bad input loses nothing: the corners given come back, flagged, and nothing raises.
    img = np.full((200, 200), 200, np.uint8)
    img[60:140, 60:140] = 30  # a black square: a clean marker border
    sq = np.array([[60, 60], [140, 60], [140, 140], [60, 140]], np.float64) - 0.5
    got, ok = corners.refine(img, sq + 0.7, 4)
    assert ok and np.abs(got - sq).max() < 0.05
    flat = np.full((200, 200), 120, np.uint8)  # no contrast
    got, ok = corners.refine(flat, sq, 4)
    assert not ok and np.array_equal(got, sq)
    at_edge = sq - 60.0  # corners at and beyond the image border
    got, ok = corners.refine(img, at_edge, 4)
    assert not ok and np.array_equal(got, at_edge)
    hidden = img.copy()
    hidden[40:160, 100:160] = 200  # half the square hidden by something as light as the margin
    got, ok = corners.refine(hidden, sq, 4)
    assert not ok and np.array_equal(got, sq)
    nan = sq.copy()
    nan[2, 0] = np.nan
    got, ok = corners.refine(img, nan, 4)
    assert not ok
    tiny = np.array([[10, 10], [12, 10], [12, 12], [10, 12]], np.float64)
    got, ok = corners.refine(img, tiny, 4)
    assert not ok and np.array_equal(got, tiny)


def test_camera_map_cli_writes_its_map(tmp_path, capsys):
    camera_map.main(["--step", "1000", "--yaws", "0,45", "--frames", "1", "--out", str(tmp_path)])
    out = capsys.readouterr().out
    assert "yaw error" in out and "0 missed" in out
    assert (tmp_path / "map.json").exists() and (tmp_path / "map.png").stat().st_size > 10000
    with pytest.raises(SystemExit):
        camera_map.main(["--step", "5"])
    with pytest.raises(SystemExit):
        camera_map.main(["--yaws", "north"])
    assert _wrap_deg(190.0) == -170.0
