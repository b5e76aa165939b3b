"""Marker corners from the four edges of the black border: lines fitted to the edge along each side,
intersected (host).

OpenCV's sub-pixel corners (CORNER_REFINE_SUBPIX) look at a few pixels around each corner: its
window is 0.3 of a marker cell, 3 x 3 px on a 30 px marker, and a blurred corner pulls the estimate
inside the square by an amount that depends on the corner's angle in the image. On rendered frames
(default camera, far side of the table) that left corners 0.6 px off and the marker's yaw 1-2
degrees off, by position and yaw (docs/vision.md). An edge is straight along the whole side:
its sub-pixel position is measured across it at many points, away from the corners, and each
corner is where two fitted edge lines meet. With a calibration the lines are fitted in undistorted
normalised coordinates, where the straight edges of a flat marker are straight.
"""

import cv2
import numpy as np

SPAN = (0.15, 0.85)  # the part of each side measured (fraction of its length from its first corner)
REACH = 0.5  # profiles across an edge reach this far each side (marker cells): black border inside
MIN_POINTS = 5  # edge points a side needs for its line
MIN_CLEAN = 0.5  # of the profiles across a side, at least this fraction must cross the edge once
MIN_CONTRAST = 20.0  # grey levels between the black border and the white margin
# A refined corner this far from the detector's (cells) is not trusted: a line on the wrong edge
# (the inner bits, the margin's outer edge) is a cell away or more; OpenCV's own corners were
# measured up to 0.6 cell off on small far markers.
MAX_MOVE = 1.0
# One line fit along the detector's sides. A second along the fitted sides was measured on 41
# rendered poses (tests/test_corners.py's draw): yaw RMS 0.027 deg against 0.024 with one fit,
# position mean 0.029 mm against 0.034: not worth its time.
ITERATIONS = 1
# Of the image along the profiles: measured (sim.camera_map), linear interpolation left 0.07 deg RMS
# of yaw error, cubic 0.05.
INTERPOLATION = cv2.INTER_CUBIC
_NEXT, _PREV = np.array([1, 2, 3, 0]), np.array([3, 0, 1, 2])  # side k+1 and side k-1 of side k
_SIDES = np.arange(4)


def refine(gray, corners, bits=4, calib=None):
    """(corners (4, 2) px, True) refined from the edges of a marker's black border, or the corners
    given and False where the edges cannot be measured (low contrast, partly hidden, at the image
    edge). corners: (4, 2) px in OpenCV order; bits: the dictionary's marker size (cells a side,
    without the one-cell border); calib: lens.Calibration, to fit the lines undistorted (or None)."""
    c0 = np.asarray(corners, np.float64).reshape(4, 2)
    if not np.all(np.isfinite(c0)):
        return c0, False
    cell = float(np.mean(np.linalg.norm(c0[_NEXT] - c0, axis=1))) / (bits + 2)
    # The marker's neighbourhood only, in floats (the profiles are interpolated).
    h, w = gray.shape[:2]
    pad = int(np.ceil(cell * (MAX_MOVE + REACH))) + 4
    x0, y0 = np.maximum(np.floor(c0.min(axis=0)).astype(int) - pad, 0)
    x1, y1 = np.minimum(np.ceil(c0.max(axis=0)).astype(int) + pad + 1, (w, h))
    if x1 - x0 < 8 or y1 - y0 < 8:
        return c0, False
    g = gray[y0:y1, x0:x1].astype(np.float32)
    at = np.array([x0, y0], np.float64)
    c = c0
    for _ in range(ITERATIONS):
        lines = _edge_lines(g, c - at, bits, calib, at)
        if lines is None:
            return c0, False
        c = _meet(lines)
        if calib is not None:
            c = calib.distort_normalized(c)
        if not np.all(np.isfinite(c)):
            return c0, False
    if np.max(np.linalg.norm(c - c0, axis=1)) > max(MAX_MOVE * cell, 1.0):
        return c0, False
    return c, True


def _edge_lines(g, c, bits, calib, at):
    """Per side k (corner k to k+1): a line (point, unit direction), or None if a side fails.
    g: the image around the marker, whose pixel (0, 0) is the frame's pixel at; c: corners in g.
    The four sides are measured together (one remap, one undistortion): the same profiles as one
    side at a time, each side with as many profiles and samples as the longest needs."""
    h, w = g.shape[:2]
    centre = c.mean(axis=0)
    nxt = c[_NEXT]
    side = np.linalg.norm(nxt - c, axis=1)  # (4,)
    along = (nxt - c) / side[:, None]
    normal = np.column_stack([along[:, 1], -along[:, 0]])
    inward = np.einsum("ij,ij->i", centre - c, normal) > 0
    normal[inward] *= -1.0  # outward, towards the white margin
    # The black border is a cell thick across a side: the neighbouring sides' cells.
    cell = np.minimum(side[_NEXT], side[_PREV]) / (bits + 2)
    reach = np.maximum(REACH * cell, 1.0)  # (4,)
    n_t = max(int(side.max() * (SPAN[1] - SPAN[0])), MIN_POINTS)
    n_off = 2 * int(np.ceil(reach.max() * 4)) + 1
    ts = (SPAN[0] + (SPAN[1] - SPAN[0]) / (n_t - 1) * np.arange(n_t))[None, :] * side[:, None]
    offs = (np.arange(n_off) * (2.0 / (n_off - 1)) - 1.0)[None, :] * reach[:, None]  # (4, n_off) px
    pts = (
        c[:, None, None, :]
        + ts[:, :, None, None] * along[:, None, None, :]
        + offs[:, None, :, None] * normal[:, None, None, :]
    )  # (4, n_t, n_off, 2) fmt: skip
    flat = pts.reshape(-1, 2)
    if flat.min() < 0 or np.any(flat.max(axis=0) > (w - 1, h - 1)):
        return None
    flat = flat.astype(np.float32)
    prof = cv2.remap(g, flat[:, 0], flat[:, 1], INTERPOLATION).reshape(4, n_t, n_off)
    ends = np.sort(prof[:, :, [0, -1]], axis=1)  # np.median's figures, without its overhead
    mid = ends[:, [(n_t - 1) // 2, n_t // 2]].mean(axis=1)
    inner, outer = mid[:, 0], mid[:, 1]
    if np.any(outer - inner < MIN_CONTRAST):
        return None
    p = prof - 0.5 * (inner + outer)[:, None, None]  # < 0 on the black border, > 0 on the margin
    up = (p[..., :-1] < 0) & (p[..., 1:] >= 0)  # (4, n_t, n_off - 1)
    one = up.sum(axis=2) == 1  # one crossing only: a clean edge there
    if np.any(one.sum(axis=1) < max(MIN_POINTS, MIN_CLEAN * n_t)):
        return None
    j = np.argmax(up, axis=2)  # (4, n_t)
    k, t = _SIDES[:, None], np.arange(n_t)[None, :]
    p0, p1 = p[k, t, j], p[k, t, j + 1]
    step = offs[:, 1] - offs[:, 0]
    with np.errstate(divide="ignore", invalid="ignore"):
        o = offs[k, j] + (-p0 / (p1 - p0)) * step[:, None]
    base = (c + at)[:, None, :] + ts[..., None] * along[:, None, :]
    edge = base + o[..., None] * normal[:, None, :]  # (4, n_t, 2) frame px
    if calib is not None:
        edge = calib.normalized(edge.reshape(-1, 2)).reshape(4, n_t, 2)
    return _fit_sides(edge, one)


def _fit_sides(pts, ok):
    """Lines (point (4, 2), unit direction (4, 2)) of the four sides' edge points pts (4, n, 2)
    where ok (4, n): total least squares, refitted without the points far off the first fit (a
    robot or a glint across the edge); None if a side has too few points left."""
    pts = np.where(ok[..., None], pts, 0.0)  # the points not ok may be inf or nan: never used
    keep = ok
    rows = _SIDES
    for _ in range(2):
        w = keep.astype(np.float64)
        n = w.sum(axis=1)
        if np.any(n < MIN_POINTS):
            return None
        m = np.einsum("knj,kn->kj", pts, w) / n[:, None]
        d0 = (pts - m[:, None, :]) * w[..., None]
        s = np.einsum("kni,knj->kij", d0, d0)  # each side's 2x2 scatter
        ang = 0.5 * np.arctan2(2.0 * s[:, 0, 1], s[:, 0, 0] - s[:, 1, 1])  # its principal axis
        cos, sin = np.cos(ang), np.sin(ang)
        r = np.abs((pts[..., 1] - m[:, 1, None]) * cos[:, None]
                   - (pts[..., 0] - m[:, 0, None]) * sin[:, None])  # fmt: skip
        srt = np.sort(np.where(keep, r, np.inf), axis=1)  # the valid ones first
        ni = n.astype(int)
        med = 0.5 * (srt[rows, (ni - 1) // 2] + srt[rows, ni // 2])
        again = keep & (r <= np.maximum(3.0 * 1.4826 * med, 1e-9)[:, None])
        if np.array_equal(again, keep):
            break
        keep = again
    return m, np.column_stack([cos, sin])


def _meet(lines):
    """Corner k where side k-1 and side k meet: (4, 2), nan where they are parallel."""
    m, d = lines
    m1, d1 = m[_PREV], d[_PREV]  # side k-1
    det = d1[:, 0] * (-d[:, 1]) - (-d[:, 0]) * d1[:, 1]
    rhs = m - m1
    with np.errstate(divide="ignore", invalid="ignore"):
        s = (rhs[:, 0] * (-d[:, 1]) - (-d[:, 0]) * rhs[:, 1]) / det
    out = m1 + s[:, None] * d1
    out[np.abs(det) < 1e-9] = np.nan
    return out
