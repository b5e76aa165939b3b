"""Camera calibration from chessboard or ChArUco views, with both lens models (host).

    python -m vision_server calibrate --images DIR --board chessboard:9x6 --out calib.toml
    python -m vision_server calibrate --images DIR --board charuco:9x6:40:30:DICT_5X5_1000:legacy ...
    python -m vision_server board --board charuco:9x6:40:30:DICT_5X5_1000 --out board.png

Both the pinhole model (k1 k2 p1 p2 k3) and the fisheye model are fitted; the tool says which fits,
prints the RMS and per-image reprojection errors, and refuses to save a calibration whose RMS is
above the threshold (1.5 px) unless forced.
"""

import glob
import math
import os

import cv2
import numpy as np

from pi.progress import Progress
from vision_server.lens import Calibration, CalibrationError

IMAGE_EXT = (".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff")
DIAGNOSE_AFTER = 3  # views in a row without the board: try the other conventions on one of them


PAPER_MM = {"A4": (297.0, 210.0), "A3": (420.0, 297.0)}  # long and short side
PRINT_MARGIN_MM = 10.0  # what most printers leave unprinted at each edge


class Board:
    """A calibration target parsed from 'chessboard:COLSxROWS[:SQUARE_MM]' (inner corners) or
    'charuco:SQX xSQY:SQUARE_MM:MARKER_MM:DICT[:legacy]' (squares)."""

    def __init__(self, spec):
        parts = spec.split(":")
        self.kind = parts[0]
        try:
            cols, rows = (int(v) for v in parts[1].lower().split("x"))
            if self.kind == "chessboard":
                self.pattern = (cols, rows)
                self.square = float(parts[2]) if len(parts) > 2 else 1.0
                grid = np.zeros((rows * cols, 3), np.float32)
                grid[:, :2] = np.mgrid[0:cols, 0:rows].T.reshape(-1, 2) * self.square
                self.grid = grid
            elif self.kind == "charuco":
                self.square, self.marker = float(parts[2]), float(parts[3])
                dictionary = cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, parts[4]))
                self.board = cv2.aruco.CharucoBoard(
                    (cols, rows), self.square, self.marker, dictionary
                )
                self.board.setLegacyPattern(len(parts) > 5 and parts[5] == "legacy")
                self.detector = cv2.aruco.CharucoDetector(self.board)
            else:
                raise ValueError
        except (ValueError, IndexError, AttributeError):
            raise CalibrationError(
                "board %r: use chessboard:COLSxROWS[:SQUARE_MM] (inner corners) or "
                "charuco:SQXxSQY:SQUARE_MM:MARKER_MM:DICT[:legacy]" % spec
            ) from None
        self.spec = spec

    def alternatives(self):
        """Board specs a user may have meant: the other size convention, the other ChArUco pattern."""
        parts = self.spec.split(":")
        cols, rows = (int(v) for v in parts[1].lower().split("x"))
        sizes = [(cols - 1, rows - 1), (cols + 1, rows + 1)]
        out = []
        if self.kind == "chessboard":
            for c, r in sizes:
                if c >= 2 and r >= 2:
                    out.append(":".join([parts[0], "%dx%d" % (c, r)] + parts[2:]))
            return out
        legacy = len(parts) > 5 and parts[5] == "legacy"
        base = parts[:5]

        def spec(c, r, leg):
            return ":".join([base[0], "%dx%d" % (c, r)] + base[2:] + (["legacy"] if leg else []))

        # Ties go to the first: the other pattern at this size, then other sizes keeping it.
        out.append(spec(cols, rows, not legacy))
        for leg in (legacy, not legacy):
            out += [spec(c, r, leg) for c, r in sizes if c >= 2 and r >= 2]
        return out

    def diagnose(self, gray):
        """A hint naming the spec that finds the board in this view where ours does not, or None."""
        best = None
        for spec in self.alternatives():
            found = Board(spec).find(gray)
            if found is not None and (best is None or len(found[0]) > len(best[1][0])):
                best = (spec, found)
        if best is None:
            return None
        spec, found = best
        if self.kind == "chessboard":
            why = "a chessboard is given by its INNER corners (squares - 1 each way)"
        else:
            why = ("a ChArUco board is given by its SQUARES, and boards printed by OpenCV "
                   "before 4.6 may need ':legacy' (the patterns differ when the rows are even)")  # fmt: skip
        return ("the board is not found with %r but %r finds %d points: %s"
                % (self.spec, spec, len(found[0]), why))  # fmt: skip

    def find(self, gray):
        """(object points (N, 3), image points (N, 2)) in one view, or None."""
        if self.kind == "chessboard":
            flags = cv2.CALIB_CB_ADAPTIVE_THRESH | cv2.CALIB_CB_NORMALIZE_IMAGE
            # Find on a reduced copy (fast on big frames), then refine at full resolution.
            scale = min(1.0, 1280.0 / max(gray.shape))
            small = (
                cv2.resize(gray, None, fx=scale, fy=scale, interpolation=cv2.INTER_AREA)
                if scale < 1
                else gray
            )
            ok, corners = cv2.findChessboardCorners(small, self.pattern, flags)
            if not ok:
                return None
            corners = corners / scale
            win = max(5, int(round(0.5 / scale * 5)))
            crit = (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_MAX_ITER, 50, 1e-3)
            corners = cv2.cornerSubPix(gray, corners.astype(np.float32), (win, win), (-1, -1), crit)
            return self.grid.copy(), corners.reshape(-1, 2)
        cc, ci, _mc, _mi = self.detector.detectBoard(gray)
        if ci is None or len(ci) < 8:
            return None
        obj, img = self.board.matchImagePoints(cc, ci)
        return obj.reshape(-1, 3).astype(np.float32), img.reshape(-1, 2).astype(np.float32)

    def squares(self):
        """Squares across and down (the printed board is one square wider each side)."""
        if self.kind == "chessboard":
            return self.pattern[0] + 1, self.pattern[1] + 1
        w, h = self.board.getChessboardSize()
        return int(w), int(h)

    def for_paper(self, paper, margin_mm=PRINT_MARGIN_MM):
        """(Board, landscape) of this pattern with the largest whole-mm squares that fit on paper
        ('A4' or 'A3') inside the printer's margin, a white square's margin round it; a ChArUco
        board keeps its marker-to-square ratio."""
        pw, ph = PAPER_MM[paper]
        cols, rows = self.squares()
        best = None
        for landscape in (True, False):
            w, h = (max(pw, ph), min(pw, ph)) if landscape else (min(pw, ph), max(pw, ph))
            sq = math.floor(min((w - 2 * margin_mm) / (cols + 2), (h - 2 * margin_mm) / (rows + 2)))
            if best is None or sq > best[0]:
                best = (sq, landscape)
        sq, landscape = best
        if sq < 5:
            raise CalibrationError("board %s does not fit on %s with squares of 5 mm or more"
                                   % (self.spec, paper))  # fmt: skip
        parts = self.spec.split(":")
        if self.kind == "chessboard":
            spec = "%s:%s:%d" % (parts[0], parts[1], sq)
        else:
            marker = math.floor(sq * self.marker / self.square * 10) / 10
            spec = ":".join([parts[0], parts[1], "%d" % sq, "%g" % marker] + parts[4:])
        return Board(spec), landscape

    def image(self, px_per_mm=4.0, page_mm=None):
        """A printable picture of the board."""
        if self.kind == "chessboard":
            cols, rows = self.pattern[0] + 1, self.pattern[1] + 1
            s = int(round(max(self.square, 20.0) * px_per_mm))
            img = np.full(((rows + 2) * s, (cols + 2) * s), 255, np.uint8)
            for r in range(rows):
                for c in range(cols):
                    if (r + c) % 2 == 0:
                        img[(r + 1) * s : (r + 2) * s, (c + 1) * s : (c + 2) * s] = 0
        else:
            w, h = self.board.getChessboardSize()
            s = int(round(self.square * px_per_mm))
            img = self.board.generateImage((w * s + 2 * s, h * s + 2 * s), marginSize=s)
        return img if page_mm is None else _on_page(img, page_mm, px_per_mm)


def _on_page(img, page_mm, px_per_mm):
    """img centred on a white page of page_mm (w, h) at px_per_mm (the page's own pixels)."""
    pw, ph = (int(round(v * px_per_mm)) for v in page_mm)
    page = np.full((ph, pw), 255, np.uint8)
    y, x = (ph - img.shape[0]) // 2, (pw - img.shape[1]) // 2
    page[y : y + img.shape[0], x : x + img.shape[1]] = img
    return page


def load_views(paths, board, progress=None):
    """[(path, obj, img)] of the views where the board was found; image size (w, h)."""
    views, size = [], None
    misses = 0
    prog = Progress("calibrate", len(paths), "images")  # time left
    for k, path in enumerate(paths):
        gray = cv2.imread(path, cv2.IMREAD_GRAYSCALE)
        if gray is None:
            if progress:
                progress("%s: not an image I can read, skipped" % path)
            continue
        h, w = gray.shape
        if size is None:
            size = (w, h)
        elif size != (w, h):
            raise CalibrationError(
                "%s is %dx%d but the first image is %dx%d: one resolution per calibration"
                % (path, w, h, size[0], size[1])
            )
        found = board.find(gray)
        if progress:
            progress(
                "[%d/%d] %s: %s  (%s)"
                % (
                    k + 1,
                    len(paths),
                    os.path.basename(path),
                    "%d points" % len(found[0]) if found else "board not found",
                    prog.eta_text(k + 1),
                )
            )
        if found is not None:
            views.append((path, found[0], found[1]))
        else:
            misses += 1
            if misses == DIAGNOSE_AFTER:
                # A wrong convention fails (nearly) every view: say so now, not once per view.
                hint = board.diagnose(gray)
                if hint:
                    raise CalibrationError(hint)
    return views, size


def _per_view(calib, views, rvecs, tvecs):
    errs = []
    for (_p, obj, img), rv, tv in zip(views, rvecs, tvecs):
        proj = calib.project(obj, rv, tv)
        errs.append(float(np.sqrt(np.mean(np.sum((proj - img) ** 2, axis=1)))))
    return errs


def fit(views, size, model):
    """(Calibration, per-view RMS list) of one lens model; CalibrationError if it cannot be fitted."""
    if len(views) < 3:
        raise CalibrationError(
            "the board was found in %d views; at least 3 are needed (15-30 is good). Check the "
            "board spec: chessboard:COLSxROWS counts inner corners, charuco:SQXxSQY counts squares "
            "(':legacy' for boards printed by OpenCV before 4.6)" % len(views)
        )
    obj = [v[1] for v in views]
    img = [v[2] for v in views]
    if model == "pinhole":
        rms, K, D, rvecs, tvecs = cv2.calibrateCamera(obj, img, size, None, None)
    else:
        flags = cv2.fisheye.CALIB_RECOMPUTE_EXTRINSIC | cv2.fisheye.CALIB_FIX_SKEW
        crit = (cv2.TERM_CRITERIA_COUNT + cv2.TERM_CRITERIA_EPS, 200, 1e-9)
        try:
            rms, K, D, rvecs, tvecs = cv2.fisheye.calibrate(
                [o.reshape(-1, 1, 3).astype(np.float64) for o in obj],
                [i.reshape(-1, 1, 2).astype(np.float64) for i in img],
                size,
                None,
                None,
                flags=flags,
                criteria=crit,
            )
        except cv2.error as e:
            raise CalibrationError(
                "the fisheye fit failed: %s" % str(e).strip().splitlines()[-1]
            ) from None
    calib = Calibration(model, K, D, size, rms, note="%d views" % len(views))
    return calib, _per_view(calib, views, rvecs, tvecs)


def calibrate(paths, board, models=("pinhole", "fisheye"), threshold=1.5, progress=None):
    """Fit each model; returns (results {model: (calib, per_view) or error text}, best model, verdict)."""
    views, size = load_views(paths, board, progress)
    results = {}
    for m in models:
        try:
            results[m] = fit(views, size, m)
        except CalibrationError as e:
            results[m] = str(e)
    fitted = {m: r for m, r in results.items() if not isinstance(r, str)}
    if not fitted:
        raise CalibrationError("; ".join("%s: %s" % kv for kv in results.items()))
    best = min(fitted, key=lambda m: fitted[m][0].rms_px)
    lines = []
    for m, r in results.items():
        if isinstance(r, str):
            lines.append("%s: %s" % (m, r))
        else:
            ok = r[0].rms_px <= threshold
            lines.append(
                "%s model: RMS %.3f px: %s"
                % (m, r[0].rms_px, "fits" if ok else "does NOT fit (above %.2f px)" % threshold)
            )
    # Prefer the simpler pinhole model when it fits nearly as well.
    if (
        "pinhole" in fitted
        and best != "pinhole"
        and fitted["pinhole"][0].rms_px <= min(threshold, 1.1 * fitted[best][0].rms_px)
    ):
        best = "pinhole"
    lines.append("use the %s model" % best)
    return results, best, "\n".join(lines), views


def image_paths(folder):
    """Images of a folder, sorted; CalibrationError if there are none."""
    paths = sorted(p for p in glob.glob(os.path.join(folder, "*")) if p.lower().endswith(IMAGE_EXT))
    if not paths:
        raise CalibrationError("no images (%s) in %s" % (", ".join(IMAGE_EXT), folder))
    return paths
