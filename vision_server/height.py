"""A robot marker's height above the table, measured from images of the robot standing still (host).

From the marker's projected size and shape: the marker lies flat at an unknown height h; its pose
(x, y, yaw) and h are fitted to the raw-pixel corners through the lens model, the camera pose known
from the table markers. A marker of side s that looks the size it does is at one distance along its
ray, so an error in s moves h: the printed size must be measured (its uncertainty is an input).
Or from a known table point: the robot placed so that its marker's centre is over (x, y), h is
where the centre's ray passes over that point.
"""

import math

import numpy as np
from scipy.optimize import least_squares

from vision_server import geometry as G


class HeightError(ValueError):
    """A height that cannot be measured from these images; the message says why."""


def _fit(calib, cam, corners, size, h0):
    """(x, y, yaw, h) of a flat marker of side size (mm) seen at corners (4, 2) px; and the fit."""
    norm = calib.normalized(corners)
    pts = G.intersect_plane(cam, norm, h0)
    centre, yaw, _r = G.square_fit(pts, size)

    def res(p):
        obj = G.marker_corners(p[0], p[1], size, p[2], p[3])
        return (calib.project(obj, cam.rvec, cam.tvec) - corners).ravel()

    sol = least_squares(res, np.array([centre[0], centre[1], yaw, h0]), x_scale=[10, 10, 0.01, 10])
    return sol.x, sol


def from_size(calib, cam, corners, size_mm, size_sigma_mm=0.5, views=1, h0=300.0):
    """Height (mm) and its parts of uncertainty (1 sigma, mm) from a marker's corners (4, 2) px
    (averaged over views still frames) and its printed side size_mm +- size_sigma_mm."""
    corners = np.asarray(corners, np.float64).reshape(4, 2)
    p, sol = _fit(calib, cam, corners, size_mm, h0)
    if not sol.success or not -500.0 < p[3] < cam.centre[2]:
        raise HeightError("no flat marker fits these corners (fitted height %.0f mm)" % p[3])
    J = sol.jac
    r = sol.fun
    s2 = max(float(r @ r) / max(r.size - 4, 1), (G.CORNER_NOISE_PX**2) / max(views, 1))
    cov = s2 * np.linalg.inv(J.T @ J)
    sig_fit = math.sqrt(cov[3, 3])
    ds = 0.01 * size_mm
    p2, _ = _fit(calib, cam, corners, size_mm + ds, p[3])
    sig_size = abs(p2[3] - p[3]) / ds * size_sigma_mm
    sig_cam = _camera_part(cam, lambda c: _fit(calib, c, corners, size_mm, p[3])[0][3])
    return {
        "height_mm": float(p[3]),
        "x_mm": float(p[0]),
        "y_mm": float(p[1]),
        "reprojection_px": float(np.sqrt(np.mean(r.reshape(-1, 2) ** 2) * 2)),
        "sigma_fit_mm": sig_fit,
        "sigma_size_mm": sig_size,
        "sigma_camera_mm": sig_cam,
        "sigma_mm": math.sqrt(sig_fit**2 + sig_size**2 + sig_cam**2),
    }


def from_point(calib, cam, corners, x_mm, y_mm, place_sigma_mm=5.0):
    """Height (mm) and its uncertainty when the marker's centre stands over table point (x, y) mm,
    placed to +- place_sigma_mm: where the ray through the marker's centre passes over it."""
    corners = np.asarray(corners, np.float64).reshape(4, 2)
    # The centre of a square seen in perspective: where its diagonals cross (in undistorted coords).
    n = calib.normalized(corners)
    centre = _diagonals(n)

    def height(c, x, y):
        d = c.rays(centre[None, :])[0]
        o = c.centre
        # The point of the ray nearest (horizontally) to (x, y): least squares over the ray length.
        lam = ((x - o[0]) * d[0] + (y - o[1]) * d[1]) / (d[0] ** 2 + d[1] ** 2)
        return float(o[2] + lam * d[2])

    h = height(cam, x_mm, y_mm)
    dhx = (height(cam, x_mm + 1.0, y_mm) - h, height(cam, x_mm, y_mm + 1.0) - h)
    sig_place = math.hypot(*dhx) * place_sigma_mm
    sig_cam = _camera_part(cam, lambda c: height(c, x_mm, y_mm))
    # Corner noise (0.3 px, the centre averages four) is left out: well under the placement's share.
    return {
        "height_mm": h,
        "sigma_place_mm": sig_place,
        "sigma_camera_mm": sig_cam,
        "sigma_mm": math.hypot(sig_place, sig_cam),
    }


def _diagonals(n):
    """Intersection (2,) of the diagonals 0-2 and 1-3 of a quad (4, 2)."""
    a, b, c, d = n
    m = np.array([c - a, b - d]).T
    t = np.linalg.solve(m, b - a)
    return a + t[0] * (c - a)


def _camera_part(cam, f):
    """1-sigma (mm) of f(camera pose) from the camera pose's covariance."""
    if cam.cov is None:
        return 0.0
    p0 = np.concatenate([cam.rvec, cam.tvec])
    J = G.numeric_jacobian(lambda p: [f(G.CameraPose(p[:3], p[3:]))], p0)
    return float(math.sqrt(max((J @ cam.cov @ J.T)[0, 0], 0.0)))


def combine(a, b):
    """Inverse-variance mean of two (height, sigma) pairs."""
    wa, wb = 1.0 / a[1] ** 2, 1.0 / b[1] ** 2
    return (a[0] * wa + b[0] * wb) / (wa + wb), math.sqrt(1.0 / (wa + wb))
