"""Figures and pictures of a simulator run: every estimator on the same recorded inputs (host).

The supervisor ran the default filter live and logged every input; the other estimators are
replays of that log (pi.replay), so all of them see exactly the same data.
"""

import json
import os

import numpy as np

from pi import replay
from pi.eventlog import read_log
from sim.metrics import error_series, estimator_metrics, motion_metrics
from sim.plots import trajectory_plot
from sim.scenario import duration

ESTIMATORS = ("ekf", "ekf_thesis", "vision_only", "imu_only")


def assemble(sc, truth, log_path, camera_stats, mode, wall_s, t_start=0.0, motion=None):
    """The result dict of a run (see the README's list of fields), and each estimator's estimates.

    t_start: the log's time of the scenario's start (realtime runs log monotonic time); estimates
    are shifted to scenario time and those before the start dropped. truth is in scenario time.
    motion: the robot program's motion records (sim.scenario.Program.targets), if any.
    """
    log = read_log(log_path)
    estimates = {"ekf": np.asarray(log.estimates).reshape(-1, 4).copy()}
    for name in ESTIMATORS[1:]:
        estimates[name] = replay.replay(log, name)
    for name, e in estimates.items():
        if len(e):
            e[:, 0] -= t_start
            estimates[name] = e[e[:, 0] >= 0.0]
    result = {
        "scenario": sc["name"],
        "description": sc["description"],
        "seed": sc["seed"],
        "mode": mode,
        "duration_s": float(duration(sc)),
        "wall_s": wall_s,
        "estimators": {n: estimator_metrics(e, truth, sc) for n, e in estimates.items()},
        "camera": camera_stats,
        "log": log_path,
        "log_problems": len(log.problems),
    }
    if motion:
        result["motion"] = {"targets": motion_metrics(motion, truth)}
        result["duration_s"] = float(truth[-1, 0]) if len(truth) else result["duration_s"]
    return result, estimates


def write(result, estimates, truth, camera_log, json_path=None, plot_path=None):
    if json_path:
        os.makedirs(os.path.dirname(os.path.abspath(json_path)), exist_ok=True)
        with open(json_path, "w") as f:
            json.dump(result, f, indent=1)
    if plot_path:
        os.makedirs(os.path.dirname(os.path.abspath(plot_path)), exist_ok=True)
        cam = np.array([[r[0], r[4], r[5]] for r in camera_log]).reshape(-1, 3)
        errs = {
            n: error_series(e, truth) for n, e in estimates.items() if len(e) and n != "imu_only"
        }
        trajectory_plot(
            plot_path,
            {n: e for n, e in estimates.items() if n != "imu_only"},
            truth[:, 1:3],
            cam,
            title="%s (%s, seed %d)" % (result["scenario"], result["mode"], result["seed"]),
            errors=errs,
            targets=[m["target"] for m in result.get("motion", {}).get("targets", [])],
            waypoints=[
                w
                for m in result.get("motion", {}).get("targets", [])
                for w in m.get("inner_waypoints", [])
            ],  # fmt: skip
        )


def table(results):
    """Markdown table of several runs: one row per scenario and estimator."""
    lines = [
        "| scenario | estimator | pos RMSE mm | pos max mm | final mm | 0.5 s after stops mm | yaw RMSE deg |",
        "|---|---|---|---|---|---|---|",
    ]

    def f(v):
        return "-" if v is None else "%.1f" % v

    for r in results:
        for name in ESTIMATORS:
            m = r["estimators"][name]
            lines.append(
                "| %s | %s | %s | %s | %s | %s | %s |"
                % (
                    r["scenario"],
                    name,
                    f(m["pos_rmse_mm"]),
                    f(m["pos_max_mm"]),
                    f(m["final_pos_err_mm"]),
                    f(m["stop_err_mm"]),
                    f(m["yaw_rmse_deg"]),
                )
            )
    lines.append("")
    lines.append(
        "| scenario | camera poses | flip rate | camera mean error mm | camera latency ms |"
    )
    lines.append("|---|---|---|---|---|")
    for r in results:
        c = r["camera"]
        lines.append(
            "| %s | %d | %.3f | %s | %s |"
            % (
                r["scenario"],
                c["poses"],
                c["flip_rate"],
                f(c["pos_mean_err_mm"]),
                f(c["latency_ms"]),
            )
        )
    motion = [r for r in results if r.get("motion")]
    if motion:
        lines.append("")
        lines.append("| scenario | target | x, y mm, yaw deg | outcome | final mm | final yaw deg |"
                     " overshoot mm | time s | profile s | time / profile |")  # fmt: skip
        lines.append("|---|---|---|---|---|---|---|---|---|---|")
        for r in motion:
            for i, m in enumerate(r["motion"]["targets"]):
                tg = m["target"]
                ratio = (m["time_s"] / m["profile_time_s"] if m["time_s"] is not None
                         and m["profile_time_s"] else None)  # fmt: skip
                lines.append(
                    "| %s | %d %s | %.0f, %.0f, %.0f | %s | %s | %s | %s | %s | %s | %s |"
                    % (r["scenario"], i, m["kind"], tg["x"], tg["y"], tg["theta_deg"],
                       m["outcome"] if m["outcome"] != "failed" else "failed: %s" % m["why"],
                       f(m["final_err_mm"]), "-" if m["final_yaw_err_deg"] is None else
                       "%.2f" % m["final_yaw_err_deg"], f(m["overshoot_mm"]),
                       "-" if m["time_s"] is None else "%.2f" % m["time_s"],
                       "-" if m["profile_time_s"] is None else "%.2f" % m["profile_time_s"],
                       "-" if ratio is None else "%.2f" % ratio)
                )  # fmt: skip
    return "\n".join(lines)
