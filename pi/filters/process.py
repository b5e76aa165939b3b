"""The default filter's model, pure: process f(x) with its Jacobian F and noise Q, and every
measurement as a function returning (residual, H, R) (host, numpy; state layout in pi/filters/state.py).

Frames: p, v at the IMU's point in the table frame (mm, mm/s); theta the robot's yaw (rad); r the
IMU's lever arm in the body frame (mm); the robot centre is p - R(theta) r. A measurement function
takes the state and the measured values and returns y = z - h(x) (angles wrapped), H = dh/dx and
R, the measurement's covariance; tests/test_jacobians.py checks every H and F by finite differences.
Adding a measurement: write it here, call Ekf._update(*measurement(...)) at its time (pi/filters/ekf.py);
a NAME_rows(X, ...) beside it (the residual at every row of states X at once) lets the UKF take all
its sigma points in one pass (pi/filters/ukf.py POINTS).
"""

import math

import numpy as np

from pi.filters import state as S
from portable.angles import wrap


def lever(x, r):
    """The lever arm r (mm, body) in the table frame at state x: R(theta) r."""
    c, sn = math.cos(x[S.TH]), math.sin(x[S.TH])
    return c * r[0] - sn * r[1], sn * r[0] + c * r[1]


def centre_velocity(x, r):
    """Velocity (mm/s, table) of the robot centre at state x: v_imu - omega J R(theta) r."""
    om = x[S.OM]
    rx, ry = lever(x, r)
    return x[S.VX] + om * ry, x[S.VY] - om * rx


def centre(x, r):
    """Robot centre (mm, table) and yaw (rad) of state x."""
    c, s = math.cos(x[S.TH]), math.sin(x[S.TH])
    rx, ry = r
    return x[S.PX] - (c * rx - s * ry), x[S.PY] - (s * rx + c * ry), x[S.TH]


def centre_jacobian(x, r):
    """d(centre x, y, theta)/dx, (3, N)."""
    th = x[S.TH]
    c, sn = math.cos(th), math.sin(th)
    rx, ry = r
    J = np.zeros((3, S.N))
    J[0, S.PX] = 1.0
    J[1, S.PY] = 1.0
    J[0, S.TH] = sn * rx + c * ry
    J[1, S.TH] = -c * rx + sn * ry
    J[2, S.TH] = 1.0
    return J


# ---- process ---------------------------------------------------------------------------------
def transition(x, dt, ax, ay):
    """(x after dt s, F = df/dx) with body-frame acceleration (ax, ay) mm/s^2 (bias not removed)."""
    x = x.copy()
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
    return x, F


def process_noise(dt, s):
    """Q (N, N) of a dt s step; s: filter settings (accel_noise, alpha_noise, bias_walk, yaw_walk,
    delay_walk while delay_learn)."""
    Q = np.zeros((S.N, S.N))
    qa = s.accel_noise**2
    # White acceleration noise: the exact discretisation of a double integrator.
    for p_i, v_i in ((S.PX, S.VX), (S.PY, S.VY)):
        Q[p_i, p_i] = qa * dt**3 / 3.0
        Q[p_i, v_i] = qa * dt * dt / 2.0
        Q[v_i, p_i] = qa * dt * dt / 2.0
        Q[v_i, v_i] = qa * dt
    qw = s.alpha_noise**2
    Q[S.TH, S.TH] = qw * dt**3 / 3.0
    Q[S.TH, S.OM] = qw * dt * dt / 2.0
    Q[S.OM, S.TH] = qw * dt * dt / 2.0
    Q[S.OM, S.OM] = qw * dt
    Q[S.BX, S.BX] = s.bias_walk**2 * dt
    Q[S.BY, S.BY] = s.bias_walk**2 * dt
    Q[S.PSI, S.PSI] = s.yaw_walk**2 * dt
    Q[S.DLY, S.DLY] = (s.delay_walk**2 * dt) if s.delay_learn else 0.0
    return Q


# ---- measurements: (residual y = z - h(x), H = dh/dx, R) --------------------------------------
def imu_yaw(x, yaw, sigma):
    """IMU yaw (rad): h = theta - psi; sigma (rad)."""
    H = np.zeros((1, S.N))
    H[0, S.TH] = 1.0
    H[0, S.PSI] = -1.0
    return np.array([wrap(yaw - (x[S.TH] - x[S.PSI]))]), H, np.array([[sigma * sigma]])


def imu_yaw_rows(X, yaw, sigma):
    """imu_yaw()'s residual at every row of states X (n, N) at once, (n, 1)."""
    return wrap(yaw - (X[:, S.TH] - X[:, S.PSI]))[:, None]


def camera_pose(x, r, z, sigma_xy, sigma_theta, time_sigma, d_used=None, frozen_delay=None):
    """Camera pose z = (x, y, theta) of the centre (mm, rad, table), fused at the capture time its
    delay estimate d_used (s) gave: h = (p - R(theta) r, theta) - (x[DLY] - d_used) (v_c, omega).

    The pose was taken (x[DLY] - d_used) s before the time it is fused at, so it lags by the centre's
    velocity v_c that long: that is how the delay state is observed. d_used None: x[DLY] (no lag
    term). frozen_delay (s): the delay is not learnt from this pose: the lag uses this value instead
    of x[DLY], so h does not depend on x[DLY] (H's delay column is zero, for the EKF and the UKF
    alike). A pose whose capture time is uncertain by time_sigma (s) is off by the centre's speed x
    that much: added to R.
    """
    cx, cy, th = centre(x, r)
    H = centre_jacobian(x, r)
    om = x[S.OM]
    rx, ry = lever(x, r)
    vx = x[S.VX] + om * ry  # the centre's velocity: v_imu - om J r
    vy = x[S.VY] - om * rx
    learn = d_used is not None and frozen_delay is None
    dly = x[S.DLY] if frozen_delay is None else frozen_delay
    dd = 0.0 if d_used is None else dly - d_used
    y = np.array([z[0] - (cx - dd * vx), z[1] - (cy - dd * vy), wrap(z[2] - (th - dd * om))])
    H[0, S.VX] -= dd
    H[0, S.OM] -= dd * ry
    H[0, S.TH] -= dd * om * rx
    H[1, S.VY] -= dd
    H[1, S.OM] += dd * rx
    H[1, S.TH] -= dd * om * ry
    H[2, S.OM] -= dd
    if learn:
        H[0, S.DLY] = -vx
        H[1, S.DLY] = -vy
        H[2, S.DLY] = -om
    sxy, sth, ts = sigma_xy, sigma_theta, time_sigma
    R = np.diag(
        [sxy * sxy + (ts * vx) ** 2, sxy * sxy + (ts * vy) ** 2, sth * sth + (ts * om) ** 2]
    )
    return y, H, R


def camera_pose_rows(X, r, z, sigma_xy, sigma_theta, time_sigma, d_used=None, frozen_delay=None):
    """camera_pose()'s residual at every row of states X (n, N) at once, (n, 3)."""
    th, om = X[:, S.TH], X[:, S.OM]
    c, sn = np.cos(th), np.sin(th)
    rx, ry = r
    lx, ly = c * rx - sn * ry, sn * rx + c * ry  # the lever arm in the table frame
    vx, vy = X[:, S.VX] + om * ly, X[:, S.VY] - om * lx  # the centre's velocity
    dly = X[:, S.DLY] if frozen_delay is None else frozen_delay
    dd = 0.0 if d_used is None else dly - d_used
    return np.stack([z[0] - (X[:, S.PX] - lx - dd * vx), z[1] - (X[:, S.PY] - ly - dd * vy),
                     wrap(z[2] - (th - dd * om))], axis=1)  # fmt: skip


def commanded_twist(x, r, vx, vy, wz, sigma_v, sigma_omega):
    """Commanded body twist (mm/s, mm/s, rad/s) of the centre: h = (R^T v - om J r, om)."""
    t, H = body_twist(x, r)
    y = np.array([vx, vy, wz]) - t
    return y, H, np.diag([sigma_v * sigma_v, sigma_v * sigma_v, sigma_omega * sigma_omega])


def commanded_twist_rows(X, r, vx, vy, wz, sigma_v, sigma_omega):
    """commanded_twist()'s residual at every row of states X (n, N) at once, (n, 3)."""
    th, om = X[:, S.TH], X[:, S.OM]
    c, sn = np.cos(th), np.sin(th)
    rx, ry = r
    return np.stack([vx - (c * X[:, S.VX] + sn * X[:, S.VY] + om * ry),
                     vy - (-sn * X[:, S.VX] + c * X[:, S.VY] - om * rx), wz - om], axis=1)  # fmt: skip


def body_twist(x, r):
    """The robot centre's body twist (vx, vy mm/s, wz rad/s) at state x and its Jacobian (3, N)."""
    th, om = x[S.TH], x[S.OM]
    c, sn = math.cos(th), math.sin(th)
    rx, ry = r
    t = np.array([c * x[S.VX] + sn * x[S.VY] + om * ry, -sn * x[S.VX] + c * x[S.VY] - om * rx, om])
    J = np.zeros((3, S.N))
    J[0, S.VX], J[0, S.VY], J[0, S.OM] = c, sn, ry
    J[1, S.VX], J[1, S.VY], J[1, S.OM] = -sn, c, -rx
    J[0, S.TH] = -sn * x[S.VX] + c * x[S.VY]
    J[1, S.TH] = -c * x[S.VX] - sn * x[S.VY]
    J[2, S.OM] = 1.0
    return t, J


def odometry(x, r, A, z, sigma):
    """Wheel surface speeds z (mm/s, (k,)) of the encoders' wheels: h = A body_twist(x), A (k, 3)
    the layout (pi/filters/odometry.py); sigma (k,) mm/s, each wheel's 1-sigma."""
    t, J = body_twist(x, r)
    sigma = np.asarray(sigma, dtype=float)
    return np.asarray(z, dtype=float) - A @ t, A @ J, np.diag(sigma * sigma)


def odometry_d2(X, r, A, z, sigma):
    """odometry()'s squared normalised residual at every row of states X (n, N) at once (the
    particle filter's likelihood): sum over wheels of ((z - A body_twist(X_i)) / sigma)^2."""
    th, om = X[:, S.TH], X[:, S.OM]
    c, sn = np.cos(th), np.sin(th)
    rx, ry = r
    T = np.stack([c * X[:, S.VX] + sn * X[:, S.VY] + om * ry,
                  -sn * X[:, S.VX] + c * X[:, S.VY] - om * rx, om])  # fmt: skip
    E = (np.asarray(z, dtype=float)[:, None] - A @ T) / np.asarray(sigma, dtype=float)[:, None]
    return (E * E).sum(axis=0)


def zero_velocity(x, sigma_v, sigma_omega):
    """Standstill: z = 0 for h = (vx, vy, omega); sigmas in mm/s and rad/s."""
    H = np.zeros((3, S.N))
    H[0, S.VX] = 1.0
    H[1, S.VY] = 1.0
    H[2, S.OM] = 1.0
    y = -x[[S.VX, S.VY, S.OM]]
    return y, H, np.diag([sigma_v * sigma_v, sigma_v * sigma_v, sigma_omega**2])


def zero_velocity_rows(X, sigma_v, sigma_omega):
    """zero_velocity()'s residual at every row of states X (n, N) at once, (n, 3)."""
    return -X[:, [S.VX, S.VY, S.OM]]


MEASUREMENTS = ("imu_yaw", "camera_pose", "commanded_twist", "odometry", "zero_velocity")
