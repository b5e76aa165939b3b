"""Room around the robot: our footprint against opponents along the way it is about to drive (pure:
numpy, no I/O).

Table frame, mm, rad. Our footprint is a rectangle (length along the body x, width along its y)
centred on the robot's centre. An opponent's shape is not known: it is a disc of radius r around its
marker, and a moving one also takes the way its tracked velocity gives it over the next predict_s,
so it is a capsule (the disc swept along a segment a-b). Distances are between the outlines: 0 when
they touch, negative when they overlap. Tracks turns the camera's poses of other markers into
positions and velocities, and forgets the ones not seen for stale_s.
"""

import math

import numpy as np

_EPS_MM = 1.0  # a way that gets closer than where the robot stands by less than this is not closer


def box_point(px, py, hl, hw):
    """Signed distance (mm) from points (px, py), box frame, to the box |x| <= hl, |y| <= hw."""
    qx, qy = np.abs(px) - hl, np.abs(py) - hw
    return np.hypot(np.maximum(qx, 0.0), np.maximum(qy, 0.0)) + np.minimum(np.maximum(qx, qy), 0.0)


def seg_point(ax, ay, bx, by, px, py):
    """Distance (mm) from points p to segments a-b (arrays broadcast together)."""
    vx, vy = bx - ax, by - ay
    u = np.clip(((px - ax) * vx + (py - ay) * vy) / np.maximum(vx * vx + vy * vy, 1e-12), 0.0, 1.0)
    return np.hypot(ax + u * vx - px, ay + u * vy - py)


def _crosses(ax, ay, bx, by, hl, hw):
    """True where segment a-b (box frame) meets the box |x| <= hl, |y| <= hw (slab test)."""
    lo, hi = np.zeros(np.shape(ax)), np.ones(np.shape(ax))
    ok = np.ones(np.shape(ax), dtype=bool)
    for a, b, h in ((ax, bx, hl), (ay, by, hw)):
        d = b - a
        flat = np.abs(d) < 1e-9
        ok &= ~flat | (np.abs(a) <= h)
        with np.errstate(divide="ignore", invalid="ignore"):
            t1, t2 = (-h - a) / d, (h - a) / d
        lo = np.where(flat, lo, np.maximum(lo, np.minimum(t1, t2)))
        hi = np.where(flat, hi, np.minimum(hi, np.maximum(t1, t2)))
    return ok & (lo <= hi)


def box_segment(ax, ay, bx, by, hl, hw):
    """Distance (mm) from the box |x| <= hl, |y| <= hw to segments a-b (box frame); where they meet,
    the depth of the deeper end inside the box (<= 0)."""
    da, db = box_point(ax, ay, hl, hw), box_point(bx, by, hl, hw)
    d = np.minimum(da, db)
    for cx, cy in ((hl, hw), (hl, -hw), (-hl, hw), (-hl, -hw)):
        d = np.minimum(d, seg_point(ax, ay, bx, by, cx, cy))
    return np.where(_crosses(ax, ay, bx, by, hl, hw), np.minimum(d, 0.0), d)


def to_body(x, y, th, px, py):
    """Points (px, py), table frame, in the body frame of poses (x, y, th) (arrays broadcast)."""
    c, s = np.cos(th), np.sin(th)
    dx, dy = px - x, py - y
    return c * dx + s * dy, -s * dx + c * dy


def footprint_clearance(poses, length, width, capsules):
    """Clearance (mm) of our footprint (length x width) at each pose (N x 3: x, y, theta) to the
    nearest capsule, and that capsule's index (-1 without capsules). capsules: [(ax, ay, bx, by, r)]."""
    poses = np.asarray(poses, dtype=float).reshape(-1, 3)
    best = np.full(len(poses), np.inf)
    which = np.full(len(poses), -1)
    x, y, th = poses[:, 0], poses[:, 1], poses[:, 2]
    for k, (ax, ay, bx, by, r) in enumerate(capsules):
        pax, pay = to_body(x, y, th, ax, ay)
        pbx, pby = to_body(x, y, th, bx, by)
        d = box_segment(pax, pay, pbx, pby, 0.5 * length, 0.5 * width) - r
        nearer = d < best
        best = np.where(nearer, d, best)
        which = np.where(nearer, k, which)
    return best, which


def first_block(d, clearance):
    """Index of the first pose of a way (d: footprint_clearance along it, d[0] where the robot stands)
    that comes within clearance of an opponent and closer than the robot is now; None if none.

    A robot that already stands within clearance (an opponent came to it) may drive on as long as
    the way does not take it closer."""
    d = np.asarray(d)
    if len(d) < 2:
        return None
    bad = (d[1:] < clearance) & (d[1:] < d[0] - _EPS_MM)
    k = np.flatnonzero(bad)
    return int(k[0]) + 1 if len(k) else None


def box_box(ax, ay, ath, a_size, bx, by, bth, b_size):
    """Distance (mm) between two rectangles (centre, yaw, (length, width)), arrays over time; 0 where
    they touch or overlap."""
    ax, ay, ath, bx, by, bth = (np.asarray(v, dtype=float) for v in (ax, ay, ath, bx, by, bth))
    ahl, ahw = 0.5 * a_size[0], 0.5 * a_size[1]
    bhl, bhw = 0.5 * b_size[0], 0.5 * b_size[1]

    def corners(x, y, th, hl, hw):
        c, s = np.cos(th), np.sin(th)
        return [(x + c * u - s * v, y + s * u + c * v)
                for u, v in ((hl, hw), (-hl, hw), (-hl, -hw), (hl, -hw))]  # fmt: skip

    ca, cb = corners(ax, ay, ath, ahl, ahw), corners(bx, by, bth, bhl, bhw)
    # Disjoint convex polygons: the closest pair has a corner of one of them; touching or overlapping
    # ones have an edge of one that meets the other (a corner inside, or edges that cross).
    d = np.full(np.shape(ax), np.inf)
    for cx, cy in cb:
        px, py = to_body(ax, ay, ath, cx, cy)
        d = np.minimum(d, np.maximum(box_point(px, py, ahl, ahw), 0.0))
    for cx, cy in ca:
        px, py = to_body(bx, by, bth, cx, cy)
        d = np.minimum(d, np.maximum(box_point(px, py, bhl, bhw), 0.0))
    for i in range(4):  # B's edges against A: 0 where one crosses A
        (p, q) = cb[i], cb[(i + 1) % 4]
        pax, pay = to_body(ax, ay, ath, p[0], p[1])
        pbx, pby = to_body(ax, ay, ath, q[0], q[1])
        d = np.where(_crosses(pax, pay, pbx, pby, ahl, ahw), 0.0, d)
    return d


class Tracks:
    """Other robots' markers as the camera sees them: position and velocity of each (table frame),
    forgotten stale_s after their last pose (capture time, s)."""

    WINDOW_S = 0.2  # s: the velocity is fitted over this much of a track (6 poses at 30 Hz)
    V_CAP = 2500.0  # mm/s: a faster jump is another robot (or a wrong pose): the track starts again
    V_FLOOR = 30.0  # mm/s: slower is a standing robot's noise (treated as standing)

    def __init__(self, stale_s):
        self.stale_s = stale_s
        self._h = {}  # marker -> [(t, x, y), ...] within WINDOW_S of the newest

    def see(self, marker, t, x, y):
        """A pose of marker captured at t (s): x, y mm, table frame."""
        if not (math.isfinite(t) and math.isfinite(x) and math.isfinite(y)):
            return
        h = self._h.setdefault(marker, [])
        if h and t <= h[-1][0]:
            return  # late or repeated: the track already has newer
        if h and math.hypot(x - h[-1][1], y - h[-1][2]) > self.V_CAP * (t - h[-1][0]) + 100.0:
            h.clear()
        h.append((t, x, y))
        while len(h) > 2 and h[0][0] < t - self.WINDOW_S:
            h.pop(0)

    def live(self, now):
        """[(marker, x, y, vx, vy, age_s)]: the tracks seen within stale_s, x and y carried to now at
        their velocity (mm, mm/s); the stale ones are forgotten."""
        out = []
        for marker in list(self._h):
            h = self._h[marker]
            age = now - h[-1][0]
            if age > self.stale_s:
                del self._h[marker]
                continue
            vx = vy = 0.0
            if h[-1][0] - h[0][0] >= 0.06:  # least squares over the window (3 poses at 30 Hz)
                a = np.asarray(h)
                tm = a[:, 0] - a[:, 0].mean()
                den = float(tm @ tm)
                vx, vy = float(tm @ a[:, 1]) / den, float(tm @ a[:, 2]) / den
                sp = math.hypot(vx, vy)
                if sp < self.V_FLOOR:
                    vx = vy = 0.0
                elif sp > self.V_CAP:
                    vx, vy = vx * self.V_CAP / sp, vy * self.V_CAP / sp
            ahead = max(0.0, age)
            out.append((marker, h[-1][1] + vx * ahead, h[-1][2] + vy * ahead, vx, vy, age))
        return out

    def capsules(self, now, predict_s, radius):
        """[(marker, (ax, ay, bx, by, r))]: each live opponent's disc from where it is now to where
        its velocity takes it in predict_s."""
        return [(m, (x, y, x + vx * predict_s, y + vy * predict_s, radius))
                for m, x, y, vx, vy, _age in self.live(now)]  # fmt: skip


def twist_way(pose, twist_body, horizon_s, step_s=0.05):
    """Poses (N x 3) of the robot holding a body twist (vx, vy mm/s, wz rad/s) from pose (x, y,
    theta) for horizon_s, every step_s (midpoint yaw); the first is pose."""
    n = max(1, int(math.ceil(horizon_s / step_s)))
    h = horizon_s / n
    vx, vy, wz = twist_body
    x, y, th = (float(v) for v in pose[:3])
    out = [(x, y, th)]
    for _ in range(n):
        tm = th + 0.5 * wz * h
        c, s = math.cos(tm), math.sin(tm)
        x, y, th = x + (c * vx - s * vy) * h, y + (s * vx + c * vy) * h, th + wz * h
        out.append((x, y, th))
    return np.asarray(out)
