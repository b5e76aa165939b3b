"""Every shipped match played whole, 100 s each (lockstep, seeded; slow; the runs are shared with
tests/test_sim.py and tests/test_results.py, whichever asks first plays them)."""

import pytest

from sim import scenario

# The other way round from tests/test_sim.py's order, so two workers play one each.
MATCHES = sorted((n for n in scenario.names() if n.startswith("match_")), reverse=True)


@pytest.mark.slow
@pytest.mark.parametrize("name", MATCHES)
def test_every_match_runs_without_taking_an_opponent_for_ours(name, shipped_run):
    """Match `name` whole: no opponent taken for ours, every event recovered within 2 s."""
    r = shipped_run(name)
    assert r["opponents"]["mistaken_for_ours"] == 0
    # Every event is recovered from within 2 s (the kidnap: 0.47 s; it took 3.4 s while the
    # re-initialised filter kept the bias it had learnt from the carry).
    for e in r.get("events", []):
        assert e["recovered_s"] is not None and e["recovered_s"] <= 2.0, e
