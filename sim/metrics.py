"""Run figures: position and yaw errors of each estimator against ground truth (host)."""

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
    from sim.scenario import event_end

    est = np.asarray(est).reshape(-1, 4)
    out = []
    starts = sorted(e["t"] for e in sc["events"])
    for e in sorted(sc["events"], key=lambda e: e["i"]):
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
