"""Re-run an estimator on a recorded event log (host).

    python -m pi.replay LOG [--model NAME (one of pi.filters.registry.MODELS)] [--config FILE]
                            [--out CSV] [--plot PNG]

With the log's own model and settings (the default) the replay must reproduce the logged EKF rows
exactly; it prints the largest difference and exits 1 if there is any. With another model or
config it prints how far the new estimates are from the logged ones.
"""

import argparse
import importlib.util
import sys

import numpy as np

from pi.filters import registry
from pi.filters.runner import run
from pi.logs import read_log
from pi.settings import SettingsError, load_toml


def replay(log, model=None, overrides=None):
    """Estimates (t, x, y, theta) of model on the log's inputs."""
    name = model or log.model or "ekf"
    if overrides is None:  # the log's settings, or those the model shares with the log's model
        overrides = log.settings if name == log.model else registry.shared_settings(
            name, log.model, log.settings)  # fmt: skip
    return run(registry.make(name, overrides), log.inputs)


def complete_steps(log, est):
    """Estimates of est that the log holds whole: one fewer when its last row is an IMU row whose
    estimate row was never written (a log cut by kill -9 or a power cut)."""
    if len(est) == len(log.estimates) + 1 and log.inputs and log.inputs[-1][1] == "imu":
        return len(est) - 1
    return len(est)


def compare(logged, new):
    """Largest absolute difference (x, y in mm, theta in rad) between two estimate arrays."""
    logged = np.asarray(logged).reshape(-1, 4)
    if len(logged) != len(new):
        return float("inf")
    return float(np.max(np.abs(logged - new))) if len(new) else 0.0


def main(argv=None):
    ap = argparse.ArgumentParser(
        prog="python -m pi.replay",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    ap.add_argument("log", help="event log (.csv) or MCAP recording (.mcap) of a run")
    ap.add_argument(
        "--model", choices=registry.MODELS, help="estimator to run (default: the log's)"
    )
    ap.add_argument(
        "--config",
        help="TOML file whose section of the model overrides (default: the log's settings)",
    )
    ap.add_argument("--out", help="write the new estimates as CSV (t, x, y, theta) (default: none)")
    ap.add_argument("--plot", help="write a PNG of logged vs replayed trajectories (default: none)")
    args = ap.parse_args(argv)
    if args.plot and importlib.util.find_spec("matplotlib") is None:
        print("replay: error: --plot needs matplotlib (the development set: `make setup`)",
              file=sys.stderr)  # fmt: skip
        return 2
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
            registry.check_config(cfg)  # a misspelled section or key is an error, not ignored
        except SettingsError as e:
            print("replay: %s" % e, file=sys.stderr)
            return 2
        try:
            overrides = registry.overrides_of(args.model or log.model or "ekf", cfg) or {}
        except ValueError as e:
            print("replay: %s" % e, file=sys.stderr)
            return 2
    try:
        est = replay(log, args.model, overrides)
    except ValueError as e:
        print("replay: %s" % e, file=sys.stderr)
        return 2
    same = (args.model in (None, log.model)) and overrides is None
    if same and complete_steps(log, est) < len(est):
        est = est[: complete_steps(log, est)]
        print("replay: the log ends inside a step (its last IMU row has no estimate row: the "
              "supervisor was killed or lost power); replayed to its last complete step")  # fmt: skip
    diff = compare(log.estimates, est)
    print("replay: %d inputs, %d estimates, model %s; largest difference from the log: %g" % (
        len(log.inputs), len(est), args.model or log.model, diff))  # fmt: skip
    if args.out:
        np.savetxt(args.out, est, delimiter=",", header="t,x_mm,y_mm,theta_rad", comments="")
    if args.plot:
        from pi.plots import trajectory_plot

        trajectory_plot(
            args.plot, {"logged": np.asarray(log.estimates), "replayed": est}, None, None
        )
    if same and diff != 0.0:
        print("replay: NOT reproduced bit for bit", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
