"""Reference estimators the filters are measured against (host)."""

import math

import numpy as np

from pi.filters.ekf import Filter, wrap


class VisionOnly(Filter):
    """The latest camera pose as it arrives, held until the next one."""

    name = "vision_only"

    def __init__(self, *_):
        self.initialized = False
        self._p = (None, 0.0, 0.0, 0.0)

    def imu(self, t, ax, ay, yaw):
        self._p = (t,) + self._p[1:]

    def command(self, t, vx, vy, wz):
        pass

    def camera(self, t_arrival, x, y, theta, age, sigma_xy, sigma_theta):
        if all(math.isfinite(v) for v in (x, y, theta)):
            self._p = (t_arrival, x, y, theta)
            self.initialized = True
            return True
        return False

    def pose(self):
        t, x, y, th = self._p
        return t, x, y, th, np.eye(3), {"initialized": self.initialized}


class ImuOnly(Filter):
    """Dead reckoning: the IMU's acceleration integrated twice from the first camera pose."""

    name = "imu_only"

    def __init__(self, imu_x=120.0, imu_y=140.0):
        self.r = (imu_x, imu_y)
        self.initialized = False
        self._yaw = None
        self.t = None
        self.p = [0.0, 0.0]
        self.v = [0.0, 0.0]
        self.th = 0.0
        self._offset = 0.0

    def imu(self, t, ax, ay, yaw):
        self._yaw = yaw
        if not self.initialized:
            return
        dt = t - self.t
        self.t = t
        self.th = wrap(yaw + self._offset)
        c, s = math.cos(self.th), math.sin(self.th)
        atx = 1000.0 * (c * ax - s * ay)
        aty = 1000.0 * (s * ax + c * ay)
        self.p[0] += self.v[0] * dt + 0.5 * atx * dt * dt
        self.p[1] += self.v[1] * dt + 0.5 * aty * dt * dt
        self.v[0] += atx * dt
        self.v[1] += aty * dt

    def command(self, t, vx, vy, wz):
        pass

    def camera(self, t_arrival, x, y, theta, age, sigma_xy, sigma_theta):
        if self.initialized or self._yaw is None:
            return False
        c, s = math.cos(theta), math.sin(theta)
        self.p = [x + c * self.r[0] - s * self.r[1], y + s * self.r[0] + c * self.r[1]]
        self.th = theta
        self._offset = wrap(theta - self._yaw)
        self.t = t_arrival
        self.initialized = True
        return True

    def pose(self):
        c, s = math.cos(self.th), math.sin(self.th)
        cx = self.p[0] - (c * self.r[0] - s * self.r[1])
        cy = self.p[1] - (s * self.r[0] + c * self.r[1])
        return self.t, cx, cy, self.th, np.eye(3) * 1e6, {"initialized": self.initialized}
