"""The particle filter: particles over the IMU point's position, the yaw, the velocity and the IMU
yaw offset, at the EKF's delayed horizon with its output predictor (host, numpy, vectorised).

ParticleFilter is Ekf's scheduler (pi/filters/ekf.py: buffers, horizon, standstill detector, output
predictor) with its own math at each step:
  proposal (every 1/ekf_hz at the horizon; IMU acceleration averaged, IMU yaw, commanded twist):
      theta_i = wrap(yaw_imu + psi_i)                  psi_i a random walk (psi_walk)
      a_i = R(theta_i) (a_imu - b) + accel_sigma noise table frame, mm/s^2; b: the mean IMU
                                                       acceleration at standstill (bias_tau)
      p_i += v_i dt + a_i dt^2/2 + pos_walk noise,  v_i += a_i dt + (v_cmd_i - v_i) dt / cmd_tau
      at standstill (the EKF's detector) v_i = 0
  likelihood (each camera pose, at its capture time): Gaussian in the pose's (x, y, theta) of the
      particle's centre, sigmas as the EKF's camera update, plus a floor (outlier) so one pose that
      is not ours cannot wipe the cloud out; systematic resampling when N_eff < resample_below N.
  global re-initialisation: a pose is unexplained when its likelihood under the whole cloud is
      below that of a collapse_sigma offset; after inject_after unexplained poses in a row, inject_frac
      of the particles are re-drawn around the camera pose (velocity: the commanded one) and that
      pose weighs them, so the cloud moves to the pose in one step (sensor resetting).
The published state x (9, pi/filters/state.py) is the particles' weighted mean, P their weighted covariance
(omega: the commanded yaw rate; bias: b), so pose(), the output predictor and the flags are the
EKF's. The random generator is seeded (seed): the same inputs give the same particles (replay).
"""

import math

import numpy as np

from pi.filters import process as M
from pi.filters import state as S
from pi.filters.ekf import MAX_STEP, Ekf
from portable.angles import wrap

PPX, PPY, PTH, PVX, PVY, PPSI = range(6)  # particle rows: mm, mm, rad, mm/s, mm/s, rad
_ROWS = (S.PX, S.PY, S.TH, S.VX, S.VY, S.PSI)  # where each row goes in the published state
INJECT_SPREAD = 2.0  # camera sigmas: injected particles hold the pose's own noise and a bit more


def systematic_resample(w, u0):
    """Indices of a systematic resample of normalised weights w with offset u0 in [0, 1)."""
    n = len(w)
    c = np.cumsum(w)
    c[-1] = 1.0  # rounding must not leave the last slot short
    return np.searchsorted(c, (u0 + np.arange(n)) / n)


class ParticleFilter(Ekf):
    """Particle filter. s: the [filter] settings and the [pf] ones (pi.filters.registry.settings_for('pf'))."""

    name = "pf"
    LEARNS_DELAY = False

    def __init__(self, s):
        super().__init__(s)
        self.n = s.particles
        self.rng = np.random.default_rng(s.seed)
        self.p = np.zeros((6, self.n))
        self.w = np.full(self.n, 1.0 / self.n)
        self.neff = float(self.n)
        self.resamples = 0
        self.injections = 0
        self._bias = [0.0, 0.0]  # mm/s^2, body frame: learned at standstill, not a particle state
        # The camera delay and the accelerometer bias: the particles carry neither, an EKF beside
        # them learns both (delay_learn, bias_from_ekf); the poses are stamped with its delay (its
        # CPU is ~1/10 of the cloud's).
        self.timing = Ekf(s) if s.delay_learn or s.bias_from_ekf > 0.0 else None

    # ---- the camera delay, from the EKF beside the cloud ------------------------------------------
    def imu(self, t, ax, ay, yaw):
        if self.timing is not None:
            self.timing.imu(t, ax, ay, yaw)
            self.timing.nis_log.clear()
        super().imu(t, ax, ay, yaw)

    def command(self, t, vx, vy, wz):
        if self.timing is not None:
            self.timing.command(t, vx, vy, wz)
        super().command(t, vx, vy, wz)

    def odometry(self, t, dt, revs):
        if self.timing is not None:
            self.timing.odometry(t, dt, revs)
        super().odometry(t, dt, revs)

    def camera(self, t_arrival, x, y, theta, age, sigma_xy, sigma_theta):
        if self.timing is not None:
            self.timing.camera(t_arrival, x, y, theta, age, sigma_xy, sigma_theta)
            self.timing.nis_log.clear()
            if self.initialized:
                self._set_horizon()  # the delay it learnt: poses stamped with it reach the horizon
            if self.s.stamp_learn:
                self.time_sigma = self.timing.time_sigma  # its stamp jitter: it models the lag
        return super().camera(t_arrival, x, y, theta, age, sigma_xy, sigma_theta)

    def delay_state(self):
        """The EKF beside the cloud's (pi.filters.ekf.Ekf.delay_state)."""
        return "fixed" if self.timing is None else self.timing.delay_state()

    def delay(self):
        """(camera delay s, 1-sigma s): the EKF beside the cloud's (the setting until it learns)."""
        if self.timing is None:
            return self.s.cam_delay, 0.0
        return self.timing.delay()

    # ---- the cloud -----------------------------------------------------------------------------
    def _draw(self, idx, x, y, theta, sxy, sth, vx, vy):
        """Particles idx around centre (x, y) mm and yaw theta (sigmas sxy mm, sth rad), velocity
        (vx, vy) mm/s of the IMU point (table)."""
        k = len(idx)
        rng = self.rng
        th = wrap(theta + sth * rng.standard_normal(k))
        cx = x + sxy * rng.standard_normal(k)
        cy = y + sxy * rng.standard_normal(k)
        c, sn = np.cos(th), np.sin(th)
        rx, ry = self.r
        p = self.p
        p[PPX, idx] = cx + c * rx - sn * ry
        p[PPY, idx] = cy + sn * rx + c * ry
        p[PTH, idx] = th
        p[PVX, idx] = vx
        p[PVY, idx] = vy
        p[PPSI, idx] = wrap(th - self._yaw) if self._yaw is not None else 0.0

    def _initialize(self, t, x, y, theta):
        super()._initialize(t, x, y, theta)
        s = self.s
        # The velocity is the EKF's start: the commanded twist at t (zero standing still).
        self._draw(np.arange(self.n), x, y, theta, s.init_sigma_xy, s.init_sigma_theta,
                   float(self.x[S.VX]), float(self.x[S.VY]))  # fmt: skip
        self.w[:] = 1.0 / self.n
        self._summarise()

    def _align_psi(self, t, yaw):
        """Each particle's IMU yaw offset from the first IMU yaw (rad) after a start without one."""
        dt = max(0.0, t - self.t)
        p = self.p
        p[PPSI] = wrap(p[PTH] + self._cmd[2] * dt - yaw)
        self._psi_known = True
        self._summarise()

    def _summarise(self):
        """x (weighted mean, angles on the circle) and P (weighted covariance) of the particles."""
        p, w = self.p, self.w
        m = p @ w
        for row in (PTH, PPSI):
            m[row] = math.atan2(float(np.sin(p[row]) @ w), float(np.cos(p[row]) @ w))
        D = p - m[:, None]
        D[PTH] = wrap(D[PTH])
        D[PPSI] = wrap(D[PPSI])
        C = (D * w) @ D.T
        x = np.zeros(S.N)
        x[list(_ROWS)] = m
        x[S.OM] = self._cmd[2]
        x[S.BX], x[S.BY] = self._bias
        x[S.DLY] = self.delay()[0]  # the particles carry no delay: the EKF beside them learns it
        P = np.eye(S.N) * 1e-6
        P[np.ix_(_ROWS, _ROWS)] = C + np.eye(6) * 1e-9
        P[S.OM, S.OM] = self.s.slip_omega**2
        self.x, self.P = x, P

    # ---- proposal ------------------------------------------------------------------------------
    def _propagate(self, dt, ax, ay, yaw, still):
        """Move every particle dt s with body acceleration (ax, ay) mm/s^2 and IMU yaw (rad, or
        None: the commanded yaw rate turns the cloud); still: the robot stands (velocity zero)."""
        if dt <= 0.0:
            return
        dt = min(dt, MAX_STEP)
        s, n, rng, p = self.s, self.n, self.rng, self.p
        th = p[PTH]
        c, sn = np.cos(th), np.sin(th)
        vx_c, vy_c, wz = self._cmd
        if still:
            p[PVX] = 0.0
            p[PVY] = 0.0
        else:
            e = rng.standard_normal((2, n)) * s.accel_sigma
            atx = c * ax - sn * ay + e[0]
            aty = sn * ax + c * ay + e[1]
            rx, ry = self.r
            kc = 1.0 - s.slip_mean  # the rollers' mean slip, as in the EKF's prior
            bvx, bvy = kc * vx_c - wz * ry, kc * vy_c + wz * rx  # the IMU point's body velocity
            k = min(1.0, dt / s.cmd_tau)
            p[PPX] += p[PVX] * dt + 0.5 * dt * dt * atx
            p[PPY] += p[PVY] * dt + 0.5 * dt * dt * aty
            p[PVX] += atx * dt + k * (c * bvx - sn * bvy - p[PVX])
            p[PVY] += aty * dt + k * (sn * bvx + c * bvy - p[PVY])
        j = rng.standard_normal((3, n))
        sq = math.sqrt(dt)
        p[PPX] += j[0] * (s.pos_walk * sq)
        p[PPY] += j[1] * (s.pos_walk * sq)
        p[PPSI] = wrap(p[PPSI] + j[2] * (s.psi_walk * sq))
        if yaw is not None:
            p[PTH] = wrap(yaw + p[PPSI])
        else:
            p[PTH] = wrap(th + wz * dt)

    def _ekf_step(self, t, measure=True):
        """One proposal step to t with the accumulated IMU (the scheduler's name for a step; the
        particles' yaw follows the IMU's at every step, measure or not)."""
        ax, ay, yaw = self._acc.take(self._yaw)
        still = self._standstill(t)
        dt = t - self.t
        tm = self.timing
        if (self.s.bias_from_ekf > 0.0 and tm is not None and tm.initialized
                and max(tm.P[S.BX, S.BX], tm.P[S.BY, S.BY]) < self.s.bias_from_ekf**2):  # fmt: skip
            # The EKF beside the cloud learns the bias while moving too (its velocity states), once
            # it is sure of it (its first seconds' bias also holds the start's model errors).
            self._bias[0], self._bias[1] = float(tm.x[S.BX]), float(tm.x[S.BY])
        elif still and dt > 0.0:  # at rest the IMU measures its own bias
            k = min(1.0, dt / self.s.bias_tau)
            self._bias[0] += k * (ax - self._bias[0])
            self._bias[1] += k * (ay - self._bias[1])
        if self.odo.n:
            th = self.x[S.TH]
            c, sn = math.cos(th), math.sin(th)
            bx, by = ax - self._bias[0], ay - self._bias[1]
            self.slip.accel(dt, c * bx - sn * by, sn * bx + c * by)
        self._propagate(dt, ax - self._bias[0], ay - self._bias[1], yaw, still)
        self.t = t
        self._acc.t = t
        self.ekf_steps += 1
        if yaw is not None:
            self._yaw = yaw
        self._summarise()
        self._check()

    def _predict(self, dt, ax, ay):
        """Blind step (no IMU): the commanded yaw rate turns the cloud."""
        self._propagate(dt, ax - self._bias[0], ay - self._bias[1], None, False)
        self._summarise()

    def _cmd_step(self, t, data):
        """The commanded twist drives the proposal (no update)."""
        if self._cmd != (0.0, 0.0, 0.0) and tuple(data) == (0.0, 0.0, 0.0):
            self._cmd_zero_since = t
        self._cmd = tuple(data)

    def _odo_step(self, t, dt, revs):
        """The wheels' speeds weigh the particles by their body velocity (process.odometry_d2, the
        EKF's measurement; noise inflated while the slip detector, on the cloud's mean, says slip)."""
        s, lay = self.s, self.odo
        z = lay.speeds(dt, revs)
        sigma = s.odo_floor + s.odo_sigma * np.abs(z)
        y, H, R = M.odometry(self.x, self.r, lay.A, z, sigma)
        try:
            nis = float(y @ np.linalg.solve(H @ self.P @ H.T + R, y))
        except np.linalg.LinAlgError:
            nis = float("inf")
        v_odo, w_odo = self._odo_velocity(z)
        slipping = self.slip.judge(t, v_odo, nis, len(z), w_odo, float(self.x[S.OM]), self.x[S.VEL])
        if slipping:
            self.odo_slipping += 1
            sigma = sigma * math.sqrt(s.odo_slip_inflate)
        self._learn_drift(t, dt, w_odo, slipping)
        X = np.tile(self.x, (self.n, 1))
        X[:, list(_ROWS)] = self.p.T
        d2 = M.odometry_d2(X, self.r, lay.A, z, sigma)
        lw = np.log(np.maximum(self.w, 1e-300)) - 0.5 * (d2 - float(d2.min()))
        w = np.exp(lw - float(lw.max()))
        self.w = w / float(w.sum())
        self._resample_if_thin()
        self.odo_fused += 1
        self._summarise()
        self._check()

    def _resample_if_thin(self):
        """Effective particle count of the weights; resample (systematic) below resample_below."""
        self.neff = 1.0 / float(self.w @ self.w)
        if self.neff < self.s.resample_below * self.n:
            idx = systematic_resample(self.w, float(self.rng.random()))
            self.p = self.p[:, idx]
            self.w = np.full(self.n, 1.0 / self.n)
            self.resamples += 1

    # ---- likelihood ----------------------------------------------------------------------------
    def _d2(self, x, y, theta, sxy, sth):
        """Squared normalised distance of every particle's centre and yaw to the camera pose."""
        p = self.p
        th = p[PTH]
        c, sn = np.cos(th), np.sin(th)
        rx, ry = self.r
        ts = self.time_sigma
        wz = self._cmd[2]
        vx = p[PVX] + wz * ry  # the centre's velocity: v_imu - om J r
        vy = p[PVY] - wz * rx
        ex = x - (p[PPX] - (c * rx - sn * ry))
        ey = y - (p[PPY] - (sn * rx + c * ry))
        et = wrap(theta - th)
        return (ex * ex / (sxy * sxy + (ts * vx) ** 2) + ey * ey / (sxy * sxy + (ts * vy) ** 2)
                + et * et / (sth * sth + (ts * wz) ** 2))  # fmt: skip

    def _camera_update(self, z):
        x, y, theta, sxy, sth = z[:5]  # (stamped with the delay of the EKF beside the cloud)
        s = self.s
        d2 = self._d2(x, y, theta, sxy, sth)
        inn, Sm = self._summary_innovation(x, y, theta, sxy, sth)
        try:
            nis = float(inn @ np.linalg.solve(Sm, inn))
        except np.linalg.LinAlgError:
            nis = float("inf")
        if math.isfinite(nis) and self.timing is None:
            self._learn_stamps(inn, Sm, *M.centre_velocity(self.x, self.r))
        lw = np.log(np.maximum(self.w, 1e-300)) - 0.5 * d2
        top = float(lw.max())
        log_q = top + math.log(float(np.exp(lw - top).sum()))  # log sum w_i exp(-d2_i / 2)
        self.nll += -log_q + math.log(sxy * sxy * sth)  # up to a constant (pi.tune's criterion)
        self.nll_count += 1
        explained = log_q >= -0.5 * s.collapse_sigma**2
        self._note_nis(nis, explained)
        if not explained:  # no particle mass near the pose
            self.rejected += 1
            self.rejected_in_row += 1
            if self.rejected_in_row >= s.inject_after:
                self._inject(x, y, theta, sxy, sth)
                d2 = self._d2(x, y, theta, sxy, sth)
        else:
            self.rejected_in_row = 0
            self.accepted += 1
        w = self.w * (np.exp(-0.5 * d2) + s.outlier)
        total = float(w.sum())
        if not (total > 0.0 and math.isfinite(total)):
            w = np.full(self.n, 1.0 / self.n)
            total = 1.0
        self.w = w / total
        self._resample_if_thin()
        self._summarise()
        self._check()
        self._set_horizon()
        return True

    def _summary_innovation(self, x, y, theta, sxy, sth):
        """(residual (mm, mm, rad), its covariance) of a camera pose against the cloud's mean and
        covariance (pi/ekf_model.camera_pose at the summary state, no lag term)."""
        inn, H, R = M.camera_pose(self.x, self.r, (x, y, theta), sxy, sth, self.time_sigma)
        return inn, H @ self.P @ H.T + R

    def _inject(self, x, y, theta, sxy, sth):
        """Re-draw inject_frac of the particles around the camera pose (the cloud lost the robot)."""
        k = max(1, int(round(self.s.inject_frac * self.n)))
        idx = self.rng.permutation(self.n)[:k]
        th = theta
        vx_c, vy_c, wz = self._cmd
        rx, ry = self.r
        bvx, bvy = vx_c - wz * ry, vy_c + wz * rx
        c, sn = math.cos(th), math.sin(th)
        self._draw(idx, x, y, theta, INJECT_SPREAD * sxy, INJECT_SPREAD * sth,
                   c * bvx - sn * bvy, sn * bvx + c * bvy)  # fmt: skip
        self.w[idx] = 1.0 / self.n
        self.w /= self.w.sum()
        self.injections += 1
        self.reinits += 1
        self.rejected_in_row = 0
