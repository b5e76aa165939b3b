"""Marker geometry on the table: camera pose from table markers, robot poses by ray-plane intersection.

Table frame: origin at a table corner, x along the 3000 mm side, y along the 2000 mm side, z up, mm.
A marker's yaw: at yaw 0 the marker reads upright for a viewer looking down with +y up the page;
its corners, in OpenCV's order (top-left, top-right, bottom-right, bottom-left), are then
(-s/2, +s/2), (+s/2, +s/2), (+s/2, -s/2), (-s/2, -s/2) around its centre; yaw turns them
counter-clockwise seen from above.
"""

import math

import cv2
import numpy as np

_LOCAL = np.array([[-0.5, 0.5], [0.5, 0.5], [0.5, -0.5], [-0.5, -0.5]])


def marker_corners(cx, cy, size, yaw, z=0.0):
    """(4, 3) table coordinates of a marker's corners in OpenCV order (mm)."""
    c, s = math.cos(yaw), math.sin(yaw)
    loc = _LOCAL * size
    x = cx + c * loc[:, 0] - s * loc[:, 1]
    y = cy + s * loc[:, 0] + c * loc[:, 1]
    return np.column_stack([x, y, np.full(4, z)])


CORNER_NOISE_PX = 0.3  # corner localisation noise (px): the floor of a fit's residual scale
WEAK_ROBOT_MM = 3.0  # a camera pose moving a robot marker more than this (1 sigma) is weak
EDGE_FRACTION = 0.03  # a corner this close to the image border (fraction of width) is at the edge
COLLINEAR = 0.1  # markers' spread across their line / along it below this: nearly in a line


class CameraPose:
    """World-to-camera rotation R (3x3) and translation t (3,), mm; centre C = -R^T t.

    cov: covariance (6x6) of (rvec rad, tvec mm) from the fit, or None; weak_reasons: why the pose
    should not be trusted (empty: strong)."""

    def __init__(self, rvec, tvec, reproj_px=float("nan"), n_markers=0, cov=None):
        self.rvec = np.asarray(rvec, dtype=np.float64).reshape(3)
        self.tvec = np.asarray(tvec, dtype=np.float64).reshape(3)
        self.R, _ = cv2.Rodrigues(self.rvec)
        self.reproj_px = reproj_px
        self.n_markers = n_markers
        self.cov = cov
        self.weak_reasons = []
        self.problem = (
            None  # why the pose cannot be right (sanity.camera_problem), None if plausible
        )
        self._sigma = None

    @property
    def weak(self):
        return bool(self.weak_reasons)

    @property
    def sigma_mm(self):
        """1-sigma uncertainty (3,) of the camera centre in the table frame (mm), nan if unknown."""
        if self.cov is None:
            return np.full(3, np.nan)
        if self._sigma is not None:
            return self._sigma
        J = numeric_jacobian(
            lambda p: CameraPose(p[:3], p[3:]).centre, np.concatenate([self.rvec, self.tvec])
        )
        self._sigma = np.sqrt(np.maximum(np.diag(J @ self.cov @ J.T), 0.0))
        return self._sigma

    def point_cov(self, calib, point, height=None):
        """Covariance (2x2, mm^2) of where a table point at height z seen at the same pixel would
        be located, from this pose's uncertainty: what the camera pose does to a robot there."""
        if self.cov is None:
            return np.zeros((2, 2))
        point = np.asarray(point, dtype=np.float64)
        z = point[2] if height is None else height
        norm = calib.normalized(calib.project(point[None, :], self.rvec, self.tvec))
        p0 = np.concatenate([self.rvec, self.tvec])
        J = numeric_jacobian(
            lambda p: intersect_plane(CameraPose(p[:3], p[3:]), norm, z)[0, :2], p0
        )
        return J @ self.cov @ J.T

    @property
    def centre(self):
        return -self.R.T @ self.tvec

    def rays(self, norm_xy):
        """Unit-free ray directions (N, 3) in the table frame through normalised image points."""
        d = np.column_stack([norm_xy, np.ones(len(norm_xy))])
        return d @ self.R  # == (R^T d^T)^T


def numeric_jacobian(f, p, steps=None):
    """Forward-difference Jacobian of f at p (rvec rad, tvec mm: steps 1e-6 rad, 1e-3 mm)."""
    p = np.asarray(p, dtype=np.float64)
    steps = np.array([1e-6] * 3 + [1e-3] * 3) if steps is None else steps
    f0 = np.asarray(f(p), dtype=np.float64).ravel()
    J = np.empty((f0.size, p.size))
    for k in range(p.size):
        q = p.copy()
        q[k] += steps[k]
        J[:, k] = (np.asarray(f(q), dtype=np.float64).ravel() - f0) / steps[k]
    return J


def pose_covariance(calib, obj, img, rvec, tvec, noise_floor_px=CORNER_NOISE_PX):
    """Covariance (6x6) of (rvec, tvec) fitted to raw pixels: (J^T J)^-1 scaled by the residual
    variance, never below noise_floor_px^2 (a perfect fit is not a perfect pose)."""
    img = np.asarray(img, dtype=np.float64)
    p0 = np.concatenate([np.ravel(rvec), np.ravel(tvec)])
    J = numeric_jacobian(lambda p: calib.project(obj, p[:3], p[3:]), p0)
    r = (calib.project(obj, p0[:3], p0[3:]) - img).ravel()
    dof = max(r.size - 6, 1)
    s2 = max(float(r @ r) / dof, noise_floor_px**2)
    try:
        return s2 * np.linalg.inv(J.T @ J)
    except np.linalg.LinAlgError:
        return np.full((6, 6), np.inf)


def weak_reasons(cam, calib, centres, corners_px, probe):
    """Why a camera pose from table markers (centres (N, 2) mm, corners (N, 4, 2) px) is weak: a
    list of short phrases, empty when strong. probe: a typical robot marker point (x, y, z mm)."""
    out = []
    w, h = calib.size
    edge = EDGE_FRACTION * w
    at_edge = [
        bool(
            np.any(
                (c[:, 0] < edge) | (c[:, 1] < edge) | (c[:, 0] > w - edge) | (c[:, 1] > h - edge)
            )
        )
        for c in corners_px
    ]
    n = len(centres)
    if n < 3:
        out.append("only %d table markers (3 or more, spread out, fix the camera)" % n)
    elif n - sum(at_edge) < 3:
        out.append("%d of %d table markers at the image edge" % (sum(at_edge), n))
    if n >= 3:
        sv = np.linalg.svd(np.asarray(centres) - np.mean(centres, axis=0), compute_uv=False)
        if sv[1] < COLLINEAR * sv[0]:
            out.append("the table markers seen are nearly in a line")
    if cam.cov is not None:
        e = float(np.sqrt(np.max(np.linalg.eigvalsh(cam.point_cov(calib, probe)))))
        if not e <= WEAK_ROBOT_MM:
            out.append(
                "its uncertainty moves a robot marker %.0f mm high by %.1f mm" % (probe[2], e)
            )
    return out


def solve_camera(calib, obj, img, guess=None, noise_floor_px=CORNER_NOISE_PX):
    """CameraPose from table points obj (N, 3) seen at pixels img (N, 2): PnP, then LM refinement;
    with the covariance of the fit (pose_covariance)."""
    norm = calib.normalized(img)
    obj = np.asarray(obj, dtype=np.float64)
    eye = np.eye(3)
    if guess is not None:
        ok, rv, tv = cv2.solvePnP(obj, norm, eye, None, guess.rvec.copy(), guess.tvec.copy(),
                                  useExtrinsicGuess=True, flags=cv2.SOLVEPNP_ITERATIVE)  # fmt: skip
    else:
        ok, rv, tv = cv2.solvePnP(obj, norm, eye, None, flags=cv2.SOLVEPNP_SQPNP)
    if not ok:
        return None
    rv, tv = cv2.solvePnPRefineLM(obj, norm, eye, None, rv, tv)
    proj = calib.project(obj, rv, tv)
    err = float(np.sqrt(np.mean(np.sum((proj - np.asarray(img, float)) ** 2, axis=1))))
    cov = pose_covariance(calib, obj, img, rv, tv, noise_floor_px)
    return CameraPose(rv, tv, err, cov=cov)


def intersect_plane(cam, norm_xy, z):
    """Table points (N, 3) where the rays through normalised image points meet the plane z (mm)."""
    c = cam.centre
    d = cam.rays(norm_xy)
    lam = (z - c[2]) / d[:, 2]
    return c + lam[:, None] * d


def square_fit(pts, size):
    """Centre (x, y), yaw (rad) and RMS residual (mm) of 4 points (OpenCV order) vs an ideal square."""
    p = np.asarray(pts)[:, :2]
    centre = p.mean(axis=0)
    # Yaw from the two edge directions that run along the marker's x axis, averaged with the two
    # that run along its y axis (turned by 90 degrees): every corner votes.
    ex = (p[1] - p[0]) + (p[2] - p[3])
    ey = (p[0] - p[3]) + (p[1] - p[2])
    yaw = math.atan2(ex[1] - ey[0], ex[0] + ey[1])
    ideal = marker_corners(centre[0], centre[1], size, yaw)[:, :2]
    res = float(np.sqrt(np.mean(np.sum((ideal - p) ** 2, axis=1))))
    return centre, yaw, res
