"""The one angle wrap (portable/angles.py): every host and board module wraps with it. Runs under
pytest and MicroPython."""

import math

from portable.angles import wrap, wrap_deg


def test_wrap_lands_in_minus_pi_to_pi_and_keeps_the_direction():
    for a in (0.0, 0.5, -0.5, 3.0, -3.0, 3.2, -3.2, 7.0, -7.0, 100.0, -100.0):
        w = wrap(a)
        assert -math.pi <= w < math.pi, (a, w)
        k = (a - w) / (2 * math.pi)
        assert abs(k - round(k)) < 1e-9, (a, w)  # a whole number of turns away
    assert abs(wrap(math.pi) + math.pi) < 1e-12  # +pi is the same heading as -pi: [-pi, pi)
    assert abs(wrap(math.radians(179.0) - math.radians(-179.0)) - math.radians(-2.0)) < 1e-12


def test_wrap_deg_lands_in_minus_180_to_180():
    for a, want in ((0.0, 0.0), (180.0, -180.0), (-180.0, -180.0), (190.0, -170.0), (-190.0, 170.0),
                    (720.0, 0.0), (359.0, -1.0)):  # fmt: skip
        assert abs(wrap_deg(a) - want) < 1e-9, (a, wrap_deg(a))
