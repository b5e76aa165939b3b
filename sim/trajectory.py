"""Ground-truth motion and ideal sensor streams for seeded scenarios (host, numpy).

The robot follows twist segments (or, for Goto segments, pi.motion's controller on the true pose)
through the chassis' own ramp and saturation (portable.mecanum),
with wheel slip; the IMU at a corner sees the true specific force at its point (centripetal and
tangential terms included), plus noise and bias; its yaw has an offset, a drift and noise; the camera
sees the robot centre with noise, late. Used by the filter tests and by the simulator's lockstep mode.
"""

import math

import numpy as np

from portable import mecanum
from portable.angles import wrap


class Segment:
    """vx, vy (mm/s, body), wz (rad/s) for t seconds; or a stop of t seconds."""

    def __init__(self, vx=0.0, vy=0.0, wz=0.0, t=1.0):
        self.vx, self.vy, self.wz, self.t = float(vx), float(vy), float(wz), float(t)


class Goto:
    """Drive to (x mm, y mm, theta rad) with pi.motion's controller on the TRUE pose (closed loop),
    until it arrives or fails; t (s) is its timeout. waypoints: [(x, y, theta), ...] for a path."""

    def __init__(self, x=None, y=None, theta=0.0, t=10.0, waypoints=None):
        self.waypoints = [tuple(w) for w in waypoints] if waypoints else [(x, y, theta)]
        self.t = float(t)
        self.outcome = None  # the controller's outcome dict, once generate() has run


def _closed_loop(segments, start, p, dt, side):
    """Command, ramped and actual twist and pose per step with Goto segments driven by pi.motion at
    cmd_hz on the true pose (the same chassis ramp, saturation and slip as the open-loop path)."""
    from pi import motion
    from pi.settings import motion_settings

    ms = motion_settings({k: p[k] for k in ("wheel_radius", "half_wheelbase", "half_track",
                                           "wheel_max")})  # fmt: skip
    geo = (p["wheel_radius"], p["half_wheelbase"], p["half_track"])
    sl = p["slip"]
    step = max(1, int(round(p["rate_hz"] / p["cmd_hz"])))
    n_max = int(round(sum(s.t for s in segments) / dt)) + int(round(0.5 / dt)) + 1
    cmd, ramped, act, pose = (np.zeros((n_max, 3)) for _ in range(4))
    pose[0] = start
    ctl = motion.Controller(ms, p["accel_lin"], p["accel_ang"])
    seg_i, t_seg, out, c = 0, 0.0, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0)
    started, t_done, k = False, None, 0
    for k in range(n_max):
        t = k * dt
        if k > 0:  # integrate the pose over the last step (midpoint in yaw)
            a = act[k - 1]
            th = pose[k - 1, 2] + 0.5 * a[2] * dt
            cs, sn = math.cos(th), math.sin(th)
            pose[k] = (pose[k - 1, 0] + (cs * a[0] - sn * a[1]) * dt,
                       pose[k - 1, 1] + (sn * a[0] + cs * a[1]) * dt, pose[k - 1, 2] + a[2] * dt)  # fmt: skip
        while t_done is None:
            s = segments[seg_i]
            if isinstance(s, Goto):
                if not started:
                    wps = [(w[0], w[1], w[2], None) for w in s.waypoints]
                    goal = {"kind": "goto" if len(wps) == 1 else "path", "waypoints": wps,
                            "limits": {}, "timeout": s.t}  # fmt: skip
                    ctl.start(t, tuple(pose[k]), goal, out)
                    started = True
                if ctl.active is not None:
                    break
                s.outcome = ctl.last
            elif t < t_seg + s.t:
                c = (s.vx, s.vy, s.wz)
                break
            seg_i, t_seg, started = seg_i + 1, t, False
            if seg_i == len(segments):
                t_done = t
        if t_done is not None:
            c = (0.0, 0.0, 0.0)
            if t >= t_done + 0.5:
                break
        elif isinstance(segments[seg_i], Goto) and k % step == 0:
            c = ctl.update(t, tuple(pose[k]), step * dt)
        kk = mecanum.saturation_scale(c[0], c[1], c[2], *geo, p["wheel_max"])
        out = mecanum.ramp(
            out, (c[0] * kk, c[1] * kk, c[2] * kk), p["accel_lin"], p["accel_ang"], dt
        )
        cmd[k], ramped[k] = c, out
        act[k] = (out[0] * (1 - sl) - side * sl * out[1], out[1] * (1 - sl) + side * sl * out[0],
                  out[2] * (1 - sl * 0.5))  # fmt: skip
    n = k + 1
    return n, cmd[:n], ramped[:n], act[:n], pose[:n]


DEFAULTS = {
    "rate_hz": 400.0,  # IMU rate
    "imu_r": (120.0, 140.0),  # mm, IMU position in the body frame
    "accel_noise": 0.03,  # m/s^2, 1-sigma
    "accel_bias": (0.04, -0.03),  # m/s^2, IMU frame
    "yaw_offset": 0.7,  # rad, table yaw minus IMU yaw at start
    "yaw_drift": 0.0005,  # rad/s
    "yaw_noise": 0.002,  # rad
    "slip": 0.03,  # fraction of speed lost and thrown sideways
    "cam_hz": 30.0,
    "cam_sigma": 1.5,  # mm
    "cam_theta_sigma": 0.01,  # rad
    "cam_delay": 0.15,  # s, glass-to-glass, unknown to the vision server
    "cam_jitter": 0.0,  # s, 1-sigma
    "cam_age": 0.01,  # s, processing time the datagram reports
    "cam_loss": 0.0,  # fraction of poses lost
    "cmd_hz": 50.0,
    "accel_lin": 1500.0,  # mm/s^2, chassis ramp
    "accel_ang": 8.0,  # rad/s^2
    "wheel_radius": 30.0,
    "half_wheelbase": 110.0,
    "half_track": 130.0,
    "wheel_max": 21.0,
    "blackouts": (),  # (start s, end s) camera blackouts
    "imu_blackouts": (),
    "outliers": (),  # (time s, dx mm, dy mm): gross camera errors
}


def _jr(x, y):
    return -y, x


def generate(segments, start=(600.0, 600.0, 0.0), seed=0, **over):
    """Dict of arrays: truth, imu, camera, commands. start = (x mm, y mm, theta rad); segments:
    Segment (open loop) and Goto (closed loop on the true pose, its outcome set on it)."""
    p = dict(DEFAULTS)
    for k, v in over.items():
        if k not in p:
            raise KeyError("unknown scenario parameter %r" % k)
        p[k] = v
    rng = np.random.default_rng(seed)
    dt = 1.0 / p["rate_hz"]
    side = 1.0 if rng.random() < 0.5 else -1.0
    if any(isinstance(s, Goto) for s in segments):
        n, cmd, ramped, act, pose = _closed_loop(segments, start, p, dt, side)
        t_end = (n - 1) * dt
        return _sensors(p, rng, dt, n, t_end, cmd, ramped, act, pose)
    t_end = sum(s.t for s in segments)
    n = int(round(t_end / dt)) + 1
    # Commanded twist per step, through the chassis' saturation and ramp.
    cmd = np.zeros((n, 3))
    ramped = np.zeros((n, 3))
    t_acc, seg_i = 0.0, 0
    out = (0.0, 0.0, 0.0)
    geo = (p["wheel_radius"], p["half_wheelbase"], p["half_track"])
    for k in range(n):
        t = k * dt
        while seg_i < len(segments) - 1 and t >= t_acc + segments[seg_i].t:
            t_acc += segments[seg_i].t
            seg_i += 1
        s = segments[seg_i] if t < t_end else Segment()  # after the last segment: stand still
        kk = mecanum.saturation_scale(s.vx, s.vy, s.wz, *geo, p["wheel_max"])
        goal = (s.vx * kk, s.vy * kk, s.wz * kk)
        out = mecanum.ramp(out, goal, p["accel_lin"], p["accel_ang"], dt)
        cmd[k] = (s.vx, s.vy, s.wz)
        ramped[k] = out
    # Actual body twist: slip loses speed and throws some of it sideways (seeded side).
    sl = p["slip"]
    act = ramped.copy()
    act[:, 0] = ramped[:, 0] * (1 - sl) - side * sl * ramped[:, 1]
    act[:, 1] = ramped[:, 1] * (1 - sl) + side * sl * ramped[:, 0]
    act[:, 2] = ramped[:, 2] * (1 - sl * 0.5)
    # Integrate the pose (midpoint in yaw).
    pose = np.zeros((n, 3))
    pose[0] = start
    for k in range(1, n):
        th = pose[k - 1, 2] + 0.5 * act[k - 1, 2] * dt
        c, s_ = math.cos(th), math.sin(th)
        vx, vy = act[k - 1, 0], act[k - 1, 1]
        pose[k, 0] = pose[k - 1, 0] + (c * vx - s_ * vy) * dt
        pose[k, 1] = pose[k - 1, 1] + (s_ * vx + c * vy) * dt
        pose[k, 2] = pose[k - 1, 2] + act[k - 1, 2] * dt
    return _sensors(p, rng, dt, n, t_end, cmd, ramped, act, pose)


def _sensors(p, rng, dt, n, t_end, cmd, ramped, act, pose):
    """IMU, camera and command streams of a run (truth arrays per IMU step)."""
    rx, ry = p["imu_r"]
    t = np.arange(n) * dt
    # Specific force at the IMU point, body frame: v_dot + om J v + alpha J r - om^2 r.
    vdot = np.gradient(act[:, :2], dt, axis=0)
    alpha = np.gradient(act[:, 2], dt)
    om = act[:, 2]
    jvx, jvy = _jr(act[:, 0], act[:, 1])
    jrx, jry = _jr(rx, ry)
    ax = vdot[:, 0] + om * jvx + alpha * jrx - om * om * rx
    ay = vdot[:, 1] + om * jvy + alpha * jry - om * om * ry
    bias = p["accel_bias"]
    imu_ax = ax / 1000.0 + bias[0] + rng.normal(0, p["accel_noise"], n)
    imu_ay = ay / 1000.0 + bias[1] + rng.normal(0, p["accel_noise"], n)
    yaw = pose[:, 2] - p["yaw_offset"] + p["yaw_drift"] * t + rng.normal(0, p["yaw_noise"], n)
    yaw = wrap(yaw)
    imu = np.column_stack([t, imu_ax, imu_ay, yaw])
    for a, b in p["imu_blackouts"]:
        imu = imu[(imu[:, 0] < a) | (imu[:, 0] >= b)]
    # Camera: capture times at cam_hz; arrival = capture + delay (+ jitter) + reported age.
    cams = []
    k_cam = np.arange(0, t_end, 1.0 / p["cam_hz"])
    for tc in k_cam:
        if any(a <= tc < b for a, b in p["blackouts"]) or rng.random() < p["cam_loss"]:
            continue
        i = min(int(round(tc / dt)), n - 1)
        x = pose[i, 0] + rng.normal(0, p["cam_sigma"])
        y = pose[i, 1] + rng.normal(0, p["cam_sigma"])
        th = pose[i, 2] + rng.normal(0, p["cam_theta_sigma"])
        for to, dx, dy in p["outliers"]:
            if abs(tc - to) < 0.5 / p["cam_hz"]:
                x += dx
                y += dy
        delay = max(
            0.0,
            p["cam_delay"] + rng.normal(0, p["cam_jitter"]) if p["cam_jitter"] else p["cam_delay"],
        )
        cams.append((tc + delay + p["cam_age"], x, y, th, p["cam_age"], p["cam_sigma"],
                     p["cam_theta_sigma"], tc))  # fmt: skip
    cams.sort(key=lambda c: c[0])
    step = max(1, int(round(p["rate_hz"] / p["cmd_hz"])))
    commands = np.column_stack([t[::step], ramped[::step]])
    return {
        "params": p, "t": t, "truth": pose, "twist": act, "commanded": cmd,
        "imu": imu, "camera": np.array(cams).reshape(-1, 8), "commands": commands,
    }  # fmt: skip


def events(data):
    """All inputs in arrival order: (t, kind, row) with kind 'imu', 'camera' or 'cmd'."""
    ev = [(r[0], 0, "imu", r) for r in data["imu"]]
    ev += [(r[0], 1, "cmd", r) for r in data["commands"]]
    ev += [(r[0], 2, "camera", r) for r in data["camera"]]
    ev.sort(key=lambda e: (e[0], e[1]))
    return [(t, kind, row) for t, _o, kind, row in ev]
