"""Re-run an estimator on a recorded event log (host).

    python -m pi.replay LOG [--model ekf|ekf_thesis|vision_only|imu_only] [--config FILE]
                            [--out CSV] [--plot PNG]

With the log's own model and settings (the default) the replay must reproduce the logged EKF rows
exactly; it prints the largest difference and exits 1 if there is any. With another model or
config it prints how far the new estimates are from the logged ones.
"""

import argparse
import sys

import numpy as np

from pi import models
from pi.eventlog import read_log
from pi.runner import run
from pi.settings import SettingsError, load_toml


def replay(log, model=None, overrides=None):
    """Estimates (t, x, y, theta) of model on the log's inputs."""
    name = model or log.model or "ekf"
    if overrides is None:
        overrides = log.settings if name == log.model else {}
    return run(models.make(name, overrides), log.inputs)


def compare(logged, new):
    """Largest absolute difference (x, y in mm, theta in rad) between two estimate arrays."""
    logged = np.asarray(logged).reshape(-1, 4)
    if len(logged) != len(new):
        return float("inf")
    return float(np.max(np.abs(logged - new))) if len(new) else 0.0


def main(argv=None):
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument("log", help="event log (.csv) or MCAP recording (.mcap) of a run")  # i18
    ap.add_argument("--model", choices=models.MODELS, help="estimator to run (default: the log's)")
    ap.add_argument("--config", help="TOML file whose [filter] or [thesis] section overrides")
    ap.add_argument("--out", help="write the new estimates as CSV (t, x, y, theta)")
    ap.add_argument("--plot", help="write a PNG of logged vs replayed trajectories")
    args = ap.parse_args(argv)
    try:
        log = read_log(args.log)
    except OSError as e:
        print("replay: cannot read %s: %s" % (args.log, e), file=sys.stderr)
        return 2
    for line, why in log.problems:
        print("replay: %s:%d skipped: %s" % (args.log, line, why), file=sys.stderr)
    overrides = None
    if args.config:
        try:
            cfg = load_toml(args.config)
        except SettingsError as e:
            print("replay: %s" % e, file=sys.stderr)
            return 2
        overrides = cfg.get("thesis" if args.model == "ekf_thesis" else "filter", {})
    try:
        est = replay(log, args.model, overrides)
    except ValueError as e:
        print("replay: %s" % e, file=sys.stderr)
        return 2
    diff = compare(log.estimates, est)
    same = (args.model in (None, log.model)) and overrides is None
    print("replay: %d inputs, %d estimates, model %s; largest difference from the log: %g" % (
        len(log.inputs), len(est), args.model or log.model, diff))  # fmt: skip
    if args.out:
        np.savetxt(args.out, est, delimiter=",", header="t,x_mm,y_mm,theta_rad", comments="")
    if args.plot:
        from sim.plots import trajectory_plot

        trajectory_plot(
            args.plot, {"logged": np.asarray(log.estimates), "replayed": est}, None, None
        )
    if same and diff != 0.0:
        print("replay: NOT reproduced bit for bit", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
