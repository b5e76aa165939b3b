"""Every shipped match played whole, 100 s each (lockstep, seeded; slow). The matches are split
over this file and tests/test_match_full_odd.py so that `make test`'s workers (one file each) play
two at a time beside the rest."""

import pytest

from sim import scenario

MATCHES = [n for n in scenario.names() if n.startswith("match_")]


def check_match(name, tmp_path):
    """Play match `name` whole; no opponent taken for ours, every event recovered within 2 s."""
    from sim.__main__ import run_one

    r = run_one(scenario.load(name), "lockstep", str(tmp_path), progress=None)
    assert r["opponents"]["mistaken_for_ours"] == 0
    # Every event is recovered from within 2 s (the kidnap: 0.47 s; it took 3.4 s while the
    # re-initialised filter kept the bias it had learnt from the carry).
    for e in r.get("events", []):
        assert e["recovered_s"] is not None and e["recovered_s"] <= 2.0, e


@pytest.mark.slow
@pytest.mark.parametrize("name", MATCHES[0::2])
def test_every_match_runs_without_taking_an_opponent_for_ours(name, tmp_path):
    check_match(name, tmp_path)
