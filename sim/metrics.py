"""Run figures: position and yaw errors of each estimator against ground truth (host)."""

import math

import numpy as np

from pi.filters.runner import errors
from sim.scenario import stop_times


def estimator_metrics(est, truth, sc):
    """pos_rmse_mm, pos_max_mm, final_pos_err_mm, stop_err_mm, yaw_rmse_deg of estimates (t, x, y, theta)."""
    est = np.asarray(est).reshape(-1, 4)
    if len(est) == 0:
        return {"pos_rmse_mm": None, "pos_max_mm": None, "final_pos_err_mm": None, "stop_err_mm": None,
                "yaw_rmse_deg": None, "estimates": 0}  # fmt: skip
    pos, yaw = errors(est, truth[:, 0], truth[:, 1:4])
    stops = []
    for ts in stop_times(sc):
        i = int(np.searchsorted(est[:, 0], ts + 0.5))
        if i < len(est):
            stops.append(pos[i])
    return {
        "pos_rmse_mm": float(np.sqrt(np.mean(pos**2))),
        "pos_max_mm": float(pos.max()),
        "final_pos_err_mm": float(pos[-1]),
        "stop_err_mm": float(max(stops)) if stops else None,
        "yaw_rmse_deg": float(np.degrees(np.sqrt(np.mean(yaw**2)))),
        "estimates": int(len(est)),
    }


def error_series(est, truth, every=10):
    est = np.asarray(est).reshape(-1, 4)[::every]
    pos, _yaw = errors(est, truth[:, 0], truth[:, 1:4])
    return est[:, 0], np.maximum(pos, 1e-3)


def motion_metrics(records, truth):
    """Per motion target (sim.scenario.Program records) against the TRUE pose: final_err_mm and
    final_yaw_err_deg when the supervisor declared the outcome, overshoot_mm (farthest past the target
    along the last approach direction, until the next segment), time_s (start to entering the
    tolerances for good, the supervisor's), profile_time_s (the limits' minimum time)."""
    out = []
    t = truth[:, 0]
    for i, r in enumerate(records):
        tg = r["targets"][-1]
        ev = r["outcome"] or {}
        m = {"kind": r["request"]["op"], "target": {"x": tg["x"], "y": tg["y"],
             "theta_deg": math.degrees(tg["theta"])}, "outcome": ev.get("state"),
             "why": ev.get("why"), "profile_time_s": r.get("profile_time_s"),
             "time_s": ev.get("time_s"), "elapsed_s": ev.get("elapsed_s"),
             "waypoints": len(r["targets"])}  # fmt: skip
        t_end = r["t_end"] if r["t_end"] is not None else t[-1]
        t_next = records[i + 1]["t_start"] if i + 1 < len(records) else t[-1]
        k_end = min(int(np.searchsorted(t, t_end)), len(t) - 1)
        x, y, th = truth[k_end, 1], truth[k_end, 2], truth[k_end, 3]
        m["final_err_mm"] = float(math.hypot(x - tg["x"], y - tg["y"]))
        m["final_yaw_err_deg"] = float(
            abs(math.degrees(math.remainder(th - tg["theta"], 2 * math.pi)))
        )
        # Approach direction: from the previous waypoint (or where this motion began) to the target.
        before = r["targets"][-2] if len(r["targets"]) > 1 else None
        k0 = min(int(np.searchsorted(t, r["t_start"])), len(t) - 1)
        frm = (before["x"], before["y"]) if before else (truth[k0, 1], truth[k0, 2])
        dx, dy = tg["x"] - frm[0], tg["y"] - frm[1]
        d = math.hypot(dx, dy)
        win = (t >= r["t_start"]) & (t <= t_next)
        last = (
            win.copy()
        )  # overshoot counts on the last leg: from the closest pass by the waypoint before
        if before and win.any():
            k = np.nonzero(win)[0]
            near = k[np.argmin(np.hypot(truth[k, 1] - before["x"], truth[k, 2] - before["y"]))]
            last[: near + 1] = False
        if d > 1.0 and last.any():
            past = (truth[last, 1] - tg["x"]) * dx / d + (truth[last, 2] - tg["y"]) * dy / d
            m["overshoot_mm"] = float(max(0.0, past.max()))
        else:
            m["overshoot_mm"] = 0.0
        if len(r["targets"]) > 1 and win.any():  # how close the robot passed each inner waypoint
            miss = [float(np.min(np.hypot(truth[win, 1] - w["x"], truth[win, 2] - w["y"])))
                    for w in r["targets"][:-1]]  # fmt: skip
            m["max_waypoint_miss_mm"] = max(miss)
            m["inner_waypoints"] = [[w["x"], w["y"], math.degrees(w["theta"])]
                                    for w in r["targets"][:-1]]  # fmt: skip
        m["reached"] = ev.get("state") == "arrived"
        m["given_way_s"] = ev.get("given_way_s", 0.0)  # plan time held back for opponents
        if ev.get("final_err_mm") is not None:  # the supervisor's own view: estimate vs target
            m["est_final_err_mm"] = ev["final_err_mm"]
            m["est_final_yaw_err_deg"] = abs(math.degrees(ev["final_yaw_err_rad"]))
        out.append(m)
    return out


def footprint(sc):
    """Our robot's footprint (length, width mm) in a scenario: its body, else the supervisor's
    [motion] footprint setting."""
    if sc["robot"]["body_mm"] is not None:
        return float(sc["robot"]["body_mm"][0]), float(sc["robot"]["body_mm"][1])
    from pi.settings import motion_settings

    ms = motion_settings(sc["motion"])
    return ms.footprint_length_mm, ms.footprint_width_mm


def opponent_clearance(sc, truth, opponents):
    """min_clearance_mm: the closest our footprint came to any opponent's (true poses, 0 = touching;
    None without opponents); contacts: how many times they touched (each touch counted once, however
    long it lasts); per_opponent: both per marker id. opponents: sim.opponents.Opponent."""
    from pi.clearance import box_box

    size = footprint(sc)
    t = truth[:, 0]
    out = {"min_clearance_mm": None, "contacts": 0, "per_opponent": {}}
    for o in opponents:
        i = np.clip(np.round(t / o.STEP).astype(int), 0, len(o.track) - 1)
        r = o.track[i]
        d = box_box(truth[:, 1], truth[:, 2], truth[:, 3], size, r[:, 1], r[:, 2], r[:, 3],
                    o.body_mm[:2])  # fmt: skip
        touch = d <= 0.0
        n = int(touch[0]) + int(np.count_nonzero(touch[1:] & ~touch[:-1])) if len(d) else 0
        low = float(d.min()) if len(d) else None
        out["per_opponent"][str(o.marker_id)] = {"min_clearance_mm": low, "contacts": n}
        out["contacts"] += n
        if low is not None and (out["min_clearance_mm"] is None or low < out["min_clearance_mm"]):
            out["min_clearance_mm"] = low
    return out


RECOVERED_MM = 10.0  # an event is over for the filter once its error is back under this
HOLD_S = 0.5  # ... and stays there this long
CAMERA_OK_MM = 10.0  # the vision server's camera centre this near the true one: replaced
WINDOW_S = 5.0  # an event's effects are looked for this long after it ends (or to the next event)


def recovery_s(est, truth, t0, t1=np.inf, limit_mm=RECOVERED_MM, hold_s=HOLD_S):
    """Seconds after t0 until the estimates' position error is under limit_mm and stays there for
    hold_s (or to t1, the next event, or the end of the run); 0.0 if it never left; None if it was
    not back by t1."""
    est = np.asarray(est).reshape(-1, 4)
    est = est[(est[:, 0] >= t0) & (est[:, 0] < t1)]
    if not len(est):
        return None
    pos, _yaw = errors(est, truth[:, 0], truth[:, 1:4])
    bad = np.nonzero(pos >= limit_mm)[0]
    if not len(bad):
        return 0.0
    for k, b in enumerate(bad):
        i = b + 1
        if i >= len(est):
            return None
        nxt = est[bad[k + 1], 0] if k + 1 < len(bad) else np.inf
        if nxt - est[i, 0] >= hold_s:
            return float(est[i, 0] - t0)
    return None


def event_metrics(sc, est, truth, cam_log):
    """Per scenario event (file order): when it ended, how long the default filter took to be back
    under RECOVERED_MM (recovered_s, from the end, within WINDOW_S and before the next event), its worst error
    meanwhile (max_err_mm, from the event's start); for a camera bump,
    when the vision server saw the move and when its camera centre was back within CAMERA_OK_MM
    of the moved camera's (cam_log from sim.camera)."""
    from sim.scenario import SAFETY_EVENTS, event_end

    est = np.asarray(est).reshape(-1, 4)
    out = []
    evs = [e for e in sc["events"] if e["kind"] not in SAFETY_EVENTS]  # see safety_metrics
    starts = sorted(e["t"] for e in evs)
    for e in sorted(evs, key=lambda e: e["i"]):
        t_end = event_end(e)
        # The next event, or WINDOW_S after this one, ends its window: later errors are the drive's.
        t_next = min([t for t in starts if t > e["t"]] + [t_end + WINDOW_S])
        rec = recovery_s(est, truth, t_end, t_next)
        t_win = min(t_next, t_end + (rec + HOLD_S if rec is not None else WINDOW_S))
        win = est[(est[:, 0] >= e["t"]) & (est[:, 0] <= t_win)]
        worst = None
        if len(win):
            pos, _yaw = errors(win, truth[:, 0], truth[:, 1:4])
            worst = float(pos.max())
        m = {
            "t": e["t"],
            "kind": e["kind"],
            "end_s": t_end,
            "recovered_s": rec,
            "max_err_mm": worst,
        }
        m.update(e[e["kind"]])
        if e["kind"] == "camera_bump":
            before = [r for r in cam_log if r[0] < e["t"]]
            moves0 = before[-1][2] if before else 0
            after = [r for r in cam_log if r[0] >= e["t"]]
            seen = next((r[0] for r in after if r[2] > moves0), None)
            m["camera_moved_seen_s"] = None if seen is None else seen - e["t"]
            back = next((r[0] for r in after if r[1] is not None and r[1] < CAMERA_OK_MM), None)
            m["camera_replaced_s"] = None if back is None else back - e["t"]
            m["camera_err_before_mm"] = before[-1][1] if before else None
            m["camera_err_after_mm"] = after[-1][1] if after else None
        out.append(m)
    return out


SETTLED_AFTER_ESTOP_S = 0.5  # the robot's stop after an e-stop is not counted: from this on it is
STANDSTILL_MM_S = 1.0  # true speed below this (mm/s; yaw rate at FOOTPRINT_R_MM) is standstill
FOOTPRINT_R_MM = 200.0


def _speed(truth):
    return np.hypot(truth[:, 4], truth[:, 5]) + np.abs(truth[:, 6]) * FOOTPRINT_R_MM


def _moved(truth, t0, t1):
    """Largest true displacement (mm) from where the robot stood at t0, over [t0, t1]."""
    t = truth[:, 0]
    k0 = min(int(np.searchsorted(t, t0)), len(t) - 1)
    win = (t >= t0) & (t <= t1)
    if not win.any():
        return 0.0
    return float(np.max(np.hypot(truth[win, 1] - truth[k0, 1], truth[win, 2] - truth[k0, 2])))


def safety_metrics(truth, rec, sc):
    """From a lockstep run's sim.lockstep.SafetyWatch record, against the TRUE pose: {"safety":
    moved_after_estop_mm (largest displacement from where the robot stood 0.5 s after each latch
    until its release), "match": end_stop_s (the chassis board's end of the match to true
    standstill for good: the last moving instant), moved_after_end_mm (displacement after it)}."""
    t_last = float(truth[-1, 0])
    moved = [_moved(truth, a + SETTLED_AFTER_ESTOP_S, t_last if b is None else b)
             for a, b in rec["latches"]]  # fmt: skip
    reqs = rec["requests"]
    out = {"safety": {
        "estops": len(rec["latches"]),
        "moved_after_estop_mm": max(moved) if moved else None,
        "latches": [[a, b] for a, b in rec["latches"]],
        "requests": len(reqs),
        "refused": [{"t": t, "op": r.get("op"), "error": p.get("error")} for t, r, p in reqs
                    if not p.get("ok")],
    }}  # fmt: skip
    if sc.get("match"):
        t_end = rec["match_end_t"]
        m = {"duration_s": sc["match"]["duration_s"], "end_t": t_end, "end_stop_s": None,
             "moved_after_end_mm": None}  # fmt: skip
        if t_end is not None:
            t = truth[:, 0]
            moving = np.nonzero((t >= t_end) & (_speed(truth) >= STANDSTILL_MM_S))[0]
            k = int(np.searchsorted(t, t_end)) if not len(moving) else int(moving[-1]) + 1
            if k < len(t):  # standstill for good from t[k]: it never moved again
                m["end_stop_s"] = float(t[k]) - t_end
                m["moved_after_end_mm"] = _moved(truth, float(t[k]), t_last)
        out["match"] = m
    return out
