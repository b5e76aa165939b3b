"""Tune the filter from recorded runs: no ground truth needed (host).

    python -m pi.tune LOG... [--holdout LOG...] [--model ekf|ekf_thesis] --out tuned.toml
                     [--params cam_delay,accel_noise,cam_sigma_scale,cam_time_sigma] [--plot loss.png]

The criterion is the likelihood of the camera innovations: with the right noise and the right camera
delay, the filter predicts each camera pose with the spread it claims, so the mean of
0.5 (y^T S^-1 y + log det S) over every fused pose is smallest. It needs nothing but the logs. A
coarse scan of the camera delay first (the criterion has steps where a pose crosses an IMU sample),
then L-BFGS-B with finite-difference gradients on all parameters (log scale for noises). When a log
has ground truth beside it (LOG.truth.csv, written by the simulator), the before/after table also
shows the position RMSE, and --supervised minimises that instead.

The output file has a [filter] (or [thesis]) section that the supervisor's config takes as it is.
"""

import argparse
import math
import os
import sys
import time

import numpy as np

from pi import models
from pi.eventlog import read_log
from pi.progress import Progress
from pi.runner import errors, run

TOO_OLD_COST = 10.0  # NLL charged for a pose the filter could not fuse (behind its horizon)

# name -> (lower, upper, log scale)
PARAMS = {
    "cam_delay": (0.0, 0.6, False),
    "accel_noise": (2.0, 2000.0, True),
    "cam_sigma_scale": (0.1, 20.0, True),
    "cam_time_sigma": (0.001, 0.2, True),
    "slip_frac": (0.01, 2.0, True),
    "imu_yaw_noise": (1e-4, 0.1, True),
}
THESIS_PARAMS = {
    "q_pos": (1e-4, 1e3, True),
    "q_vel": (1e-4, 1e3, True),
    "r_loc": (0.1, 1e4, True),
    "r_rot": (1e-7, 1e-1, True),
}


def load_truth(log_path):
    """Ground truth (t, x, y, theta) beside a log, or None."""
    path = log_path + ".truth.csv"
    if not os.path.exists(path):
        return None
    return np.loadtxt(path, delimiter=",", skiprows=1).reshape(-1, 4)


class Problem:
    """The logs and the objective of one tuning run."""

    def __init__(self, logs, model, names, base, supervised=False):
        self.logs = logs  # [(path, Log, truth or None)]
        self.model = model
        self.names = names
        self.base = dict(base)
        self.table = THESIS_PARAMS if model == "ekf_thesis" else PARAMS
        self.supervised = supervised
        self.evals = 0

    def _from_unit(self, name, u):
        lo, hi, log = self.table[name]
        u = min(1.0, max(0.0, float(u)))
        return (
            math.exp(math.log(lo) + u * (math.log(hi) - math.log(lo)))
            if log
            else lo + u * (hi - lo)
        )

    def settings(self, v):
        """Settings from unit coordinates (0..1 over each parameter's range, log where it is)."""
        s = dict(self.base)
        for name, u in zip(self.names, v):
            s[name] = float(self._from_unit(name, u))
        if self.model == "ekf":
            s["gate"] = 100.0  # tuning sees every pose: a gate would make the criterion jump
            s["reinit_after"] = 1000
        return s

    def to_x(self, settings):
        out = []
        for name in self.names:
            lo, hi, log = self.table[name]
            v = min(hi, max(lo, float(settings[name])))
            out.append(
                (math.log(v) - math.log(lo)) / (math.log(hi) - math.log(lo))
                if log
                else (v - lo) / (hi - lo)
            )
        return np.array(out)

    def bounds(self):
        return [(0.0, 1.0)] * len(self.names)

    def evaluate(self, settings, logs=None):
        """Mean camera-innovation NLL (and position RMSE where there is truth) over logs."""
        nll, n, rmse = 0.0, 0, []
        for _path, log, truth in logs if logs is not None else self.logs:
            f = models.make(self.model, settings)
            est = run(f, log.inputs)
            if not np.all(np.isfinite(est)) or not np.all(np.isfinite(f.P)):
                return float("inf"), None
            if self.model == "ekf":
                # A pose that arrived behind the fusion horizon was never fused: it must cost, or
                # a delay that drops the hard poses would look better than the right one.
                nll += f.nll + TOO_OLD_COST * f.too_old
                n += f.nll_count + f.too_old
            if truth is not None and len(est):
                pos, _yaw = errors(est, truth[:, 0], truth[:, 1:4])
                rmse.append(float(np.sqrt(np.mean(pos**2))))
        self.evals += 1
        mean_nll = nll / n if n else float("inf")
        return mean_nll, (float(np.mean(rmse)) if rmse else None)

    def objective(self, x):
        nll, rmse = self.evaluate(self.settings(x))
        if self.supervised:
            return rmse if rmse is not None else float("inf")
        return nll


def tune(problem, progress=print, maxiter=25):
    """(best settings, loss history): scan the camera delay, L-BFGS-B on everything, scan the delay
    again finely around its value, L-BFGS-B again. Parameters move in unit coordinates."""
    from scipy.optimize import minimize

    history = []
    x = problem.to_x(problem.base)
    # i18: time left, from the evaluations so far: two scans (21 and ~25), two descents of at most
    # maxiter iterations of ~n+2 evaluations (finite-difference gradient and line search)
    n_scan = 46 if "cam_delay" in problem.names else 0
    prog = Progress("tune", n_scan + 2 * maxiter * (len(problem.names) + 2), "evaluations")

    def f(v):
        val = problem.objective(v)
        history.append(val)
        prog.count += 1
        return val if math.isfinite(val) else 1e9

    def eta():
        return " (%d of ~%d evaluations, %s)" % (prog.count, prog.total, prog.eta_text(prog.count))

    def scan(x, delays):
        if "cam_delay" not in problem.names:
            return x
        k = problem.names.index("cam_delay")
        lo, hi, _log = problem.table["cam_delay"]
        best = (f(x), x[k])
        for d in delays:
            v = x.copy()
            v[k] = (d - lo) / (hi - lo)
            val = f(v)
            if progress:
                progress("tune: scan cam_delay %.4f s: loss %.4f%s" % (d, val, eta()))
            if val < best[0]:
                best = (val, v[k])
        x = x.copy()
        x[k] = best[1]
        return x

    def descend(x):
        it = [0]

        def report(xk):
            it[0] += 1
            if progress:
                s = problem.settings(xk)
                progress(
                    "tune: iteration %d: loss %.4f  %s%s"
                    % (it[0], history[-1], "  ".join("%s=%.4g" % (n, s[n]) for n in problem.names),
                       eta())
                )  # fmt: skip

        res = minimize(
            f,
            x,
            method="L-BFGS-B",
            bounds=problem.bounds(),
            callback=report,
            options={"maxiter": maxiter, "eps": 0.005, "ftol": 1e-7},
        )
        return res.x

    x = scan(x, np.arange(0.0, 0.5001, 0.025))
    x = descend(x)
    if "cam_delay" in problem.names:
        d0 = problem.settings(x)["cam_delay"]
        x = scan(x, [d for d in np.arange(d0 - 0.03, d0 + 0.0301, 0.0025) if d >= 0.0])
        x = descend(x)
    return problem.settings(x), history


def write_params(path, model, settings, names, note):
    section = "thesis" if model == "ekf_thesis" else "filter"
    with open(path, "w") as f:
        f.write(
            "# Tuned by `python -m pi.tune` (%s)\n# Copy this section into the supervisor's config.\n"
            % note
        )
        f.write("[%s]\n" % section)
        for n in names:
            f.write("%s = %r\n" % (n, float(settings[n])))


def _load(paths):
    out = []
    for p in paths:
        log = read_log(p)
        for line, why in log.problems:
            print("tune: %s:%d skipped: %s" % (p, line, why), file=sys.stderr)
        if not log.inputs:
            raise ValueError("%s has no inputs" % p)
        out.append((p, log, load_truth(p)))
    return out


def main(argv=None):
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument("logs", nargs="+", help="event logs to train on")
    ap.add_argument("--holdout", nargs="*", default=[], help="logs to report on, not trained on")
    ap.add_argument("--model", choices=("ekf", "ekf_thesis"), default="ekf")
    ap.add_argument(
        "--params", help="comma-separated settings to tune (default: the model's usual set)"
    )
    ap.add_argument("--start", help="TOML whose [filter]/[thesis] section is the starting point")
    ap.add_argument(
        "--supervised", action="store_true", help="minimise position RMSE (logs need truth)"
    )
    ap.add_argument("--maxiter", type=int, default=25)
    ap.add_argument("--out", required=True, help="tuned settings (TOML) to write")
    ap.add_argument("--plot", help="PNG of the loss per evaluation")
    args = ap.parse_args(argv)
    t0 = time.perf_counter()
    try:
        train, hold = _load(args.logs), _load(args.holdout)
    except (OSError, ValueError) as e:
        print("tune: error: %s" % e, file=sys.stderr)
        return 2
    table = THESIS_PARAMS if args.model == "ekf_thesis" else PARAMS
    names = (
        args.params.split(",")
        if args.params
        else (
            list(THESIS_PARAMS)
            if args.model == "ekf_thesis"
            else ["cam_delay", "accel_noise", "cam_sigma_scale", "cam_time_sigma"]
        )
    )
    bad = [n for n in names if n not in table]
    if bad:
        print(
            "tune: error: cannot tune %s (choose from %s)" % (", ".join(bad), ", ".join(table)),
            file=sys.stderr,
        )
        return 2
    base = models.settings_dict(models.settings_for(args.model))
    if args.start:
        from pi.settings import load_toml

        base.update(
            load_toml(args.start).get("thesis" if args.model == "ekf_thesis" else "filter", {})
        )
    elif train[0][1].model == args.model:
        base.update(train[0][1].settings)
    prob = Problem(train, args.model, names, base, args.supervised)
    before = {
        "train": prob.evaluate(prob.settings(prob.to_x(base))),
        "holdout": prob.evaluate(prob.settings(prob.to_x(base)), hold) if hold else None,
    }
    best, history = tune(prob, maxiter=args.maxiter)
    after = {"train": prob.evaluate(best), "holdout": prob.evaluate(best, hold) if hold else None}
    final = dict(best)
    if args.model == "ekf":
        final["gate"] = base.get("gate", 5.0)
        final["reinit_after"] = base.get("reinit_after", 10)
    write_params(
        args.out, args.model, final, names, "%d logs, %d evaluations" % (len(train), prob.evals)
    )

    def fmt(v):
        return "-" if v is None else ("%.2f" % v)

    print("\n| set | loss (NLL/pose) before | after | position RMSE mm before | after |")
    print("|---|---|---|---|---|")
    for k in ("train", "holdout"):
        if before[k] is None:
            continue
        print(
            "| %s | %s | %s | %s | %s |"
            % (k, fmt(before[k][0]), fmt(after[k][0]), fmt(before[k][1]), fmt(after[k][1]))
        )
    print("\n" + "\n".join("%s: %.4g -> %.4g" % (n, base[n], best[n]) for n in names))
    print(
        "tune: wrote %s (%d evaluations, %.1f s)" % (args.out, prob.evals, time.perf_counter() - t0)
    )
    if args.plot:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        fig, ax = plt.subplots(figsize=(7, 4))
        h = np.array([v if math.isfinite(v) else np.nan for v in history])
        ax.plot(h, ".-", lw=0.8)
        ax.set_xlabel("evaluation (delay scan, then L-BFGS-B)")
        ax.set_ylabel("supervised RMSE (mm)" if args.supervised else "mean innovation NLL per pose")
        ax.grid(alpha=0.3)
        fig.tight_layout()
        fig.savefig(args.plot, dpi=110)
        print("tune: loss plot %s" % args.plot)
    return 0


if __name__ == "__main__":
    sys.exit(main())
