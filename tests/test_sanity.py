"""A camera pose that cannot be right is refused with its likely cause named, and the command exits
non-zero: a field file of another table, a calibration of another resolution, the wrong dictionary
(real 2023 frames; locate, run and the preview)."""

import os

import cv2
import numpy as np
import pytest

from vision_server import sanity
from vision_server.__main__ import main as cli
from vision_server.field import Field
from vision_server.lens import Calibration
from vision_server.locator import Locator
from vision_server.preview import annotate

REAL = "tests/data/real/eurobot2023-robotx/"
FRAME = REAL + "CoordsDetection_test.png"
CALIB = REAL + "calib_fisheye.toml"


def _err_lines(capsys, prefix):
    return [ln for ln in capsys.readouterr().err.splitlines() if ln.startswith(prefix)]


@pytest.fixture(scope="module")
def gray():
    return cv2.imread(FRAME, cv2.IMREAD_GRAYSCALE)


@pytest.fixture
def folder(tmp_path):
    """An image folder source of the one real frame."""
    d = tmp_path / "frames"
    d.mkdir()
    os.symlink(os.path.abspath(FRAME), d / "000.png")
    return d


def _run(folder, *extra):
    return cli(["run", "--source", str(folder), "--send", "127.0.0.1:9", "--insecure",
                "--duration", "20", *extra])  # fmt: skip


def test_locate_refuses_a_field_file_of_another_table_and_names_survey(capsys):
    # The 2025 layout has the same ids at other places: the pose puts the camera under the table.
    assert cli(["locate", "--image", FRAME, "--calib", CALIB, "--field", "eurobot2025"]) == 1
    lines = _err_lines(capsys, "locate: camera pose refused")
    assert len(lines) == 1, lines
    assert "below the table" in lines[0] and "does not match this table" in lines[0]
    assert "vision_server survey" in lines[0]
    # The right layout is accepted (the refusal is not a blanket one).
    assert cli(["locate", "--image", FRAME, "--calib", CALIB, "--field", "eurobot2023"]) == 0
    assert not _err_lines(capsys, "locate: camera pose refused")


def test_run_and_the_preview_refuse_a_field_file_of_another_table(folder, capsys, gray):
    assert _run(folder, "--calib", CALIB, "--field", "eurobot2025") == 3
    lines = _err_lines(capsys, "run: error: camera pose refused")
    assert len(lines) == 1 and "survey" in lines[0], lines
    # The preview's frame says it too, in red.
    loc = Locator(Field.load("eurobot2025"), Calibration.load(CALIB))
    res = loc.process(gray, 0.0)
    assert res.camera is None and "below the table" in res.refused
    img = annotate(gray, res, loc.field, loc.calib)
    plain = annotate(gray, type(res)(), loc.field, loc.calib)
    red = (img[..., 2] > 200) & (img[..., 1] < 60) & (img[..., 0] < 60)
    red0 = (plain[..., 2] > 200) & (plain[..., 1] < 60) & (plain[..., 0] < 60)
    assert red[40:220].sum() > red0[40:220].sum() + 500


def test_a_calibration_of_another_resolution_is_refused(folder, tmp_path, capsys, gray):
    calib = Calibration.load(CALIB)
    small = calib.scaled(1280, 720)
    small.save(str(tmp_path / "720.toml"))
    assert _run(folder, "--calib", str(tmp_path / "720.toml"), "--field", "eurobot2023") == 2
    lines = _err_lines(capsys, "run: error:")
    assert len(lines) == 1 and "calibrate at this resolution" in lines[0], lines
    # A 720p calibration whose file was relabelled 1920x1080: the focal length is 2/3 of the
    # camera's, the markers reproject far worse than any real calibration leaves them.
    relabelled = Calibration(small.model, small.K, small.D, calib.size)
    relabelled.save(str(tmp_path / "relabelled.toml"))
    args = ["locate", "--image", FRAME, "--calib", str(tmp_path / "relabelled.toml"),
            "--field", "eurobot2023"]  # fmt: skip
    assert cli(args) == 1
    lines = _err_lines(capsys, "locate: camera pose refused")
    assert len(lines) == 1 and "reproject" in lines[0] and "calibrate again" in lines[0], lines


def test_the_wrong_dictionary_is_named_with_the_right_one(folder, capsys):
    args = ["--calib", CALIB, "--field", "eurobot2023", "--dictionary", "DICT_5X5_100"]
    assert cli(["locate", "--image", FRAME] + args) == 1
    lines = _err_lines(capsys, "locate: no table markers of DICT_5X5_100")
    assert len(lines) == 1 and "use --dictionary DICT_4X4_" in lines[0], lines
    assert _run(folder, "--loop", *args) == 3
    lines = _err_lines(capsys, "run: error: no table markers of DICT_5X5_100")
    assert len(lines) == 1 and "--dictionary DICT_4X4_" in lines[0], lines


def test_a_blank_frame_names_no_other_dictionary():
    blank = np.full((1080, 1920), 128, np.uint8)
    assert sanity.dictionary_problem(blank, Field.load("eurobot2023")) is None
