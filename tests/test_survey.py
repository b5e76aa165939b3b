"""Table survey, camera-pose uncertainty, dictionary and ids, marker height, fast detection: on real
2023 frames (no truth: consistency) and on rendered frames with markers moved and rescaled (truth)."""

import json
import math
import os
import subprocess
import sys

import cv2
import numpy as np
import pytest

from vision_server import height as H
from vision_server.__main__ import _detections
from vision_server.__main__ import main as cli
from vision_server.detect import Detector, uniform
from vision_server.field import Field, FieldError, TableMarker
from vision_server.lens import Calibration
from vision_server.locator import Locator
from vision_server.render import Renderer, look_at
from vision_server.survey import survey

REAL = "tests/data/real/eurobot2023-robotx/"
FRAMES = ("CoordsDetection_test", "LocatorNet_2", "LocatorNet_img")
CALIB = REAL + "calib_fisheye.toml"
PINHOLE = Calibration(
    "pinhole",
    [[1000, 0, 960], [0, 1000, 540], [0, 0, 1]],
    [-0.12, 0.05, 0.0005, -0.0003, 0.0],
    (1920, 1080),
)
SMALL = PINHOLE.scaled(1280, 720)  # rendered survey views (cheaper to render)
CAMERAS = (  # three phone positions around the table: (position, look-at) mm
    ((1500, -400, 1900), (1500, 1000, 0)),
    ((300, -350, 1500), (1700, 1000, 0)),
    ((2900, 2350, 1700), (1300, 900, 0)),
)


def _real(name):
    return REAL + name + ".png"


def _truth_field(rules, moves, size, drop=()):
    """rules' markers moved by moves {id: (dx, dy) mm} and printed at size (mm), drop left out."""
    ms = []
    for m in rules.markers.values():
        if m.id not in drop:
            dx, dy = moves.get(m.id, (0.0, 0.0))
            ms.append(TableMarker(m.id, m.x + dx, m.y + dy, size, math.degrees(m.yaw)))
    return Field(rules.dictionary_name, ms, [], 70.0, 430.0, rules.size_mm, "truth")


def _gauge(truth, rules, a, b, free_size):
    """Truth marker positions {id: (x, y)} expressed in the survey's gauge (A at its rule position,
    B on the rule direction; scaled to the rule A-B distance when the size is free) and the scale."""
    ta, tb = (
        np.array([truth.markers[a].x, truth.markers[a].y]),
        np.array([truth.markers[b].x, truth.markers[b].y]),
    )
    ra, rb = (
        np.array([rules.markers[a].x, rules.markers[a].y]),
        np.array([rules.markers[b].x, rules.markers[b].y]),
    )
    ang = math.atan2(*(rb - ra)[::-1]) - math.atan2(*(tb - ta)[::-1])
    k = np.linalg.norm(rb - ra) / np.linalg.norm(tb - ta) if free_size else 1.0
    R = np.array([[math.cos(ang), -math.sin(ang)], [math.sin(ang), math.cos(ang)]])
    return {i: ra + k * R @ (np.array([m.x, m.y]) - ta) for i, m in truth.markers.items()}, k, ang


_RENDERERS = {}


def _rendered_views(truth, rng, moved_in_view=None):
    views = []
    for k, (pos, at) in enumerate(CAMERAS):
        field = truth if moved_in_view is None or k != 1 else moved_in_view
        if k not in _RENDERERS:  # the rays of each camera computed once
            _RENDERERS[k] = Renderer(field, SMALL, look_at(pos, at))
        img = _RENDERERS[k].with_field(field).frame(blur_px=0.6, noise=2.0, rng=rng)
        views.append(("view%d" % k, img))
    return views


@pytest.fixture(scope="module")
def rules():
    return Field.load("eurobot2025")


# ---- real frames: the acceptance checks ---------------------------------------------------


def test_survey_of_the_real_2023_frames_then_locate_each(tmp_path, capsys):
    out = tmp_path / "table.toml"
    args = ["survey", "--calib", CALIB, "--field", "eurobot2023", "--out", str(out), "--images"]
    assert cli(args + [_real(n) for n in FRAMES]) == 0
    text = capsys.readouterr().out
    assert "surveyed" in text and "fitted" in text
    cams = {}
    for name in FRAMES:
        js = tmp_path / (name + ".json")
        assert cli(["locate", "--image", _real(name), "--calib", CALIB, "--field", str(out),
                    "--json", str(js)]) == 0  # fmt: skip
        cams[name] = json.loads(js.read_text())["camera"]
    for c in cams.values():
        assert c["reprojection_px"] <= 1.0, c
    strong = [c for c in cams.values() if c["markers"] >= 3]
    assert len(strong) == 2 and not any(c["weak"] for c in strong)
    p = [np.array(c["position_mm"]) for c in strong]
    assert np.linalg.norm(p[0] - p[1]) <= 20.0
    two = cams["LocatorNet_img"]
    assert two["markers"] == 2 and two["weak"] and "only 2 table markers" in two["weak_reasons"][0]
    # Its sigma covers its distance to the others: within 3 sigma on every axis.
    d = np.abs(np.array(two["position_mm"]) - np.mean(p, axis=0))
    assert np.all(d <= 3.0 * np.array(two["sigma_mm"])), (d, two["sigma_mm"])
    assert "camera pose WEAK" in capsys.readouterr().err


def test_survey_refuses_when_the_scale_cannot_be_known_from_these_frames(tmp_path, capsys):
    # A measured marker size as the only scale: 3 frames from one camera cannot fix the far markers
    # to 10 mm (the distance along the view is what a size tells least well).
    out = tmp_path / "t.toml"
    args = ["survey", "--calib", CALIB, "--field", "eurobot2023", "--out", str(out),
            "--marker-size-mm", "100", "--images"] + [_real(n) for n in FRAMES]  # fmt: skip
    assert cli(args) == 1
    assert "NOT written" in capsys.readouterr().err and not out.exists()
    # One frame with fewer than 2 table markers only: nothing to survey.
    blank = tmp_path / "blank.png"
    cv2.imwrite(str(blank), np.full((1080, 1920), 128, np.uint8))
    assert cli(args[:-4] + ["--images", str(blank)]) == 2
    assert "no image shows 2 or more table markers" in capsys.readouterr().err


def test_fast_detector_finds_every_marker_the_plain_one_finds_on_real_frames():
    d = cv2.aruco.getPredefinedDictionary(cv2.aruco.DICT_4X4_250)
    plain = cv2.aruco.ArucoDetector(d, cv2.aruco.DetectorParameters())
    fast = Detector(d)
    for name in FRAMES:
        g = cv2.imread(_real(name), cv2.IMREAD_GRAYSCALE)
        c1, i1, _ = plain.detectMarkers(g)
        c2, i2 = fast.detect(g)
        ours = {int(i): c.reshape(4, 2) for c, i in zip(c2, i2.ravel())}
        for c, i in zip(c1, i1.ravel()):
            assert int(i) in ours, (name, int(i))
            # Ours refines corners to sub-pixel, the plain detector leaves them on the contour.
            assert np.max(np.linalg.norm(ours[int(i)] - c.reshape(4, 2), axis=1)) < 2.5


def test_fast_detector_reads_a_marker_whose_plate_is_the_only_large_quad():
    # CoordsDetection_test moved 4 px right and down (the frame reflected at its edges): at the reduced scale
    # the quad of marker 20 (58 px) is lost and only the plate around it is traced, large and not a
    # marker. That plate must still reach the full-resolution pass (it once was dropped for its size).
    d = cv2.aruco.getPredefinedDictionary(cv2.aruco.DICT_4X4_250)
    g = cv2.imread(_real("CoordsDetection_test"), cv2.IMREAD_GRAYSCALE)
    h, w = g.shape
    moved = cv2.copyMakeBorder(g, 8, 8, 8, 8, cv2.BORDER_REFLECT)[4 : 4 + h, 4 : 4 + w].copy()
    plain = cv2.aruco.ArucoDetector(d, cv2.aruco.DetectorParameters()).detectMarkers(moved)[1]
    assert 20 in plain.ravel()
    ours = Detector(d).detect(moved)[1]
    assert set(plain.ravel()) <= set(ours.ravel())


def _small_marker(d, mid, side, angle, rng):
    """A frame (160 x 160, uint8) with marker mid of side px on a white plate, rotated by angle
    rad, blurred and noisy like a far camera's; its outer corners (4, 2) in OpenCV's order."""
    big = 20 * (d.markerSize + 2)
    img = np.full((big * 3, big * 3), 215, np.uint8)
    img[big : 2 * big, big : 2 * big] = cv2.aruco.generateImageMarker(d, mid, big, borderBits=1)
    img = 40 + (img.astype(np.float64) * 0.8)  # black 40, white 212: a real print under lights
    c, sn = math.cos(angle) * side / big, math.sin(angle) * side / big
    m = np.array([[c, -sn, 0.0], [sn, c, 0.0]])
    m[:, 2] = np.array([80.0, 80.0]) - m[:, :2] @ np.array([1.5 * big, 1.5 * big])
    out = cv2.warpAffine(img, m, (160, 160), flags=cv2.INTER_AREA, borderValue=172)
    out = cv2.GaussianBlur(out, (0, 0), 0.8) + rng.normal(0, 3, out.shape)
    sq = np.array([[big, big], [2 * big, big], [2 * big, 2 * big], [big, 2 * big]], np.float64)
    return np.clip(out, 0, 255).astype(np.uint8), sq @ m[:, :2].T + m[:, 2]


def test_plain_blob_rule_never_takes_a_marker_for_a_blob():
    # The fast detector drops candidate quads that are one grey inside (chessboard squares) before
    # the full-resolution passes. A marker must never be one: every id of the dictionary, small
    # (15-24 px, ~2.5-4 px a bit), turned, blurred, noisy, its quad off by up to 1.5 px a corner.
    rng = np.random.default_rng(3)
    for name in ("DICT_4X4_250", "DICT_6X6_250"):
        d = cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, name))
        for mid in range(250):
            img, quad = _small_marker(d, mid, rng.uniform(15, 24), rng.uniform(0, 2 * math.pi), rng)
            quads = (quad + rng.uniform(-1.5, 1.5, (4, 2)))[None]
            assert not uniform(img, quads, d.markerSize)[0], (name, mid)
    # ...and it does take a dark square on light, and a light square on dark, for blobs.
    for fg, bg in ((40, 200), (200, 60)):
        img = np.full((160, 160), bg, np.uint8)
        img[60:82, 60:82] = fg
        img = np.clip(img + rng.normal(0, 3, img.shape), 0, 255).astype(np.uint8)
        sq = np.array([[[60, 60], [81, 60], [81, 81], [60, 81]]], np.float64)
        assert uniform(img, sq + rng.uniform(-1, 1, (1, 4, 2)), 4)[0]


def test_fast_detector_reads_markers_over_the_cut_between_its_two_bands():
    # The reduced image is read as two bands cut at 0.4 of its height that overlap by a twelfth of
    # it each side: markers over the cut up to a sixth of the frame tall are wholly in one band, the
    # taller ones are found whole by the coarse pass; each is found once. Rows: the cut, the middle.
    d = cv2.aruco.getPredefinedDictionary(cv2.aruco.DICT_4X4_250)
    sides = {7: 30, 8: 60, 9: 120, 10: 200, 11: 330}  # id: side (px); all centred on one row
    for row in (432, 540):
        rng = np.random.default_rng(5)
        img = np.clip(rng.normal(150, 12, (1080, 1920)), 0, 255).astype(np.uint8)
        x = 100
        for mid, side in sides.items():
            plate = np.full((side + side // 2,) * 2, 235, np.uint8)
            m = side // 4
            plate[m : m + side, m : m + side] = cv2.aruco.generateImageMarker(d, mid, side)
            y = row - plate.shape[0] // 2 + (3 if side == 60 else 0)  # one a little off the row
            img[y : y + plate.shape[0], x : x + plate.shape[0]] = plate
            x += plate.shape[0] + 40
        img = cv2.GaussianBlur(img, (0, 0), 0.8)
        plain = cv2.aruco.ArucoDetector(d, cv2.aruco.DetectorParameters()).detectMarkers(img)[1]
        assert sorted(plain.ravel()) == sorted(sides)
        ours = Detector(d).detect(img)[1].ravel().tolist()
        # each once, the 330 px one (0.31 of the height) too
        assert sorted(ours) == sorted(sides), row


def test_dictionary_override_and_ids_outside_the_dictionary(tmp_path, capsys):
    base = ["locate", "--image", _real("CoordsDetection_test"), "--calib", CALIB, "--field",
            "eurobot2023", "--json", str(tmp_path / "o.json")]  # fmt: skip
    assert cli(base + ["--robot", "134:300"]) == 2
    assert "robot id 134 is outside DICT_4X4_50 (ids 0-49)" in capsys.readouterr().err
    assert cli(base + ["--robot", "134:300", "--dictionary", "DICT_4X4_250"]) == 0
    d = json.loads((tmp_path / "o.json").read_text())
    assert d["dictionary"] == "DICT_4X4_250"
    assert [r["id"] for r in d["robots"] if r["ours"]] == [134]
    assert d["unknown_markers"] == [140]  # seen, neither a table marker nor a configured robot
    assert "unknown id seen: 140" in capsys.readouterr().err
    assert cli(base + ["--dictionary", "DICT_9X9_1"]) == 2
    assert "unknown ArUco dictionary" in capsys.readouterr().err
    with pytest.raises(FieldError, match="table marker id 60 is outside"):
        Field("DICT_4X4_50", [TableMarker(60, 0, 0, 100)], [], 70.0, 430.0, (3000, 2000))


def test_locate_reads_corners_from_the_edges_by_default_or_from_opencv_when_asked(tmp_path, capsys):
    base = ["locate", "--image", _real("CoordsDetection_test"), "--calib", CALIB, "--field",
            "eurobot2023", "--robot", "134:300", "--dictionary", "DICT_4X4_250"]  # fmt: skip
    got = {}
    for how in ("edges", "opencv"):
        out = tmp_path / (how + ".json")
        assert (
            cli(base + ["--json", str(out)] + (["--corners", how] if how != "edges" else [])) == 0
        )
        got[how] = json.loads(out.read_text())
    poses = [{r["id"]: (r["x_mm"], r["y_mm"]) for r in got[h]["robots"] if r["ours"]}
             for h in ("edges", "opencv")]  # fmt: skip
    assert poses[0].keys() == poses[1].keys() == {134}
    moved = math.dist(poses[0][134], poses[1][134])
    assert 0.0 < moved < 10.0, moved  # the same robot, measured from other corners
    with pytest.raises(SystemExit):
        cli(base + ["--corners", "harris"])
    assert "invalid choice: 'harris'" in capsys.readouterr().err


# ---- rendered frames: the truth is known ----------------------------------------------------------


@pytest.mark.parametrize("scale", ["rule", "tape", "size"])
def test_survey_recovers_moved_and_rescaled_markers(rules, scale):
    moves = {20: (15.0, -10.0), 21: (30.0, 0.0), 22: (0.0, -25.0), 23: (-20.0, 25.0)}
    truth = _truth_field(rules, moves, 92.0)
    views = _rendered_views(truth, np.random.default_rng(7))
    dets = _detections(rules, SMALL, views)
    t20, t23 = truth.markers[20], truth.markers[23]
    tape = math.hypot(t23.x - t20.x, t23.y - t20.y)
    s = survey(SMALL, rules, dets, 92.0 if scale == "size" else None,
               ab_mm=tape if scale == "tape" else None)  # fmt: skip
    assert s.message == "" and s.converged and s.anchor == (20, 23)
    assert s.rms_before > 2.0 and s.rms_after < 0.6
    a, b = s.anchor
    expect, k, ang = _gauge(truth, rules, a, b, scale == "rule")
    for mid, m in s.markers.items():
        err = math.hypot(m.x - expect[mid][0], m.y - expect[mid][1])
        # A scale from the printed size carries the corner bias (see vision_server/survey.py):
        # distances from A are then good to 3 %, not to the fit's sigma.
        bias = (
            0.03 * math.hypot(m.x - rules.markers[a].x, m.y - rules.markers[a].y)
            if scale == "size"
            else 0.0
        )
        assert err < 8.0 + bias and err < 3 * m.sigma_mm + 0.5 + bias, (mid, err, m.sigma_mm)
        assert abs(m.turned_deg - math.degrees(ang)) < 1.0  # the gauge turns every marker alike
    # Detected corners of a ~25 px marker sit a little inside it (blur): the fitted size is the
    # size as detected, which is what locate then uses with the same detector.
    assert abs(s.size_mm / (92.0 * k) - 1.0) < 0.03
    assert abs(s.ab_mm / tape - 1.0) < (
        0.03 if scale == "size" else 1e-9 if scale == "tape" else 0.02
    )


def test_survey_keeps_an_unseen_marker_and_refuses_a_marker_moved_between_images(rules, tmp_path):
    truth = _truth_field(rules, {21: (25.0, 10.0)}, 100.0, drop=(22,))
    views = _rendered_views(truth, np.random.default_rng(8))
    s = survey(SMALL, rules, _detections(rules, SMALL, views))
    assert s.message == ""
    assert s.markers[22].status == "not seen" and s.markers[22].moved_mm == 0.0
    m = s.markers[21]
    assert math.hypot(m.x - 2425.0, m.y - 610.0) < 3 * m.sigma_mm + 0.5, (m.x, m.y, m.sigma_mm)
    # Marker 21 knocked by 80 mm between the images: no layout fits every image; not written.
    truth = _truth_field(rules, {21: (25.0, 10.0)}, 100.0)
    knocked = _truth_field(rules, {21: (105.0, 10.0)}, 100.0)
    views = _rendered_views(truth, np.random.default_rng(9), moved_in_view=knocked)
    s = survey(SMALL, rules, _detections(rules, SMALL, views))
    assert "image 1 does not fit the others" in s.message, s.message


def test_weak_camera_pose_inflates_the_robot_sigma_and_covers_its_error(rules):
    rng = np.random.default_rng(10)
    cam = look_at((1500, -400, 1900), (1500, 1000, 0))
    two = _truth_field(rules, {}, 100.0, drop=(22, 23))  # only 20 and 21 on the table
    robot = (1, 1500.0, 1300.0, 0.4, 360.0)
    sig, err = {}, {}
    base = Renderer(rules, SMALL, cam)
    for name, f in (("four", rules), ("two", two)):
        field = Field(f.dictionary_name, list(f.markers.values()), list(rules.robots.values()),
                      70.0, 430.0, f.size_mm)  # fmt: skip
        img = base.with_field(field).frame([robot], blur_px=0.6, noise=2.0, rng=rng)
        loc = Locator(field, SMALL)
        res = loc.process(img, t=0.0)
        assert res.camera.weak == (name == "two")
        p = [q for q in res.robots if q.id == 1][0]
        sig[name], err[name] = p.sigma_xy, math.hypot(p.x - robot[1], p.y - robot[2])
        if name == "two":
            assert "only 2 table markers" in res.camera.weak_reasons[0]
            assert p.quality["sigma_camera_mm"] > 1.0
    assert sig["two"] > 2 * sig["four"]
    assert err["two"] < 3 * sig["two"] and err["four"] < 3 * sig["four"]


def test_camera_pose_stays_strong_through_occlusion_and_turns_weak_after_a_move(rules):
    loc = Locator(rules, SMALL, recheck_every=2)
    cam = look_at((1500, -400, 1900), (1500, 1000, 0))
    rng = np.random.default_rng(11)
    base = Renderer(rules, SMALL, cam)
    img = base.frame(blur_px=0.6, noise=2.0, rng=rng)
    loc.process(img, t=0.0)
    strong = loc.camera
    assert not strong.weak
    # Two markers only (the others covered) and their corners far off the average: a "move" with
    # two of two seen -> the pose from them replaces the strong one, weak, as it must be (the camera
    # did move); with no move the strong one stays.
    two = _truth_field(rules, {}, 100.0, drop=(22, 23))
    img2 = base.with_field(two).frame(blur_px=0.6, noise=2.0, rng=rng)
    for k in range(1, 5):
        loc.process(img2, t=k / 30.0)
    assert not loc.camera.weak and loc.camera.n_markers == 4  # the averages keep all four
    moved = look_at((1530, -400, 1900), (1500, 1000, 0))
    img3 = Renderer(two, SMALL, moved).frame(blur_px=0.6, noise=2.0, rng=rng)
    res = loc.process(img3, t=0.2)
    assert loc.camera_moves == 1 and res.camera.weak


def test_measure_height_from_size_and_from_a_known_point(rules, tmp_path, capsys):
    field = Field(
        rules.dictionary_name, list(rules.markers.values()), [], 70.0, 430.0, rules.size_mm
    )
    r = Renderer(field, PINHOLE, look_at((1500, -400, 1900), (1500, 1000, 0)))
    rng = np.random.default_rng(12)
    paths = []
    for k in range(5):
        p = str(tmp_path / ("s%d.png" % k))
        cv2.imwrite(p, r.frame([(5, 1200.0, 900.0, 0.3, 355.0)], blur_px=0.6, noise=2.0, rng=rng))
        paths.append(p)
    PINHOLE.save(str(tmp_path / "c.toml"))
    js = tmp_path / "h.json"
    assert cli(["measure-height", "--calib", str(tmp_path / "c.toml"), "--id", "5", "--size-mm", "70",
                "--at", "1200,900", "--json", str(js), "--images"] + paths) == 0  # fmt: skip
    d = json.loads(js.read_text())
    for part in (d["from_size"], d["from_point"], d):
        assert abs(part["height_mm"] - 355.0) < 3 * part["sigma_mm"] + 1.0, part
        assert part["sigma_mm"] < 40.0
    assert d["from_point"]["sigma_mm"] < 10.0  # a known point beats the size at 2.3 m
    assert d["from_size"]["sigma_size_mm"] > 0.0 and "use --robot 5:" in capsys.readouterr().out
    # A wrongly given size moves the height: the printed size must be measured.
    cam_corners = _detections(field, PINHOLE, [("x", cv2.imread(paths[0], 0))])[0]
    loc = Locator(field, PINHOLE)
    loc.process(cv2.imread(paths[0], 0), t=0.0)
    h_small = H.from_size(PINHOLE, loc.camera, cam_corners[5], 63.0)["height_mm"]
    assert h_small > 355.0 + 50.0  # a smaller marker that looks as big is nearer the camera


def test_cli_from_another_directory_has_help_for_every_command(tmp_path, capsys):
    # From another directory (the bench was once imported from the repository's bench/).
    r = subprocess.run([sys.executable, "-m", "vision_server", "bench", "--help"], cwd=tmp_path,
                       capture_output=True, text=True, env={**os.environ, "PYTHONPATH": ""})  # fmt: skip
    assert r.returncode == 0 and "python -m vision_server bench" in r.stdout, r.stderr
    for cmd, default in (("survey", "(default: 10)"), ("measure-height", "(default: 0.5)"),
                         ("bench", "(default: 10)")):  # fmt: skip
        with pytest.raises(SystemExit) as e:
            cli([cmd, "--help"])
        assert e.value.code == 0
        out = capsys.readouterr().out
        assert "python -m vision_server %s" % cmd in out and default in out
