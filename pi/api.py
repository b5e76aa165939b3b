"""The robot-program API: JSON lines, one function per op with its own validation, one table (host).

A request is one JSON object per line with an "op"; the reply is one JSON object per line with
"ok". Error rules: a request that is not valid JSON, nests deeper than MAX_BRACKETS, holds an
integer of more than MAX_DIGITS digits, is longer than MAX_LINE bytes, names an unknown op or
carries a bad value is answered {"ok": false, "error": "..."}; any other exception inside an op is
answered {"ok": false, "error": "internal error ..."} and logged. Nothing a client sends ends the
loop. Commands for a board whose link is down, or that speaks another protocol version, answer an
error and send nothing. A lift or gripper command is answered with the board's verdict (accepted,
clamped to what, refused and why) once it arrives, or an error after verdict_timeout_s; the
client's next request is served after that answer.
"""

import json
import math

from pi import names
from protocol import schema

MAX_LINE = 65536  # bytes in one request line
MAX_BRACKETS = 32  # [ and { in one request (requests are flat objects)
MAX_DIGITS = 20  # digits of one JSON integer

LIFT_MODES = {"stop": schema.LIFT_STOP, "height": schema.LIFT_HEIGHT, "speed": schema.LIFT_SPEED,
              "home": schema.LIFT_HOME}  # fmt: skip
PRESETS = {"open": schema.SERVO_OPEN, "close": schema.SERVO_CLOSE}
LIFT_VALUE_MAX = 3000.0  # mm or mm/s
SERVO_MAX_DEG = 360.0
SUBSCRIBE_HZ = (0.1, 1000.0)

LIFT_MODE_NAMES = {v: k for k, v in LIFT_MODES.items()}  # a status's mode as a request names it


class ApiError(ValueError):
    """A request the API cannot honour; the message goes back to the client."""


def _int(text):
    if len(text.lstrip("-")) > MAX_DIGITS:
        raise ApiError("a number has more than %d digits" % MAX_DIGITS)
    return int(text)


def _constant(name):
    raise ApiError("%s: numbers must be finite" % name)


def parse(line):
    """The request dict of one line (bytes); ApiError for anything else."""
    if len(line) > MAX_LINE:
        raise ApiError("request longer than %d bytes" % MAX_LINE)
    if line.count(b"[") + line.count(b"{") > MAX_BRACKETS:
        raise ApiError("request nests deeper than %d brackets" % MAX_BRACKETS)
    try:
        req = json.loads(line, parse_int=_int, parse_constant=_constant)
    except ValueError as e:  # JSONDecodeError and UnicodeDecodeError are ValueErrors
        if isinstance(e, ApiError):
            raise
        raise ApiError("not JSON: %s" % e) from None
    if not isinstance(req, dict):
        raise ApiError("a request is one JSON object per line")
    return req


def number(req, key, default=None):
    """req[key] as a finite float; ApiError naming the key."""
    v = req.get(key, default)
    if v is None:
        raise ApiError("missing %r" % key)
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        raise ApiError("%r must be a finite number" % key)
    try:
        v = float(v)
    except OverflowError:
        raise ApiError("%r must be a finite number" % key) from None
    if not math.isfinite(v):
        raise ApiError("%r must be a finite number" % key)
    return v


def choice(req, key, table):
    """table[req[key]] for a string key of table; ApiError listing the choices."""
    v = req.get(key)
    if not isinstance(v, str) or v not in table:
        raise ApiError("%s must be one of %s" % (key, ", ".join(sorted(table))))
    return table[v]


def _velocity(sup, req, now, client):
    s = sup.s
    frame = req.get("frame", "body")
    if frame not in ("body", "table"):
        raise ApiError("frame must be 'body' or 'table'")
    vx, vy, wz = number(req, "vx", 0.0), number(req, "vy", 0.0), number(req, "wz", 0.0)
    if vx or vy or wz:  # a zero velocity moves nothing: honoured even while latched
        sup.guard.check("velocity")
    sup.require(sup.chassis)
    k = min(1.0, s.speed_limit / max(math.hypot(vx, vy), 1e-9))
    wz = max(-s.omega_limit, min(s.omega_limit, wz))
    sup.motion_end_by("velocity", now)  # a velocity cancels a running motion
    sup.target = (frame, vx * k, vy * k, wz)
    sup.target_t = now
    # Not blocked whatever the opponents (the operator's choice), but the footprint check is told.
    twist = sup._body_target(now)
    return {"ok": True, "expires_s": s.cmd_timeout_s, "clearance": sup.clearance_report(now, twist)}


def _stop(sup, req, now, client):
    """Always honoured: the target is zero whatever the links (a board without a link stops)."""
    sup.motion_end_by(req.get("op", "stop"), now)  # stop cancels a motion, estop fails it
    sup.target = ("body", 0.0, 0.0, 0.0)
    sup.target_t = now
    return {"ok": True}


def _estop(sup, req, now, client):
    """Always honoured: latched here whatever the links, sent to every board that can hear it."""
    _stop(sup, req, now, client)
    sup.guard.trip(now, schema.LATCH_PI, "e-stop asked through the API")
    sent = []
    for port in sup.ports():
        if port.up:  # even a board of another protocol version honours an e-stop
            port.link.send(schema.ESTOP, (schema.LATCH_PI,))
            sent.append(port.name)
    reply = {
        "ok": True,
        "latched": True,
        "sent_to": sent,
        "note": "latched until released (python -m pi.client release, once the robot stands)",
    }
    down = [p.name for p in sup.ports() if not p.up]
    if down:
        reply["warning"] = "%s link down: not delivered now (that board stops on its link " \
            "timeout); sent as soon as the link is back" % " and ".join(down)  # fmt: skip
    silent = [p.name for p in sup.ports() if p.up and p.silent(now) is not None]
    if silent:  # a board we cannot hear may still listen: sent, but not known to be delivered
        reply["warning"] = (reply.get("warning", "") + "; " if "warning" in reply else "") + (
            "%s silent: sent, not confirmed (the board stops on its link timeout)"
            % " and ".join(silent))  # fmt: skip
    return reply


def _release(sup, req, now, client):
    return sup.guard.release(sup, now)


def _match(sup, req, now, client):
    return sup.guard.match_op(sup, req, now)


def _lift(sup, req, now, client):
    mode = choice(req, "mode", LIFT_MODES)
    value = number(req, "value", 0.0)
    if abs(value) > LIFT_VALUE_MAX:
        raise ApiError("value must be within +-%g (mm or mm/s)" % LIFT_VALUE_MAX)
    if mode != schema.LIFT_STOP:
        sup.guard.check("lift")
    sup.require(sup.lift)
    seq = sup.lift.link.send(schema.LIFT_CMD, (mode, value))
    return sup.await_verdict(schema.LIFT_CMD, seq, client, now)


def _gripper(sup, req, now, client):
    if "preset" in req:
        values = (choice(req, "preset", PRESETS), 0.0, 0.0)
    else:
        left, right = number(req, "left"), number(req, "right")
        if not (abs(left) <= SERVO_MAX_DEG and abs(right) <= SERVO_MAX_DEG):
            raise ApiError("angles must be within +-%g deg" % SERVO_MAX_DEG)
        values = (schema.SERVO_ANGLES, left, right)
    sup.guard.check("gripper")
    sup.require(sup.lift)
    seq = sup.lift.link.send(schema.SERVO_CMD, values)
    return sup.await_verdict(schema.SERVO_CMD, seq, client, now)


def _pose(sup, req, now, client):
    return sup.pose_reply(now)


def _subscribe(sup, req, now, client):
    hz = number(req, "hz", 50.0)
    if not SUBSCRIBE_HZ[0] <= hz <= SUBSCRIBE_HZ[1]:
        raise ApiError("hz must be within %g to %g" % SUBSCRIBE_HZ)
    if client is not None:
        client.sub_period = 1.0 / hz
        client.sub_next = now
    return {"ok": True, "subscribed_hz": hz}


def _status(sup, req, now, client):
    return sup.status_reply(now)


def _motion(sup, req, now, client):
    """goto, path, cancel: parsed and checked by pi.motion_api, run by the supervisor's controller."""
    if req.get("op") != "cancel":
        sup.guard.check(req.get("op"))
    return sup.motion_op(req, now, client)


OPS = {"velocity": _velocity, "stop": _stop, "estop": _estop, "lift": _lift, "gripper": _gripper,
       "pose": _pose, "subscribe": _subscribe, "status": _status,
       "goto": _motion, "path": _motion, "cancel": _motion, "release": _release,
       "match": _match}  # fmt: skip


def handle(sup, req, now, client=None):
    """One request (dict) -> reply (dict); raises ApiError for a bad one."""
    op = req.get("op")
    fn = OPS.get(op) if isinstance(op, str) else None
    if fn is None:
        raise ApiError("unknown op %r (%s)" % (op, ", ".join(OPS)))
    return fn(sup, req, now, client)


def answer(sup, line, now, client=None):
    """The reply to one request line (bytes), whatever it holds; never raises."""
    try:
        return handle(sup, parse(line), now, client)
    except ApiError as e:
        return {"ok": False, "error": str(e)}
    except Exception as e:  # noqa: BLE001 - a request must never end the loop
        print("supervisor: internal error on a request: %s: %s" % (type(e).__name__, e), flush=True)
        return {"ok": False, "error": "internal error: %s" % type(e).__name__}


# Why the lift/IMU board refused or clamped a command (LIFT_REPLY.reason), in words.
REFUSAL_WHY = {schema.F_NOT_HOMED: "the lift is not homed (send lift home first)",
               schema.F_LIFT_LIMIT: "outside the lift's limits (lift_min_mm..lift_max_mm, "
                                    "speed_max in the board's lift_config.json)",
               schema.F_BAD_COMMAND: "outside the board's range",
               schema.F_FINGERPRINT: "the board has not heard the Pi's heartbeat yet"}  # fmt: skip
VERDICTS = {schema.V_ACCEPTED: "accepted", schema.V_CLAMPED: "clamped", schema.V_REFUSED: "refused"}


def verdict_reply(msg_id, verdict, reason, a, b):
    """The API reply for a LIFT_REPLY: ok with the values applied, or the refusal in words."""
    what = "lift" if msg_id == schema.LIFT_CMD else "gripper"
    word = VERDICTS.get(verdict, "unknown")
    if verdict == schema.V_REFUSED:
        return {"ok": False, "verdict": word, "reason": names.fault(reason),
                "error": "the %s board refused: %s" % (what, REFUSAL_WHY.get(reason, "code %d"
                                                                          % reason))}  # fmt: skip
    out = {"ok": True, "verdict": word}
    if msg_id == schema.SERVO_CMD:
        out["applied_deg"] = [a, b]
        if verdict == schema.V_CLAMPED:
            out["note"] = "clamped to left %.1f, right %.1f deg (the servos' range)" % (a, b)
    else:
        out["applied"] = a
    return out


def in_words(msg_name, d):
    """A board status dict with words beside its codes (state_name, mode_name, fault_names)."""
    out = dict(d)
    if "state" in d and msg_name == "chassis_status":
        out["state_name"] = names.chassis_state(d["state"])
    if "mode" in d and msg_name == "lift_status":
        out["mode_name"] = LIFT_MODE_NAMES.get(d["mode"], "unknown")
    if "faults" in d:
        out["fault_names"] = fault_names(d["faults"])
    return out


def fault_names(mask):
    """Names of the F_* bits set in mask."""
    return [names.fault(code) for code in range(16) if mask & (1 << code)]
