"""The thesis' filter, faithfully: the baseline the default filter is measured against (host).

State [x, y, theta, vx, vy] at the IMU's point, table frame; control u = R(theta) a_imu; F the
constant-velocity transition; B = [[dt^2, 0], [0, dt^2], [0, 0], [dt, 0], [0, dt]] (b_half = 1 uses
dt^2/2); two separate updates, R_loc for camera positions (translated to the IMU point) and R_rot for
IMU yaw, each when its sensor reports; no camera delay, no gating, no bias, no zero-velocity update.
Beside the thesis, it sums the negative log-likelihood of its camera innovations (nll, nll_count),
the criterion pi.tune minimises; it does not change the estimate.
Yaw from the quaternion with atan2 (the thesis' equation 24 prints the ratio upside down); the IMU's
yaw is aligned to the table once, at the first camera pose.
"""

import math

import numpy as np

from pi.filters.ekf import Filter, wrap

X, Y, TH, VX, VY = range(5)


class ThesisEkf(Filter):
    """s: pi.settings.thesis_settings()."""

    name = "ekf_thesis"

    def __init__(self, s):
        self.s = s
        self.r = (s.imu_x, s.imu_y)
        self.x = np.zeros(5)
        self.P = np.eye(5) * 100.0
        self.Q = np.diag([s.q_pos, s.q_pos, s.q_theta, s.q_vel, s.q_vel])
        self.t = None
        self.initialized = False
        self._yaw = None
        self._offset = 0.0
        self._F = np.eye(5)
        self._H_loc = np.zeros((2, 5))
        self._H_loc[0, X] = self._H_loc[1, Y] = 1.0
        self._R_loc = np.eye(2) * s.r_loc
        self.nll = 0.0  # sum of 0.5 (y^T S^-1 y + log det S) over fused camera positions (pi.tune)
        self.nll_count = 0

    def imu(self, t, ax, ay, yaw):
        if not (math.isfinite(ax) and math.isfinite(ay) and math.isfinite(yaw)):
            return
        self._yaw = yaw
        if not self.initialized:
            return
        dt = t - self.t
        if dt > 0:
            self.predict(dt, 1000.0 * ax, 1000.0 * ay)
            self.t = t
        self.update_yaw(wrap(yaw + self._offset))

    def predict(self, dt, ax, ay):
        """x = F x + B R(theta) u; P = F P F^T + Q (F is also the Jacobian used)."""
        x = self.x
        c, s = math.cos(x[TH]), math.sin(x[TH])
        ux, uy = c * ax - s * ay, s * ax + c * ay
        b = dt * dt * (0.5 if self.s.b_half else 1.0)
        x[X] += x[VX] * dt + b * ux
        x[Y] += x[VY] * dt + b * uy
        x[VX] += dt * ux
        x[VY] += dt * uy
        F = self._F
        F[X, VX] = F[Y, VY] = dt
        self.P = F @ self.P @ F.T + self.Q

    def update_yaw(self, theta):
        """Scalar update of theta with R_rot."""
        P = self.P
        s = P[TH, TH] + self.s.r_rot
        K = P[:, TH] / s
        self.x += K * wrap(theta - self.x[TH])
        self.x[TH] = wrap(self.x[TH])
        self.P = P - np.outer(K, P[TH, :])

    def camera(self, t_arrival, x, y, theta, age, sigma_xy, sigma_theta):
        """Camera position, translated to the IMU point, fused on arrival (no delay model)."""
        if not all(math.isfinite(v) for v in (t_arrival, x, y, theta)):
            return False
        c, s = math.cos(theta), math.sin(theta)
        zx = x + c * self.r[0] - s * self.r[1]
        zy = y + s * self.r[0] + c * self.r[1]
        if not self.initialized:
            self.x[:] = (zx, zy, theta, 0.0, 0.0)
            self.P = np.diag([25.0, 25.0, 1e-3, 100.0, 100.0])
            self.t = t_arrival
            self._offset = wrap(theta - self._yaw) if self._yaw is not None else 0.0
            self.initialized = True
            return True
        H, P = self._H_loc, self.P
        S_ = H @ P @ H.T + self._R_loc
        Si = np.linalg.inv(S_)
        K = P @ H.T @ Si
        y = np.array([zx, zy]) - H @ self.x
        det = S_[0, 0] * S_[1, 1] - S_[0, 1] * S_[1, 0]  # 2 x 2: no slogdet call on the hot path
        if det > 0.0:
            self.nll += 0.5 * (float(y @ Si @ y) + math.log(det))
            self.nll_count += 1
        self.x += K @ y
        self.P = (np.eye(5) - K @ H) @ P
        return True

    def command(self, t, vx, vy, wz):
        """The thesis' filter does not use the commanded twist."""

    def pose(self):
        x = self.x
        c, s = math.cos(x[TH]), math.sin(x[TH])
        cx = x[X] - (c * self.r[0] - s * self.r[1])
        cy = x[Y] - (s * self.r[0] + c * self.r[1])
        cov = self.P[:3, :3].copy()
        flags = {"initialized": self.initialized, "degraded": False, "imu_blackout": False,
                 "standstill": False}  # fmt: skip
        return self.t, cx, cy, wrap(x[TH]), cov, flags
