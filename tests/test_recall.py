"""What the plain ArUco detector finds, ours finds too: real 2023 frames blurred, dimmed and rescaled
(copies a camera could give), by the fast detector alone and by the Locator's full-frame search."""

import cv2
import numpy as np
import pytest

from vision_server.detect import Detector
from vision_server.field import Field
from vision_server.lens import Calibration
from vision_server.locator import Locator

REAL = "tests/data/real/eurobot2023-robotx/"
FRAMES = ("CoordsDetection_test", "LocatorNet_2", "LocatorNet_img")
TABLE = {20, 21, 22, 23}


@pytest.fixture(scope="module")
def frames():
    return {n: cv2.imread(REAL + n + ".png", cv2.IMREAD_GRAYSCALE) for n in FRAMES}


def _ids(found):
    return set() if found is None else {int(i) for i in np.ravel(found)}


def _rescaled(g, f):
    """g scaled by f about its top-left corner, grey-padded back to its size (a farther camera)."""
    h, w = g.shape
    r = cv2.resize(g, None, fx=f, fy=f, interpolation=cv2.INTER_AREA)
    out = np.full((h, w), 128, np.uint8)
    out[: r.shape[0], : r.shape[1]] = r[:h, :w]
    return out


def test_fast_detector_finds_the_table_markers_of_blurred_and_dimmed_frames(frames):
    # A blurred border's edge is too shallow for the 3 px window on the reduced image (the plain
    # detector's 13 and 23 px windows see it): the coarse pass on half that image does.
    d = cv2.aruco.getPredefinedDictionary(cv2.aruco.DICT_4X4_250)
    plain = cv2.aruco.ArucoDetector(d, cv2.aruco.DetectorParameters())
    fast = Detector(d)
    for name, g in frames.items():
        for how, img in (("blur 2 px", cv2.GaussianBlur(g, (0, 0), 2.0)), ("dim", g // 2)):
            want = _ids(plain.detectMarkers(img)[1]) & TABLE
            assert want, (name, how)
            assert want <= _ids(fast.detect(img)[1]), (name, how)


def test_locator_searches_again_for_a_table_marker_the_fast_pass_lost(frames):
    # 0.8 of the frame: marker 23 is 26 x 10 px, and the fast pass's reduced image loses it; the
    # field says it is there, so the full-frame search reads the frame with the plain detector's
    # windows as well, on the first frame already.
    img = _rescaled(frames["CoordsDetection_test"], 0.8)
    d = cv2.aruco.getPredefinedDictionary(cv2.aruco.DICT_4X4_50)
    want = _ids(cv2.aruco.ArucoDetector(d).detectMarkers(img)[1]) & TABLE
    assert 23 in want
    loc = Locator(Field.load("eurobot2023"), Calibration.load(REAL + "calib_fisheye.toml"))
    _corners, ids = loc.detect_full(img)
    assert want <= set(ids) and loc.counts["fallback"] == 1
