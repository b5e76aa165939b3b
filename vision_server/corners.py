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

import math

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
_SIDES = np.arange(4)


def refine(gray, corners, bits=4, calib=None):
    """(corners (4, 2) px, True) refined from the edges of a marker's black border, or the corners
    given and False where the edges cannot be measured (low contrast, partly hidden, at the image
    edge). corners: (4, 2) px in OpenCV order; bits: the dictionary's marker size (cells a side,
    without the one-cell border); calib: lens.Calibration, to fit the lines undistorted (or None)."""
    # Four corners: their own arithmetic in Python floats (numpy's per-call cost is most of the time
    # on arrays this small), the profiles across the edges in numpy.
    c0 = np.asarray(corners, np.float64).reshape(4, 2)
    pl = c0.tolist()
    if not all(math.isfinite(v) for q in pl for v in q):
        return c0, False
    sides = [math.hypot(pl[k - 3][0] - pl[k][0], pl[k - 3][1] - pl[k][1]) for k in range(4)]
    cell = (sum(sides) / 4.0) / (bits + 2)
    # The marker's neighbourhood only, in floats (the profiles are interpolated).
    h, w = gray.shape[:2]
    pad = int(math.ceil(cell * (MAX_MOVE + REACH))) + 4
    xs, ys = [q[0] for q in pl], [q[1] for q in pl]
    x0, y0 = max(math.floor(min(xs)) - pad, 0), max(math.floor(min(ys)) - pad, 0)
    x1, y1 = min(math.ceil(max(xs)) + pad + 1, w), min(math.ceil(max(ys)) + pad + 1, h)
    if x1 - x0 < 8 or y1 - y0 < 8:
        return c0, False
    g = gray[y0:y1, x0:x1].astype(np.float32)
    at = (float(x0), float(y0))
    c = c0
    for _ in range(ITERATIONS):
        lines = _edge_lines(g, [(x - at[0], y - at[1]) for x, y in c.tolist()], bits, calib, at)
        if lines is None:
            return c0, False
        c = _meet(lines)
        if c is None:
            return c0, False
        if calib is not None:
            c = calib.distort_normalized(c)
        c = np.asarray(c, np.float64).reshape(4, 2)
        if not np.all(np.isfinite(c)):
            return c0, False
    lim = max(MAX_MOVE * cell, 1.0)
    if any(math.hypot(x - p[0], y - p[1]) > lim for (x, y), p in zip(c.tolist(), pl)):
        return c0, False
    return c, True


def _edge_lines(g, c, bits, calib, at):
    """Per side k (corner k to k+1): a line (point, unit direction), or None if a side fails.
    g: the image around the marker, whose pixel (0, 0) is the frame's pixel at (x, y); c: the four
    corners in g [(x, y)]. The four sides are measured together (one remap, one undistortion): the
    same profiles as one side at a time, each side with as many profiles and samples as the longest
    needs."""
    h, w = g.shape[:2]
    cx, cy = sum(q[0] for q in c) / 4.0, sum(q[1] for q in c) / 4.0
    side, along, normal = [], [], []
    for k in range(4):
        (xa, ya), (xb, yb) = c[k], c[k - 3]
        n = math.hypot(xb - xa, yb - ya)
        ax, ay = (xb - xa) / n, (yb - ya) / n
        nx, ny = ay, -ax
        if (cx - xa) * nx + (cy - ya) * ny > 0:
            nx, ny = -nx, -ny  # outward, towards the white margin
        side.append(n)
        along.append((ax, ay))
        normal.append((nx, ny))
    # The black border is a cell thick across a side: the neighbouring sides' cells.
    reach = [max(REACH * min(side[k - 3], side[k - 1]) / (bits + 2), 1.0) for k in range(4)]
    n_t = max(int(max(side) * (SPAN[1] - SPAN[0])), MIN_POINTS)
    n_off = 2 * int(math.ceil(max(reach) * 4)) + 1
    # The samples reach farthest at the ends of their span: all inside the image?
    t0, t1 = SPAN[0], SPAN[0] + (SPAN[1] - SPAN[0]) / (n_t - 1) * (n_t - 1)
    for (xa, ya), n, (ax, ay), (nx, ny), r in zip(c, side, along, normal, reach):
        for t in (t0 * n, t1 * n):
            for o in (-r, r):
                x, y = xa + t * ax + o * nx, ya + t * ay + o * ny
                if x < 0 or y < 0 or x > w - 1 or y > h - 1:
                    return None
    cc, side = np.array(c, np.float64), np.array(side)
    along, normal, reach = np.array(along), np.array(normal), np.array(reach)
    ts = (SPAN[0] + (SPAN[1] - SPAN[0]) / (n_t - 1) * np.arange(n_t))[None, :] * side[:, None]
    offs = (np.arange(n_off) * (2.0 / (n_off - 1)) - 1.0)[None, :] * reach[:, None]  # (4, n_off) px
    pts = (
        cc[:, None, None, :]
        + ts[:, :, None, None] * along[:, None, None, :]
        + offs[:, None, :, None] * normal[:, None, None, :]
    )  # (4, n_t, n_off, 2) fmt: skip
    flat = pts.reshape(-1, 2).astype(np.float32)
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
    den = p1 - p0  # > 0 where an edge was crossed; elsewhere the point is not used
    frac = np.divide(-p0, den, out=np.zeros_like(den), where=den != 0)
    o = offs[k, j] + frac * step[:, None]
    base = (cc + at)[:, None, :] + ts[..., None] * along[:, None, :]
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
    """Corner k where side k-1 and side k meet: (4, 2) [(x, y)], None where two are parallel."""
    m, d = (a.tolist() for a in lines)
    out = []
    for k in range(4):
        (mx, my), (dx, dy) = m[k], d[k]
        (ax, ay), (ex, ey) = m[k - 1], d[k - 1]  # side k-1
        det = ex * (-dy) - (-dx) * ey
        if abs(det) < 1e-9:
            return None
        s = ((mx - ax) * (-dy) - (-dx) * (my - ay)) / det
        out.append((ax + s * ex, ay + s * ey))
    return out
