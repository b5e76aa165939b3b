"""The figures in docs/results.md and README.md, generated from recorded runs (host).

`make eval` and `make bench` write their results to out/; `--update` records them in
docs/results/*.json (with the commit, date and machine they came from) and rewrites every block.
A doc holds a block per table, between two lines, and this tool rewrites what is inside:

    <!-- results eval:filters -->
    <!-- end results -->

python -m tools.results             rewrite every block from docs/results/*.json
python -m tools.results --update    first record out/eval and out/bench (what is there) in docs/results/
python -m tools.results --check     exit 1 naming each block that differs from the recorded figures

So a figure in the docs is always the recorded run's; tests/test_results.py re-runs some of the
recorded scenarios and checks that the code still gives them.
"""

import argparse
import datetime
import json
import math
import os
import pathlib
import platform
import re
import subprocess
import sys

ROOT = pathlib.Path(__file__).resolve().parent.parent
DATA = ROOT / "docs" / "results"
DOCS = sorted((ROOT / "docs").glob("*.md")) + [ROOT / "README.md"]
BLOCK = re.compile(r"(<!-- results ([\w]+):([\w\-]+) -->\n)(.*?)(<!-- end results -->)", re.S)
HEADLINE = ("thesis_forward", "thesis_sideways", "thesis_complex")  # the thesis' moving paths


def _f(v, fmt="%.1f"):
    if v is None or (isinstance(v, float) and not math.isfinite(v)):
        return "-"
    return fmt % v


def _md(header, rows):
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    lines += ["| " + " | ".join(str(c) for c in r) + " |" for r in rows]
    return "\n".join(lines)


def _source(rec, command):
    m = rec.get("meta", {})
    return "`%s` at %s, %s (%s, %s cores, load %s)" % (
        command, m.get("commit", "?")[:10], m.get("date", "?"), m.get("machine", "?"),
        m.get("cores", "?"), m.get("load", "?"))  # fmt: skip


def eval_filters(rec):
    """Scenario x estimator: position and yaw errors against the truth."""
    rows = []
    for r in rec["results"]:
        for name, m in r["estimators"].items():
            rows.append([r["scenario"], name, _f(m["pos_rmse_mm"]), _f(m["pos_max_mm"]),
                         _f(m["final_pos_err_mm"]), _f(m["stop_err_mm"]), _f(m["yaw_rmse_deg"])])  # fmt: skip
    head = ["scenario", "estimator", "pos RMSE mm", "pos max mm", "final mm",
            "0.5 s after stops mm", "yaw RMSE deg"]  # fmt: skip
    return _md(head, rows) + "\n\nFrom " + _source(rec, "python -m sim eval") + "."


def eval_camera(rec):
    """Scenario: what the camera delivered."""
    rows = []
    for r in rec["results"]:
        c = r["camera"]
        rows.append([r["scenario"], c["poses"], "%.3f" % c["flip_rate"], _f(c["pos_mean_err_mm"]),
                     _f(c["latency_ms"]), _f(c.get("delay_ms")), _f(r.get("learnt_delay_ms"))])  # fmt: skip
    head = ["scenario", "camera poses", "flip rate", "camera mean error mm", "camera latency ms",
            "delay less age ms", "learnt delay ms"]  # fmt: skip
    return _md(head, rows)


def eval_motion(rec):
    """Every motion target of the motion scenarios: outcome, error, time against the profile's."""
    rows = []
    for r in rec["results"]:
        for i, m in enumerate((r.get("motion") or {}).get("targets", [])):
            tg = m["target"]
            ratio = (m["time_s"] / m["profile_time_s"] if m.get("time_s") is not None
                     and m.get("profile_time_s") else None)  # fmt: skip
            rows.append([r["scenario"], "%d %s" % (i, m["kind"]),
                         "%.0f, %.0f, %.0f" % (tg["x"], tg["y"], tg["theta_deg"]), m["outcome"],
                         _f(m.get("final_mm")), _f(m.get("final_yaw_deg"), "%.2f"),
                         _f(m.get("overshoot_mm")), _f(m.get("time_s"), "%.2f"),
                         _f(m.get("profile_time_s"), "%.2f"), _f(ratio, "%.2fx")])  # fmt: skip
    head = ["scenario", "target", "x, y mm, yaw deg", "outcome", "final mm", "final yaw deg",
            "overshoot mm", "time s", "profile s", "time / profile"]  # fmt: skip
    return _md(head, rows)


def _flat(prefix, v, out):
    if isinstance(v, dict):
        for k in sorted(v):
            _flat(prefix + "." + str(k) if prefix else str(k), v[k], out)
    elif isinstance(v, list):
        if all(isinstance(x, (int, float)) or x is None for x in v):
            out[prefix] = ", ".join(_f(x, "%.4g") if isinstance(x, float) else str(x) for x in v)
        else:
            for i, x in enumerate(v):
                _flat("%s[%d]" % (prefix, i), x, out)
    elif isinstance(v, float):
        out[prefix] = _f(v, "%.4g")
    else:
        out[prefix] = str(v)


MATCH_KEYS = ("opponents", "events", "safety", "match")  # scenario metrics beyond the estimators'


def eval_match(rec):
    """The metrics of the scenarios with opponents, events, e-stops or a match clock."""
    rows = []
    for r in rec["results"]:
        for key in MATCH_KEYS:
            if key in r and r[key]:
                out = {}
                _flat(key, r[key], out)
                rows += [[r["scenario"], k, v] for k, v in out.items() if ".poses" not in k]
    return _md(["scenario", "metric", "value"], rows)


def eval_kidnap(rec):
    """Recovery from a 1 m carry while standing, every estimator and seed."""
    k = rec["kidnap"]
    seeds = k.get("seeds") or list(range(1, 1 + len(next(iter(k["recovery_s"].values())))))
    rows = [[name] + ["never" if t is None else "%.2f" % t for t in ts]
            for name, ts in k["recovery_s"].items()]  # fmt: skip
    head = ["estimator"] + ["seed %d: recovered after s" % s for s in seeds]
    return _md(head, rows) + "\n\nCarried %.0f mm; recovered once the error stays below %.0f mm." % (
        k["jump_mm"], k["tol_mm"])  # fmt: skip


def _headline(rec):
    """(ekf, vision_only, ekf_thesis) pos RMSE ranges over the thesis' moving paths, mm."""
    by = {r["scenario"]: r["estimators"] for r in rec["results"]}
    out = []
    for name in ("ekf", "vision_only", "ekf_thesis"):
        v = [by[s][name]["pos_rmse_mm"] for s in HEADLINE if s in by]
        out.append((min(v), max(v)) if v else (math.nan, math.nan))
    return out


def eval_headline(rec):
    """README's sentence: the default filter against the late camera alone and the thesis' filter."""
    (e0, e1), (v0, v1), (t0, t1) = _headline(rec)
    rng = lambda a, b: ("%.0f" % a) if round(a) == round(b) else "%.0f-%.0f" % (a, b)  # noqa: E731
    return (
        "In simulation the default filter is %s mm RMSE off on the thesis' paths where the late camera\n"
        "alone is %s mm off and the thesis' filter %s mm ([results](docs/results.md))."
        % (rng(e0, e1), rng(v0, v1), rng(t0, t1))
    )


def bench_section(name):
    def render(rec):
        b = rec["bench"].get(name)
        if b is None:
            return "(no `%s` bench recorded: `python -m tools.bench --only %s`, then --update)" % (
                name, name)  # fmt: skip
        text = b.get("printed", "").strip("\n")
        return "```\n%s\n```\n\nFrom %s; %.0f s." % (
            text, _source(rec, "python -m tools.bench --only %s" % name), b.get("wall_s", 0))  # fmt: skip

    return render


RENDER = {
    ("eval", "filters"): eval_filters,
    ("eval", "camera"): eval_camera,
    ("eval", "motion"): eval_motion,
    ("eval", "match"): eval_match,
    ("eval", "kidnap"): eval_kidnap,
    ("eval", "headline"): eval_headline,
}
for _n in ("protocol", "imu", "filter", "vision", "supervisor"):
    RENDER[("bench", _n)] = bench_section(_n)


def meta():
    """Where a recording comes from: commit, UTC date, machine, cores, load average."""
    try:
        commit = subprocess.run(["git", "rev-parse", "HEAD"], cwd=ROOT, capture_output=True,
                                text=True, timeout=10).stdout.strip() or "?"  # fmt: skip
    except OSError:
        commit = "?"
    load = "%.1f" % os.getloadavg()[0] if hasattr(os, "getloadavg") else "?"
    date = datetime.datetime.now(datetime.UTC).strftime("%Y-%m-%d %H:%M UTC")
    return {"commit": commit, "date": date, "machine": platform.machine(), "cores": os.cpu_count(),
            "load": load}  # fmt: skip


def load(kind, data=DATA):
    path = pathlib.Path(data) / (kind + ".json")
    try:
        return json.loads(path.read_text())
    except FileNotFoundError:
        raise SystemExit("results: %s not recorded (make %s, then python -m tools.results "
                         "--update)" % (path.relative_to(ROOT), kind)) from None  # fmt: skip


def update(eval_dir, bench_dir, data=DATA):
    """Record out/eval's and out/bench's results (those present) in data/*.json; the files written."""
    data = pathlib.Path(data)
    data.mkdir(parents=True, exist_ok=True)
    wrote = []
    summary = pathlib.Path(eval_dir) / "summary.json"
    if summary.is_file():
        rec = {"meta": meta(), "results": json.loads(summary.read_text())}
        rec["kidnap"] = json.loads((pathlib.Path(eval_dir) / "kidnap.json").read_text())
        (data / "eval.json").write_text(json.dumps(rec, indent=1, sort_keys=True) + "\n")
        wrote.append(data / "eval.json")
    benches = sorted(pathlib.Path(bench_dir).glob("*.json"))
    if benches:
        path = data / "bench.json"
        rec = json.loads(path.read_text()) if path.is_file() else {"bench": {}}
        for b in benches:
            r = json.loads(b.read_text())
            rec["bench"][b.stem] = {"printed": r.get("printed", ""), "wall_s": r.get("wall_s", 0)}
        rec["meta"] = meta()
        path.write_text(json.dumps(rec, indent=1, sort_keys=True) + "\n")
        wrote.append(path)
    return wrote


def run(check=False, docs=None, data=DATA):
    """Rewrite (or with check, compare) every results block; the problems found."""
    problems, cache = [], {}
    for doc in docs or DOCS:
        text = doc.read_text()

        def fill(m, doc=doc):
            kind, name = m.group(2), m.group(3)
            if (kind, name) not in RENDER:
                problems.append("%s: unknown results block %s:%s" % (doc.name, kind, name))
                return m.group(0)
            if kind not in cache:
                cache[kind] = load(kind, data)
            body = RENDER[(kind, name)](cache[kind]) + "\n"
            if check and body != m.group(4):
                problems.append("%s: block %s:%s differs from docs/results/%s.json (python -m "
                                "tools.results)" % (doc.name, kind, name, kind))  # fmt: skip
            return m.group(1) + body + m.group(5)

        new = BLOCK.sub(fill, text)
        if not check and new != text:
            doc.write_text(new)
            print("results: rewrote %s" % doc.relative_to(ROOT))
    return problems


def main(argv=None):
    ap = argparse.ArgumentParser(prog="python -m tools.results", description=__doc__.split("\n")[0],
                                 epilog="Blocks: " + ", ".join("%s:%s" % k for k in RENDER))  # fmt: skip
    ap.add_argument("--check", action="store_true", help="only compare; exit 1 on a difference")
    ap.add_argument("--update", action="store_true",
                    help="first record out/eval and out/bench in docs/results/")  # fmt: skip
    ap.add_argument("--eval", default=str(ROOT / "out" / "eval"), help="(default: %(default)s)")
    ap.add_argument("--bench", default=str(ROOT / "out" / "bench"), help="(default: %(default)s)")
    args = ap.parse_args(argv)
    if args.update:
        for p in update(args.eval, args.bench):
            print("results: recorded %s" % p.relative_to(ROOT))
    problems = run(check=args.check)
    for p in problems:
        print(p, file=sys.stderr)
    return 1 if problems else 0


if __name__ == "__main__":
    sys.exit(main())
