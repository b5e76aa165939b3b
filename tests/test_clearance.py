"""Giving way to opponents, pure (pi.clearance, pi.motion): the footprint geometry against brute force,
opponent tracks, and the controller on the plant of tests/test_motion.py with opponents that cross,
stand on the way, leave, or come beside the robot, seen late and at 30 Hz as the camera sees them."""

import math

import numpy as np
import pytest

from pi import clearance, motion
from pi.settings import motion_settings
from tests.test_motion import A_ANG, A_LIN, MS, Plant

OPP = (300.0, 300.0)  # the opponents' true footprint (the controller sees a disc of radius 220)
LATENCY_S = 0.16  # capture to arrival of a camera pose (the scenarios' camera + network)


def _outline(length, width, n):
    """n points along each side of a length x width rectangle centred at the origin."""
    u = np.linspace(-0.5, 0.5, n)
    sides = [np.column_stack([u * length, np.full(n, w * width)]) for w in (-0.5, 0.5)]
    sides += [np.column_stack([np.full(n, w * length), u * width]) for w in (-0.5, 0.5)]
    return np.concatenate(sides)


def _brute_box_capsule(pose, length, width, cap, n=160):
    """Footprint to capsule distance by sampling the rectangle's outline and the segment densely."""
    x, y, th = pose
    ax, ay, bx, by, r = cap
    edge = _outline(length, width, n)
    c, s = math.cos(th), math.sin(th)
    px, py = x + c * edge[:, 0] - s * edge[:, 1], y + s * edge[:, 0] + c * edge[:, 1]
    v = np.linspace(0.0, 1.0, n)
    sx, sy = ax + v * (bx - ax), ay + v * (by - ay)
    d = np.hypot(px[:, None] - sx[None, :], py[:, None] - sy[None, :]).min()
    bxp, byp = clearance.to_body(x, y, th, sx, sy)
    inside = (np.abs(bxp) <= 0.5 * length) & (np.abs(byp) <= 0.5 * width)
    return (0.0 if inside.any() else d) - r


def test_footprint_to_capsule_distance_matches_brute_force():
    rng = np.random.default_rng(5)
    for _ in range(100):
        pose = (rng.uniform(-300, 300), rng.uniform(-300, 300), rng.uniform(-math.pi, math.pi))
        a = rng.uniform(-700, 700, 2)
        b = a + (rng.uniform(-400, 400, 2) if rng.random() < 0.7 else 0.0)
        cap = (a[0], a[1], b[0], b[1], rng.uniform(50, 250))
        (d,), (k,) = clearance.footprint_clearance([pose], 300.0, 240.0, [cap])
        want = _brute_box_capsule(pose, 300.0, 240.0, cap)
        assert k == 0
        if want > 0:  # apart: the distance; touching or overlapping: at most -r
            assert abs(d - want) < 3.0, (pose, cap, d, want)
        else:
            assert d <= 0.0 and want <= 0.0


def test_box_to_box_distance_matches_brute_force_and_is_zero_when_they_touch():
    rng = np.random.default_rng(6)
    for _ in range(150):
        a = (rng.uniform(-200, 200), rng.uniform(-200, 200), rng.uniform(-3, 3))
        b = (rng.uniform(-600, 600), rng.uniform(-600, 600), rng.uniform(-3, 3))
        d = float(clearance.box_box(*a, (300, 300), *b, (300, 200)))
        # Brute force: the outline of B sampled, each point's distance to box A (0 inside).
        edge = _outline(300, 200, 300)
        c, s = math.cos(b[2]), math.sin(b[2])
        px, py = b[0] + c * edge[:, 0] - s * edge[:, 1], b[1] + s * edge[:, 0] + c * edge[:, 1]
        qx, qy = clearance.to_body(a[0], a[1], a[2], px, py)
        want = max(0.0, float(clearance.box_point(qx, qy, 150, 150).min()))
        inside = abs(clearance.to_body(b[0], b[1], b[2], a[0], a[1])[0]) <= 150 and abs(
            clearance.to_body(b[0], b[1], b[2], a[0], a[1])[1]) <= 100  # fmt: skip
        if inside:
            want = 0.0  # A's centre inside B
        assert abs(d - want) < 2.0, (a, b, d, want)
    assert float(clearance.box_box(0, 0, 0, (300, 300), 300, 0, 0, (300, 300))) == 0.0  # touching
    assert abs(float(clearance.box_box(0, 0, 0, (300, 300), 400, 0, 0, (300, 300))) - 100) < 1e-9
    crossed = clearance.box_box(0, 0, 0, (600, 50), 0, 0, math.pi / 2, (600, 50))  # a cross: no
    assert float(crossed) == 0.0  # corner of either inside the other, yet they overlap


def test_a_way_is_blocked_only_where_it_comes_within_clearance_and_closer_than_now():
    assert clearance.first_block([500, 300, 120, 90, 60], 100) == 3
    assert clearance.first_block([500, 300, 200], 100) is None
    # Standing within clearance (an opponent came to the robot): driving away or alongside is free,
    # driving closer is not.
    assert clearance.first_block([60, 70, 90, 150], 100) is None
    assert clearance.first_block([60, 60.5, 59.5, 61], 100) is None  # alongside, within 1 mm
    assert clearance.first_block([60, 70, 40], 100) == 2
    assert clearance.first_block([500], 100) is None


def test_tracks_give_velocity_carry_positions_to_now_and_forget_stale_ones():
    tr = clearance.Tracks(stale_s=1.0)
    for k in range(10):  # 400 mm/s along -y, seen at 30 Hz
        t = k / 30.0
        tr.see(6, t, 1500.0, 1600.0 - 400.0 * t)
    tr.see(7, 0.2, 800.0, 800.0)
    tr.see(7, 0.1, 900.0, 900.0)  # late: older than what the track has
    (m6, x, y, vx, vy, age), (m7, x7, y7, vx7, vy7, _a) = tr.live(0.5)
    assert (m6, m7) == (6, 7)
    assert abs(vx) < 1.0 and abs(vy + 400.0) < 1.0
    assert abs(age - (0.5 - 0.3)) < 1e-9 and abs(y - (1600.0 - 400.0 * 0.5)) < 1.0
    assert (x7, y7, vx7, vy7) == (800.0, 800.0, 0.0, 0.0)
    (cap,) = [c for m, c in tr.capsules(0.5, 1.0, 220.0) if m == 6]
    assert abs(cap[3] - (cap[1] - 400.0)) < 1.0 and cap[4] == 220.0
    tr.see(6, 0.4, 200.0, 200.0)  # a jump no robot makes: the track starts again (no velocity)
    assert [o[3:5] for o in tr.live(0.45) if o[0] == 6] == [(0.0, 0.0)]
    assert [o[0] for o in tr.live(1.3)] == [6]  # 7 last seen at 0.2 s: forgotten after 1 s
    assert tr.live(2.5) == []


def _run(goal, start, opponents, t_max=14.0, ms=MS, plant=None):
    """Drive goal from start on the plant with opponents [f(t) -> (x, y, theta) or None]: camera
    poses of each at 30 Hz reach the controller LATENCY_S late through Tracks. Returns the outcome,
    the motion events, the closest true approach (footprint to the opponents' true squares, mm),
    the times of touching and the trace (t, x, y, theta)."""
    c = motion.Controller(ms, A_LIN, A_ANG)
    plant = plant or Plant(start)
    tracks = clearance.Tracks(ms.opponent_stale_s)
    c.start(0.0, start, goal)
    events, trace, seen, cmd = [], [], [], (0.0, 0.0, 0.0)
    pending = []
    for k in range(int(t_max * 1000)):
        t = k / 1000.0
        truth = [f(t) for f in opponents]
        if k % 33 == 0:  # a camera frame: every opponent it sees, delivered late
            pending += [(t + LATENCY_S, 10 + i, t, o) for i, o in enumerate(truth) if o is not None]
        while pending and pending[0][0] <= t:
            _t, mid, tc, o = pending.pop(0)
            tracks.see(mid, tc, o[0], o[1])
        if k % 20 == 0:
            caps = tracks.capsules(t, ms.opponent_predict_s, ms.opponent_radius_mm)
            cmd = c.update(t, plant.pose(), 0.02, caps)
            events += c.events
            c.events.clear()
            if c.active is None:
                break
        plant.step(cmd)
        trace.append((t,) + plant.pose())
        seen.append([o if o is not None else (np.nan, np.nan, 0.0) for o in truth])
    trace, seen = np.array(trace), np.array(seen).reshape(len(trace), len(opponents), 3)
    size = (ms.footprint_length_mm, ms.footprint_width_mm)
    closest, touching = math.inf, 0
    for i in range(len(opponents)):
        o = seen[:, i]
        ok = ~np.isnan(o[:, 0])
        d = clearance.box_box(trace[ok, 1], trace[ok, 2], trace[ok, 3], size, o[ok, 0], o[ok, 1],
                              o[ok, 2], OPP)  # fmt: skip
        if len(d):
            closest = min(closest, float(d.min()))
            touch = d <= 0.0
            touching += int(touch[0]) + int(np.count_nonzero(touch[1:] & ~touch[:-1]))
    return c.last, events, closest, touching, trace


def _goal(x, y, th):
    return {"kind": "goto", "waypoints": [(x, y, th, None)], "limits": {}, "timeout": None}


def _crossing(x0, y0, vx, vy, t0, t1=99.0):
    """An opponent standing at (x0, y0) until t0 (s), then driving (vx, vy) mm/s until t1."""

    def f(t):
        u = min(max(t, t0), t1) - t0
        return x0 + vx * u, y0 + vy * u, 0.0

    return f


@pytest.mark.parametrize(("speed", "sign"), [(250.0, 1), (500.0, -1), (800.0, 1)])
def test_a_goto_stands_for_an_opponent_crossing_its_way_and_arrives_once_it_has_passed(speed, sign):
    # Across the line y = 1000 at x = 1500, ahead of a 1700 mm goto, timed to meet the robot.
    y0 = 1000.0 - sign * 700.0
    t0 = 1.5 - 700.0 / speed
    opp = _crossing(1500.0, y0, 0.0, sign * speed, max(0.0, t0))
    out, events, closest, touching, _tr = _run(_goal(2300, 1000, 0.0), (600.0, 1000.0, 0.0), [opp])
    assert out["state"] == "arrived", out
    assert out["final_err_mm"] <= MS.pos_tol and out["given_way_s"] > 0.3, out
    assert touching == 0 and closest >= MS.clearance_mm - 20.0, closest


def test_a_path_gives_way_on_a_corner_leg_and_passes_its_waypoints():
    path = {"kind": "path", "limits": {}, "timeout": None,
            "waypoints": [(1400, 600, 0.0, None), (1400, 1400, math.pi / 2, None),
                          (2200, 1400, 0.0, None)]}  # fmt: skip
    opp = _crossing(900.0, 1000.0, 400.0, 0.0, 1.2, 6.0)  # across the second leg, left to right
    out, events, closest, touching, tr = _run(path, (600.0, 600.0, 0.0), [opp])
    assert out["state"] == "arrived", out
    assert any(e["state"] == "waiting" for e in events) and out["given_way_s"] > 0.3
    assert touching == 0 and closest >= MS.clearance_mm - 20.0, closest
    # It still passed by its inner waypoints (blended corners: within the blend of 150 mm).
    for wx, wy in ((1400, 600), (1400, 1400)):
        assert np.hypot(tr[:, 1] - wx, tr[:, 2] - wy).min() < 80.0


def test_an_opponent_standing_on_the_goal_ends_the_goto_after_the_wait_timeout_with_why():
    ms = motion_settings({"wait_timeout_s": 1.5})
    opp = _crossing(1900.0, 1000.0, 0.0, 0.0, 0.0)  # never leaves
    out, events, closest, touching, tr = _run(_goal(2000, 1000, 0.0), (600.0, 1000.0, 0.0), [opp],
                                              ms=ms)  # fmt: skip
    assert out["state"] == "failed", out
    assert out["why"].startswith("blocked by an opponent for 1.") and "marker 10" in out["why"], out
    assert [e["state"] for e in events if e["state"] in ("waiting", "resumed")] == ["waiting"]
    assert touching == 0 and closest >= ms.clearance_mm - 20.0, closest
    assert tr[-1, 1] < 1900.0 - 150 - 150 - ms.clearance_mm + 20.0  # stood before it


def test_an_opponent_that_stands_on_the_way_then_leaves_lets_the_goto_arrive():
    def opp(t):  # stands across the way, leaves sideways at 3 s
        return (1500.0, 1000.0 + max(0.0, t - 3.0) * 400.0, 0.0)

    out, events, closest, touching, _tr = _run(_goal(2300, 1000, 0.0), (600.0, 1000.0, 0.0), [opp])
    assert out["state"] == "arrived", out
    states = [e["state"] for e in events if e["state"] in ("waiting", "resumed")]
    assert states == ["waiting", "resumed"], states
    assert touching == 0 and closest >= MS.clearance_mm - 20.0


def test_an_opponent_beside_the_robot_within_clearance_does_not_hold_a_goto_that_leaves_it():
    opp = _crossing(900.0, 1320.0, 0.0, 0.0, 0.0)  # 170 mm beside the robot's side: within 100?
    out, events, _closest, touching, _tr = _run(_goal(600, 600, 0.0), (900.0, 1000.0, 0.0), [opp])
    assert out["state"] == "arrived" and "given_way_s" not in out, out
    assert touching == 0


def test_a_stale_opponent_is_forgotten_and_an_unseen_one_is_driven_through():
    # Seen for the first 0.5 s only, standing on the way: forgotten after opponent_stale_s.
    def opp(t):
        return (1500.0, 1000.0, 0.0) if t < 0.5 else None

    out, events, _c, _t, _tr = _run(_goal(2300, 1000, 0.0), (600.0, 1000.0, 0.0), [opp])
    assert out["state"] == "arrived", out


def test_with_give_way_off_the_robot_drives_into_the_opponent():
    ms = motion_settings({"give_way": 0})
    opp = _crossing(1500.0, 1000.0, 0.0, 0.0, 0.0)
    _out, _events, closest, touching, _tr = _run(_goal(2300, 1000, 0.0), (600.0, 1000.0, 0.0),
                                                 [opp], ms=ms, t_max=4.0)  # fmt: skip
    assert touching >= 1 and closest == 0.0
