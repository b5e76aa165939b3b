"""Progress lines: time left at the average rate so far, units, bounds (CPython)."""

import io

from pi.progress import Progress, clock_text, time_left


class FakeClock:
    def __init__(self):
        self.t = 100.0

    def __call__(self):
        return self.t


def test_time_left_is_the_average_rate_so_far():
    assert time_left(0, 10, 5.0) is None
    assert time_left(2, 10, 4.0) == 16.0
    assert time_left(10, 10, 30.0) == 0.0
    assert [clock_text(s) for s in (4.24, 42, 185, 3725)] == ["4.2 s", "42 s", "3 min 05 s",
                                                            "1 h 02 min"]  # fmt: skip


def test_progress_lines_say_what_is_done_and_what_is_left():
    clock, out = FakeClock(), io.StringIO()
    p = Progress("eval", 40.0, "s simulated", out=out, clock=clock)
    clock.t += 10.0
    p.done(8.0, "thesis_forward")
    clock.t += 10.0
    p.done(12.0)
    lines = out.getvalue().splitlines()
    assert lines[0] == ("eval: 8 / 40 s simulated (20 %), 10 s elapsed, about 40 s left"
                        "  thesis_forward")  # fmt: skip
    assert lines[1] == "eval: 20 / 40 s simulated (50 %), 20 s elapsed, about 20 s left"
    p.done(20.0)
    assert out.getvalue().splitlines()[2] == "eval: 40 / 40 s simulated (100 %), 20 s elapsed"
    b = Progress("tune", 100, "evaluations", bound=True, clock=clock)
    clock.t += 5.0
    assert b.eta_text(50) == "5.0 s elapsed, at most 5.0 s left"
