"""Run figures: position and yaw errors of each estimator against ground truth (host)."""

import math

import numpy as np

from pi.runner import errors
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
        if ev.get("final_err_mm") is not None:  # the supervisor's own view: estimate vs target
            m["est_final_err_mm"] = ev["final_err_mm"]
            m["est_final_yaw_err_deg"] = abs(math.degrees(ev["final_yaw_err_rad"]))
        out.append(m)
    return out
