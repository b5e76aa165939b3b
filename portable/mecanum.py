"""Mecanum kinematics and motion limits, pure math (runs on MicroPython and CPython).

Convention, written once for the whole project:
- Body frame: origin at the robot centre, +x forward, +y to the left, +z up;
  wz > 0 turns counter-clockwise seen from above. Speeds in mm/s, rates in rad/s.
- Wheels: 0 front-left (FL), 1 front-right (FR), 2 rear-left (RL), 3 rear-right (RR).
  A positive wheel speed (rad/s) rolls the robot forward.
- Rollers in the "X" pattern of Taheri et al. 2015 (thesis equation 1); lx = half wheelbase,
  ly = half track (mm), r = wheel radius (mm).
"""

import math

FL = 0
FR = 1
RL = 2
RR = 3
WHEEL_NAMES = ("FL", "FR", "RL", "RR")


def inverse(vx, vy, wz, r, lx, ly):
    """Wheel speeds (rad/s; FL, FR, RL, RR) from a body twist (mm/s, mm/s, rad/s)."""
    k = (lx + ly) * wz
    return (
        (vx - vy - k) / r,
        (vx + vy + k) / r,
        (vx + vy - k) / r,
        (vx - vy + k) / r,
    )


def forward(w, r, lx, ly):
    """Body twist (mm/s, mm/s, rad/s) from four wheel speeds (rad/s), least squares."""
    # The pseudo-inverse of the inverse map: its columns are orthogonal, so this is exact
    # for consistent wheel speeds and the least-squares twist for slipping ones.
    vx = r * (w[0] + w[1] + w[2] + w[3]) / 4.0
    vy = r * (-w[0] + w[1] + w[2] - w[3]) / 4.0
    wz = r * (-w[0] + w[1] - w[2] + w[3]) / (4.0 * (lx + ly))
    return vx, vy, wz


def saturation_scale(vx, vy, wz, r, lx, ly, w_max):
    """Factor in (0, 1] that brings the fastest wheel to w_max (rad/s); keeps the direction."""
    worst = 0.0
    for w in inverse(vx, vy, wz, r, lx, ly):
        if abs(w) > worst:
            worst = abs(w)
    if worst <= w_max:
        return 1.0
    return w_max / worst


def ramp(current, target, a_lin, a_ang, dt):
    """Twist moved from current toward target within a_lin (mm/s^2) and a_ang (rad/s^2) over dt (s).

    The linear step is limited as a vector, so the direction of travel does not bend.
    """
    dvx = target[0] - current[0]
    dvy = target[1] - current[1]
    dwz = target[2] - current[2]
    step = a_lin * dt
    norm = math.sqrt(dvx * dvx + dvy * dvy)
    if norm > step:
        dvx *= step / norm
        dvy *= step / norm
    step = a_ang * dt
    if dwz > step:
        dwz = step
    elif dwz < -step:
        dwz = -step
    return (current[0] + dvx, current[1] + dvy, current[2] + dwz)


def drive_step(current, target, a_lin, a_ang, dt, r, lx, ly, w_max):
    """The chassis' driven twist after dt (s): target saturated to w_max (rad/s), ramped from
    current within a_lin (mm/s^2) and a_ang (rad/s^2), saturated again (the linear and angular
    parts ramp at their own rates, so a mid-ramp twist can ask more of a wheel than either end)."""
    k = saturation_scale(target[0], target[1], target[2], r, lx, ly, w_max)
    out = ramp(current, (target[0] * k, target[1] * k, target[2] * k), a_lin, a_ang, dt)
    k = saturation_scale(out[0], out[1], out[2], r, lx, ly, w_max)
    return (out[0] * k, out[1] * k, out[2] * k)


def body_to_table(vx, vy, theta):
    """Body-frame velocity (mm/s) to table frame for robot yaw theta (rad)."""
    c = math.cos(theta)
    s = math.sin(theta)
    return (c * vx - s * vy, s * vx + c * vy)


def table_to_body(vx, vy, theta):
    """Table-frame velocity (mm/s) to body frame for robot yaw theta (rad)."""
    c = math.cos(theta)
    s = math.sin(theta)
    return (c * vx + s * vy, -s * vx + c * vy)
