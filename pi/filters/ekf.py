"""The default fusion filter: an EKF at a delayed fusion horizon plus an IMU-rate output predictor.

Pure: numpy only, no I/O, no clock. Time is whatever the caller passes (seconds, one time base).

Late camera poses are fused at their capture time the way PX4's EKF2 does it: the EKF runs
`cam_delay + horizon_margin` seconds behind the newest IMU sample, where every measurement has
already arrived, and takes IMU samples, commands and camera poses from time-ordered buffers as its
time reaches theirs.
An output predictor integrates each IMU sample at once from the EKF's latest estimate and is
corrected to it after every EKF step, so the pose is current at IMU rate.

Model (state in pi/filters/state.py, at the IMU's point):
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

Where things live, in this package: the model (f, F, Q and each measurement's (residual, H, R)) in
process.py, the input buffers and IMU accumulator in horizon.py, the output predictor in
predictor.py; Ekf here schedules them.
"""

import copy
import math

import numpy as np

from pi.filters import process as M
from pi.filters import state as S
from pi.filters.horizon import Accumulator, Buffers
from pi.filters.odometry import Layout, SlipDetector, SlipLearner, YawDrift
from pi.filters.predictor import PX, PY, OutputPredictor
from portable.angles import wrap

__all__ = ("Ekf", "Filter", "wrap", "yaw_from_quaternion")
# An IMU yaw that jumps by more than this between two samples (less than imu_timeout apart), beyond
# the turn the state expects, is the sensor's reference restarting (a BNO086 reset starts its game
# rotation vector again at 0), not motion: the robot turns at most ~10 rad/s, 0.5 rad in 50 ms.
_YAW_STEP = 0.5  # rad

TABLE_CENTRE = (1500.0, 1000.0)  # mm: where a filter that lost its numbers waits for a camera pose
MAX_STEP = 1.0  # s: a longer predict step is bounded (covariance still grows)
SINGULAR_NLL = 50.0  # NLL charged for a camera innovation whose covariance is not positive definite
DELAY_SETTLE = 1.0  # s after a (re-)initialisation before camera poses teach the delay state
# The delay shows only when the body-frame velocity changes: at a constant twist (a straight line or
# a circle) a delay error is a position lag, an accelerometer bias or an IMU yaw offset to the
# filter. It is learnt for this long after the commanded twist changed faster than delay_excite.
DELAY_EXCITE_S = 0.5  # s
# A delay still doubted by more than this fraction of delay_step_sigma (at the start, after a
# declared step) learns from every moving pose: a rough delay costs more than what bias it absorbs.
UNGATED = 1.0 / 3.0
# A pose stamped less than this share of the usual gap after the one before was held back behind it
# (a stream delivered in order, without a frame clock): it carries the same lateness, so it is no
# new evidence of a delay step (it is still fused).
HELD_GAP = 0.25
# The delay test's allowance per pose (sigma): the transients' model errors (a chassis that does
# not follow its ramp exactly) move a right delay's score by up to ~0.5; a delay 20 ms wrong
# scores ~1 per pose at 300 mm/s through 15 ms of stamp jitter.
DELAY_TEST_K = 0.5
# The shadow's learnt delay replaces the setting when they differ by more than this many of its
# sigmas and at least DELAY_ADOPT_MIN (a right setting learnt from a ramp comes out up to ~13 ms
# off, 2.6 sigma: the chassis' model errors at the transients); it is dropped, the setting
# confirmed, once its sigma is below DELAY_CONFIRM.
DELAY_ADOPT_SIGMAS = 3.0
DELAY_ADOPT_MIN = 0.015  # s
DELAY_CONFIRM = 0.006  # s
GAP_EMA = 0.05  # weight of each new stamp gap in the usual gap's running mean
# The stamps' jitter learnt from the innovations (stamp_learn): along the centre's velocity a pose
# stamped dt off is off by speed x dt, so (e_along^2 - its predicted variance) / speed^2 is one
# sample of the jitter's variance; its running mean over the poses of a robot moving faster than
# STAMP_SPEED, each weighing STAMP_EMA (~50 poses: 2 s of driving at 30 Hz), clipped per pose at
# STAMP_MAX^2 (an outlier is no jitter).
# The horizon's margin follows the datagrams' ages: their recent peak (decaying in AGE_TAU) plus
# AGE_SLACK (one EKF step and some), at least horizon_margin and at most MARGIN_MAX.
AGE_TAU = 10.0  # s
AGE_SLACK = 0.015  # s
MARGIN_MAX = 0.3  # s
NIS_CAP = 1e12  # the NIS kept for a pose whose innovation covariance was singular
NIS_RECENT = 100  # camera poses the status' recent gate figures are over
LATE_KEPT = 64  # poses too late for the horizon kept for the health's numbers
STAMP_SPEED = 100.0  # mm/s
STAMP_EMA = 0.02
STAMP_MAX = 0.2  # s
STAMP_RHO = (
    0.6  # largest lag-1 correlation counted: the variance grows at most (1 + r) / (1 - r) = 4x
)
EXCITE_LEVER = 100.0  # mm: a yaw acceleration (rad/s^2) counts as this many mm/s^2 per rad/s^2
CAL_FRESH = 0.3  # s: the drive wheels' slip is learnt while a camera pose was fused this recently
STEP_SLACK = 1e-9  # s: an EKF step is due when the accumulated time reaches 1/ekf_hz less this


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

    def imu_restart(self, t):
        """The IMU's board restarted at about t (s): its yaw reference began again (no-op here)."""

    def odometry(self, t, dt, revs):
        """Encoder travel: revs (revolutions per wheel) in the dt s ending at t (ignored here)."""


class Ekf(Filter):
    """The default filter. s: pi.settings.filter_settings()."""

    name = "ekf"
    LEARNS_DELAY = True  # the delay state is learnt (the particle filter's is not)
    _RING = 1024  # output predictor history (IMU samples); > horizon x IMU rate

    def __init__(self, s):
        self.s = s
        self.horizon = s.cam_delay + s.horizon_margin  # s behind the newest IMU sample
        # The camera delay (s) and its variance (s^2) while no state holds them (before the first
        # pose): the setting, doubted by delay_sigma if it is learned (state DLY).
        self._dly = (s.cam_delay, s.delay_sigma**2)  # not learnt: a constant no update touches
        self.r = np.array([s.imu_x, s.imu_y])
        self._ci = math.cos(s.imu_yaw)
        self._si = math.sin(s.imu_yaw)
        self.x = np.zeros(S.N)
        self.P = np.eye(S.N)
        self.t = None  # time of the EKF state, the fusion horizon (s)
        self._t_full = None  # time of the last full EKF step when odometry steps came after it (s)
        self.initialized = False
        self._buf = Buffers()  # inputs not yet consumed by the EKF
        self._acc = Accumulator()  # IMU acceleration of the EKF step being accumulated
        self._last_imu_t = None  # newest IMU sample (s)
        self._last_cam_t = None  # newest fused capture time (s)
        self._cmd = (0.0, 0.0, 0.0)
        self._cmd_prev = (0.0, 0.0, 0.0, 0.0)  # t, vx, vy, wz of the previous command
        self._cmd_zero_since = 0.0
        self._accel_peak = 0.0  # recent peak of the bias-free IMU acceleration (mm/s^2)
        self._accel_peak_t = None  # time of the sample that last updated it (s)
        self._yaw = None  # IMU yaw at the horizon (rad)
        self._yaw_now = None  # newest IMU yaw (rad)
        self._psi_known = False  # the IMU yaw offset is aligned to an IMU yaw (else a guess)
        self._out = OutputPredictor(self._RING)
        self._k_in = 0  # IMU samples seen
        self._k_ekf = 0  # IMU samples consumed by the EKF
        self.rejected = 0
        self.rejected_in_row = 0
        self._bias_before = np.zeros(2)  # accelerometer bias when this run of rejections began
        self.accepted = 0
        self.nll = 0.0  # negative log-likelihood of the fused camera innovations (pi.tune)
        self.nll_count = 0
        self.too_old = 0
        self.reinits = 0
        self.bad_input = 0  # inputs refused, in all
        self.bad_inputs = {}  # refused inputs by cause (pi.names.BAD_INPUT_WORDS)
        self.ekf_steps = 0
        self._q, self._q_dt = None, None  # the last process noise and its step (s)
        self._init_t = -1e9  # time of the last (re-)initialisation (s)
        self._yaw_raw = None  # newest IMU yaw as received (rad)
        self._yaw_shift = 0.0  # subtracted from every IMU yaw: the sum of its reference steps (rad)
        self.yaw_resets = 0
        self._cmd_change_t = -1e9  # last time the commanded twist changed fast (delay_excite)
        self._dstep = (0.0, 0.0)  # CUSUM sums of the delay's normalised updates (up, down)
        self._dtest = (0.0, 0.0)  # CUSUM sums of the poses' delay scores while it is not learnt
        self._delay_free = not s.delay_hold  # the delay state is learnt (the setting shown wrong)
        # A copy of this filter that learns the delay from the first pose on, beside it until its
        # delay either shows the setting wrong (its state is adopted) or agrees with it.
        self._shadow = None
        self._shadow_done = False
        self.delay_adopted = False  # the shadow's learnt delay was adopted
        self.delay_steps = 0  # delay steps declared (the doubt raised to delay_step_sigma)
        self._stamp = None  # newest camera stamp, arrival - age (s)
        self._gap = None  # running mean of the gap between camera stamps (s)
        self._rearm = False  # the IMU restarted: the next sample's yaw anchors a new reference
        self.imu_restarts = 0
        self._ts2 = s.cam_time_sigma**2  # running mean of the stamps' jitter variance (s^2)
        self._ts_n = 0  # moving poses the jitter was learnt from
        self._ts_c1 = 0.0  # running mean of the lag-1 product of the stamp errors (s^2)
        self._ts_prev = None  # (time s, stamp error s) of the previous moving pose
        self.time_sigma = s.cam_time_sigma  # s: the stamps' jitter in use (learnt or the setting)
        self.nis = None  # normalised innovation squared of the newest camera pose (3 dof)
        self.nis_log = []  # (capture time s, NIS, accepted) of camera poses since the last take
        self._nis_recent = []  # (NIS, accepted) of the newest NIS_RECENT camera poses
        self._late = []  # (arrival s, how much too late s) of the newest poses behind the horizon
        self._age_peak = 0.0  # recent peak of the datagrams' age (s), decaying with AGE_TAU
        self._age_t = None  # arrival of the pose that last updated it (s)
        self.odo = Layout(s)  # the encoders' geometry (odo_kind 'none': no odometry is fused)
        self.slip = SlipDetector(s)
        self.slip_cal = SlipLearner(s)  # drive wheels: their slip, learnt while the camera sees
        self.drift = YawDrift(s)  # the IMU yaw's drift rate, learnt against the wheels' yaw
        self.odo_fused = 0
        self.odo_slipping = 0  # odometry inputs fused with their noise inflated (the wheels slip)

    # ---- public inputs -----------------------------------------------------------------------
    def imu(self, t, ax, ay, yaw):
        """IMU sample at t (s): linear acceleration (m/s^2, IMU frame) and IMU yaw (rad)."""
        if self._shadow is not None:
            self._shadow.imu(t, ax, ay, yaw)
            self._shadow.nis_log.clear()
        if not _finite(t, ax, ay, yaw):
            self._refuse("imu_not_finite")
            return
        if self._last_imu_t is not None and t <= self._last_imu_t:
            self._refuse("imu_not_newer")
            return
        if self.odo.n:
            yaw = wrap(yaw - self.drift.correction(t))  # the drift the wheels showed taken out
        yaw = self._continuous_yaw(t, yaw)
        c, s = self._ci, self._si
        bx = 1000.0 * (c * ax - s * ay)  # IMU frame -> body frame, mm/s^2
        by = 1000.0 * (s * ax + c * ay)
        if self.initialized:
            hold = self._standstill(self.t) and self._buf.commands_zero()
            self._out.step(t, self._k_in, bx, by, yaw, self.x, hold)
        else:
            self._out.step(t, self._k_in, bx, by, yaw, None, False)
        self._last_imu_t = t
        self._yaw_now = yaw
        self._buf.imu.append((t, bx, by, yaw))
        if self.initialized and not self._psi_known:
            self._align_psi(t, yaw)
        self._k_in += 1
        if self.initialized:
            self._advance(t - self.horizon)
        else:
            while len(self._buf.imu) > self._RING // 2:
                self._buf.imu.popleft()
                self._k_ekf += 1

    def imu_restart(self, t):
        """The IMU's board restarted at about t (s): the next sample's yaw reference (the BNO086's
        game rotation vector starts again at 0) is re-anchored to the state, however long the gap."""
        self._rearm = True
        self.imu_restarts += 1

    def _reanchor(self, t, yaw):
        """A new IMU yaw reference: the shift that continues the state's own yaw (theta - psi,
        carried to t at the yaw rate); psi then doubts what theta doubts, and is as correlated."""
        self._yaw_raw = yaw
        if not self.initialized or self.t is None:
            self._yaw_shift = 0.0
            return yaw
        x, P = self.x, self.P
        dt = max(0.0, t - self.t)
        expected = wrap(x[S.TH] - x[S.PSI] + x[S.OM] * dt)
        self._yaw_shift = wrap(yaw - expected)
        # psi_new = theta - IMU yaw: its error is theta's (plus the yaw rate's over dt and the
        # sensor's noise), and it covaries with the state as theta does.
        th, om = S.TH, S.OM
        P[S.PSI, :] = P[th, :] + dt * P[om, :]
        P[:, S.PSI] = P[S.PSI, :]
        P[S.PSI, S.PSI] = (P[th, th] + 2 * dt * P[th, om] + dt * dt * P[om, om]
                           + self.s.imu_yaw_noise**2)  # fmt: skip
        self.yaw_resets += 1
        return expected

    def _continuous_yaw(self, t, yaw):
        """IMU yaw (rad) with the sensor's reference steps taken out, so psi stays valid."""
        if self._rearm:
            self._rearm = False
            return self._reanchor(t, yaw)
        raw, self._yaw_raw = self._yaw_raw, yaw
        if raw is not None and t - self._last_imu_t <= self.s.imu_timeout:
            step = wrap(yaw - raw - self.x[S.OM] * (t - self._last_imu_t))
            if abs(step) > _YAW_STEP:
                self._yaw_shift = wrap(self._yaw_shift + step)
                self.yaw_resets += 1
        return wrap(yaw - self._yaw_shift)

    def command(self, t, vx, vy, wz):
        """Twist the chassis is driving at t (body frame, mm/s, mm/s, rad/s), after its ramp."""
        if self._shadow is not None:
            self._shadow.command(t, vx, vy, wz)
        if not _finite(t, vx, vy, wz):
            self._refuse("command_not_finite")
            return
        self._buf.cmd.append((t, vx, vy, wz))
        if self.initialized and self._imu_stale(t):
            self._advance(t - self.horizon)

    def odometry(self, t, dt, revs):
        """Encoder travel: revs (revolutions per wheel, the layout's order) in the dt s ending at t;
        fused at the interval's middle as the wheels' speeds."""
        if self._shadow is not None:
            self._shadow.odometry(t, dt, revs)
        n = self.odo.n
        if n == 0:
            return
        if not _finite(t, dt, *revs[:n]) or dt <= 0.0 or len(revs) < n:
            self.bad_input += 1
            return
        self._buf.odo.append((t - 0.5 * dt, dt, tuple(revs[:n])))
        if self.initialized and self._imu_stale(t):
            self._advance(t - self.horizon)

    def camera(self, t_arrival, x, y, theta, age, sigma_xy, sigma_theta):
        """Camera pose of the robot centre (mm, rad, table); captured at t_arrival - age - cam_delay.

        Returns False if it is not finite or too old to fuse; gating happens when it is fused.
        """
        if self._shadow is not None:
            self._shadow.camera(t_arrival, x, y, theta, age, sigma_xy, sigma_theta)
            self._shadow.nis_log.clear()
            self._judge_shadow()
        ok = self._camera_in(t_arrival, x, y, theta, age, sigma_xy, sigma_theta)
        if (self.initialized and self.s.delay_learn and self.LEARNS_DELAY and not self._delay_free
                and self._shadow is None and not self._shadow_done):  # fmt: skip
            self._shadow = copy.deepcopy(self)  # the same filter, learning the delay from now on
            self._shadow._delay_free = True
        return ok

    def _judge_shadow(self):
        """Adopt the shadow's state when its learnt delay shows the configured one wrong (off by
        more than DELAY_ADOPT_SIGMAS of its doubt and DELAY_ADOPT_MIN); drop it once it agrees
        with the setting to within DELAY_CONFIRM (s, 1-sigma)."""
        sh = self._shadow
        if not sh.initialized:
            return
        d, sd = sh.delay()
        off = abs(d - self.s.cam_delay)
        if off > max(DELAY_ADOPT_SIGMAS * sd, DELAY_ADOPT_MIN):
            self._shadow = None
            self.__dict__.update(
                sh.__dict__
            )  # its state, buffers and output: learnt from the start
            self.delay_adopted = True
        elif sd < DELAY_CONFIRM and off < DELAY_ADOPT_MIN:
            self._shadow = None  # the setting is right: learning stays off (the delay test watches)
            self._shadow_done = True

    def _camera_in(self, t_arrival, x, y, theta, age, sigma_xy, sigma_theta):
        """camera() of this filter alone (the shadow has had the pose)."""
        if not _finite(t_arrival, x, y, theta, age, sigma_xy, sigma_theta):
            self._refuse("camera_not_finite")
            return False
        s = self.s
        if self._age_t is not None and t_arrival > self._age_t:
            self._age_peak *= math.exp(-(t_arrival - self._age_t) / AGE_TAU)
        self._age_peak, self._age_t = max(self._age_peak, age), t_arrival
        if self.initialized:
            self._set_horizon()
        d = self.delay()[0]  # stamped with the delay learnt so far; its state corrects the rest
        t_c = t_arrival - age - d
        z = (x, y, theta, max(sigma_xy * s.cam_sigma_scale, s.cam_sigma_min),
             max(sigma_theta * s.cam_sigma_scale, s.cam_theta_sigma_min), d,
             self._held(t_arrival - age))  # fmt: skip
        if not self.initialized:
            for t_s, _bx, _by, yaw_s in self._buf.imu:  # the IMU yaw at the capture time aligns psi
                if t_s <= t_c:
                    self._yaw = yaw_s
            self._initialize(t_c, x, y, theta)
            if not self._psi_known and self._buf.imu:  # the IMU began after the capture
                t_s, _bx, _by, yaw_s = self._buf.imu[0]
                self._align_psi(t_s, yaw_s)
            self._last_cam_t = t_c
            if self._last_imu_t is not None:
                self._advance(self._last_imu_t - self.horizon)
            return True
        if t_c < self.t - 0.5 / s.ekf_hz:
            # Behind the horizon (an age beyond the recent peak's margin, or one above MARGIN_MAX).
            self.too_old += 1
            self._late.append((t_arrival, self.t - t_c, age))
            del self._late[:-LATE_KEPT]
            return False
        self._buf.add_camera(t_c, z)
        if self._imu_stale(t_arrival):
            self._advance(t_arrival - self.horizon)
        return True

    def _held(self, stamp):
        """True if the pose stamped at stamp (s, arrival - age) came bunched behind the one before."""
        prev, self._stamp = self._stamp, stamp
        if prev is None:
            return False
        gap = stamp - prev
        held = self._gap is not None and gap < HELD_GAP * self._gap
        if gap > 0.0:
            g = gap if self._gap is None else min(gap, 4.0 * self._gap)
            self._gap = g if self._gap is None else self._gap + GAP_EMA * (g - self._gap)
        return held

    # ---- outputs -----------------------------------------------------------------------------
    def delay(self):
        """(camera delay s, its 1-sigma s) as learnt: the state once initialised, else cam_delay;
        (cam_delay, 0) when it is not learnt."""
        if not self.s.delay_learn:
            return self.s.cam_delay, 0.0
        if self.initialized:
            return float(self.x[S.DLY]), math.sqrt(max(0.0, float(self.P[S.DLY, S.DLY])))
        return self._dly[0], math.sqrt(self._dly[1])

    def delay_state(self):
        """In words: 'fixed' (not learnt), 'checking' (the setting held while a shadow learns),
        'confirmed' (the shadow agreed with the setting) or 'learnt' (the delay state is free)."""
        if not self.s.delay_learn:
            return "fixed"
        if self._delay_free:
            return "learnt"
        return "checking" if not self._shadow_done else "confirmed"

    def _set_horizon(self):
        """Horizon (s) = the delay in use (at most delay_max) + horizon_margin: poses are stamped
        with the delay in use, so they reach the horizon in time whatever the true delay is (the
        delay state's lag term accounts for the difference)."""
        s = self.s
        self.horizon = min(s.delay_max, max(self.delay()[0], 0.0)) + self.margin()
        if not s.delay_learn:
            self.horizon = s.cam_delay + self.margin()

    def margin(self):
        """The horizon's room for the datagrams' age (s): horizon_margin, or more when the poses'
        recent peak age needs it (a frame clock's ages carry each frame's lateness), so a pose
        stamped arrival - age - delay reaches the horizon in time; at most MARGIN_MAX."""
        return max(self.s.horizon_margin, min(self._age_peak + AGE_SLACK, MARGIN_MAX))

    def centre(self, x=None):
        """Robot centre (mm, table) and yaw of a state vector."""
        return M.centre(self.x if x is None else x, self.r)

    def pose(self):
        """(t, x_mm, y_mm, theta_rad, cov 3x3 of (x, y, theta), flags) of the robot centre, now.

        Position and yaw come from the output predictor (current at IMU rate), the covariance from
        the EKF at the horizon.
        """
        J = M.centre_jacobian(self.x, self.r)
        cov = J @ self.P @ J.T
        out = self._out
        if out.t is None or not self.initialized:
            cx, cy, th = self.centre()
            return self.t, cx, cy, wrap(th), cov, self.flags()
        th = self._theta_now()
        c, s = math.cos(th), math.sin(th)
        rx, ry = self.r
        o = out.o
        return (out.t, o[PX] - (c * rx - s * ry), o[PY] - (s * rx + c * ry), th, cov,
                self.flags())  # fmt: skip

    def flags(self):
        t = self._last_imu_t if self._last_imu_t is not None else (self.t or 0.0)
        degraded = (
            (not self.initialized)
            or self._last_cam_t is None
            or (t - self._last_cam_t) > self.s.cam_timeout + self.horizon
        )
        return {
            "initialized": self.initialized,
            "degraded": degraded,
            # Degraded though poses arrive: they come too late for the fusion horizon.
            "camera_late": bool(degraded and self.initialized and self.late_status(t)),
            "imu_blackout": self._last_imu_t is None or self.t is None
            or (self.t - self._last_imu_t) > self.s.imu_timeout,
            "standstill": self.t is not None and self._standstill(self.t),
        }  # fmt: skip

    def _align_psi(self, t, yaw):
        """Set the IMU yaw offset from the first IMU yaw (rad) seen after a start without one, at
        t (s, after the state's time): psi = theta + omega (t - t_state) - yaw, doubted as theta
        and by init_sigma_theta more. Until then the pose's yaw is the state's, not yaw + psi."""
        dt = max(0.0, t - self.t)
        x, P = self.x, self.P
        x[S.PSI] = wrap(x[S.TH] + x[S.OM] * dt - yaw)
        row = P[S.TH] + dt * P[S.OM]
        P[S.PSI, :] = row
        P[:, S.PSI] = row
        P[S.PSI, S.PSI] = (P[S.TH, S.TH] + 2.0 * dt * P[S.TH, S.OM] + dt * dt * P[S.OM, S.OM]
                           + self.s.init_sigma_theta**2)  # fmt: skip
        self._psi_known = True

    def _theta_now(self):
        if self._yaw_now is None or not self._psi_known:
            return wrap(self.x[S.TH])
        return wrap(self._yaw_now + self.x[S.PSI])

    # ---- the EKF at the horizon --------------------------------------------------------------
    def _advance(self, t_h):
        """Run the EKF forward to t_h, consuming buffered IMU, command and camera events in order."""
        if self.t is None:
            return
        s = self.s
        step = 1.0 / s.ekf_hz
        buf = self._buf
        acc = self._acc
        # The caller's present (s): a camera update below can move the horizon (a learnt delay that
        # jumps), and t_h + the new horizon would look past the newest IMU sample, i.e. a blackout.
        now = t_h + self.horizon
        while buf.imu_due(t_h):
            t, bx, by, yaw = buf.imu.popleft()
            self._k_ekf += 1
            if t <= self.t:
                self._yaw = yaw
                continue
            self._track_accel_peak(t, math.hypot(bx - self.x[S.BX], by - self.x[S.BY]))
            self._commands_until(t)
            # Odometry inside this sample's interval: the state steps to its time first (a wheel
            # speed fused at the wrong time is off by the acceleration x the gap, which the filter
            # would take for a turned heading); the IMU's yaw is fused at the EKF's rate only.
            for t_o, dt_o, revs in buf.odometry_until(t):
                if acc.t < t_o and t - acc.t <= s.imu_timeout:
                    if self._t_full is None:
                        self._t_full = self.t
                    acc.add(bx, by, yaw, t_o, s.imu_timeout)
                    self._ekf_step(t_o, measure=False)
                self._odo_step(t_o, dt_o, revs)
            # A camera pose captured inside this sample's interval: step exactly to its time.
            for t_c, z in buf.cameras_until(t):
                if t_c > acc.t and t - acc.t > s.imu_timeout:
                    # Captured in a gap of the IMU (before its first sample, a blackout): this
                    # sample is no measure of then, neither its acceleration nor its yaw.
                    if acc.dt > 0:
                        self._ekf_step(acc.t)
                    self._predict(t_c - self.t, 0.0, 0.0)
                    self.t = acc.t = t_c
                elif t_c > acc.t:
                    acc.add(bx, by, yaw, t_c, s.imu_timeout)
                    self._ekf_step(t_c)
                self._camera_update(z)
                self._last_cam_t = max(self._last_cam_t or t_c, t_c)
            acc.add(bx, by, yaw, t, s.imu_timeout)
            if t - (self.t if self._t_full is None else self._t_full) >= step - STEP_SLACK:
                self._ekf_step(t)
                self._t_full = None
                self._out.correct(self.x, self._k_ekf, self._k_in)
        # No IMU to carry the horizon (blackout): move it blind so measurements still fuse.
        if t_h > self.t and self._imu_stale(now):
            if acc.dt > 0:
                self._ekf_step(acc.t)
            self._commands_until(t_h)
            self._odometry_until(t_h)
            for t_c, z in buf.cameras_until(t_h):
                self._predict(t_c - self.t, 0.0, 0.0)
                self.t = max(self.t, t_c)
                self._camera_update(z)
                self._last_cam_t = max(self._last_cam_t or t_c, t_c)
            self._predict(t_h - self.t, 0.0, 0.0)
            self.t = t_h
            acc.t = t_h
            self._out.blind(self.x, self.t, self.horizon)

    def _track_accel_peak(self, t, mag):
        """Recent peak of the IMU acceleration (mm/s^2), decaying with time constant zupt_accel_tau."""
        dt = t - self._accel_peak_t if self._accel_peak_t is not None else 0.0
        self._accel_peak = max(mag, self._accel_peak * math.exp(-dt / self.s.zupt_accel_tau))
        self._accel_peak_t = t

    def _ekf_step(self, t, measure=True):
        """Predict to t with the mean accumulated acceleration, then the IMU-yaw update (and the
        standstill's) unless measure is False (a step to an odometry input's time)."""
        ax, ay, yaw = self._acc.take(self._yaw)
        if self.odo.n:
            th = self.x[S.TH]
            c, sn = math.cos(th), math.sin(th)
            ux, uy = ax - self.x[S.BX], ay - self.x[S.BY]
            self.slip.accel(t - self.t, c * ux - sn * uy, sn * ux + c * uy)
        self._predict(t - self.t, ax, ay)
        self.t = t
        self._acc.t = t
        self.ekf_steps += 1
        if yaw is None:
            return
        self._yaw = yaw
        if not measure:
            return
        self._measure_scalar(M.imu_yaw, (yaw, self.s.imu_yaw_noise))
        if self._standstill(t):
            s = self.s
            self._measure(M.zero_velocity, (s.zupt_sigma, s.zupt_omega_sigma))
        self._check()

    def _commands_until(self, t):
        for tc, vx, vy, wz in self._buf.commands_until(t):
            self._cmd_step(tc, (vx, vy, wz))

    def _odometry_until(self, t):
        for t_o, dt, revs in self._buf.odometry_until(t):
            self._odo_step(t_o, dt, revs)

    def _odo_step(self, t, dt, revs):
        """Fuse one odometry input (its interval's middle t s, length dt s): the wheels' speeds,
        their noise inflated by odo_slip_inflate while the slip detector says they slip."""
        s, lay = self.s, self.odo
        z = lay.speeds(dt, revs)
        self._learn_slip(t, z)
        sigma = s.odo_floor + s.odo_sigma * np.abs(z)
        args = (self.r, lay.A, z, sigma)
        y, Sm, gain = self._innovation(M.odometry, args)
        try:
            nis = float(y @ np.linalg.solve(Sm, y))
        except np.linalg.LinAlgError:
            nis = float("inf")
        v_odo, w_odo = self._odo_velocity(z)
        slipping = self.slip.judge(t, v_odo, nis, len(z), w_odo, float(self.x[S.OM]), self.x[S.VEL])
        if slipping:
            self.odo_slipping += 1
            args = (self.r, lay.A, z, sigma * math.sqrt(s.odo_slip_inflate))
            y, Sm, gain = self._innovation(M.odometry, args)
        self._learn_drift(t, dt, w_odo, slipping)
        self._fuse(y, gain)
        self.odo_fused += 1
        self._check()

    def _learn_drift(self, t, dt, w_odo, slipping):
        """The IMU yaw's drift against the wheels' yaw rate w_odo (rad/s, over dt s at t), when the
        wheels measure it on their own (three or more)."""
        if self.odo.n >= 3 and self._yaw is not None:
            self.drift.learn(t, dt, w_odo, self._yaw, slipping)

    def _learn_slip(self, t, z):
        """Drive wheels with odo_learn_slip: while the camera's poses hold the filter (one fused in
        the last CAL_FRESH s) and the wheels do not slip, learn how the body's velocity differs
        from theirs (sim: 3 % lost, 3 % thrown sideways) and use it from then on."""
        lay = self.odo
        if (lay.kind != "wheels" or not self.s.odo_learn_slip or self._last_cam_t is None
                or t - self._last_cam_t > CAL_FRESH or self.slip.slipping(t)):  # fmt: skip
            return
        v_w = np.linalg.lstsq(lay.A0, z, rcond=None)[0]
        v_f = M.body_twist(self.x, self.r)[0]
        if self.slip_cal.learn(v_w, v_f):
            lay.calibrate(self.slip_cal.angle, self.slip_cal.gain)

    def _odo_velocity(self, z):
        """(table-frame velocity of the IMU's point mm/s, yaw rate rad/s) the wheels' speeds z say
        (the slip detector compares it with the IMU's); two tracking wheels leave the yaw rate to
        the state's."""
        lay, om = self.odo, float(self.x[S.OM])
        if lay.n >= 3:
            vx, vy, w = lay.twist(z)
        else:
            vx, vy = np.linalg.lstsq(lay.A[:, :2], z - lay.A[:, 2] * om, rcond=None)[0]
            w = om
        c, sn = math.cos(self.x[S.TH]), math.sin(self.x[S.TH])
        rx, ry = M.lever(self.x, self.r)
        return np.array([c * vx - sn * vy - w * ry, sn * vx + c * vy + w * rx]), float(w)

    def _initialize(self, t, x, y, theta):
        s = self.s
        if (
            self.initialized
            and math.isfinite(self.x[S.DLY])
            and math.isfinite(self.P[S.DLY, S.DLY])
        ):
            self._dly = (float(self.x[S.DLY]), float(self.P[S.DLY, S.DLY]))
        self.x = np.zeros(S.N)
        self.x[S.DLY] = self._dly[0]
        c, sn = math.cos(theta), math.sin(theta)
        self.x[S.PX] = x + c * self.r[0] - sn * self.r[1]
        self.x[S.PY] = y + sn * self.r[0] + c * self.r[1]
        self.x[S.TH] = theta
        self.x[S.PSI] = wrap(theta - self._yaw) if self._yaw is not None else 0.0
        self._psi_known = self._yaw is not None
        d = np.zeros(S.N)
        d[S.POS] = s.init_sigma_xy**2
        d[S.TH] = s.init_sigma_theta**2
        d[S.VEL] = s.init_sigma_v**2
        d[S.OM] = s.init_sigma_omega**2
        d[S.BIAS] = s.bias_init**2
        d[S.PSI] = s.init_sigma_theta**2 if self._yaw is not None else s.init_sigma_psi**2
        d[S.DLY] = self._dly[1]
        # Starting while moving: the velocity is the commanded twist at t (the chassis follows it to
        # within the slip prior), doubted by that prior; the position by how far the robot moves in
        # the delay's doubt on top.
        vx, vy, wz = self._command_at(t)
        # Commands older than t are history: the velocity above already holds the newest of them.
        self._buf.commands_until(t)
        self._buf.odometry_until(t)
        self._cmd = (vx, vy, wz)
        self._cmd_prev = (t, vx, vy, wz)
        self._init_t = t
        speed = math.hypot(vx, vy)
        if speed > 0.0 or wz != 0.0:
            rx, ry = self.r[0] * c - self.r[1] * sn, self.r[0] * sn + self.r[1] * c
            self.x[S.VX] = c * vx - sn * vy - wz * ry  # v_imu = R v_body + om J R r
            self.x[S.VY] = sn * vx + c * vy + wz * rx
            self.x[S.OM] = wz
            sv = s.slip_floor + s.slip_frac * speed
            d[S.VEL] = max(s.init_sigma_v, sv) ** 2
            d[S.OM] = max(s.init_sigma_omega, s.slip_omega + s.slip_frac * abs(wz)) ** 2
            if s.delay_learn:
                d[S.POS] += (speed * math.sqrt(self._dly[1])) ** 2
        self.P = np.diag(d)
        self.t = t
        self._t_full = None
        self._acc.t = t
        self._acc.clear()
        self.initialized = True
        self.rejected_in_row = 0
        self._out_reset(t)
        self._set_horizon()

    def _out_reset(self, t):
        """Output predictor from the state at t: the samples since t at its velocity, so the pose
        is current at once even when the filter starts while moving."""
        out, x = self._out, self.x
        px, py, vx, vy = x[S.PX], x[S.PY], x[S.VX], x[S.VY]
        out.reset(px, py, vx, vy)
        if vx == 0.0 and vy == 0.0:
            return
        for i, (t_s, _bx, _by, _yaw) in enumerate(self._buf.imu):
            if t_s > t:
                out.ring[(self._k_ekf + i) % out.size] = (
                    px + vx * (t_s - t),
                    py + vy * (t_s - t),
                    vx,
                    vy,
                )
        if out.t is not None and out.t > t:
            out.o = [px + vx * (out.t - t), py + vy * (out.t - t), vx, vy]

    def _command_at(self, t):
        """The newest command (body mm/s, mm/s, rad/s) at or before t, the EKF's or a buffered one."""
        cmd = self._cmd
        for tc, vx, vy, wz in self._buf.cmd:
            if tc > t:
                break
            cmd = (vx, vy, wz)
        return cmd

    def _predict(self, dt, ax, ay):
        """Propagate dt seconds with body-frame acceleration (ax, ay) mm/s^2 (bias not removed)."""
        if dt <= 0.0:
            return
        dt = min(dt, MAX_STEP)  # a long gap: bound the step, covariance still grows
        self.x, F = M.transition(self.x, dt, ax, ay)
        if dt != self._q_dt:  # steps mostly repeat one dt: build Q only when it changes
            self._q, self._q_dt = M.process_noise(dt, self.s), dt
        self.P = F @ self.P @ F.T + self._q

    # ---- measurement hooks: the EKF's linearised math (pi/filters/ukf.py replaces these four) ----------
    def _measure(self, fn, args):
        """Fuse measurement fn(x, *args) -> (residual, H, R) of pi/filters/process.py."""
        self._update(*fn(self.x, *args))

    def _measure_scalar(self, fn, args):
        """Fuse a one-row measurement fn(x, *args) (cheaper: no matrix solve)."""
        y, H, R = fn(self.x, *args)
        self._update_scalar(y[0], H[0], R[0, 0])

    def _innovation(self, fn, args):
        """(residual y, its covariance S, what _fuse needs) of fn(x, *args), for gating."""
        y, H, R = fn(self.x, *args)
        return y, H @ self.P @ H.T + R, (H, R)

    def _fuse(self, y, gain):
        """Fuse an innovation from _innovation."""
        self._update(y, *gain)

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
        # The chassis follows a command some tens of ms late and not exactly as mirrored: while the
        # twist changes, the prior is worth less, by how much it changes in cmd_timing seconds.
        pt, pvx, pvy, pwz = self._cmd_prev
        rate_v = rate_w = 0.0
        if t > pt:
            rate_v = math.hypot(vx - pvx, vy - pvy) / (t - pt)
            rate_w = abs(wz - pwz) / (t - pt)
        self._cmd_prev = (t, vx, vy, wz)
        if rate_v + EXCITE_LEVER * rate_w >= s.delay_excite:
            self._cmd_change_t = t
        sv = s.slip_floor + s.slip_frac * math.hypot(vx, vy) + s.cmd_timing * rate_v
        so = s.slip_omega + s.slip_frac * abs(wz) + s.cmd_timing * rate_w
        k = 1.0 - s.slip_mean  # the rollers lose this share of the commanded speed on average
        self._measure(M.commanded_twist, (self.r, k * vx, k * vy, wz, sv, so))
        self._check()

    def _standstill(self, t):
        return (
            self._cmd == (0.0, 0.0, 0.0)
            and t - self._cmd_zero_since >= self.s.zupt_after
            and self._accel_peak < self.s.zupt_accel
        )

    def _camera_update(self, z):
        x, y, theta, sxy, sth, d_used, held = z
        # Just (re-)initialised, position and velocity still settling, would be taken for a delay
        # error; standing still, there is nothing to learn from; at a constant twist a delay error
        # is a position lag, a bias or a yaw offset (learnt only near twist changes, unless still
        # doubted): the delay waits (frozen).
        st = self.s
        idle = (not st.delay_learn or self.t - self._init_t < DELAY_SETTLE
                or self._standstill(self.t))  # fmt: skip
        steady = st.delay_excite > 0.0 and self.t - self._cmd_change_t > DELAY_EXCITE_S
        # The configured delay holds until the data show it wrong (the delay test below): a delay
        # that is right costs nothing, the transients' model errors do not pull it away.
        testing = st.delay_learn and not self._delay_free and not idle and not steady
        frozen = (idle or not self._delay_free
                  or (steady and self.P[S.DLY, S.DLY] < (st.delay_step_sigma * UNGATED) ** 2))  # fmt: skip
        args = (self.r, (x, y, theta), sxy, sth, self.time_sigma, d_used,
                float(self.x[S.DLY]) if frozen else None)  # fmt: skip
        inn, Sm, gain = self._innovation(M.camera_pose, args)
        try:
            d2 = float(inn @ np.linalg.solve(Sm, inn))
        except np.linalg.LinAlgError:
            d2 = float("inf")
        if math.isfinite(d2):
            sign, logdet = np.linalg.slogdet(Sm)
            self.nll += 0.5 * (d2 + logdet) if sign > 0 else SINGULAR_NLL
            self.nll_count += 1
            self._learn_stamps(inn, Sm, *M.centre_velocity(self.x, self.r))
        ok = math.sqrt(max(d2, 0.0)) <= self.s.gate
        self._note_nis(d2, ok)
        if testing and ok:
            self._delay_test(inn, Sm)
        if not ok:
            self.rejected += 1
            self.rejected_in_row += 1
            if self.rejected_in_row == 1:
                # The bias as it was before the camera disagreed: what the filter learns while
                # lost (a robot carried across the table, its IMU seeing the carry while the
                # command says stand) is the carry, not the bias.
                self._bias_before = self.x[S.BIAS].copy()
            if self.rejected_in_row >= self.s.reinit_after:
                # The camera has disagreed for a while: it was right and we were lost.
                self.reinits += 1
                keep_t, keep_x = self.t, self.x.copy()
                self._initialize(keep_t, x, y, theta)
                self.x[S.BIAS] = self._bias_before
                self.x[S.PSI] = wrap(theta - self._yaw) if self._yaw is not None else keep_x[S.PSI]
                return True
            return False
        self.rejected_in_row = 0
        self.accepted += 1
        d0, p0 = float(self.x[S.DLY]), float(self.P[S.DLY, S.DLY])
        self._fuse(inn, gain)
        if not frozen and not held:
            self._delay_step(d0, p0)
        self.x[S.DLY] = min(max(self.x[S.DLY], 0.0), self.s.delay_max)
        self._set_horizon()
        self._check()
        return True

    def _note_nis(self, d2, accepted):
        """Keep the camera pose's normalised innovation squared (3 dof) for the log and status."""
        d2 = d2 if math.isfinite(d2) else NIS_CAP  # a singular S: JSON and the log take no inf
        self.nis = d2
        self.nis_log.append((self.t, d2, accepted))
        del self.nis_log[:-256]
        self._nis_recent.append((d2, accepted))
        del self._nis_recent[:-NIS_RECENT]

    def gate_status(self):
        """The gate in numbers: chi-square threshold (3 dof), poses gated of all (share), and over
        the newest NIS_RECENT poses the share gated and the median NIS (3 for a consistent filter:
        its mean; the median of chi2(3) is 2.37)."""
        total = self.accepted + self.rejected
        rec = self._nis_recent
        vals = sorted(v for v, _ok in rec)
        return {"gate_nis": self.s.gate**2, "gated_share": self.rejected / total if total else 0.0,
                "recent_poses": len(rec),
                "recent_gated_share": sum(1 for _v, ok in rec if not ok) / len(rec) if rec else 0.0,
                "recent_nis_median": vals[len(vals) // 2] if vals else None,
                "stamp_sigma_s": self.time_sigma}  # fmt: skip

    def late_status(self, now):
        """(poses, median lateness s, median age s) of the camera poses that came too late for the
        horizon in the last cam_timeout + horizon seconds before now (s), or None."""
        win = self.s.cam_timeout + self.horizon
        rec = [(d, a) for t, d, a in self._late if now - t <= win]
        if not rec:
            return None
        late, ages = sorted(d for d, _a in rec), sorted(a for _d, a in rec)
        return len(rec), late[len(late) // 2], ages[len(ages) // 2]

    def take_nis(self):
        """[(capture time s, NIS, accepted)] of the camera poses fused since the last call."""
        out, self.nis_log = self.nis_log, []
        return out

    def _learn_stamps(self, y, Sm, vx, vy):
        """One sample of the stamps' jitter from a camera innovation y (mm, mm, rad) with covariance
        Sm, the centre moving at (vx, vy) mm/s: the along-track error less what the state's doubt
        and the camera's sigma explain, over the speed squared (s^2)."""
        s = self.s
        v2 = vx * vx + vy * vy
        if not s.stamp_learn or v2 < STAMP_SPEED * STAMP_SPEED:
            return
        v = math.sqrt(v2)
        ux, uy = vx / v, vy / v
        ts2 = self.time_sigma**2
        # Sm holds diag((ts vx)^2, (ts vy)^2) of the jitter in use: take it out along u.
        s0 = (ux * ux * Sm[0, 0] + 2.0 * ux * uy * Sm[0, 1] + uy * uy * Sm[1, 1]
              - ts2 * (ux * ux * vx * vx + uy * uy * vy * vy))  # fmt: skip
        e = ux * y[0] + uy * y[1]
        q = min((e * e - s0) / v2, STAMP_MAX * STAMP_MAX)
        self._ts_n += 1
        w = max(STAMP_EMA, 1.0 / self._ts_n)
        self._ts2 += w * (q - self._ts2)
        prev, self._ts_prev = self._ts_prev, (self.t, e / v)
        if prev is not None and self.t - prev[0] < 0.2:
            # Lag-1 covariance of the stamp errors: poses held back together (in-order delivery)
            # are late together, and correlated errors say less than their variance suggests.
            c = min(max(prev[1] * e / v, -(STAMP_MAX**2)), STAMP_MAX**2)
            self._ts_c1 += w * (c - self._ts_c1)
        rho = min(max(self._ts_c1 / self._ts2, 0.0), STAMP_RHO) if self._ts2 > 0 else 0.0
        ts2 = max(self._ts2, 0.0) * (1.0 + rho) / (1.0 - rho)
        self.time_sigma = min(max(math.sqrt(ts2), s.cam_time_sigma), STAMP_MAX)

    def _delay_test(self, y, Sm):
        """Is the configured delay wrong? The pose's score for a delay error, z = h' S^-1 y /
        sqrt(h' S^-1 h) with h = dh/d(delay) = -(v_centre, omega), is N(0, 1) when the delay is
        right; a two-sided CUSUM of z (allowance DELAY_TEST_K, threshold delay_step_h) frees the
        delay state, doubted by delay_sigma, once the poses agree that it is not."""
        vx, vy = M.centre_velocity(self.x, self.r)
        h = np.array([-vx, -vy, -float(self.x[S.OM])])
        try:
            w = np.linalg.solve(Sm, h)
        except np.linalg.LinAlgError:
            return
        info = float(h @ w)
        if info <= 1e-12:
            return
        z = float(w @ y) / math.sqrt(info)
        up, down = self._dtest
        up = max(0.0, up + z - DELAY_TEST_K)
        down = max(0.0, down - z - DELAY_TEST_K)
        self._dtest = (up, down)
        if max(up, down) > self.s.delay_step_h:
            self._delay_free = True
            self._dtest = (0.0, 0.0)
            self.P[S.DLY, S.DLY] = max(self.P[S.DLY, S.DLY], self.s.delay_sigma**2)

    def _delay_step(self, d0, p0):
        """Two-sided CUSUM of the delay's normalised updates (delay d0 s, variance p0 s^2 before
        this pose): a delay that stepped pushes every informative pose the same way; when the sum
        passes delay_step_h, the delay's doubt is raised to delay_step_sigma so it follows at once."""
        s = self.s
        if s.delay_step_h <= 0.0:
            return
        var = p0 - float(self.P[S.DLY, S.DLY])  # the update's variance were the delay right
        if var <= 1e-12:
            return
        u = (float(self.x[S.DLY]) - d0) / math.sqrt(var)
        up, down = self._dstep
        up = max(0.0, up + u - s.delay_step_k)
        down = max(0.0, down - u - s.delay_step_k)
        if up > s.delay_step_h or down > s.delay_step_h:
            self.P[S.DLY, S.DLY] = max(self.P[S.DLY, S.DLY], s.delay_step_sigma**2)
            self.delay_steps += 1
            up = down = 0.0
        self._dstep = (up, down)

    def _refuse(self, cause):
        """Count a refused input (or a dropped state) by its cause."""
        self.bad_input += 1
        self.bad_inputs[cause] = self.bad_inputs.get(cause, 0) + 1

    def _check(self):
        """Never let a NaN out: a non-finite state is dropped; the next camera pose re-initialises."""
        if np.all(np.isfinite(self.x)) and np.all(np.isfinite(self.P)):
            return
        self._refuse("state_not_finite")
        self._initialize(self.t, TABLE_CENTRE[0], TABLE_CENTRE[1], 0.0)
        self.initialized = False
