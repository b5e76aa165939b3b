"""Software-in-the-loop simulator (host).

    python -m sim run --scenario thesis_complex [--seed N] [--mode lockstep|realtime]
                      [--json OUT.json] [--plot OUT.png] [--live]
    python -m sim eval [--scenarios a,b] [--out out/eval] [--jobs N]   every shipped scenario, one table
    python -m sim list                                         the shipped scenarios
    python -m sim demo                                         what `make demo` runs
    python -m sim sandbox [--live] [--api-port P]              a robot to try commands on (make sandbox)

Scenarios are files (sim/scenarios/*.json, or any path): see docs/sim.md.
"""

import argparse
import concurrent.futures
import json
import os
import sys

try:
    import matplotlib  # noqa: F401 - the plots; checked here so the hint comes first
    import numpy  # noqa: F401 - the same

    from pi.plots import summary_plot
    from pi.progress import Progress
    from sim import kidnap, report, scenario
    from sim.run import eval_one, run_one, training_scenario
except ModuleNotFoundError as _e:
    sys.exit(
        "sim: this Python (%s) has no %s: the simulator needs the development set. Run `make setup`"
        " once, then `.venv/bin/python -m sim ...` (or `. .venv/bin/activate` first)."
        % (sys.executable, _e.name)
    )

OUT = "out"


def print_table(results):
    print()
    print(report.table(results))
    print()


def cmd_run(args):
    if args.live and args.mode != "realtime":
        print("sim: --live needs --mode realtime (lockstep runs record the scene in MCAP instead)",
              file=sys.stderr)  # fmt: skip
        return 2
    sc = scenario.load(args.scenario, seed=args.seed)
    out_dir = os.path.join(OUT, "sim", sc["name"])
    json_path = args.json or os.path.join(out_dir, "result.json")
    plot_path = args.plot or os.path.join(out_dir, "plot.png")
    print(
        "sim: %s (%s), seed %d, %s mode, %.1f s"
        % (sc["name"], sc["description"], sc["seed"], args.mode, scenario.duration(sc))
    )
    result = run_one(sc, args.mode, out_dir, json_path, plot_path, live=args.live)
    print_table([result])
    print("sim: wrote %s and %s (%.1f s wall)" % (json_path, plot_path, result["wall_s"]))
    return 0


def cmd_eval(args):
    names = args.scenarios.split(",") if args.scenarios else scenario.eval_names()
    scs = [scenario.load(name, seed=args.seed) for name in names]
    prog = Progress("eval", sum(scenario.duration(sc) for sc in scs), "s simulated")
    jobs = max(1, min(args.jobs or os.cpu_count() or 1, len(names)))
    print("eval: %d scenarios on %d process%s" % (len(names), jobs, "es" if jobs > 1 else ""),
          flush=True)  # fmt: skip
    results = [None] * len(names)
    meta = report.run_meta()  # the commit, date and machine of this evaluation
    with concurrent.futures.ProcessPoolExecutor(jobs) as pool:
        todo = {pool.submit(eval_one, sc, os.path.join(args.out, name)): k
                for k, (name, sc) in enumerate(zip(names, scs))}  # fmt: skip
        for n, fut in enumerate(concurrent.futures.as_completed(todo)):
            k = todo[fut]
            results[k] = fut.result()
            print("eval [%d/%d] %s" % (n + 1, len(names), names[k]), flush=True)
            prog.done(scenario.duration(scs[k]), "done: %s" % names[k])
    os.makedirs(args.out, exist_ok=True)
    print("eval: the 1 m kidnap (sim/kidnap.py), every estimator", flush=True)
    kid_md, kid = kidnap.table()
    with open(os.path.join(args.out, "summary.json"), "w") as f:
        json.dump(results, f, indent=1)
    with open(os.path.join(args.out, "meta.json"), "w") as f:
        json.dump(meta, f, indent=1)
    with open(os.path.join(args.out, "kidnap.json"), "w") as f:
        json.dump({"jump_mm": 1000.0, "tol_mm": 30.0, "recovery_s": kid}, f, indent=1)
    md = (
        report.table(results)
        + "\n\nKidnap: carried 1 m while standing (python -m sim.kidnap)\n\n"
        + kid_md
    )
    with open(os.path.join(args.out, "summary.md"), "w") as f:
        f.write(md + "\n")
    summary_plot(os.path.join(args.out, "summary.png"), results)
    print_table(results)
    print(kid_md + "\n")
    print("eval: wrote %s/summary.json, summary.md, summary.png, kidnap.json and a plot per scenario"
          % args.out)  # fmt: skip
    return 0


def cmd_record(args):
    """Record the training set for pi.tune: varied lockstep runs, logs + truth, in out/train/ and the
    last --holdout of them in out/holdout/, so one glob per set is right."""
    if not 0 <= args.holdout < args.runs:
        print("sim: error: --holdout must be within 0 to --runs - 1", file=sys.stderr)
        return 2
    os.makedirs(args.out, exist_ok=True)
    logs = {"train": [], "holdout": []}
    prog = Progress("record", args.runs, "runs")
    for k in range(args.runs):
        if k:
            prog.done(1)
        sc = scenario.load(training_scenario(k, args.seed or 1))
        if args.camera_latency_ms is not None:
            sc["camera"]["latency_ms"] = args.camera_latency_ms
        if args.filter:
            sc["filter"] = json.loads(args.filter)
        part = "holdout" if k >= args.runs - args.holdout else "train"
        print("record [%d/%d] %s (%s)" % (k + 1, args.runs, sc["name"], part), flush=True)
        r = run_one(sc, "lockstep", os.path.join(args.out, part, sc["name"]), progress=None)
        logs[part].append(r["log"])
    prog.done(1)
    for part, paths in logs.items():
        with open(os.path.join(args.out, part + ".txt"), "w") as f:
            f.write("".join(p + "\n" for p in paths))
    print("record: %d training and %d holdout logs; tune with:" % (len(logs["train"]),
                                                                  len(logs["holdout"])))  # fmt: skip
    print("  python -m pi.tune %s --holdout %s --out tuned.toml" % (
        os.path.join(args.out, "train", "*", "logs", "run-*[0-9].csv"),
        os.path.join(args.out, "holdout", "*", "logs", "run-*[0-9].csv")))  # fmt: skip
    return 0


def cmd_demo(args):
    import tomllib

    from pi import tune

    out_dir = os.path.join(OUT, "demo")
    print(
        "demo: the whole stack in simulation, every part its own process over real pseudo-terminals, UDP,"
    )
    print(
        "      HTTP and TCP on this machine: firmware + world, vision server, supervisor, robot program."
    )
    print(
        "\ndemo 1/3: a short calibration drive with the configured camera delay (%.0f ms)"
        % (scenario.DEFAULTS["camera"]["latency_ms"] + scenario.DEFAULTS["network"]["delay_ms"])
    )
    cal = scenario.load(training_scenario(0, args.seed or 1))  # a line out and back: 6 s
    cal["name"] = "calibration_drive"
    r_cal = run_one(cal, "realtime", os.path.join(out_dir, "calibration"), progress=None)
    print("demo 2/3: learn the camera delay from that log alone (pi.tune, no ground truth used)")
    tuned_path = os.path.join(out_dir, "tuned.toml")
    tune.main([r_cal["log"], "--params", "cam_delay", "--out", tuned_path, "--maxiter", "4"])
    delay = tomllib.load(open(tuned_path, "rb"))["filter"]["cam_delay"]
    print("demo 3/3: the thesis' complex path with the learned delay (%.0f ms)" % (delay * 1000))
    sc = scenario.load("thesis_complex", seed=args.seed)
    sc["filter"] = {"cam_delay": delay, "delay_learn": 1}  # and learn it online
    json_path = os.path.join(out_dir, "result.json")
    load = LoadSampler()
    try:
        result = run_one(
            sc, "realtime", out_dir, json_path, os.path.join(out_dir, "plot.png"), live=True
        )  # the Foxglove live view of the run
    finally:
        load.stop()
    print_table([result])
    if result.get("learnt_delay_ms") is not None:  # learnt online while it drove
        print(
            "demo: camera delay learnt online %.0f ms +- %.0f (started from %.0f ms; the camera's "
            "delay less the datagram's age was %s ms)"
            % (result["learnt_delay_ms"], result["learnt_delay_sigma_ms"], delay * 1000,
               "%.0f" % result["camera"]["delay_ms"] if result["camera"].get("delay_ms") else "?")
        )  # fmt: skip
    checks = demo_conditions(result, sc, delay, load)
    result["conditions"] = [{"ok": ok, "text": text} for ok, text in checks]
    with open(json_path, "w") as f:
        json.dump(result, f, indent=1)
    print("demo: conditions of this run")
    for ok, text in checks:
        print("  %s  %s" % ("ok  " if ok else "FAIL", text))
    bad = [t for ok, t in checks if not ok]
    if bad:
        print("demo: NOT REPRESENTATIVE: %d of %d conditions failed (above), so the figures above "
              "describe this machine's state, not the stack; rerun `make demo` on an idle machine."
              % (len(bad), len(checks)))  # fmt: skip
    else:
        print("demo: representative run: every condition held.")
    print(
        "demo: plot %s, numbers %s, supervisor log %s"
        % (os.path.join(out_dir, "plot.png"), json_path, result["log"])
    )
    print("\ndemo: closed-loop gotos on the fused pose (the supervisor drives to each target)")
    sc = scenario.load("motion_demo", seed=args.seed)
    sc["filter"] = {"cam_delay": delay}
    d = os.path.join(out_dir, "motion")
    result = run_one(sc, "realtime", d, os.path.join(d, "result.json"), os.path.join(d, "plot.png"))
    print_table([result])
    print("demo: goto plot %s (targets marked), numbers %s" % (os.path.join(d, "plot.png"),
          os.path.join(d, "result.json")))  # fmt: skip
    return 0


class LoadSampler:
    """The 1-min load average per core: before (now) and the highest every 2 s until stop()."""

    def __init__(self, period_s=2.0):
        import threading

        self.cores = os.cpu_count() or 1
        self.before = os.getloadavg()[0] / self.cores
        self.peak = self.before
        self._stop = threading.Event()
        self._period = period_s
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _run(self):
        while not self._stop.wait(self._period):
            self.peak = max(self.peak, os.getloadavg()[0] / self.cores)

    def stop(self):
        self._stop.set()
        self._thread.join(5)


def demo_conditions(result, sc, delay_s, load):
    """report.conditions() of a realtime result: rates, camera delay vs cam_delay, CPU load."""
    from sim import realtime

    t0 = result["t_start"]
    imu_hz, cam_hz, age_ms = report.input_rates(result["log"], t0, t0 + result["duration_s"])
    measured = {"imu_hz": imu_hz, "camera_hz": cam_hz, "age_ms": age_ms,
                "latency_ms": result["camera"].get("latency_ms"),
                "delay_ms": result["camera"].get("delay_ms"),
                "load_before": load.before, "load_max": load.peak}  # fmt: skip
    expected = {"imu_hz": float(sc["imu"]["rate_hz"]),
                "camera_hz": min(realtime.FPS_MAX, float(sc["camera"]["fps"])),
                "cam_delay_ms": delay_s * 1000.0}  # fmt: skip
    return report.conditions(measured, expected)


def main(argv=None):
    argv = sys.argv[1:] if argv is None else list(argv)
    if argv[:1] == ["sandbox"]:  # its own options: python -m sim sandbox --help
        from sim import sandbox

        return sandbox.main(argv[1:])
    ap = argparse.ArgumentParser(
        prog="python -m sim",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    sub = ap.add_subparsers(dest="cmd", required=True)
    r = sub.add_parser("run", help="run one scenario")
    r.add_argument("--scenario", required=True, help="a shipped name or a file")
    r.add_argument("--seed", type=int, help="the run's seed (default: the scenario's)")
    r.add_argument(
        "--mode",
        choices=("lockstep", "realtime"),
        default="lockstep",
        help="one process on a simulated clock, or separate processes (default: %(default)s)",
    )
    r.add_argument("--json", help="metrics file (default: out/sim/SCENARIO/result.json)")
    r.add_argument("--plot", help="plot file (default: out/sim/SCENARIO/plot.png)")
    r.add_argument("--live", action="store_true", help="realtime: serve the Foxglove live view")
    e = sub.add_parser("eval", help="every shipped scenario in lockstep, one table")
    e.add_argument("--scenarios", help="comma-separated names (default: all shipped)")
    e.add_argument("--seed", type=int, help="seed of every run (default: each scenario's)")
    e.add_argument("--out", default=os.path.join(OUT, "eval"), help="(default: %(default)s)")
    e.add_argument("--jobs", type=int, default=0,
                   help="scenarios played at once, one process each (default: one per core)")  # fmt: skip
    d = sub.add_parser("demo", help="the complex path in realtime mode (what make demo runs)")
    d.add_argument("--seed", type=int, help="seed of the runs (default: the scenarios')")
    rec = sub.add_parser("record", help="record a training set for pi.tune (varied lockstep runs)")
    rec.add_argument("--runs", type=int, default=10, help="runs in all (default: %(default)s)")
    rec.add_argument(
        "--holdout",
        type=int,
        default=2,
        help="of them, the last N go to OUT/holdout/, the rest to OUT/train/ (default: %(default)s)",
    )
    rec.add_argument("--seed", type=int, help="seed of the set (default: 1)")
    rec.add_argument("--out", default=os.path.join(OUT, "tune"), help="(default: %(default)s)")
    rec.add_argument(
        "--camera-latency-ms",
        type=float,
        help="true glass-to-glass latency of these runs (default: the scenario's, 150 ms)",
    )
    rec.add_argument(
        "--filter",
        help="JSON of [filter] settings the supervisor runs with while recording (default: none)",
    )
    sub.add_parser("list", help="the shipped scenarios")
    sub.add_parser("sandbox", help="a simulated robot with no program, until Ctrl-C (make sandbox;"
                   " python -m sim sandbox --help)")  # fmt: skip
    args = ap.parse_args(argv)
    try:
        if args.cmd == "list":
            for n in scenario.eval_names():
                print("%-18s %s" % (n, scenario.load(n)["description"]))
            return 0
        return {"run": cmd_run, "eval": cmd_eval, "demo": cmd_demo, "record": cmd_record}[args.cmd](
            args
        )
    except scenario.ScenarioError as e:
        print("sim: error: %s" % e, file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
