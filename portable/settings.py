"""Settings with units and bounds, validated once at start (runs on MicroPython and CPython).

A table is a tuple of (name, default, lo, hi, unit, doc). Numbers are checked against [lo, hi];
a setting whose default is an integer takes integers only (a float default takes either);
entries with lo None are checked only for type (pins, choices given in doc; a bool default takes
true/false only).
"""

import math


class SettingsError(ValueError):
    """A bad setting; the message names the key and the allowed range."""


class Settings:
    """Attribute access to validated values: Settings(TABLE, {"loop_hz": 200}).loop_hz."""

    def __init__(self, table, overrides=None):
        known = {}
        for name, default, lo, hi, unit, _doc in table:
            known[name] = (lo, hi, unit, default)
            setattr(self, name, default)
        for name in overrides or {}:
            if name not in known:
                raise SettingsError(
                    "unknown setting %r (known: %s)" % (name, ", ".join(sorted(known)))
                )
            setattr(self, name, overrides[name])
        for name in known:
            lo, hi, unit, default = known[name]
            _check(name, getattr(self, name), lo, hi, unit, default)
        self._table = table

    def describe(self):
        """Lines 'name = value unit  [lo, hi]  doc' for a README or a REPL."""
        out = []
        for name, _d, lo, hi, unit, doc in self._table:
            rng = "" if lo is None else "  [%s, %s]" % (lo, hi)
            out.append("%s = %r %s%s  %s" % (name, getattr(self, name), unit, rng, doc))
        return out


def _check(name, value, lo, hi, unit, default):
    if lo is None:
        if isinstance(default, bool) and not isinstance(value, bool):
            raise SettingsError("setting %s must be true or false" % name)
        if default is not None and value is not None and type(value) is not type(default):
            if not (isinstance(default, (tuple, list)) and isinstance(value, (tuple, list))):
                raise SettingsError("setting %s must be like %r" % (name, default))
        return
    if not isinstance(value, (int, float)) or isinstance(value, bool):
        raise SettingsError("setting %s must be a number in [%s, %s] %s" % (name, lo, hi, unit))
    if isinstance(default, int) and not isinstance(value, int):
        raise SettingsError("setting %s must be an integer in [%s, %s] %s" % (name, lo, hi, unit))
    if isinstance(value, float) and (math.isnan(value) or math.isinf(value)):
        raise SettingsError("setting %s is not finite" % name)
    if value < lo or value > hi:
        raise SettingsError("setting %s = %r %s is outside [%s, %s]" % (name, value, unit, lo, hi))


def read_overrides(path):
    """Settings overrides from a JSON file: {} if there is none; ValueError if it is unreadable."""
    import json

    try:
        f = open(path)
    except OSError:
        return {}
    try:
        data = json.load(f)
    except ValueError:
        raise ValueError("%s is not valid JSON" % path) from None
    finally:
        f.close()
    if not isinstance(data, dict):
        raise ValueError("%s must hold one JSON object" % path)
    return data


def boot_pins(table, overrides, keys):
    """Every pin number under keys (ints or nested lists of them), from overrides() if that works,
    else from the table's defaults: what boot.py drives low before anything else can fail."""
    values = {}
    for row in table:
        values[row[0]] = row[1]
    defaults = _flat([values[k] for k in keys])
    try:
        values.update(overrides())
        return _flat([values[k] for k in keys])
    except Exception:  # noqa: BLE001 - boot must reach a safe state whatever the file holds
        return defaults


def _flat(v):
    if isinstance(v, (list, tuple)):
        out = []
        for x in v:
            out.extend(_flat(x))
        return out
    return [int(v)]


# The safety inputs every board may have (appended to each board's TABLE): a team's own e-stop
# button beside the mandatory power cut, and the start cord. Pin -1: not wired (nothing changes).
# fmt: off
SAFETY_INPUTS = (
    ("estop_pin", -1, -1, 39, "GPIO", "the team's e-stop button input; -1: none"),
    ("estop_pull", "up", None, None, "", "'up', 'down' or 'none': the input's pull resistor"),
    ("estop_active", 1, 0, 1, "level", "level while pressed (NC to ground, pull-up: 1; a cut wire latches)"),
    ("estop_debounce_ms", 5, 0, 1000, "ms", "pressed this long before the board latches"),
    ("cord_pin", -1, -1, 39, "GPIO", "start cord input; -1: none (this board keeps no match clock)"),
    ("cord_pull", "up", None, None, "", "'up', 'down' or 'none': the input's pull resistor"),
    ("cord_active", 1, 0, 1, "level", "level once the cord is pulled (cord to ground, pull-up: 1)"),
    ("cord_debounce_ms", 20, 0, 1000, "ms", "pulled (or put back) this long before it counts"),
)
# fmt: on


def check_safety_inputs(s, used):
    """SettingsError if a safety input's pull is unknown or its pin is one of used (other outputs)."""
    for name in ("estop", "cord"):
        pull = getattr(s, name + "_pull")
        if pull not in ("up", "down", "none"):
            raise SettingsError("setting %s_pull must be 'up', 'down' or 'none'" % name)
        pin = getattr(s, name + "_pin")
        if pin >= 0 and pin in used:
            raise SettingsError(
                "setting %s_pin = %d is already used by another setting" % (name, pin)
            )
    if s.estop_pin >= 0 and s.estop_pin == s.cord_pin:
        raise SettingsError("settings estop_pin and cord_pin must differ")
