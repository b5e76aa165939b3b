"""The unscented filter: the EKF's state, measurements, delayed horizon and output predictor, with
the unscented transform in place of the linearisation (host, numpy).

Ukf is Ekf (pi/filters/ekf.py) with its four math hooks replaced: the scheduler, the buffers, the gating,
the re-initialisation and the output predictor are the EKF's. Predict: 2N+1 sigma points of (x, P)
go through the model's transition f (pi/filters/process.py, no Jacobian used), their weighted mean and
spread plus Q are the new (x, P). Update: each measurement function of pi/filters/process.py gives the
residual z - h(X_i) at every sigma point (its R from the mean; all but odometry through POINTS
below, every point in one numpy pass); mean residual, S = P_yy + R, P_xy, K = P_xy S^-1. Angles
(theta, psi, and the angle rows of a residual) are averaged as wrapped differences from the
central point, so a spread across +-pi averages to the right side.
Sigma points: the scaled set (Van der Merwe), lambda = alpha^2 (N + kappa) - N.
"""

import numpy as np

from pi.filters import process as M
from pi.filters import state as S
from pi.filters.ekf import Ekf
from portable.angles import wrap

_ANGLES = (S.TH, S.PSI)  # state rows that are angles
# The residual rows of each measurement that are angles (wrapped when averaged).
_RESIDUAL_ANGLES = {
    M.imu_yaw: (0,),
    M.camera_pose: (2,),
    M.commanded_twist: (),
    M.odometry: (),
    M.zero_velocity: (),
}


# The residuals at every sigma point in one numpy pass (pi/filters/process.py's row versions; the
# measurements without one, odometry, run once a point); tests/test_estimators.py holds each to
# its measurement function.
POINTS = {
    M.imu_yaw: M.imu_yaw_rows,
    M.commanded_twist: M.commanded_twist_rows,
    M.camera_pose: M.camera_pose_rows,
    M.zero_velocity: M.zero_velocity_rows,
}


def weights(n, alpha, beta, kappa):
    """(lambda, Wm (2n+1,), Wc (2n+1,)) of the scaled unscented transform."""
    lam = alpha * alpha * (n + kappa) - n
    wm = np.full(2 * n + 1, 0.5 / (n + lam))
    wc = wm.copy()
    wm[0] = lam / (n + lam)
    wc[0] = wm[0] + (1.0 - alpha * alpha + beta)
    return lam, wm, wc


def sigma_points(x, P, c):
    """(2N+1, N) points x, x +- columns of sqrt(c P) (Cholesky; a P that is not positive definite
    is repaired by clipping its eigenvalues)."""
    try:
        L = np.linalg.cholesky(c * P)
    except np.linalg.LinAlgError:
        w, V = np.linalg.eigh(0.5 * (P + P.T))
        L = V * np.sqrt(c * np.maximum(w, 1e-12))
    X = np.empty((2 * len(x) + 1, len(x)))
    X[0] = x
    X[1 : len(x) + 1] = x + L.T
    X[len(x) + 1 :] = x - L.T
    for i in _ANGLES:
        X[:, i] = wrap(X[:, i])
    return X


def mean_of(Y, wm, angles):
    """Weighted mean of rows Y; the columns in angles as wrapped offsets from row 0."""
    D = Y - Y[0]
    for i in angles:
        D[:, i] = wrap(D[:, i])
    m = Y[0] + wm @ D
    for i in angles:
        m[i] = wrap(m[i])
    return m


def deviations(Y, m, angles):
    """Rows of Y minus m, the columns in angles wrapped."""
    D = Y - m
    for i in angles:
        D[:, i] = wrap(D[:, i])
    return D


def transition_points(X, dt, ax, ay):
    """The model's transition (pi/ekf_model.transition, mean part) of every row of X at once."""
    X = X.copy()
    th = X[:, S.TH]
    c, sn = np.cos(th), np.sin(th)
    ux = ax - X[:, S.BX]
    uy = ay - X[:, S.BY]
    atx = c * ux - sn * uy
    aty = sn * ux + c * uy
    h = 0.5 * dt * dt
    X[:, S.PX] += X[:, S.VX] * dt + atx * h
    X[:, S.PY] += X[:, S.VY] * dt + aty * h
    X[:, S.VX] += atx * dt
    X[:, S.VY] += aty * dt
    X[:, S.TH] = wrap(th + X[:, S.OM] * dt)
    return X


class Ukf(Ekf):
    """Unscented filter. s: the [filter] and [ukf] settings (registry.settings_for('ukf'))."""

    name = "ukf"

    def __init__(self, s):
        super().__init__(s)
        self._lam, self._wm, self._wc = weights(S.N, s.alpha, s.beta, s.kappa)
        self._c = S.N + self._lam

    def _predict(self, dt, ax, ay):
        """Propagate dt s: the sigma points through the model's f, then (mean, spread + Q)."""
        if dt <= 0.0:
            return
        dt = min(dt, 1.0)  # as the EKF's MAX_STEP
        X = transition_points(sigma_points(self.x, self.P, self._c), dt, ax, ay)
        x = mean_of(X, self._wm, _ANGLES)
        D = deviations(X, x, _ANGLES)
        if dt != self._q_dt:
            self._q, self._q_dt = M.process_noise(dt, self.s), dt
        P = (D.T * self._wc) @ D + self._q
        self.x = x
        self.P = 0.5 * (P + P.T)

    def _innovation(self, fn, args):
        """(mean residual, S = P_yy + R, (P_xy, S)) of fn(x, *args) over the sigma points."""
        X = sigma_points(self.x, self.P, self._c)
        _y0, _H, R = fn(self.x, *args)  # R at the mean (the camera's grows with speed)
        batch = POINTS.get(fn)
        Y = batch(X, *args) if batch else np.array([fn(xi, *args)[0] for xi in X])
        ang = _RESIDUAL_ANGLES.get(fn, ())
        y = mean_of(Y, self._wm, ang)
        DY = deviations(Y, y, ang)
        DX = deviations(X, self.x, _ANGLES)
        Sm = (DY.T * self._wc) @ DY + R
        # Residuals are z - h(X_i): P_xh = -sum Wc dX dY^T.
        Pxy = -(DX.T * self._wc) @ DY
        return y, Sm, (Pxy, Sm)

    def _fuse(self, y, gain):
        Pxy, Sm = gain
        try:
            K = np.linalg.solve(Sm, Pxy.T).T
        except np.linalg.LinAlgError:
            return False
        self.x = self.x + K @ y
        self.x[S.TH] = wrap(self.x[S.TH])
        self.x[S.PSI] = wrap(self.x[S.PSI])
        P = self.P - K @ Sm @ K.T
        self.P = 0.5 * (P + P.T)
        return True

    def _measure(self, fn, args):
        y, Sm, gain = self._innovation(fn, args)
        self._fuse(y, gain)

    def _measure_scalar(self, fn, args):
        self._measure(fn, args)
