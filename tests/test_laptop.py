"""The laptop's set-up commands: a board sized to a sheet, locate's readable summary (real 2023
frame)."""

import json
import re

import cv2
import pytest

from vision_server.__main__ import main as cli
from vision_server.calibrate import Board

REAL = "tests/data/real/eurobot2023-robotx/"


@pytest.mark.parametrize("paper,page_px", [("A4", (1188, 840)), ("A3", (1680, 1188))])
def test_board_for_a_sheet_fits_it_and_is_found(tmp_path, capsys, paper, page_px):
    out = tmp_path / "b.png"
    spec = "charuco:9x6:40:30:DICT_5X5_1000"  # 440 x 320 mm as given: larger than A3
    assert cli(["board", "--board", spec, "--out", str(out), "--paper", paper]) == 0
    text = capsys.readouterr().out
    img = cv2.imread(str(out), cv2.IMREAD_GRAYSCALE)
    assert (img.shape[1], img.shape[0]) == page_px  # the whole sheet at 4 px/mm
    used = re.search(r"--board (\S+)", text).group(1)
    b = Board(used)
    assert b.square < 40 and abs(b.marker / b.square - 0.75) < 0.01
    mm = re.search(r"(\d+) x (\d+) mm with its margin", text).groups()
    long_side, short_side = {"A4": (297, 210), "A3": (420, 297)}[paper]
    assert max(map(int, mm)) <= long_side - 20 and min(map(int, mm)) <= short_side - 20
    assert len(b.find(img)[0]) == 8 * 5  # every inner corner
    # Without --paper the same board is written at its size, with a warning that it is over A3.
    assert cli(["board", "--board", spec, "--out", str(out)]) == 0
    assert "larger than A3" in capsys.readouterr().err


def test_locate_prints_a_readable_summary_beside_its_json(tmp_path, capsys):
    js = tmp_path / "o.json"
    args = ["locate", "--image", REAL + "LocatorNet_2.png", "--calib", REAL + "calib_fisheye.toml",
            "--field", "eurobot2023", "--robot", "82:300", "--dictionary", "DICT_4X4_250",
            "--json", str(js)]  # fmt: skip
    assert cli(args) == 0
    out = capsys.readouterr().out
    d = json.loads(js.read_text())
    x, y, z = d["camera"]["position_mm"]
    assert "camera at x %.0f, y %.0f, z %.0f mm" % (x, y, z) in out
    assert re.search(r"looking \d+ deg down", out) and "3 table markers" in out
    assert "camera pose WEAK:" in out or "camera pose strong" in out
    r = d["robots"][0]
    assert "robot 82: x %.1f, y %.1f mm" % (r["x_mm"], r["y_mm"]) in out
    assert re.search(r"robot 82: .* -?\d+\.\d deg", out)
    assert not out.lstrip().startswith("{")  # the JSON goes to the file, not the terminal
