"""The other half of tests/test_match_full.py's matches (a file of its own: its own worker)."""

import pytest

from tests.test_match_full import MATCHES, check_match


@pytest.mark.slow
@pytest.mark.parametrize("name", MATCHES[1::2])
def test_every_other_match_runs_without_taking_an_opponent_for_ours(name, tmp_path):
    check_match(name, tmp_path)
