"""Odometry for the filters: the wheels' geometry as a matrix and the slip detector (host, numpy).

An odometry input is the travel of each encoder's wheel over an interval (revolutions, from count
differences); at the interval's middle it measures the wheels' surface speeds z = A t (mm/s), t the
robot centre's body twist (vx, vy mm/s, wz rad/s) and A (k, 3) the layout:
- drive wheels (mecanum, FL FR RL RR): the rows of portable.mecanum.inverse x radius, divided by
  1 - odo_slip_mean (the rollers lose that share: the wheels turn faster than the body goes);
- tracking wheels at (x, y) rolling along d: row (cos d, sin d, x sin d - y cos d), no slip share.
The measurement itself (residual, H, R) is pi/filters/process.py's odometry(), for every estimator.
"""

import math

import numpy as np

from portable import mecanum
from portable.angles import wrap
from portable.settings import SettingsError


class Layout:
    """The encoders' geometry from filter settings s: A (k, 3), radius (k,) mm, kind."""

    def __init__(self, s):
        self.kind = s.odo_kind
        if s.odo_kind == "wheels":
            r, lx, ly = s.odo_wheel_radius, s.odo_half_wheelbase, s.odo_half_track
            cols = [mecanum.inverse(*(unit + (r, lx, ly))) for unit in
                    ((1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, 0.0, 1.0))]  # fmt: skip
            self.A0 = np.array(cols).T * r  # wheel speeds of a body twist, no slip
            self.A = self.A0 / (1.0 - s.odo_slip_mean)
            self.radius = np.full(4, r)
        elif s.odo_kind == "tracking":
            rows, radius = [], []
            wheels = s.odo_tracking
            if not 2 <= len(wheels) <= 3 or not all(len(w) == 4 for w in wheels):
                raise SettingsError("[filter] odo_tracking needs 2 or 3 (x, y, direction, radius)")
            for x, y, d, rad in wheels:
                c, sn = math.cos(math.radians(d)), math.sin(math.radians(d))
                rows.append((c, sn, x * sn - y * c))
                if not rad > 0:
                    raise SettingsError("[filter] odo_tracking: a radius must be above 0 mm")
                radius.append(float(rad))
            self.A = np.array(rows)  # unpowered: they slip far less (odo_slip_mean is not theirs)
            self.radius = np.array(radius)
        elif s.odo_kind == "none":
            self.A = None
            self.radius = None
        else:
            raise SettingsError("[filter] odo_kind must be 'none', 'wheels' or 'tracking'")

    def calibrate(self, angle, gain):
        """Drive wheels: the body goes gain x the wheels' velocity, turned by angle (rad): mecanum
        rollers lose speed and throw some of it sideways (the sign depends on the rollers)."""
        c, sn = math.cos(angle), math.sin(angle)
        M = np.array([[c, sn, 0.0], [-sn, c, 0.0], [0.0, 0.0, gain]]) / gain  # R(-angle) / gain
        self.A = self.A0 @ M

    @property
    def n(self):
        return 0 if self.A is None else len(self.A)

    def speeds(self, dt, revs):
        """Surface speeds (mm/s, (k,)) of the wheels that turned revs revolutions in dt s."""
        return 2.0 * math.pi * self.radius * np.asarray(revs[: self.n], dtype=float) / dt

    def twist(self, z):
        """Least-squares body twist (vx, vy mm/s, wz rad/s) of wheel speeds z (mm/s); with two
        tracking wheels (rank 2) the minimum-norm one."""
        return np.linalg.lstsq(self.A, z, rcond=None)[0]


class SlipLearner:
    """The drive wheels' slip learnt while the camera holds the pose: the angle (rad) and gain
    between the wheels' body velocity and the filter's, running means over moving, non-slipping
    samples (weight CAL_EMA each), within CAL_MAX_ANGLE and CAL_GAIN."""

    CAL_EMA = 0.02
    CAL_SPEED = 100.0  # mm/s: slower samples say little of the angle
    CAL_MAX_ANGLE = 0.2  # rad
    CAL_GAIN = (0.7, 1.1)

    def __init__(self, s):
        self.angle = 0.0
        self.gain = 1.0 - s.odo_slip_mean
        self.samples = 0

    def learn(self, v_wheels, v_filter):
        """One sample: the wheels' body velocity at no slip (mm/s) and the filter's (mm/s)."""
        a, b = v_wheels, v_filter
        na = math.hypot(a[0], a[1])
        if na < self.CAL_SPEED:
            return False
        ang = math.atan2(a[0] * b[1] - a[1] * b[0], a[0] * b[0] + a[1] * b[1])
        g = math.hypot(b[0], b[1]) / na
        if abs(ang) > self.CAL_MAX_ANGLE or not self.CAL_GAIN[0] <= g <= self.CAL_GAIN[1]:
            return False
        self.angle += self.CAL_EMA * (ang - self.angle)
        self.gain += self.CAL_EMA * (g - self.gain)
        self.samples += 1
        return True


class SlipDetector:
    """Says when the wheels slip: the odometry's innovation beyond odo_gate, or the wheels' body
    velocity or yaw rate against the IMU's, held for odo_slip_hold s after the last sign.

    The IMU's velocity here is a complementary track: the bias-free IMU acceleration integrated,
    pulled to the wheels' velocity with time constant TAU; a push (the wheels stay, the body moves)
    or a wheel spinning on the spot parts them by more than odo_slip_dv."""

    TAU = 0.15  # s

    def __init__(self, s):
        self.s = s
        self.until = -1e9  # s: slipping until then
        self.v = None  # mm/s, table frame: the IMU's track of its own point's velocity
        self.t = None
        self.events = 0  # times a slip began
        self.why = None
        self.log = []  # (t, why) of the newest slips' starts

    def slipping(self, t):
        return t < self.until

    def accel(self, dt, atx, aty):
        """Integrate dt s of the IMU's bias-free table-frame acceleration (mm/s^2) into the track."""
        if self.v is not None:
            self.v = self.v + np.array([atx, aty]) * dt

    def judge(self, t, v_odo, nis, dof, w_odo, w_imu, v_state):
        """One odometry measurement at t: the velocity of the IMU's point the wheels say (mm/s,
        table), its NIS (dof rows), the wheels' and the IMU's yaw rates (rad/s), the filter's
        velocity of that point (mm/s, table: the IMU's while the wheels slip). True if the wheels
        slip now."""
        s = self.s
        sign = None
        if self.v is None:
            self.v = np.array(v_odo, dtype=float)
        else:
            dt = 0.0 if self.t is None else max(0.0, t - self.t)
            gap = float(np.hypot(*(self.v - v_odo)))
            if gap > s.odo_slip_dv:
                sign = "velocity"
            # Slipping wheels say nothing of the velocity: the track follows the filter's then.
            k = min(1.0, dt / self.TAU)
            ref = v_state if self.slipping(t) else v_odo
            self.v = self.v + k * (np.asarray(ref, dtype=float) - self.v)
        self.t = t
        if abs(w_odo - w_imu) > s.odo_slip_dw:
            sign = "yaw rate"
        if nis > s.odo_gate**2:
            sign = "innovation"
        if sign is not None:
            if not self.slipping(t):
                self.events += 1
                self.log.append((t, sign))
                del self.log[:-50]
            self.why = sign
            self.until = t + s.odo_slip_hold
        return self.slipping(t)


class YawDrift:
    """The IMU yaw's drift rate (rad/s), learnt against the wheels' yaw (the game rotation vector
    drifts, the wheels' yaw rate integrated does not): the slope of d(t) = the IMU yaw's change -
    the wheels' integrated yaw rate, a least-squares line over time forgetting with odo_drift_tau,
    in use once it spans MIN_SPAN s. The IMU's yaw is fused with correction(t) taken out: the
    learnt rate integrated (continuous when the rate is learnt again). Readings while the wheels
    slip are left out, the IMU's yaw change over them too."""

    MIN_SPAN = 10.0  # s

    def __init__(self, s):
        self.tau = s.odo_drift_tau
        self.rate = 0.0  # rad/s, in use
        self.d = 0.0  # rad: IMU yaw change less the wheels' yaw, since the first reading
        self._prev = None  # raw IMU yaw (rad) of the previous reading kept
        self._t0 = None  # s: time of the first reading kept (the line's origin)
        self._sums = np.zeros(5)  # forgetting sums of 1, t, t^2, d, t d
        self._d0, self._td = 0.0, 0.0  # the correction is _d0 + rate (t - _td)

    def correction(self, t):
        """What is taken out of the IMU's yaw at t (s): rad."""
        return self._d0 + self.rate * (t - self._td)

    def learn(self, t, dt, w_odo, yaw, slipping):
        """One odometry reading at t (s, lasting dt s): the wheels' yaw rate w_odo (rad/s) and the
        IMU's yaw then as fused (rad, the correction taken out)."""
        if self.tau <= 0.0:
            return
        if slipping:
            self._prev = None
            return
        raw = yaw + self.correction(t)
        if self._prev is None:
            self._prev = raw
            if self._t0 is None:
                self._t0 = t
            return
        self.d += wrap(raw - self._prev) - w_odo * dt
        self._prev = raw
        x = t - self._t0
        self._sums *= math.exp(-dt / self.tau)
        self._sums += (1.0, x, x * x, self.d, x * self.d)
        n, sx, sxx, sy, sxy = self._sums
        det = n * sxx - sx * sx
        if x < self.MIN_SPAN or det <= 0.0:
            return
        self._d0, self._td = self.correction(t), t
        self.rate = (n * sxy - sx * sy) / det
