"""The motion ops of the robot-program API, parsed and checked (pure: request dict -> goal or error).

    {"op": "goto", "x": mm, "y": mm, "theta": rad, "v_max": mm/s, "w_max": rad/s, "a_max": mm/s^2,
     "alpha_max": rad/s^2, "timeout": s}                   (limits and timeout optional)
    {"op": "path", "waypoints": [{"x": mm, "y": mm, "theta": rad, "v_max": mm/s}, ...], ...limits}
    {"op": "cancel"}

A goal is {"kind": "goto" | "path", "waypoints": [(x, y, theta, v_max or None), ...],
"limits": {name: value}, "timeout": s or None}, the input of pi.motion.Controller.start.
"""

import math

LIMITS = {"v_max": "mm/s", "w_max": "rad/s", "a_max": "mm/s^2", "alpha_max": "rad/s^2"}
WAYPOINT_KEYS = ("x", "y", "theta", "v_max")
GOTO_KEYS = ("op", "x", "y", "theta", "timeout") + tuple(LIMITS)
PATH_KEYS = ("op", "waypoints", "timeout") + tuple(LIMITS)


class MotionRequestError(ValueError):
    """A motion request that cannot be honoured; the message says which key and why."""


def _num(d, key, where, default=None, required=True):
    v = d.get(key, default)
    if v is None:
        if required:
            raise MotionRequestError("%smissing %r" % (where, key))
        return None
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
        raise MotionRequestError("%s%r must be a finite number" % (where, key))
    return float(v)


def _positive(d, key, where, unit):
    v = _num(d, key, where, required=False)
    if v is not None and v <= 0:
        raise MotionRequestError("%s%r must be > 0 %s" % (where, key, unit))
    return v


def _unknown(d, known, where):
    extra = sorted(str(k) for k in d if k not in known)
    if extra:
        raise MotionRequestError(
            "%sunknown key%s %s (known: %s)"
            % (where, "s" if len(extra) > 1 else "", ", ".join(extra), ", ".join(known))
        )


def _waypoint(d, ms, where):
    x, y = _num(d, "x", where), _num(d, "y", where)
    theta = _num(d, "theta", where)
    m = ms.margin_mm
    if not (m <= x <= ms.table_x - m and m <= y <= ms.table_y - m):
        raise MotionRequestError(
            "%s(%.0f, %.0f) mm is outside the table less the robot's margin: x in [%.0f, %.0f],"
            " y in [%.0f, %.0f] mm" % (where, x, y, m, ms.table_x - m, m, ms.table_y - m)
        )
    return x, y, theta, _positive(d, "v_max", where, "mm/s")


def _common(req):
    limits = {}
    for k, unit in LIMITS.items():
        v = _positive(req, k, "", unit)
        if v is not None:
            limits[k] = v
    return limits, _positive(req, "timeout", "", "s")


def parse(req, ms):
    """Goal dict of a goto or path request; MotionRequestError with a clear message if bad.

    ms: pi.settings.motion_settings() (table size, margin, most waypoints)."""
    op = req.get("op")
    if op == "goto":
        _unknown(req, GOTO_KEYS, "")
        limits, timeout = _common(req)
        return {"kind": "goto", "waypoints": [_waypoint(req, ms, "")], "limits": limits,
                "timeout": timeout}  # fmt: skip
    if op == "path":
        _unknown(req, PATH_KEYS, "")
        wps = req.get("waypoints")
        if not isinstance(wps, list) or not wps:
            raise MotionRequestError("'waypoints' must be a non-empty list of {x, y, theta}")
        if len(wps) > ms.max_waypoints:
            raise MotionRequestError("at most %d waypoints (got %d)" % (ms.max_waypoints, len(wps)))
        out = []
        for i, w in enumerate(wps):
            where = "waypoint %d: " % i
            if not isinstance(w, dict):
                raise MotionRequestError(where + "must be an object {x, y, theta[, v_max]}")
            _unknown(w, WAYPOINT_KEYS, where)
            out.append(_waypoint(w, ms, where))
        limits, timeout = _common(req)
        return {"kind": "path", "waypoints": out, "limits": limits, "timeout": timeout}
    raise MotionRequestError("not a motion op: %r" % op)
