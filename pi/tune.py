"""Tune the filter from recorded runs: no ground truth needed (host).

    python -m pi.tune LOG... [--holdout LOG...] [--model NAME] --out tuned.toml
                     [--params cam_delay,accel_noise,cam_sigma_scale,cam_time_sigma] [--plot loss.png]
                     [--force]

When the holdout's loss or position RMSE gets worse, it says so and writes nothing unless --force.

The criterion is the likelihood of the camera innovations: with the right noise and the right camera
delay, the filter predicts each camera pose with the spread it claims, so the mean of
0.5 (y^T S^-1 y + log det S) over every fused pose is smallest. It needs nothing but the logs. A
coarse scan of the camera delay first (the criterion has steps where a pose crosses an IMU sample),
then L-BFGS-B with finite-difference gradients on all parameters (log scale for noises). When a log
has ground truth beside it (LOG.truth.csv, written by the simulator), the before/after table also
shows the position RMSE, and --supervised minimises that instead.

--model: any model of pi.filters.registry with tunable settings (ekf, the default; ekf_thesis, whose Q and R
are fitted by the same criterion on its own camera innovations). The output file has the model's
section ([filter], [thesis]) that the supervisor's config takes as it is.
"""

import argparse
import importlib.util
import math
import os
import sys
import time

import numpy as np

from pi.filters import registry
from pi.filters.runner import errors, run
from pi.logs import read_log
from pi.progress import Progress

TOO_OLD_COST = 10.0  # NLL charged for a pose the filter could not fuse (behind its horizon)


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
        self.spec = registry.get(model)
        self.table = self.spec.tunable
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
        s.update(self.spec.tune_fixed)  # e.g. no gate: it would make the criterion jump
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
            f = registry.make(self.model, settings)
            est = run(f, log.inputs)
            if not np.all(np.isfinite(est)) or not np.all(np.isfinite(f.P)):
                return float("inf"), None
            # A pose that arrived behind the fusion horizon was never fused: it must cost, or
            # a delay that drops the hard poses would look better than the right one.
            too_old = getattr(f, "too_old", 0)
            nll += f.nll + TOO_OLD_COST * too_old
            n += f.nll_count + too_old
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
    # time left, from the evaluations so far: two scans (21 and ~25), two descents of at most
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
    section = registry.section_of(model)
    with open(path, "w") as f:
        f.write(
            "# Tuned by `python -m pi.tune` (%s)\n# Copy this section into the supervisor's config.\n"
            % note
        )
        f.write("[%s]\n" % section)
        for n in names:
            f.write("%s = %r\n" % (n, float(settings[n])))


WORSE = 1.001  # the holdout counts as worse when a figure grows by more than 0.1 %


def log_paths(paths, what):
    """The event logs among paths: ground-truth files (*.truth.csv) are skipped with one note."""
    truth = [p for p in paths if p.endswith(".truth.csv")]
    if truth:
        print("tune: %s: skipped %d ground-truth file(s) (*.truth.csv, the simulator's truth beside "
              "each log, read with its log); give only logs, e.g. .../logs/run-*[0-9].csv"
              % (what, len(truth)), file=sys.stderr)  # fmt: skip
    logs = [p for p in paths if not p.endswith(".truth.csv")]
    if paths and not logs:
        raise ValueError("%s: no event logs among the %d files given" % (what, len(paths)))
    return logs


def holdout_worse(before, after):
    """[why] when the holdout's loss or position RMSE grew (by more than WORSE); [] otherwise."""
    why = []
    for k, name, unit in ((0, "loss", " NLL/pose"), (1, "position RMSE", " mm")):
        b, a = before[k], after[k]
        if b is not None and a is not None and math.isfinite(b) and a > b + abs(b) * (WORSE - 1):
            why.append("%s %.2f -> %.2f%s" % (name, b, a, unit))
    return why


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
        prog="python -m pi.tune",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    ap.add_argument("logs", nargs="+", help="event logs to train on (*.truth.csv are skipped)")
    ap.add_argument(
        "--holdout", nargs="*", default=[], help="logs to report on, not trained on (default: none)"
    )
    tunable = [m for m in registry.MODELS if registry.get(m).tunable]
    ap.add_argument("--model", choices=tunable, default="ekf", help="(default: ekf)")
    ap.add_argument(
        "--params", help="comma-separated settings to tune (default: the model's usual set)"
    )
    ap.add_argument("--start", help="TOML whose section of the model is the starting point")
    ap.add_argument(
        "--supervised", action="store_true", help="minimise position RMSE (logs need truth)"
    )
    ap.add_argument(
        "--maxiter",
        type=int,
        default=25,
        help="L-BFGS-B iterations per pass (default: %(default)s)",
    )
    ap.add_argument("--out", required=True, help="tuned settings (TOML) to write")
    ap.add_argument("--plot", help="PNG of the loss per evaluation (default: none)")
    ap.add_argument(
        "--force", action="store_true", help="write --out even if the holdout got worse"
    )
    args = ap.parse_args(argv)
    t0 = time.perf_counter()
    try:
        import scipy.optimize  # noqa: F401 - fail here, with a hint, not after loading the logs
    except ImportError:
        print("tune: error: pi.tune needs SciPy, which is in the development set only: "
              "`make setup` and run .venv/bin/python -m pi.tune", file=sys.stderr)  # fmt: skip
        return 2
    if args.plot and importlib.util.find_spec("matplotlib") is None:
        print("tune: error: --plot needs matplotlib (the development set: `make setup`, then "
              ".venv/bin/python -m pi.tune)", file=sys.stderr)  # fmt: skip
        return 2
    try:
        train_paths = log_paths(args.logs, "training logs")
        hold_paths = log_paths(args.holdout, "--holdout")
        both = sorted(
            set(map(os.path.abspath, train_paths)) & set(map(os.path.abspath, hold_paths))
        )
        if both:
            raise ValueError("%d log(s) are both trained on and held out, e.g. %s: the holdout "
                             "must be other runs (python -m sim record puts them in holdout/)"
                             % (len(both), both[0]))  # fmt: skip
        train, hold = _load(train_paths), _load(hold_paths)
    except (OSError, ValueError) as e:
        print("tune: error: %s" % e, file=sys.stderr)
        return 2
    spec = registry.get(args.model)
    table = spec.tunable
    names = args.params.split(",") if args.params else list(spec.tune_default)
    bad = [n for n in names if n not in table]
    if bad:
        print(
            "tune: error: cannot tune %s (choose from %s)" % (", ".join(bad), ", ".join(table)),
            file=sys.stderr,
        )
        return 2
    base = registry.settings_dict(registry.settings_for(args.model))
    if args.start:
        from pi.settings import load_toml

        base.update(load_toml(args.start).get(spec.section, {}))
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
    for k in spec.tune_fixed:  # forced only while tuning: the file keeps the starting values
        final[k] = base[k]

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
    worse = holdout_worse(before["holdout"], after["holdout"]) if hold else []
    if worse:
        print("tune: WARNING: the holdout got worse (%s): the tuned values fit the training runs "
              "but not the others" % "; ".join(worse), file=sys.stderr)  # fmt: skip
    if worse and not args.force:
        print("tune: %s not written (--force writes it anyway); try more or more varied training "
              "runs, or fewer --params" % args.out, file=sys.stderr)  # fmt: skip
        code = 1
    else:
        write_params(
            args.out, args.model, final, names, "%d logs, %d evaluations" % (len(train), prob.evals)
        )
        print(
            "tune: wrote %s (%d evaluations, %.1f s)"
            % (args.out, prob.evals, time.perf_counter() - t0)
        )
        code = 0
    if args.plot:
        from pi.plots import loss_plot

        ylabel = "supervised RMSE (mm)" if args.supervised else "mean innovation NLL per pose"
        loss_plot(args.plot, history, ylabel)
        print("tune: loss plot %s" % args.plot)
    return code


if __name__ == "__main__":
    sys.exit(main())
