"""The figures in docs/results.md and README.md, generated from recorded runs (host).

`make eval` and `make bench` write their results to out/; `--update` records them in
docs/results/*.json (with the commit, date and machine they came from) and rewrites every block.
A doc holds a block per table, between two lines, and this tool rewrites what is inside:

    <!-- results eval:filters -->
    <!-- end results -->

python -m tools.results             rewrite every block from docs/results/*.json
python -m tools.results --update    first record out/eval and out/bench (what is there) in docs/results/
python -m tools.results --update --merge   only replace (or add) the rows of the scenarios in out/eval
python -m tools.results --check     exit 1 naming each block that differs from the recorded figures

So a figure in the docs is always the recorded run's; tests/test_results.py re-runs some of the
recorded scenarios and checks that the code still gives them.
"""

import argparse
import json
import math
import pathlib
import re
import sys

from sim.metrics import RECOVERED_MM
from sim.report import run_meta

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
    """Scenario x estimator position RMSE, then the default filter's other figures, per scenario."""
    names = list(rec["results"][0]["estimators"]) if rec["results"] else []
    rows = [[r["scenario"]] + [_f(r["estimators"][n]["pos_rmse_mm"]) for n in names]
            for r in rec["results"]]  # fmt: skip
    first = _md(["scenario: pos RMSE mm"] + names, rows)
    rows = []
    for r in rec["results"]:
        m, cpu = r["estimators"][names[0]], r.get("cpu_us_per_imu", {})
        rows.append([r["scenario"], _f(m["pos_max_mm"]), _f(m["final_pos_err_mm"]),
                     _f(m["stop_err_mm"]), _f(m["yaw_rmse_deg"]), _f(cpu.get(names[0]), "%.0f"),
                     " / ".join(_f(cpu.get(n), "%.0f") for n in names[1:])])  # fmt: skip
    head = ["scenario: %s" % names[0], "pos max mm", "final mm", "0.5 s after stops mm",
            "yaw RMSE deg", "CPU us / IMU sample", "the others' (%s)" % ", ".join(names[1:])]  # fmt: skip
    return first + "\n\n" + _md(head, rows) + "\n\nFrom " + _source(rec, "python -m sim eval") + "."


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
            outcome = m["outcome"] if m["outcome"] != "failed" else "failed: %s" % m.get("why")
            rows.append([r["scenario"], "%d %s" % (i, m["kind"]),
                         "%.0f, %.0f, %.0f" % (tg["x"], tg["y"], tg["theta_deg"]), outcome,
                         _f(m.get("final_err_mm")), _f(m.get("final_yaw_err_deg"), "%.2f"),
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


EVENT_KEYS = ("recovered_s", "max_err_mm", "camera_moved_seen_s", "camera_replaced_s")
SKIP = (".poses", ".per_opponent", "safety.refused", "safety.requests")


def eval_match(rec):
    """The metrics of the scenarios with opponents, events, e-stops or a match clock."""
    rows = []
    for r in rec["results"]:
        for key in MATCH_KEYS:
            if not r.get(key):
                continue
            if key == "events":
                for e in r["events"]:
                    rows.append([r["scenario"], "%s at %.1f s" % (e["kind"], e["t"]), ", ".join(
                        "%s %s" % (k, _f(e[k], "%.3g")) for k in EVENT_KEYS if k in e)])  # fmt: skip
                continue
            out = {}
            _flat(key, r[key], out)
            rows += [[r["scenario"], k, v] for k, v in out.items() if not any(x in k for x in SKIP)]
    return _md(["scenario", "metric", "value"], rows) if rows else "(no such scenario recorded)"


def eval_kidnap(rec):
    """Recovery from a 1 m carry while standing, every estimator and seed."""
    k = rec["kidnap"]
    seeds = k.get("seeds") or list(range(1, 1 + len(next(iter(k["recovery_s"].values())))))
    rows = [[name] + ["never" if t is None else "%.2f" % t for t in ts]
            for name, ts in k["recovery_s"].items()]  # fmt: skip
    head = ["estimator"] + ["seed %d: recovered after s" % s for s in seeds]
    return _md(head, rows) + "\n\nCarried %.0f mm; recovered once the error stays below %.0f mm." % (
        k["jump_mm"], k["tol_mm"])  # fmt: skip


ODOMETRY = (  # (what, scenario prefix, the figure) of the odometry table, one row each
    ("camera blind 1.5 s and 3 s while driving: RMSE", "camera_blackout", "rmse"),
    ("100 s match, the camera off after 1 s: error at the end", "match_camera_off", "final"),
    ("shoved 80 mm in 0.5 s: back under %.0f mm after, worst error" % RECOVERED_MM, "push", "push"),
)


def _odometry_cell(r, figure):
    if r is None:
        return "-"
    m = r["estimators"]["ekf"]
    if figure == "rmse":
        return _f(m["pos_rmse_mm"]) + " mm"
    if figure == "final":
        return _f(m["final_pos_err_mm"], "%.0f") + " mm"
    ev = [e for e in r.get("events") or [] if e["kind"] == "push"]
    if not ev:
        return "-"
    return "%s s, %s mm" % (_f(ev[0]["recovered_s"], "%.2f"), _f(ev[0]["max_err_mm"]))


def eval_odometry(rec):
    """The default filter with each kind of encoders (sim/scenarios/odometry/), and without."""
    by = {r["scenario"]: r for r in rec["results"]}
    rows = [[what, _odometry_cell(by.get(prefix), figure),
             _odometry_cell(by.get(prefix + "_wheels"), figure),
             _odometry_cell(by.get(prefix + "_tracking"), figure)]
            for what, prefix, figure in ODOMETRY]  # fmt: skip
    head = ["ekf", "without odometry", "drive-wheel encoders", "tracking wheels"]
    metas = [by[n]["meta"] for n in by if "meta" in by[n] and n.endswith(("_wheels", "_tracking"))]
    src = _source({"meta": metas[0]} if metas else rec, "python -m sim eval")
    return (
        _md(head, rows) + "\n\nLockstep, seeded; without odometry: the shipped `camera_blackout` "
        "(the same path). From %s." % src
    )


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


def _motion_row(rec):
    """README's motion figures over every goto and path of the motion scenarios."""
    seen, blind = [], []
    for r in rec["results"]:
        for m in (r.get("motion") or {}).get("targets", []):
            if r.get("opponents"):
                continue  # giving way takes the time it takes: its own row
            (blind if r["scenario"] == "motion_blind" else seen).append(m)
    if not seen:
        return "-"
    n = len(seen)
    ok = lambda f: sum(1 for m in seen if m["outcome"] == "arrived" and f(m))  # noqa: E731
    worst = lambda k: max(m[k] for m in seen if m[k] is not None)  # noqa: E731
    ratio = [m["time_s"] / m["profile_time_s"] for m in seen if m["time_s"] and m["profile_time_s"]]
    return ("%d of %d camera-seen targets <= 3 mm (%.1f at worst), %d of %d within 0.5 deg (%.2f), "
            "%d of %d within 1.15x their profile time (%.2f at worst); %s mm with the camera blind "
            "for the last second; overshoot <= %.1f mm" % (
                ok(lambda m: m["final_err_mm"] <= 3.0), n, worst("final_err_mm"),
                ok(lambda m: m["final_yaw_err_deg"] <= 0.5), n, worst("final_yaw_err_deg"),
                ok(lambda m: m["time_s"] <= 1.15 * m["profile_time_s"]), n, max(ratio),
                " / ".join("%.1f" % m["final_err_mm"] for m in blind) or "-",
                worst("overshoot_mm")))  # fmt: skip


def _kidnap_row(rec):
    """README's mid-match kidnap: recovery of the match scenarios' carries (sim.metrics)."""
    ev = [e for r in rec["results"] for e in r.get("events") or [] if e["kind"] == "kidnap"]
    if not ev:
        return "-"
    return "back within %.0f mm of the truth %s s after the carry (worst %.0f mm meanwhile)" % (
        RECOVERED_MM, " / ".join(_f(e["recovered_s"], "%.2f") for e in ev),
        max(e["max_err_mm"] for e in ev))  # fmt: skip


def _give_way_row(rec):
    """README's give-way figures: the scenarios whose opponents cross our way (sim.metrics)."""
    rows = [r for r in rec["results"] if (r.get("opponents") or {}).get("min_clearance_mm")
            is not None and r.get("motion")]  # fmt: skip
    if not rows:
        return "-"
    parts = []
    for r in rows:
        o, tg = r["opponents"], r["motion"]["targets"]
        arrived = [m for m in tg if m["outcome"] == "arrived"]
        parts.append("%s: %d contacts, closest footprints %.0f mm, %d of %d targets reached (%s mm)"
                     % (r["scenario"], o["contacts"], o["min_clearance_mm"], len(arrived), len(tg),
                        " / ".join("%.1f" % m["final_err_mm"] for m in arrived) or "-"))  # fmt: skip
    return "; ".join(parts)


def _vision_row(bench):
    """README's detection figures from the vision bench (vision_server/bench.py's result)."""
    v = bench.get("vision")
    try:
        rr = v["real"]["frames"]
        speed = sum(x["plain_ms"] for x in rr) / sum(x["ours_ms"] for x in rr)
        missed = sum(len(x["missed"]) for x in rr)
        found = sum(len(x["plain_ids"]) for x in rr)
        parts = ["%.2fx the plain ArUco detector on %d real table photos, %d of %d markers missed"
                 % (speed, len(rr), missed, found)]  # fmt: skip
        cp = v["real"].get("copies")
        if cp:
            parts[0] += ", %d of %d on %d moved and rescaled copies" % (
                len(cp["missed"]), cp["plain_markers"], cp["copies"])  # fmt: skip
        for size in ("1280x720", "1920x1080"):
            plain = v[size + "_plain_default"]["median_ms"]
            parts.append("rendered %s: tracking %.1f ms median (%.1fx plain), full frame %.1f ms "
                         "(%.1fx)" % (size, v[size + "_tracking"]["median_ms"],
                                      plain / v[size + "_tracking"]["median_ms"],
                                      v[size + "_full"]["median_ms"],
                                      plain / v[size + "_full"]["median_ms"]))  # fmt: skip
        return "; ".join(parts)
    except (KeyError, TypeError, ZeroDivisionError):
        return "-"


def readme_measured(recs):
    """README's table of headline figures, each with the command that gives it."""
    ev, be = recs["eval"], recs["bench"]
    (e0, e1), (v0, v1), (t0, t1) = _headline(ev)
    rows = [
        ["filter on the thesis' paths (lockstep sim)",
         "%.1f-%.1f mm RMSE; the thesis' filter %.0f-%.0f, the late camera alone %.0f-%.0f"
         % (e0, e1, t0, t1, v0, v1), "`make eval`"],
        ["robot carried by hand mid-match (kidnap)", _kidnap_row(ev), "`make eval`"],
        ["goto / path on the fused pose (lockstep)", _motion_row(ev), "`make eval`"],
        ["goto and path giving way to opponents crossing their way (lockstep, true poses)",
         _give_way_row(ev), "`make eval`"],
        ["marker detection", _vision_row(be["bench"]), "`python -m tools.bench --only vision`"],
    ]  # fmt: skip
    return _md(["what", "figure", "command"], rows) + (
        "\n\nRecorded: %s; %s."  # the table's one bench figure is the vision section's, its own run
        % (
            _source(ev, "make eval"),
            _source(be["bench"].get("vision", be), "python -m tools.bench --only vision"),
        )  # fmt: skip
    )


def bench_section(name):
    def render(recs):
        rec = recs["bench"]
        b = rec["bench"].get(name)
        if b is None:
            return "(no `%s` bench recorded: `python -m tools.bench --only %s`, then --update)" % (
                name, name)  # fmt: skip
        text = b.get("printed", "").strip("\n")
        # Each section's own run (a partial update re-measures only some), else the recording's.
        src = {"meta": b.get("meta") or rec.get("meta", {})}
        return "```\n%s\n```\n\nFrom %s; %.0f s." % (
            text, _source(src, "python -m tools.bench --only %s" % name), b.get("wall_s", 0))  # fmt: skip

    return render


RENDER = {
    ("eval", "filters"): lambda recs: eval_filters(recs["eval"]),
    ("eval", "camera"): lambda recs: eval_camera(recs["eval"]),
    ("eval", "motion"): lambda recs: eval_motion(recs["eval"]),
    ("eval", "match"): lambda recs: eval_match(recs["eval"]),
    ("eval", "kidnap"): lambda recs: eval_kidnap(recs["eval"]),
    ("eval", "headline"): lambda recs: eval_headline(recs["eval"]),
    ("eval", "odometry"): lambda recs: eval_odometry(recs["eval"]),
}
RENDER[("readme", "measured")] = readme_measured
for _n in ("protocol", "imu", "filter", "vision", "supervisor"):
    RENDER[("bench", _n)] = bench_section(_n)


def load(kind, data=DATA):
    path = pathlib.Path(data) / (kind + ".json")
    try:
        return json.loads(path.read_text())
    except FileNotFoundError:
        raise SystemExit("results: %s not recorded (make %s, then python -m tools.results "
                         "--update)" % (path, kind)) from None  # fmt: skip


class Recordings(dict):
    """recs["eval"], recs["bench"]: each recording read when first asked for."""

    def __init__(self, data=DATA):
        super().__init__()
        self.data = data

    def __missing__(self, kind):
        self[kind] = load(kind, self.data)
        return self[kind]


def merge_rows(rec, rows, meta):
    """rec's results with rows (each stamped with meta: the run it came from) in place of the
    recorded rows of the same scenarios, or after them; the rest of rec kept."""
    new = {r["scenario"]: dict(r, meta=meta) for r in rows}
    out = [new.pop(r["scenario"], r) for r in rec["results"]]
    return dict(rec, results=out + [new[r["scenario"]] for r in rows if r["scenario"] in new])


def update(eval_dir, bench_dir, data=DATA, merge=False):
    """Record out/eval's and out/bench's results (those present) in data/*.json; the files written.
    merge: eval's rows replace the recorded rows of their scenarios (`sim eval --scenarios`), the
    other rows, the kidnap table and the recording's meta stay."""
    data = pathlib.Path(data)
    data.mkdir(parents=True, exist_ok=True)
    wrote = []
    summary = pathlib.Path(eval_dir) / "summary.json"
    if summary.is_file():
        meta_file = pathlib.Path(eval_dir) / "meta.json"
        meta = json.loads(meta_file.read_text()) if meta_file.is_file() else run_meta()
        rows = json.loads(summary.read_text())
        if merge:
            rec = merge_rows(load("eval", data), rows, meta)
        else:
            rec = {"meta": meta, "results": rows}
            rec["kidnap"] = json.loads((pathlib.Path(eval_dir) / "kidnap.json").read_text())
        (data / "eval.json").write_text(json.dumps(rec, indent=1) + "\n")
        wrote.append(data / "eval.json")
    benches = sorted(pathlib.Path(bench_dir).glob("*.json"))
    if benches:
        path = data / "bench.json"
        rec = json.loads(path.read_text()) if path.is_file() else {"bench": {}}
        for b in benches:
            r = json.loads(b.read_text())
            rec["bench"][b.stem] = r
        metas = [rec["bench"][b.stem].get("meta") for b in benches]
        rec["meta"] = next((m for m in metas if m), None) or run_meta()
        path.write_text(json.dumps(rec, indent=1) + "\n")
        wrote.append(path)
    return wrote


def run(check=False, docs=None, data=DATA):
    """Rewrite (or with check, compare) every results block; the problems found."""
    problems, recs = [], Recordings(data)
    for doc in docs or DOCS:
        text = doc.read_text()

        def fill(m, doc=doc):
            kind, name = m.group(2), m.group(3)
            if (kind, name) not in RENDER:
                problems.append("%s: unknown results block %s:%s" % (doc.name, kind, name))
                return m.group(0)
            body = RENDER[(kind, name)](recs) + "\n"
            if check and body != m.group(4):
                problems.append("%s: block %s:%s differs from docs/results/%s.json (python -m "
                                "tools.results)" % (doc.name, kind, name, kind))  # fmt: skip
            return m.group(1) + body + m.group(5)

        new = BLOCK.sub(fill, text)
        if not check and new != text:
            doc.write_text(new)
            print("results: rewrote %s" % doc)
    return problems


def main(argv=None):
    ap = argparse.ArgumentParser(prog="python -m tools.results", description=__doc__.split("\n")[0],
                                 epilog="Blocks: " + ", ".join("%s:%s" % k for k in RENDER))  # fmt: skip
    ap.add_argument("--check", action="store_true", help="only compare; exit 1 on a difference")
    ap.add_argument("--update", action="store_true",
                    help="first record out/eval and out/bench in docs/results/")  # fmt: skip
    ap.add_argument("--merge", action="store_true",
                    help="with --update: out/eval's rows replace those of their scenarios only "
                    "(after `python -m sim eval --scenarios A,B`)")  # fmt: skip
    ap.add_argument("--eval", default=str(ROOT / "out" / "eval"), help="(default: %(default)s)")
    ap.add_argument("--bench", default=str(ROOT / "out" / "bench"), help="(default: %(default)s)")
    args = ap.parse_args(argv)
    if args.update:
        for p in update(args.eval, args.bench, merge=args.merge):
            print("results: recorded %s" % p)
    problems = run(check=args.check)
    for p in problems:
        print(p, file=sys.stderr)
    return 1 if problems else 0


if __name__ == "__main__":
    sys.exit(main())
