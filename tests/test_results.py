"""The recorded figures (docs/results/*.json) are what the docs show and what the code still gives.

docs/results.md's and README.md's tables are generated from the recordings (tools/results.py); here
every shipped scenario that `make test` plays whole anyway (tests/conftest.py's shared runs) is
compared with its recorded row, so a change that moves a figure fails until the figures are recorded
again (`make eval`, `python -m tools.results --update`).
"""

import json

import pytest

from sim import scenario
from tools import results

# Played whole by make test (tests/test_sim.py, test_match_full.py, test_motion_sim.py share them);
# motion_give_way's figures are held by tests/test_give_way_sim.py on its own run.
RECHECKED = [n for n in scenario.names() if n != "motion_give_way"]
METRICS = ("pos_rmse_mm", "pos_max_mm", "final_pos_err_mm", "stop_err_mm", "yaw_rmse_deg")


def _close(a, b, rel=0.05, floor=0.3):
    """Seeded lockstep runs repeat on one machine; another CPU may round the odd pixel otherwise."""
    if a is None or b is None:
        return a is None and b is None
    return abs(a - b) <= rel * abs(b) + floor


def test_every_results_block_matches_the_recorded_figures():
    assert results.run(check=True) == []


def test_the_check_finds_a_stale_block_and_an_unknown_one(tmp_path):
    data = tmp_path / "results"
    data.mkdir()
    rec = {"meta": {}, "kidnap": {"jump_mm": 1000.0, "tol_mm": 30.0, "recovery_s": {"ekf": [0.5]}},
           "results": []}  # fmt: skip
    (data / "eval.json").write_text(json.dumps(rec))
    doc = tmp_path / "x.md"
    doc.write_text("<!-- results eval:kidnap -->\n| stale |\n<!-- end results -->\n"
                   "<!-- results eval:nope -->\n<!-- end results -->\n")  # fmt: skip
    problems = results.run(check=True, docs=[doc], data=data)
    assert any("eval:kidnap differs" in p for p in problems), problems
    assert any("unknown results block eval:nope" in p for p in problems), problems
    assert results.run(docs=[doc], data=data) == [p for p in problems if "unknown" in p]
    assert "| ekf | 0.50 |" in doc.read_text()  # rewritten from the recording
    assert results.run(check=True, docs=[doc], data=data) == [p for p in problems if "unknown" in p]


def test_a_merge_replaces_the_rows_of_its_scenarios_and_keeps_the_rest(tmp_path):
    data, out = tmp_path / "results", tmp_path / "eval"
    data.mkdir()
    out.mkdir()
    kid = {"jump_mm": 1000.0, "tol_mm": 30.0, "recovery_s": {"ekf": [0.5]}}
    old = {"meta": {"commit": "old"}, "kidnap": kid,
           "results": [{"scenario": "a", "v": 1}, {"scenario": "b", "v": 2}]}  # fmt: skip
    (data / "eval.json").write_text(json.dumps(old))
    (out / "summary.json").write_text(
        json.dumps([{"scenario": "b", "v": 3}, {"scenario": "c", "v": 4}])
    )
    (out / "meta.json").write_text(json.dumps({"commit": "new"}))
    results.update(out, tmp_path / "no-bench", data=data, merge=True)
    rec = json.loads((data / "eval.json").read_text())
    assert rec["meta"] == {"commit": "old"} and rec["kidnap"] == kid
    assert [(r["scenario"], r["v"], r.get("meta")) for r in rec["results"]] == [
        ("a", 1, None),
        ("b", 3, {"commit": "new"}),
        ("c", 4, {"commit": "new"}),
    ]


@pytest.mark.slow
@pytest.mark.parametrize("name", RECHECKED)
def test_the_code_still_gives_the_recorded_figures(name, shipped_run):
    rec = {r["scenario"]: r for r in results.load("eval")["results"]}
    assert name in rec, "%s has no recorded row: make eval, then python -m tools.results --update"
    old, new = rec[name], shipped_run(name)
    stale = []
    for est, m in old["estimators"].items():
        for k in METRICS:
            if not _close(new["estimators"][est][k], m[k]):
                stale.append("%s %s %s: recorded %s, now %s" % (name, est, k, m[k],
                                                                new["estimators"][est][k]))  # fmt: skip
    if not _close(new["camera"]["flip_rate"], old["camera"]["flip_rate"], rel=0.0, floor=0.002):
        stale.append("%s camera flip rate: recorded %s, now %s" % (
            name, old["camera"]["flip_rate"], new["camera"]["flip_rate"]))  # fmt: skip
    if not _close(new["camera"]["poses"], old["camera"]["poses"], rel=0.02, floor=1):
        stale.append("%s camera poses: recorded %s, now %s" % (name, old["camera"]["poses"],
                                                               new["camera"]["poses"]))  # fmt: skip
    for i, (a, b) in enumerate(zip(old.get("motion", {}).get("targets", []),
                                   new.get("motion", {}).get("targets", []))):  # fmt: skip
        if a["outcome"] != b["outcome"] or not _close(b["final_err_mm"], a["final_err_mm"]):
            stale.append("%s target %d: recorded %s %s mm, now %s %s mm" % (
                name, i, a["outcome"], a["final_err_mm"], b["outcome"], b["final_err_mm"]))  # fmt: skip
    # The events' recovery (README's kidnap row: its time and the worst error meanwhile).
    old_ev, new_ev = old.get("events") or [], new.get("events") or []
    if [e["kind"] for e in old_ev] != [e["kind"] for e in new_ev]:
        stale.append("%s events: recorded %s, now %s" % (
            name, [e["kind"] for e in old_ev], [e["kind"] for e in new_ev]))  # fmt: skip
    for a, b in zip(old_ev, new_ev):
        if not (_close(b["recovered_s"], a["recovered_s"], floor=0.05)
                and _close(b["max_err_mm"], a["max_err_mm"])):  # fmt: skip
            stale.append("%s %s: recorded back in %s s (worst %s mm), now %s s (%s mm)" % (
                name, a["kind"], a["recovered_s"], a["max_err_mm"], b["recovered_s"],
                b["max_err_mm"]))  # fmt: skip
    assert not stale, "\n".join(stale) + "\n(make eval, then python -m tools.results --update)"


def test_every_recorded_scenario_keeps_the_estimators_promises():
    """docs/estimators.md: on every shipped scenario the UKF is within 10 % of the EKF's position
    RMSE and the particle filter within 2x (or 3 mm); the recording is the code's (checked above).
    The odometry scenarios are not held to it: with the camera off for 100 s the PF's heading (the
    IMU's yaw and each particle's offset) is not yet corrected by the wheels as the EKF's is."""
    shipped = set(scenario.names())
    broken = []
    for r in (r for r in results.load("eval")["results"] if r["scenario"] in shipped):
        est = r["estimators"]
        ekf = est["ekf"]["pos_rmse_mm"]
        if est["ukf"]["pos_rmse_mm"] > 1.1 * ekf + 0.05:  # the table's rounding
            broken.append("%s ukf %s vs ekf %s" % (r["scenario"], est["ukf"]["pos_rmse_mm"], ekf))
        if est["pf"]["pos_rmse_mm"] > max(2.0 * ekf, ekf + 3.0) + 0.05:
            broken.append("%s pf %s vs ekf %s" % (r["scenario"], est["pf"]["pos_rmse_mm"], ekf))
    assert not broken, broken
