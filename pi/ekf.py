"""The default fusion filter: an EKF at a delayed fusion horizon plus an IMU-rate output predictor.

Pure: numpy only, no I/O, no clock. Time is whatever the caller passes (seconds, one time base).

Late camera poses are fused at their capture time the way PX4's EKF2 does it: the EKF runs
`cam_delay + horizon_margin` seconds behind the newest IMU sample, where every measurement has
already arrived, and
takes IMU samples, commands and camera poses from time-ordered buffers as its time reaches theirs.
An output predictor integrates each IMU sample at once from the EKF's latest estimate and is
corrected to it after every EKF step, so the pose is current at IMU rate.

Model (state in pi/state.py, at the IMU's point):
  predict (ekf_hz, IMU averaged):  a = R(th) (a_imu - b)                       table frame, mm/s^2
      p += v dt + a dt^2/2,  v += a dt,  th += om dt;  om, b, psi random walks
  updates:
      IMU yaw           z = yaw_imu            h = th - psi                      every EKF step
      camera pose       z = (x, y, th)_centre  h = (p - R(th) r_imu, th)         at capture time
      commanded twist   z = (vx, vy, wz)_body  h = R(th)^T v - om J r_imu, om    weak prior (slip)
      zero velocity     z = 0                  h = (v, om)                       at standstill
Every update is a Joseph-form update; innovation angles are wrapped; P is kept symmetric.
A camera pose is gated by its Mahalanobis distance; after reinit_after rejections in a row the
filter trusts the camera and re-initialises.
"""

import math
from collections import deque

import numpy as np

from pi import state as S

_TWO_PI = 2.0 * math.pi
# An IMU yaw that jumps by more than this between two samples (less than imu_timeout apart), beyond
# the turn the state expects, is the sensor's reference restarting (a BNO086 reset starts its game
# rotation vector again at 0), not motion: the robot turns at most ~10 rad/s, 0.5 rad in 50 ms.
_YAW_STEP = 0.5  # rad


def wrap(a):
    """Angle in [-pi, pi)."""
    return (a + math.pi) % _TWO_PI - math.pi


def yaw_from_quaternion(qi, qj, qk, qr):
    """Yaw (rad) about +z of a quaternion (i, j, k, real): atan2(2(wz + xy), w^2 + x^2 - y^2 - z^2)."""
    return math.atan2(2.0 * (qr * qk + qi * qj), qr * qr + qi * qi - qj * qj - qk * qk)


def _finite(*vals):
    for v in vals:
        if not math.isfinite(v):
            return False
    return True


class Filter:
    """Common face of every estimator: feed imu/camera/command, read pose(); never raises on data."""

    name = "base"

    def imu(self, t, ax, ay, yaw):
        raise NotImplementedError

    def camera(self, t_arrival, x, y, theta, age, sigma_xy, sigma_theta):
        raise NotImplementedError

    def command(self, t, vx, vy, wz):
        raise NotImplementedError

    def pose(self):
        raise NotImplementedError


class Ekf(Filter):
    """The default filter. s: pi.settings.filter_settings()."""

    name = "ekf"
    _RING = 1024  # output predictor history (IMU samples); > horizon x IMU rate

    def __init__(self, s):
        self.s = s
        self.horizon = s.cam_delay + s.horizon_margin  # s behind the newest IMU sample
        self.r = np.array([s.imu_x, s.imu_y])
        self._ci = math.cos(s.imu_yaw)
        self._si = math.sin(s.imu_yaw)
        self.x = np.zeros(S.N)
        self.P = np.eye(S.N)
        self.t = None  # time of the EKF state, the fusion horizon (s)
        self.initialized = False
        self._imu_buf = deque()  # (t, ax, ay, yaw) not yet consumed by the EKF, body mm/s^2
        self._cmd_buf = deque()  # (t, vx, vy, wz)
        self._cam_buf = []  # (t_capture, z), sorted
        # sum ax dt, sum ay dt (body frame of the step's first sample), sum dt, first yaw, last yaw
        self._acc = [0.0, 0.0, 0.0, 0.0, None]
        self._acc_last = 0.0  # time up to which IMU samples are accumulated (s)
        self._last_imu_t = None  # newest IMU sample (s)
        self._last_cam_t = None  # newest fused capture time (s)
        self._cmd = (0.0, 0.0, 0.0)
        self._cmd_prev = (0.0, 0.0, 0.0, 0.0)  # t, vx, vy, wz of the previous command
        self._cmd_zero_since = 0.0
        self._accel_peak = 0.0
        self._yaw = None  # IMU yaw at the horizon (rad)
        self._yaw_now = None  # newest IMU yaw (rad)
        # Output predictor: IMU-point position and velocity now, and its history ring.
        self._o = [0.0, 0.0, 0.0, 0.0]
        self._t_out = None
        self._ring = np.zeros((self._RING, 4))
        self._k_in = 0  # IMU samples seen
        self._k_ekf = 0  # IMU samples consumed by the EKF
        self.rejected = 0
        self.rejected_in_row = 0
        self.accepted = 0
        self.nll = 0.0  # negative log-likelihood of the fused camera innovations (pi.tune)
        self.nll_count = 0
        self.too_old = 0
        self.reinits = 0
        self.bad_input = 0
        self.ekf_steps = 0
        self._yaw_raw = None  # newest IMU yaw as received (rad)
        self._yaw_shift = 0.0  # subtracted from every IMU yaw: the sum of its reference steps (rad)
        self.yaw_resets = 0

    # ---- public inputs -----------------------------------------------------------------------
    def imu(self, t, ax, ay, yaw):
        """IMU sample at t (s): linear acceleration (m/s^2, IMU frame) and IMU yaw (rad)."""
        if not _finite(t, ax, ay, yaw) or (self._last_imu_t is not None and t <= self._last_imu_t):
            self.bad_input += 1
            return
        yaw = self._continuous_yaw(t, yaw)
        c, s = self._ci, self._si
        bx = 1000.0 * (c * ax - s * ay)  # IMU frame -> body frame, mm/s^2
        by = 1000.0 * (s * ax + c * ay)
        self._output_step(t, bx, by, yaw)
        self._last_imu_t = t
        self._yaw_now = yaw
        self._imu_buf.append((t, bx, by, yaw))
        self._k_in += 1
        if self.initialized:
            self._advance(t - self.horizon)
        else:
            while len(self._imu_buf) > self._RING // 2:
                self._imu_buf.popleft()
                self._k_ekf += 1

    def _continuous_yaw(self, t, yaw):
        """IMU yaw (rad) with the sensor's reference steps taken out, so psi stays valid."""
        raw, self._yaw_raw = self._yaw_raw, yaw
        if raw is not None and t - self._last_imu_t <= self.s.imu_timeout:
            step = wrap(yaw - raw - self.x[S.OM] * (t - self._last_imu_t))
            if abs(step) > _YAW_STEP:
                self._yaw_shift = wrap(self._yaw_shift + step)
                self.yaw_resets += 1
        return wrap(yaw - self._yaw_shift)

    def command(self, t, vx, vy, wz):
        """Twist the chassis is driving at t (body frame, mm/s, mm/s, rad/s), after its ramp."""
        if not _finite(t, vx, vy, wz):
            self.bad_input += 1
            return
        self._cmd_buf.append((t, vx, vy, wz))
        if self.initialized and self._imu_stale(t):
            self._advance(t - self.horizon)

    def camera(self, t_arrival, x, y, theta, age, sigma_xy, sigma_theta):
        """Camera pose of the robot centre (mm, rad, table); captured at t_arrival - age - cam_delay.

        Returns False if it is not finite or too old to fuse; gating happens when it is fused.
        """
        if not _finite(t_arrival, x, y, theta, age, sigma_xy, sigma_theta):
            self.bad_input += 1
            return False
        s = self.s
        t_c = t_arrival - age - s.cam_delay
        z = (x, y, theta, max(sigma_xy * s.cam_sigma_scale, s.cam_sigma_min),
             max(sigma_theta * s.cam_sigma_scale, s.cam_theta_sigma_min))  # fmt: skip
        if not self.initialized:
            for sample in self._imu_buf:  # the IMU yaw at the capture time aligns psi
                if sample[0] <= t_c:
                    self._yaw = sample[3]
            self._initialize(t_c, x, y, theta)
            self._last_cam_t = t_c
            if self._last_imu_t is not None:
                self._advance(self._last_imu_t - self.horizon)
            return True
        if t_c < self.t - 0.5 / s.ekf_hz:
            self.too_old += (
                1  # behind the horizon: raise horizon_margin (or cam_delay) if this counts up
            )
            return False
        self._cam_buf.append((t_c, z))
        self._cam_buf.sort(key=lambda c: c[0])
        if self._imu_stale(t_arrival):
            self._advance(t_arrival - self.horizon)
        return True

    # ---- outputs -----------------------------------------------------------------------------
    def centre(self, x=None):
        """Robot centre (mm, table) and yaw of a state vector."""
        x = self.x if x is None else x
        c, s = math.cos(x[S.TH]), math.sin(x[S.TH])
        rx, ry = self.r
        return x[S.PX] - (c * rx - s * ry), x[S.PY] - (s * rx + c * ry), x[S.TH]

    def pose(self):
        """(t, x_mm, y_mm, theta_rad, cov 3x3 of (x, y, theta), flags) of the robot centre, now.

        Position and yaw come from the output predictor (current at IMU rate), the covariance from
        the EKF at the horizon.
        """
        J = self._centre_jacobian()
        cov = J @ self.P @ J.T
        if self._t_out is None or not self.initialized:
            cx, cy, th = self.centre()
            return self.t, cx, cy, wrap(th), cov, self.flags()
        th = self._theta_now()
        c, s = math.cos(th), math.sin(th)
        rx, ry = self.r
        o = self._o
        return (
            self._t_out,
            o[0] - (c * rx - s * ry),
            o[1] - (s * rx + c * ry),
            th,
            cov,
            self.flags(),
        )

    def flags(self):
        t = self._last_imu_t if self._last_imu_t is not None else (self.t or 0.0)
        return {
            "initialized": self.initialized,
            "degraded": (not self.initialized) or self._last_cam_t is None
            or (t - self._last_cam_t) > self.s.cam_timeout + self.horizon,
            "imu_blackout": self._last_imu_t is None or self.t is None
            or (self.t - self._last_imu_t) > self.s.imu_timeout,
            "standstill": self.t is not None and self._standstill(self.t),
        }  # fmt: skip

    # ---- output predictor --------------------------------------------------------------------
    def _theta_now(self):
        if self._yaw_now is None or self._yaw is None:
            return wrap(self.x[S.TH])
        return wrap(self._yaw_now + self.x[S.PSI])

    def _output_step(self, t, bx, by, yaw):
        o = self._o
        if self._t_out is not None and self.initialized:
            dt = t - self._t_out
            if self._standstill(self.t) and self._cmd_buf_zero():
                o[2] = o[3] = (
                    0.0  # standing still and told to: do not integrate accelerometer noise
                )
            elif 0.0 < dt < 0.1:
                th = wrap(yaw + self.x[S.PSI])
                c, s = math.cos(th), math.sin(th)
                ux, uy = bx - self.x[S.BX], by - self.x[S.BY]
                atx, aty = c * ux - s * uy, s * ux + c * uy
                o[0] += o[2] * dt + 0.5 * atx * dt * dt
                o[1] += o[3] * dt + 0.5 * aty * dt * dt
                o[2] += atx * dt
                o[3] += aty * dt
        self._t_out = t
        self._ring[self._k_in % self._RING] = o

    def _cmd_buf_zero(self):
        """No command waiting in the buffer asks for motion (they reach the EKF only later)."""
        for _t, vx, vy, wz in self._cmd_buf:
            if vx != 0.0 or vy != 0.0 or wz != 0.0:
                return False
        return True

    def _correct_output(self):
        """Shift the output predictor and its history by the EKF's correction at the horizon."""
        if self._k_ekf < 1 or self._k_in - self._k_ekf >= self._RING:
            return
        row = self._ring[(self._k_ekf - 1) % self._RING]
        x = self.x
        d = np.array([x[S.PX] - row[0], x[S.PY] - row[1], x[S.VX] - row[2], x[S.VY] - row[3]])
        self._ring += d
        o = self._o
        o[0] += d[0]
        o[1] += d[1]
        o[2] += d[2]
        o[3] += d[3]

    # ---- the EKF at the horizon --------------------------------------------------------------
    def _advance(self, t_h):
        """Run the EKF forward to t_h, consuming buffered IMU, command and camera events in order."""
        if self.t is None:
            return
        s = self.s
        step = 1.0 / s.ekf_hz
        buf = self._imu_buf
        while buf and buf[0][0] <= t_h:
            t, bx, by, yaw = buf.popleft()
            self._k_ekf += 1
            if t <= self.t:
                self._yaw = yaw
                continue
            mag = math.hypot(bx - self.x[S.BX], by - self.x[S.BY])
            self._accel_peak = max(mag, self._accel_peak * 0.98)
            self._commands_until(t)
            # A camera pose captured inside this sample's interval: step exactly to its time.
            cams = self._cam_buf
            while cams and cams[0][0] <= t:
                t_c, z = cams.pop(0)
                if t_c > self._acc_last:
                    self._accumulate(bx, by, yaw, t_c)
                    self._ekf_step(t_c)
                self._camera_update(z)
                self._last_cam_t = max(self._last_cam_t or t_c, t_c)
            self._accumulate(bx, by, yaw, t)
            if t - self.t >= step - 1e-9:
                self._ekf_step(t)
                self._correct_output()
        # No IMU to carry the horizon (blackout): move it blind so measurements still fuse.
        if t_h > self.t and self._imu_stale(t_h + self.horizon):
            if self._acc[2] > 0:
                self._ekf_step(self._acc_last)
            self._commands_until(t_h)
            while self._cam_buf and self._cam_buf[0][0] <= t_h:
                t_c, z = self._cam_buf.pop(0)
                self._predict(t_c - self.t, 0.0, 0.0)
                self.t = max(self.t, t_c)
                self._camera_update(z)
                self._last_cam_t = max(self._last_cam_t or t_c, t_c)
            self._predict(t_h - self.t, 0.0, 0.0)
            self.t = t_h
            self._acc_last = t_h
            self._sync_output_blind()

    def _accumulate(self, bx, by, yaw, t):
        """Hold the sample's acceleration from the last accumulated time to t."""
        dt = t - self._acc_last
        if dt <= 0:
            return
        if dt > self.s.imu_timeout:
            bx = by = 0.0  # first sample after a gap: do not stretch it over the gap
        acc = self._acc
        if acc[2] == 0.0:
            acc[3] = yaw  # the step's first yaw: later samples are rotated into its frame
        else:
            d = yaw - acc[3]
            c, sn = math.cos(d), math.sin(d)
            bx, by = c * bx - sn * by, sn * bx + c * by
        acc[0] += bx * dt
        acc[1] += by * dt
        acc[2] += dt
        acc[4] = yaw
        self._acc_last = t

    def _ekf_step(self, t):
        """Predict to t with the mean accumulated acceleration, then the IMU-yaw update."""
        acc = self._acc
        dt = acc[2]
        ax = acc[0] / dt if dt > 0 else 0.0
        ay = acc[1] / dt if dt > 0 else 0.0
        yaw = acc[4] if dt > 0 else self._yaw
        acc[0] = acc[1] = acc[2] = 0.0
        self._predict(t - self.t, ax, ay)
        self.t = t
        self._acc_last = t
        self.ekf_steps += 1
        if yaw is None:
            return
        self._yaw = yaw
        h = np.zeros(S.N)
        h[S.TH] = 1.0
        h[S.PSI] = -1.0
        self._update_scalar(wrap(yaw - (self.x[S.TH] - self.x[S.PSI])), h, self.s.imu_yaw_noise**2)
        if self._standstill(t):
            self._zupt()
        self._check()

    def _commands_until(self, t):
        while self._cmd_buf and self._cmd_buf[0][0] <= t:
            tc, vx, vy, wz = self._cmd_buf.popleft()
            self._cmd_step(tc, (vx, vy, wz))

    def _sync_output_blind(self):
        """Without IMU the output is the EKF state carried to the present at constant velocity."""
        x = self.x
        h = self.horizon
        self._o = [x[S.PX] + x[S.VX] * h, x[S.PY] + x[S.VY] * h, x[S.VX], x[S.VY]]
        self._t_out = self.t + h

    def _initialize(self, t, x, y, theta):
        s = self.s
        self.x = np.zeros(S.N)
        c, sn = math.cos(theta), math.sin(theta)
        self.x[S.PX] = x + c * self.r[0] - sn * self.r[1]
        self.x[S.PY] = y + sn * self.r[0] + c * self.r[1]
        self.x[S.TH] = theta
        self.x[S.PSI] = wrap(theta - self._yaw) if self._yaw is not None else 0.0
        d = np.zeros(S.N)
        d[S.POS] = s.init_sigma_xy**2
        d[S.TH] = s.init_sigma_theta**2
        d[S.VEL] = 50.0**2
        d[S.OM] = 0.2**2
        d[S.BIAS] = s.bias_init**2
        d[S.PSI] = s.init_sigma_theta**2 if self._yaw is not None else 4.0
        self.P = np.diag(d)
        self.t = t
        self._acc_last = t
        self._acc[0] = self._acc[1] = self._acc[2] = 0.0
        self.initialized = True
        self.rejected_in_row = 0
        self._o = [self.x[S.PX], self.x[S.PY], 0.0, 0.0]
        self._ring[:] = self._o

    def _predict(self, dt, ax, ay):
        """Propagate dt seconds with body-frame acceleration (ax, ay) mm/s^2 (bias not removed)."""
        if dt <= 0.0:
            return
        if dt > 1.0:
            dt = 1.0  # a long gap: bound the step, covariance still grows
        s = self.s
        x = self.x
        th = x[S.TH]
        c, sn = math.cos(th), math.sin(th)
        ux = ax - x[S.BX]
        uy = ay - x[S.BY]
        atx = c * ux - sn * uy
        aty = sn * ux + c * uy
        h = 0.5 * dt * dt
        x[S.PX] += x[S.VX] * dt + atx * h
        x[S.PY] += x[S.VY] * dt + aty * h
        x[S.VX] += atx * dt
        x[S.VY] += aty * dt
        x[S.TH] = wrap(th + x[S.OM] * dt)
        F = np.eye(S.N)
        F[S.PX, S.VX] = dt
        F[S.PY, S.VY] = dt
        F[S.TH, S.OM] = dt
        # d(a_table)/d(theta) and d(a_table)/d(bias)
        dax, day = -aty, atx
        F[S.PX, S.TH] = dax * h
        F[S.PY, S.TH] = day * h
        F[S.VX, S.TH] = dax * dt
        F[S.VY, S.TH] = day * dt
        F[S.PX, S.BX], F[S.PX, S.BY] = -c * h, sn * h
        F[S.PY, S.BX], F[S.PY, S.BY] = -sn * h, -c * h
        F[S.VX, S.BX], F[S.VX, S.BY] = -c * dt, sn * dt
        F[S.VY, S.BX], F[S.VY, S.BY] = -sn * dt, -c * dt
        P = F @ self.P @ F.T
        qa = s.accel_noise**2
        # White acceleration noise: the exact discretisation of a double integrator.
        for p_i, v_i in ((S.PX, S.VX), (S.PY, S.VY)):
            P[p_i, p_i] += qa * dt**3 / 3.0
            P[p_i, v_i] += qa * dt * dt / 2.0
            P[v_i, p_i] += qa * dt * dt / 2.0
            P[v_i, v_i] += qa * dt
        qw = s.alpha_noise**2
        P[S.TH, S.TH] += qw * dt**3 / 3.0
        P[S.TH, S.OM] += qw * dt * dt / 2.0
        P[S.OM, S.TH] += qw * dt * dt / 2.0
        P[S.OM, S.OM] += qw * dt
        P[S.BX, S.BX] += s.bias_walk**2 * dt
        P[S.BY, S.BY] += s.bias_walk**2 * dt
        P[S.PSI, S.PSI] += s.yaw_walk**2 * dt
        self.P = P

    def _update(self, y, H, R):
        """Joseph-form update with innovation y (m,), Jacobian H (m, N), noise R (m, m)."""
        P = self.P
        PHt = P @ H.T
        Sm = H @ PHt + R
        try:
            K = np.linalg.solve(Sm, PHt.T).T
        except np.linalg.LinAlgError:
            return False
        self.x += K @ y
        self.x[S.TH] = wrap(self.x[S.TH])
        self.x[S.PSI] = wrap(self.x[S.PSI])
        A = np.eye(S.N) - K @ H
        P = A @ P @ A.T + K @ R @ K.T
        self.P = 0.5 * (P + P.T)
        return True

    def _update_scalar(self, y, h, r):
        """Joseph-form update for one measurement with Jacobian row h (N,) and variance r."""
        P = self.P
        ph = P @ h
        s = float(h @ ph) + r
        K = ph / s
        self.x += K * y
        self.x[S.TH] = wrap(self.x[S.TH])
        self.x[S.PSI] = wrap(self.x[S.PSI])
        # (I - K h) P (I - K h)^T + K r K^T without forming the matrices.
        AP = P - np.outer(K, h @ P)
        AP = AP - np.outer(AP @ h, K)
        AP += r * np.outer(K, K)
        self.P = 0.5 * (AP + AP.T)

    def _imu_stale(self, t):
        return self._last_imu_t is None or (t - self._last_imu_t) > self.s.imu_timeout

    def _cmd_step(self, t, data):
        vx, vy, wz = data
        if self._cmd != (0.0, 0.0, 0.0) and (vx, vy, wz) == (0.0, 0.0, 0.0):
            self._cmd_zero_since = t
        self._cmd = (vx, vy, wz)
        s = self.s
        x = self.x
        th, om = x[S.TH], x[S.OM]
        c, sn = math.cos(th), math.sin(th)
        rx, ry = self.r
        # Predicted body velocity of the centre: R^T v_imu - om J r, J r = (-ry, rx).
        bvx = c * x[S.VX] + sn * x[S.VY] + om * ry
        bvy = -sn * x[S.VX] + c * x[S.VY] - om * rx
        y = np.array([vx - bvx, vy - bvy, wz - om])
        H = np.zeros((3, S.N))
        H[0, S.VX], H[0, S.VY], H[0, S.OM] = c, sn, ry
        H[1, S.VX], H[1, S.VY], H[1, S.OM] = -sn, c, -rx
        H[0, S.TH] = -sn * x[S.VX] + c * x[S.VY]
        H[1, S.TH] = -c * x[S.VX] - sn * x[S.VY]
        H[2, S.OM] = 1.0
        # The chassis follows a command some tens of ms late and not exactly as mirrored: while the
        # twist changes, the prior is worth less, by how much it changes in cmd_timing seconds.
        pt, pvx, pvy, pwz = self._cmd_prev
        rate_v = rate_w = 0.0
        if t > pt:
            rate_v = math.hypot(vx - pvx, vy - pvy) / (t - pt)
            rate_w = abs(wz - pwz) / (t - pt)
        self._cmd_prev = (t, vx, vy, wz)
        sv = s.slip_floor + s.slip_frac * math.hypot(vx, vy) + s.cmd_timing * rate_v
        so = s.slip_omega + s.slip_frac * abs(wz) + s.cmd_timing * rate_w
        self._update(y, H, np.diag([sv * sv, sv * sv, so * so]))
        self._check()

    def _standstill(self, t):
        return (
            self._cmd == (0.0, 0.0, 0.0)
            and t - self._cmd_zero_since >= self.s.zupt_after
            and self._accel_peak < self.s.zupt_accel
        )

    def _zupt(self):
        H = np.zeros((3, S.N))
        H[0, S.VX] = 1.0
        H[1, S.VY] = 1.0
        H[2, S.OM] = 1.0
        z = self.s.zupt_sigma
        y = -self.x[[S.VX, S.VY, S.OM]]
        self._update(y, H, np.diag([z * z, z * z, (z / 1000.0) ** 2]))

    def _centre_jacobian(self, x=None):
        x = self.x if x is None else x
        th = x[S.TH]
        c, sn = math.cos(th), math.sin(th)
        rx, ry = self.r
        J = np.zeros((3, S.N))
        J[0, S.PX] = 1.0
        J[1, S.PY] = 1.0
        J[0, S.TH] = sn * rx + c * ry
        J[1, S.TH] = -c * rx + sn * ry
        J[2, S.TH] = 1.0
        return J

    def _camera_update(self, z):
        x, y, theta, sxy, sth = z
        cx, cy, th = self.centre()
        inn = np.array([x - cx, y - cy, wrap(theta - th)])
        H = self._centre_jacobian()
        # A pose whose capture time is uncertain by cam_time_sigma is off by speed x that much.
        ts = self.s.cam_time_sigma
        om = self.x[S.OM]
        c, sn = math.cos(self.x[S.TH]), math.sin(self.x[S.TH])
        rx = c * self.r[0] - sn * self.r[1]  # lever arm in the table frame
        ry = sn * self.r[0] + c * self.r[1]
        vx = self.x[S.VX] + om * ry  # the centre's velocity: v_imu - om J r
        vy = self.x[S.VY] - om * rx
        R = np.diag(
            [sxy * sxy + (ts * vx) ** 2, sxy * sxy + (ts * vy) ** 2, sth * sth + (ts * om) ** 2]
        )
        Sm = H @ self.P @ H.T + R
        try:
            d2 = float(inn @ np.linalg.solve(Sm, inn))
        except np.linalg.LinAlgError:
            d2 = float("inf")
        if math.isfinite(d2):
            sign, logdet = np.linalg.slogdet(Sm)
            self.nll += 0.5 * (d2 + logdet) if sign > 0 else 50.0
            self.nll_count += 1
        if not math.sqrt(max(d2, 0.0)) <= self.s.gate:
            self.rejected += 1
            self.rejected_in_row += 1
            if self.rejected_in_row >= self.s.reinit_after:
                # The camera has disagreed for a while: it was right and we were lost.
                self.reinits += 1
                keep_t, keep_x = self.t, self.x.copy()
                self._initialize(keep_t, x, y, theta)
                self.x[S.BIAS] = keep_x[S.BIAS]
                self.x[S.PSI] = wrap(theta - self._yaw) if self._yaw is not None else keep_x[S.PSI]
                return True
            return False
        self.rejected_in_row = 0
        self.accepted += 1
        self._update(inn, H, R)
        self._check()
        return True

    def _check(self):
        """Never let a NaN out: a non-finite state is dropped; the next camera pose re-initialises."""
        if np.all(np.isfinite(self.x)) and np.all(np.isfinite(self.P)):
            return
        self.bad_input += 1
        self._initialize(self.t, 1500.0, 1000.0, 0.0)
        self.initialized = False
