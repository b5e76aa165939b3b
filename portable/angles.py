"""Angles, written once for both runtimes and for numpy arrays (MicroPython and CPython)."""

import math

_TWO_PI = 2.0 * math.pi


def wrap(a):
    """Angle a (rad; a float or a numpy array) in [-pi, pi)."""
    return (a + math.pi) % _TWO_PI - math.pi


def wrap_deg(a):
    """Angle a (deg; a float or a numpy array) in [-180, 180)."""
    return (a + 180.0) % 360.0 - 180.0
