"""Camera delay learnt online: the figures of docs/results.md#camera-timing, from lockstep runs (host).

    python -m tools.delay_study [--out out/delay_study] [--scenarios a,b] [--filter JSON]
    python -m tools.delay_study --seeds 1-10,14 [--filter JSON]   # tests/test_delay.py over seeds

Each scenario runs once in lockstep (seeded; the run is kept in --out and reused), then the
supervisor's log is replayed through the EKF with delay_learn 0 and 1 (the replay is the live
filter bit for bit on open-loop scenarios; the motion_* ones steer on the estimate, so their
replay is an approximation of a live run with learning on). --filter: [filter] settings for
both replays, e.g. '{"delay_walk": 0.004, "delay_step_h": 0, "delay_excite": 0}' (the old learner).
Prints the ekf pos RMSE per shipped scenario off/on, and for tests/data/scenarios/phone_230*.json
the moving RMSE with cam_delay 80 ms off each way, the learnt delay's error 10 s in and how soon
after the 40 ms step the learnt delay stays within 10 ms. --seeds: instead, the two phone tests of
tests/test_delay.py (their scenarios, starts and check times) run with each seed, and their figures
per run and over all: a bound a test asserts should hold on every seed, not on the shipped one alone.
"""

import argparse
import json
import os
import pickle

import numpy as np

from pi.filters import registry
from pi.filters.runner import run
from pi.logs import read_log
from sim import lockstep, scenario
from sim.metrics import estimator_metrics

DATA = os.path.join(os.path.dirname(__file__), "..", "tests", "data", "scenarios")


def record(name, out, seed=None, filt=None):
    """(scenario, truth, log path, camera delay rows (t_delivery, arrival - age - capture)); seed and
    filt ([filter] settings) override the scenario's."""
    d = os.path.join(out, name if seed is None else "%s_seed%d" % (name, seed))
    pk = os.path.join(d, "run.pkl")
    if os.path.exists(pk):
        with open(pk, "rb") as f:
            return pickle.load(f)
    path = os.path.join(DATA, name + ".json")
    sc = scenario.load(path if os.path.exists(path) else name)
    if seed is not None:
        sc["seed"] = seed
    if filt:
        sc["filter"] = dict(sc.get("filter", {}), **filt)
    truth, log_path, camera, _w, _t = lockstep.run(sc, d, progress=None)
    eff = np.array([(r[7], r[7] - r[8] - r[0]) for r in camera.log if r[7] is not None])
    rec = (sc, truth, log_path, eff)
    with open(pk, "wb") as f:
        pickle.dump(rec, f)
    return rec


def replay(log_path, over, steps=None):
    """EKF estimates (t, x, y, theta) and (t, learnt delay s) on the log with these settings; steps
    (a list) gets the delay steps the filter declared."""
    log = read_log(log_path)
    f = registry.make("ekf", dict(log.settings, **over))
    dl = []
    est = run(f, log.inputs, on_output=lambda t, pose: dl.append((t, f.delay()[0])))
    if steps is not None:
        steps.append(f.delay_steps)
    return np.asarray(est).reshape(-1, 4), np.array(dl)


def moving_rmse(truth, est):
    """Position RMSE (mm) while the robot moves faster than 50 mm/s."""
    t = truth[:, 0]
    speed = np.hypot(np.gradient(truth[:, 1], t), np.gradient(truth[:, 2], t))
    err = np.hypot(est[:, 1] - np.interp(est[:, 0], t, truth[:, 1]),
                   est[:, 2] - np.interp(est[:, 0], t, truth[:, 2]))  # fmt: skip
    return float(np.sqrt(np.mean(err[np.interp(est[:, 0], t, speed) > 50.0] ** 2)))


def learnt_error(eff, dl, t):
    """Learnt delay at t less the true one (median of the 4 s of poses before t), s."""
    i = min(np.searchsorted(dl[:, 0], t), len(dl) - 1)
    m = (eff[:, 0] > t - 4.0) & (eff[:, 0] <= t)
    return dl[i, 1] - float(np.median(eff[m, 1]))


def phone(out, over):
    sc, truth, log_path, eff = record("phone_230", out)
    true = float(np.median(eff[:, 1]))
    print("phone_230 (truth %.0f ms): moving RMSE, |learnt - true| at 11-13 s" % (true * 1e3))
    for cd in (true - 0.08, true + 0.08, true):
        est, dl = replay(log_path, dict(over, delay_learn=1, cam_delay=cd))
        e = max(abs(learnt_error(eff, dl, t)) for t in (11.0, 12.0, 13.0))
        print("  cam_delay %.3f: %.2f mm, %.1f ms" % (cd, moving_rmse(truth, est), e * 1e3))
    est, _dl = replay(log_path, dict(over, delay_learn=0, cam_delay=true))
    print("  delay known, not learnt: %.2f mm" % moving_rmse(truth, est))
    sc, truth, log_path, eff = record("phone_230_step", out)
    t_step = sc["camera"]["latency_steps"][0][0]
    print("phone_230_step: s after the step from which |learnt - true| <= 10 ms; RMSE")
    for ts in (0.015, 0.045):
        for cd in (0.29, 0.17):
            o = dict(over, delay_learn=1, cam_delay=cd, cam_time_sigma=ts)
            est, dl = replay(log_path, o)
            errs = [learnt_error(eff, dl, t) for t in np.arange(t_step + 1.0, t_step + 10.01, 0.5)]
            ok = [1.0 + 0.5 * i for i in range(len(errs)) if max(map(abs, errs[i:])) <= 0.010]
            print("  cam_time_sigma %.3f cam_delay %.2f: %s, %.1f mm" % (
                ts, cd, "+%.1f s" % ok[0] if ok else "not in 10 s", moving_rmse(truth, est)))  # fmt: skip


# tests/test_delay.py's two phone tests: scenario, [filter] of the run, cam_delay starts, check times
# (s; relative to the step for the step scenario).
SEED_TESTS = (
    ("phone_230", {"delay_learn": 1}, (0.13, 0.29), (11.0, 12.0, 13.0)),
    ("phone_230_step", {"delay_learn": 1, "cam_time_sigma": 0.045}, (0.29, 0.17), (8.0, 9.0)),
)


def seeds(out, over, seed_list):
    """The phone tests over seeds: per run the worst |learnt - true| at the check times, the moving
    RMSE, that RMSE over the same run's with the true delay fixed (delay_learn 0) and the steps
    declared; then median / 90 % / worst over all runs."""
    for name, filt, starts, checks in SEED_TESTS:
        print("%s: worst |learnt - true| ms at %s s%s, moving RMSE mm, / delay known, delay steps" % (
            name, "/".join("%g" % c for c in checks), " after the step" if "step" in name else ""))  # fmt: skip
        rows = []
        for seed in seed_list:
            sc, truth, log_path, eff = record(name, out, seed, filt)
            t0 = sc["camera"]["latency_steps"][0][0] if sc["camera"]["latency_steps"] else 0.0
            known = float("nan")  # one fixed delay is the truth only where the delay never steps
            if not sc["camera"]["latency_steps"]:
                fixed = dict(over, **filt)
                fixed.update(delay_learn=0, cam_delay=float(np.median(eff[:, 1])))
                known = moving_rmse(truth, replay(log_path, fixed)[0])
            for cd in starts:
                n = []
                est, dl = replay(log_path, dict(over, **filt, cam_delay=cd), n)
                e = max(abs(learnt_error(eff, dl, t0 + c)) for c in checks) * 1e3
                r = moving_rmse(truth, est)
                rows.append((e, r, r / known, n[0]))
                print("  seed %3d cam_delay %.2f: %5.1f ms %5.2f mm %4.2fx %d" % ((seed, cd) + rows[-1]),
                      flush=True)  # fmt: skip
        a = np.array(rows)
        print("  %d runs: error median %.1f, 90 %% %.1f, worst %.1f ms; RMSE worst %.2f mm, %.2f-%.2fx "
              "(median %.2f) the delay known; steps %d-%d"
              % (len(a), np.median(a[:, 0]), np.percentile(a[:, 0], 90), a[:, 0].max(), a[:, 1].max(),
                 a[:, 2].min(), a[:, 2].max(), np.median(a[:, 2]), a[:, 3].min(), a[:, 3].max()))  # fmt: skip


def seed_list(text):
    """'1-10,14' -> [1, ..., 10, 14]."""
    out = []
    for part in text.split(","):
        a, _, b = part.partition("-")
        out.extend(range(int(a), int(b or a) + 1))
    return out


def main(argv=None):
    ap = argparse.ArgumentParser(prog="python -m tools.delay_study", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)  # fmt: skip
    ap.add_argument(
        "--out", default=os.path.join("out", "delay_study"), help="(default: %(default)s)"
    )
    ap.add_argument("--scenarios", help="comma-separated shipped names (default: all)")
    ap.add_argument("--filter", default="{}", help="[filter] settings as JSON (default: none)")
    ap.add_argument(
        "--seeds", type=seed_list, help="the phone tests over these seeds, e.g. 1-10,14"
    )
    args = ap.parse_args(argv)
    over = json.loads(args.filter)
    if args.seeds:
        seeds(args.out, over, args.seeds)
        return
    phone(args.out, over)
    names = args.scenarios.split(",") if args.scenarios else scenario.names()
    print("%-18s %9s %9s" % ("ekf pos RMSE mm", "learn 0", "learn 1"))
    for n in names:
        sc, truth, log_path, _eff = record(n, args.out)
        r = []
        for learn in (0, 1):
            est, _dl = replay(log_path, dict(over, delay_learn=learn))
            r.append(estimator_metrics(est[est[:, 0] >= 0], truth, sc)["pos_rmse_mm"])
        print("%-18s %9.2f %9.2f  %+5.1f %%" % (n, r[0], r[1], 100.0 * (r[1] / r[0] - 1.0)))


if __name__ == "__main__":
    main()
