"""Kidnap: the robot is carried 1 m by hand while it stands; how long each estimator takes to find it.

    python -m sim.kidnap [--seeds 1,2,3] [--jump 1000] [--tol 30]

A filter-level test, seeded (sim.trajectory's generator, no world or firmware): the robot drives,
stops, and at t_kidnap its camera poses (and the truth) jump by `jump` mm while the IMU and the
commanded twist still say standstill. Time to recover: from the kidnap to the first estimate after
which the position error stays below tol mm to the end. The camera's own delay (about 0.16 s from
capture to arrival here) is inside every figure; so is the fusion horizon (cam_delay + margin)
for the filters that fuse at capture time.
"""

import argparse
import sys

import numpy as np

from pi.filters import registry
from pi.filters.runner import errors, run
from sim.trajectory import Segment, events, generate

PATH = [Segment(t=1.0), Segment(300, 0, 0, 1.5), Segment(t=4.5)]  # drive, stop, stand
T_KIDNAP = 4.0  # s: the robot has stood still for about 1.3 s
JUMP = (1000.0, 0.0)  # mm: carried 1 m along +x


def kidnapped(seed, jump=JUMP, t_kidnap=T_KIDNAP):
    """Generator data (sim.trajectory) of PATH with the robot carried by jump (mm) at t_kidnap:
    camera poses captured after it and the truth move; the IMU and the commands do not."""
    d = generate(PATH, seed=seed)
    cam = d["camera"].copy()
    after = cam[:, 7] >= t_kidnap  # capture time
    cam[after, 1] += jump[0]
    cam[after, 2] += jump[1]
    d["camera"] = cam
    truth = d["truth"].copy()
    moved = d["t"] >= t_kidnap
    truth[moved, 0] += jump[0]
    truth[moved, 1] += jump[1]
    d["truth"] = truth
    return d


def recovery_time(est, d, t_kidnap=T_KIDNAP, tol=30.0):
    """Seconds from t_kidnap to the estimate after which the error stays below tol mm (None: never)."""
    pos, _yaw = errors(est, d["t"], d["truth"])
    after = est[:, 0] >= t_kidnap
    bad = np.nonzero(after & (pos >= tol))[0]
    if len(bad) == 0:
        return 0.0
    if bad[-1] + 1 >= len(est):
        return None
    return float(est[bad[-1] + 1, 0] - t_kidnap)


def measure(name, seed, tol=30.0, jump=JUMP):
    """(recovery time s or None, the filter) of model name on the kidnap of seed."""
    d = kidnapped(seed, jump)
    f = registry.make(name)
    est = run(f, events(d))
    return recovery_time(est, d, tol=tol), f


def table(seeds=(1, 2, 3), tol=30.0, jump=1000.0):
    """(markdown table, {model: [recovery s or None per seed]}) of every model of pi.filters.registry."""
    lines = ["| estimator | " + " | ".join("seed %d: recovered after s" % s for s in seeds)
             + " | how |", "|---|" + "---|" * (len(seeds) + 1)]  # fmt: skip
    out = {}
    for name in registry.MODELS:
        cells, how, out[name] = [], "", []
        for seed in seeds:
            t, f = measure(name, seed, tol, (jump, 0.0))
            out[name].append(t)
            cells.append("never" if t is None else "%.2f" % t)
            if getattr(f, "reinits", 0):
                how = "re-initialised %d x" % f.reinits
        lines.append("| %s | %s | %s |" % (name, " | ".join(cells), how))
    return "\n".join(lines), out


def main(argv=None):
    ap = argparse.ArgumentParser(prog="python -m sim.kidnap", description=__doc__.split("\n")[0])
    ap.add_argument("--seeds", default="1,2,3", help="comma-separated seeds")
    ap.add_argument("--jump", type=float, default=1000.0, help="mm along +x")
    ap.add_argument(
        "--tol", type=float, default=30.0, help="mm: recovered when the error stays below"
    )
    args = ap.parse_args(argv)
    md, _ = table([int(s) for s in args.seeds.split(",")], args.tol, args.jump)
    print(md)
    return 0


if __name__ == "__main__":
    sys.exit(main())
