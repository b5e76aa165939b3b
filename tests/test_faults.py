"""The fault campaign's deterministic cases (tools/faults.py) against the real supervisor (CPython).

Each case runs the real supervisor on pseudo-terminals with fake boards, real UDP and TCP, and
asserts a property (refused, fused, answered, flagged), never a duration. The timed figures
(floods, burst gaps, latency) are in bench/supervisor_bench.py.
"""

import pytest

from tools import faults


@pytest.mark.parametrize("name", [c[0] for c in faults.CASES])
def test_fault_case(name):
    ok, observed = faults.run_case(name)
    assert ok, observed
