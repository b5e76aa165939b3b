"""Progress lines with an estimate of the time left, for commands that run longer than a few seconds.

    p = Progress("eval", total=52.0, unit="s simulated")
    p.done(8.0, "thesis_forward")   ->  eval: 8 / 52 s simulated (15 %), 9 s elapsed, about 50 s left

The estimate assumes the rest goes at the average rate so far (work given in any unit: seconds of
scenario, runs, iterations). Lines go to stderr so that stdout keeps the tables (host).
"""

import sys
import time


def time_left(done, total, elapsed):
    """Seconds left at the average rate so far; None before anything is done."""
    if done <= 0 or total <= 0:
        return None
    return max(0.0, elapsed * (total - done) / done)


def clock_text(s):
    """'4.2 s', '42 s', '3 min 05 s', '1 h 02 min'."""
    if s < 10:
        return "%.1f s" % s
    s = int(round(s))
    if s < 60:
        return "%d s" % s
    if s < 3600:
        return "%d min %02d s" % (s // 60, s % 60)
    return "%d h %02d min" % (s // 3600, (s % 3600) // 60)


class Progress:
    """Reports work done out of total; bound: 'at most' when total is an upper limit (iterations)."""

    def __init__(self, label, total, unit="", bound=False, out=None, clock=time.monotonic):
        self.label, self.total, self.unit, self.bound = label, float(total), unit, bound
        self.out = out or sys.stderr
        self.clock = clock
        self.t0 = clock()
        self.count = 0.0

    def eta_text(self, done):
        """'12 s elapsed, about 30 s left' after done units."""
        el = self.clock() - self.t0
        left = time_left(done, self.total, el)
        txt = "%s elapsed" % clock_text(el)
        if left is not None and done < self.total:
            txt += ", %s %s left" % ("at most" if self.bound else "about", clock_text(left))
        return txt

    def line(self, done, note=""):
        """The progress line after done units (pure text)."""
        pct = 100.0 * done / self.total if self.total else 100.0
        unit = " " + self.unit if self.unit else ""
        txt = "%s: %g / %g%s (%.0f %%), %s" % (
            self.label, round(done, 1), round(self.total, 1), unit, pct, self.eta_text(done))  # fmt: skip
        return txt + (("  " + note) if note else "")

    def done(self, amount, note=""):
        """amount more units are done: print the line."""
        self.count += amount
        print(self.line(self.count, note), file=self.out, flush=True)
