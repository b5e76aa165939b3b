"""Figures and pictures of a simulator run: every estimator on the same recorded inputs (host).

The supervisor ran the default filter live and logged every input; the other estimators are
replays of that log (pi.replay), so all of them see exactly the same data.
"""

import json
import os

import numpy as np

from pi import replay
from pi.eventlog import read_log
from sim.metrics import error_series, estimator_metrics
from sim.plots import trajectory_plot
from sim.scenario import duration

ESTIMATORS = ("ekf", "ekf_thesis", "vision_only", "imu_only")


def assemble(sc, truth, log_path, camera_stats, mode, wall_s, t_start=0.0):
    """The result dict of a run (see the README's list of fields), and each estimator's estimates.

    t_start: the log's time of the scenario's start (realtime runs log monotonic time); estimates
    are shifted to scenario time and those before the start dropped. truth is in scenario time.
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
    match = [r for r in results if r.get("opponents") or r.get("events")]
    if match:
        lines += ["", "| scenario | opponent poses taken for ours | opponents' tracking RMSE mm |",
                  "|---|---|---|"]  # fmt: skip
        for r in match:
            o = r.get("opponents") or {}
            rm = ", ".join(
                "%s: %s" % (k, f(v)) for k, v in sorted((o.get("rmse_mm") or {}).items())
            )
            lines.append(
                "| %s | %s | %s |" % (r["scenario"], o.get("mistaken_for_ours", "-"), rm or "-")
            )
        lines += ["", "| scenario | event | t s | ekf back under 10 mm after s | ekf max error mm |",
                  "|---|---|---|---|---|"]  # fmt: skip
        for r in match:
            for e in r.get("events", []):
                lines.append("| %s | %s | %.1f | %s | %s |" % (r["scenario"], e["kind"], e["t"],
                             "never" if e["recovered_s"] is None else "%.2f" % e["recovered_s"],
                             f(e["max_err_mm"])))  # fmt: skip
    return "\n".join(lines)
