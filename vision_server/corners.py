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
ITERATIONS = 2  # fit, then fit again along the refined sides
# Of the image along the profiles: measured (sim.camera_map), linear interpolation left 0.07 deg RMS
# of yaw error, cubic 0.05.
INTERPOLATION = cv2.INTER_CUBIC


def refine(gray, corners, bits=4, calib=None):
    """(corners (4, 2) px, True) refined from the edges of a marker's black border, or the corners
    given and False where the edges cannot be measured (low contrast, partly hidden, at the image
    edge). corners: (4, 2) px in OpenCV order; bits: the dictionary's marker size (cells a side,
    without the one-cell border); calib: lens.Calibration, to fit the lines undistorted (or None)."""
    c0 = np.asarray(corners, np.float64).reshape(4, 2)
    if not np.all(np.isfinite(c0)):
        return c0, False
    cell = float(np.mean(np.linalg.norm(np.roll(c0, -1, axis=0) - c0, axis=1))) / (bits + 2)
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
    g: the image around the marker, whose pixel (0, 0) is the frame's pixel at; c: corners in g."""
    h, w = g.shape[:2]
    centre = c.mean(axis=0)
    side = np.linalg.norm(np.roll(c, -1, axis=0) - c, axis=1)
    out = []
    for k in range(4):
        a, b = c[k], c[(k + 1) % 4]
        along = (b - a) / side[k]
        normal = np.array([along[1], -along[0]])
        if np.dot(centre - a, normal) > 0:
            normal = -normal  # outward, towards the white margin
        # The black border is a cell thick across this side: the neighbouring sides' cells.
        cell = min(side[(k + 1) % 4], side[(k + 3) % 4]) / (bits + 2)
        reach = max(REACH * cell, 1.0)
        n_t = max(int(side[k] * (SPAN[1] - SPAN[0])), MIN_POINTS)
        ts = np.linspace(SPAN[0], SPAN[1], n_t) * side[k]
        offs = np.linspace(-reach, reach, 2 * int(np.ceil(reach * 4)) + 1)
        pts = a + ts[:, None, None] * along + offs[None, :, None] * normal  # (n_t, n_off, 2)
        if pts.min() < 0 or np.any(pts[..., 0] > w - 1) or np.any(pts[..., 1] > h - 1):
            return None
        prof = cv2.remap(g, pts[..., 0].astype(np.float32), pts[..., 1].astype(np.float32),
                         INTERPOLATION)  # fmt: skip
        inner, outer = np.median(prof[:, 0]), np.median(prof[:, -1])
        if outer - inner < MIN_CONTRAST:
            return None
        p = prof - 0.5 * (inner + outer)  # < 0 on the black border, > 0 on the white margin
        up = (p[:, :-1] < 0) & (p[:, 1:] >= 0)
        one = up.sum(axis=1) == 1  # one crossing only: a clean edge there
        if one.sum() < max(MIN_POINTS, MIN_CLEAN * n_t):
            return None
        rows = np.flatnonzero(one)
        j = np.argmax(up[rows], axis=1)
        p0, p1 = p[rows, j], p[rows, j + 1]
        o = offs[j] + (-p0 / (p1 - p0)) * (offs[1] - offs[0])
        edge = a + ts[rows, None] * along + o[:, None] * normal + at
        if calib is not None:
            edge = calib.normalized(edge)
        line = _fit(edge)
        if line is None:
            return None
        out.append(line)
    return out


def _fit(pts):
    """Total-least-squares line (point, unit direction) of points (N, 2), refitted without the
    points far off the first fit (a robot or a glint across the edge); None if too few are left."""
    for _ in range(2):
        if len(pts) < MIN_POINTS:
            return None
        m = pts.mean(axis=0)
        _u, _s, vt = np.linalg.svd(pts - m, full_matrices=False)
        d = vt[0]
        r = np.abs((pts - m) @ np.array([-d[1], d[0]]))
        mad = 1.4826 * np.median(r)
        keep = r <= max(3.0 * mad, 1e-9)
        if keep.all():
            break
        pts = pts[keep]
    return m, d


def _meet(lines):
    """Corner k where side k-1 and side k meet: (4, 2), nan where they are parallel."""
    out = np.full((4, 2), np.nan)
    for k in range(4):
        (m1, d1), (m2, d2) = lines[(k + 3) % 4], lines[k]
        A = np.column_stack([d1, -d2])
        if abs(np.linalg.det(A)) < 1e-9:
            continue
        s = np.linalg.solve(A, m2 - m1)
        out[k] = m1 + s[0] * d1
    return out
