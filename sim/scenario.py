"""Scenario files: what the robot is asked to do and the world it does it in (host).

A scenario is a JSON or TOML file; every key is optional except segments. See the README's
"Scenarios" section for the keys and their units.
"""

import copy
import json
import math
import os
import tomllib

SCENARIO_DIR = os.path.join(os.path.dirname(__file__), "scenarios")

DEFAULTS = {
    "name": "",
    "description": "",
    "seed": 1,
    "start": {"x": 600.0, "y": 600.0, "theta_deg": 0.0},
    "settle_s": 1.0,  # standing still before the first segment (the camera finds the robot)
    "segments": [],
    "camera": {
        "position_mm": [1500.0, -400.0, 1900.0],
        "look_at_mm": [1500.0, 1000.0, 0.0],
        "fps": 30.0,
        "resolution": [1920, 1080],
        "hfov_deg": 80.0,
        "lens": "pinhole",  # or "fisheye"
        "distortion": [-0.12, 0.05, 0.0005, -0.0003, 0.0],
        "latency_ms": 150.0,  # glass to glass, unknown to the vision server
        "jitter_ms": 10.0,
        "blur_px": 0.6,
        "noise": 2.0,  # grey levels, 1-sigma
        "processing_ms": 8.0,  # vision server time per frame, reported as the datagram's age
        "blackouts": [],  # [[start s, end s], ...] no frames
        # A phone as it really delivers; the defaults are an ideal camera.
        "period_drift_ppm": 0.0,  # capture period = 1/fps x (1 + this x 1e-6)
        "latency_tail_ms": 0.0,  # mean of an exponential tail added to latency_ms (skew)
        "latency_steps": [],  # [[t s, add ms], ...] latency_ms changes by add from t on
        "burst_every_s": 0.0,  # mean s between MJPEG holds (0: none)
        "burst_hold_ms": 0.0,  # a hold: frames reaching the server in it are released at its end
        "drop": 0.0,  # fraction of frames the phone never delivers
        "frame_clock": False,  # the vision server stamps poses with its fitted capture clock
        "exposure_ms": 0.0,  # exposure time: robots blur along their image motion (0 = none)
        "rolling_shutter_ms": 0.0,  # readout time top to bottom row (0 = global shutter)
    },
    "imu": {
        "rate_hz": 400.0,
        "accel_noise": 0.03,  # m/s^2, 1-sigma per sample
        "gyro_noise": 0.01,  # rad/s, 1-sigma per sample: integrates into the IMU's yaw
        "accel_bias": [0.04, -0.03],  # m/s^2, IMU frame
        "bias_drift": 0.002,  # m/s^2/sqrt(s)
        "yaw_offset_deg": 40.0,  # IMU yaw minus table yaw at power-on
        "yaw_drift": 0.0005,  # rad/s (the game rotation vector's slow drift)
        "blackouts": [],
    },
    # The motors' static friction (duty): null = the chassis' min_duty (a calibrated robot); a
    # number sets a mismatch (the wheels start later or earlier than the firmware thinks).
    "motors": {"stiction": None},
    "slip": 0.03,  # fraction of wheel speed lost and thrown sideways; more when braking hard
    "network": {"delay_ms": 5.0, "jitter_ms": 2.0, "loss": 0.0},
    "robot": {
        "marker_id": 1,
        "marker_height_mm": 360.0,
        "imu_mm": [120.0, 140.0],
        # [length, width, height] mm of the box the camera sees; null: the marker plate alone (as
        # before bodies; the shipped scenarios but match_* keep it so their figures stay comparable)
        "body_mm": None,
    },
    "filter": {},  # [filter] overrides for the supervisor (cam_delay defaults to the true delay)
    "motion": {},  # [motion] overrides for the supervisor
    "links": {"chassis_down": []},  # [[start s, end s], ...] the Pi's chassis UART fails (lockstep)
    "opponents": [],  # other robots: see OPPONENT
    "events": [],  # [{"t": s, KIND: {...}}, ...]: see EVENTS
    # A match: the chassis board gets a start cord (pulled by a cord_pull event), the simulator arms
    # the match at MATCH_ARM_S; null: no cord, no match clock (as before).
    "match": None,  # {"duration_s": s}
    # Encoders on the chassis board: {"kind": "wheels"} (one per drive motor) or {"kind":
    # "tracking"} (passive tracking wheels), other keys overriding ODOMETRY; null: none.
    "odometry": None,
}
MATCH_ARM_S = 0.3  # s: when the simulator arms the match (the boards have reported by then)
MATCH_KEYS = {"duration_s": (100.0, 1.0, 600.0)}  # key -> (default, low, high)

# An opponent: its own marker on its own mast, driving its own segments (same syntax as ours).
OPPONENT = {
    "marker_id": 6,
    "start": {"x": 2550.0, "y": 1000.0, "theta_deg": 180.0},
    "segments": [],
    "marker_height_mm": 430.0,  # the rules' beacon support
    "body_mm": [300.0, 300.0, 350.0],
}

# Timed events: kind -> (its keys with defaults, (key, low, high) bounds).
EVENTS = {
    "camera_bump": ({"dx_mm": 0.0, "dy_mm": 0.0, "dz_mm": 0.0, "yaw_deg": 0.0, "pitch_deg": 0.0},
                    (("dx_mm", -500, 500), ("dy_mm", -500, 500), ("dz_mm", -500, 500),
                     ("yaw_deg", -30, 30), ("pitch_deg", -30, 30))),
    "kidnap": ({"x": None, "y": None, "theta_deg": 0.0, "duration_s": 1.0, "lift_mm": 100.0},
               (("x", 0, 3000), ("y", 0, 2000), ("theta_deg", -360, 360),
                ("duration_s", 0.2, 10.0), ("lift_mm", 0.0, 500.0))),
    "lighting": ({"gain": None}, (("gain", 0.05, 4.0),)),
    "imu_reset": ({}, ()),
    "estop": ({}, ()),  # the API's estop op
    "release": ({}, ()),  # the API's release op
    "cord_pull": ({}, ()),  # the start cord is pulled (needs the scenario's match)
    "api": (None, ()),  # one API request as a robot program sends it: {"op": ..., ...}
    "lift_reboot": ({"down_ms": 300.0}, (("down_ms", 1.0, 10000.0),)),
    # An opponent shoves the robot by (dx, dy) mm, table frame, over duration_s: it moves, its
    # driven wheels keep turning as commanded (they slip), tracking wheels roll with it.
    "push": ({"dx_mm": 0.0, "dy_mm": 0.0, "duration_s": 0.5},
             (("dx_mm", -1000, 1000), ("dy_mm", -1000, 1000), ("duration_s", 0.05, 10.0))),
}  # fmt: skip

SAFETY_EVENTS = ("estop", "release", "cord_pull", "api")  # judged by sim.metrics.safety_metrics
GOTO_KEYS = ("goto", "timeout", "blind_s", "v_max", "w_max", "a_max", "alpha_max")
PATH_KEYS = ("path", "timeout", "blind_s", "v_max", "w_max", "a_max", "alpha_max")
TARGET_KEYS = ("x", "y", "theta_deg", "v_max")
MOTION_TIMEOUT_S = 20.0  # a motion segment's default timeout


class ScenarioError(ValueError):
    """A scenario file that cannot be run; the message names the file and the key."""


def _merge(base, over, where):
    out = copy.deepcopy(base)
    for k, v in over.items():
        if k not in base:
            raise ScenarioError(
                "%s: unknown key %r (known: %s)" % (where, k, ", ".join(sorted(base)))
            )
        if isinstance(base[k], dict) and k not in ("filter", "motion", "odometry"):
            if not isinstance(v, dict):
                raise ScenarioError("%s: %r must be a table" % (where, k))
            out[k] = _merge(base[k], v, where + "." + k)
        else:
            out[k] = v
    return out


def names(sub=None):
    """The shipped scenarios' names (those in SCENARIO_DIR, or with sub those in its folder sub,
    named sub/NAME)."""
    d = SCENARIO_DIR if sub is None else os.path.join(SCENARIO_DIR, sub)
    return sorted(
        (f.rsplit(".", 1)[0] if sub is None else sub + "/" + f.rsplit(".", 1)[0])
        for f in os.listdir(d)
        if f.endswith((".json", ".toml"))
    )


EVAL_FOLDERS = ("odometry",)  # shipped scenario folders `python -m sim eval` plays too


def eval_names():
    """What `python -m sim eval` plays by default: every shipped scenario, EVAL_FOLDERS' too."""
    return names() + [n for sub in EVAL_FOLDERS for n in names(sub)]


def load(name_or_path, **overrides):
    """Scenario dict with defaults filled in; overrides (e.g. seed=3) win."""
    path = name_or_path
    if not os.path.exists(path):
        for ext in (".json", ".toml"):
            cand = os.path.join(SCENARIO_DIR, name_or_path + ext)
            if os.path.exists(cand):
                path = cand
                break
        else:
            raise ScenarioError(
                "scenario %r not found (shipped: %s)" % (name_or_path, ", ".join(names()))
            )
    try:
        with open(path, "rb") as f:
            data = tomllib.load(f) if path.endswith(".toml") else json.load(f)
    except (ValueError, tomllib.TOMLDecodeError) as e:
        raise ScenarioError(
            "%s is not valid %s: %s" % (path, "TOML" if path.endswith(".toml") else "JSON", e)
        ) from None
    sc = _merge(DEFAULTS, data, os.path.basename(path))
    for k, v in overrides.items():
        if v is not None:
            sc[k] = v
    if not sc["name"]:
        sc["name"] = os.path.basename(path).rsplit(".", 1)[0]
    sc["segments"] = segments(sc["segments"], path)
    sc["opponents"] = [
        _opponent(o, "%s: opponents[%d]" % (path, i)) for i, o in enumerate(sc["opponents"])
    ]
    ids = [sc["robot"]["marker_id"]] + [o["marker_id"] for o in sc["opponents"]]
    if len(set(ids)) != len(ids):
        raise ScenarioError("%s: marker ids %s are not all different" % (path, ids))
    sc["match"] = _match(sc["match"], path)
    sc["odometry"] = _odometry(sc["odometry"], os.path.basename(path))
    sc["events"] = _events(sc["events"], path)
    for e in sc["events"]:
        if e["kind"] == "cord_pull" and (sc["match"] is None or e["t"] <= MATCH_ARM_S):
            raise ScenarioError("%s: events[%d]: cord_pull needs the scenario's match and t above "
                                "%g s (the match is armed then)" % (path, e["i"], MATCH_ARM_S))  # fmt: skip
    st = sc["motors"]["stiction"]
    if st is not None and (isinstance(st, bool) or not isinstance(st, (int, float))
                           or not 0.0 <= st <= 0.9):  # fmt: skip
        raise ScenarioError(
            "%s: motors.stiction must be null or a duty 0 to 0.9, not %r" % (path, st)
        )
    sc["path"] = path
    return sc


def segments(raw, where):
    """Segments in their full form {vx, vy, wz_deg, t, stop}; ScenarioError naming where and which."""
    if not isinstance(raw, list):
        raise ScenarioError("%s: segments must be a list" % where)
    segs = []
    for i, s in enumerate(raw):
        if not isinstance(s, dict):
            raise ScenarioError("%s: segment %d must be a table" % (where, i))
        if "goto" in s or "path" in s:
            segs.append(_motion_segment(s, "%s: segment %d" % (where, i)))
        elif "stop" in s:
            segs.append({"vx": 0.0, "vy": 0.0, "wz_deg": 0.0, "t": float(s["stop"]), "stop": True})
        elif "t" in s:
            unknown = set(s) - {"vx", "vy", "wz_deg", "t"}
            if unknown:
                raise ScenarioError(
                    "%s: segment %d has unknown keys %s" % (where, i, sorted(unknown))
                )
            segs.append({"vx": float(s.get("vx", 0.0)), "vy": float(s.get("vy", 0.0)),
                         "wz_deg": float(s.get("wz_deg", 0.0)), "t": float(s["t"]), "stop": False})  # fmt: skip
        else:
            raise ScenarioError(
                "%s: segment %d needs t (s) or stop (s), or goto or path" % (where, i)
            )
    if not segs:
        raise ScenarioError("%s: no segments" % where)
    return segs


def _opponent(raw, where):
    if not isinstance(raw, dict):
        raise ScenarioError("%s must be a table" % where)
    o = _merge(OPPONENT, raw, where)
    o["segments"] = segments(o["segments"], where)
    if any("motion" in seg for seg in o["segments"]):
        raise ScenarioError("%s: opponents drive velocity and stop segments only" % where)
    return o


def _match(raw, where):
    """The scenario's match {duration_s} with defaults, or None; ScenarioError naming the key."""
    if raw is None:
        return None
    if not isinstance(raw, dict) or set(raw) - set(MATCH_KEYS):
        raise ScenarioError(
            "%s: match must be a table with keys %s" % (where, ", ".join(MATCH_KEYS))
        )
    out = {}
    for key, (default, lo, hi) in MATCH_KEYS.items():
        v = raw.get(key, default)
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not lo <= v <= hi:
            raise ScenarioError(
                "%s: match.%s must be a number within %g to %g" % (where, key, lo, hi)
            )
        out[key] = float(v)
    return out


def _events(raw, where):
    """Events sorted by time, each {"t", "kind", "i" (index in the file), KIND: {key: value}}."""
    if not isinstance(raw, list):
        raise ScenarioError("%s: events must be a list" % where)
    out = []
    for i, e in enumerate(raw):
        w = "%s: events[%d]" % (where, i)
        kinds = [k for k in e if k != "t"] if isinstance(e, dict) else []
        if not isinstance(e, dict) or "t" not in e or len(kinds) != 1 or kinds[0] not in EVENTS:
            raise ScenarioError("%s must be {\"t\": s, KIND: {...}} with one KIND of %s"
                                % (w, ", ".join(sorted(EVENTS))))  # fmt: skip
        kind = kinds[0]
        defaults, bounds = EVENTS[kind]
        args = e[kind] if isinstance(e[kind], dict) else None
        if args is None:
            raise ScenarioError("%s: %s must be a table" % (w, kind))
        t = e["t"]
        if isinstance(t, bool) or not isinstance(t, (int, float)) or t < 0:
            raise ScenarioError("%s: t must be a time in s, >= 0" % w)
        if defaults is None:  # api: the request goes to the supervisor as it is (it checks it)
            if not isinstance(args.get("op"), str):
                raise ScenarioError('%s: api must be one API request, {"op": ..., ...}' % w)
            out.append({"t": float(t), "kind": kind, "i": i, kind: dict(args)})
            continue
        unknown = set(args) - set(defaults)
        if unknown:
            raise ScenarioError("%s: %s has unknown keys %s (known: %s)"
                                % (w, kind, sorted(unknown), ", ".join(sorted(defaults))))  # fmt: skip
        v = dict(defaults, **args)
        for key, lo, hi in bounds:
            x = v[key]
            if isinstance(x, bool) or not isinstance(x, (int, float)) or not lo <= x <= hi:
                raise ScenarioError(
                    "%s: %s.%s must be a number within %g to %g" % (w, kind, key, lo, hi)
                )
            v[key] = float(x)
        t = e["t"]
        if isinstance(t, bool) or not isinstance(t, (int, float)) or t < 0:
            raise ScenarioError("%s: t must be a time in s, >= 0" % w)
        out.append({"t": float(t), "kind": kind, "i": i, kind: v})
    return sorted(out, key=lambda e: e["t"])


# Encoders (the scenario's "odometry": its kind -> defaults, any of them overridden; sim/odometry.py)
ODOMETRY = {
    "wheels": {"cpr": 64, "gear": 50.0, "diameter_error": 0.002},
    "tracking": {"cpr": 8192, "gear": 1.0, "diameter_error": 0.002, "slip": 0.001,
                 # (x mm, y mm, rolling direction deg, radius mm), body frame
                 "wheels": [[0.0, 100.0, 0.0, 19.0], [0.0, -100.0, 0.0, 19.0],
                            [-80.0, 0.0, 90.0, 19.0]]},
}  # fmt: skip
ODOMETRY_BOUNDS = {"cpr": (1, 100000), "gear": (1.0, 1000.0), "diameter_error": (0.0, 0.05),
          "slip": (0.0, 0.5)}  # fmt: skip


def _odometry(raw, where):
    """The scenario's odometry table with its kind's defaults, or None; ScenarioError naming the key."""
    if raw is None:
        return None
    if not isinstance(raw, dict) or raw.get("kind") not in ODOMETRY:
        raise ScenarioError('%s: odometry must be {"kind": "wheels"} or {"kind": "tracking"}, '
                            "with any of its keys" % where)  # fmt: skip
    kind = raw["kind"]
    out = dict(ODOMETRY[kind], kind=kind)
    for k, v in raw.items():
        if k == "kind":
            continue
        if k not in ODOMETRY[kind]:
            raise ScenarioError("%s: odometry.%s is not a key of kind %r (known: %s)"
                                % (where, k, kind, ", ".join(sorted(ODOMETRY[kind]))))  # fmt: skip
        if k == "wheels":
            if (not isinstance(v, list) or not 2 <= len(v) <= 3
                    or not all(isinstance(w, list) and len(w) == 4 for w in v)):  # fmt: skip
                raise ScenarioError("%s: odometry.wheels must hold 2 or 3 [x mm, y mm, dir deg, "
                                    "radius mm]" % where)  # fmt: skip
            out[k] = [[float(a) for a in w] for w in v]
            continue
        lo, hi = ODOMETRY_BOUNDS[k]
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not lo <= v <= hi:
            raise ScenarioError("%s: odometry.%s must be a number within %g to %g"
                                % (where, k, lo, hi))  # fmt: skip
        out[k] = type(ODOMETRY[kind][k])(v)
    return out


def event_end(e):
    """Time (s) an event is over: a kidnap ends when the robot is put down, the others at once."""
    if e["kind"] in ("kidnap", "push"):
        return e["t"] + e[e["kind"]]["duration_s"]
    return e["t"]


def _target(d, where):
    if not isinstance(d, dict):
        raise ScenarioError("%s: a target is a table {x, y, theta_deg}" % where)
    unknown = set(d) - set(TARGET_KEYS)
    if unknown or "x" not in d or "y" not in d:
        raise ScenarioError("%s: a target needs x, y (mm) and may have theta_deg, v_max; got %s"
                            % (where, sorted(d)))  # fmt: skip
    out = {"x": float(d["x"]), "y": float(d["y"]), "theta": math.radians(d.get("theta_deg", 0.0))}
    if "v_max" in d:
        out["v_max"] = float(d["v_max"])
    return out


def _motion_segment(s, where):
    kind = "goto" if "goto" in s else "path"
    unknown = set(s) - set(GOTO_KEYS if kind == "goto" else PATH_KEYS)
    if unknown:
        raise ScenarioError("%s has unknown keys %s" % (where, sorted(unknown)))
    if kind == "goto":
        targets = [_target(s["goto"], where)]
    else:
        if not isinstance(s["path"], list) or not s["path"]:
            raise ScenarioError("%s: path must be a list of targets" % where)
        targets = [_target(w, where) for w in s["path"]]
    req = {"op": kind}
    for k in ("v_max", "w_max", "a_max", "alpha_max"):
        if k in s:
            req[k] = float(s[k])
    if kind == "goto":
        req.update(targets[0])
    else:
        req["waypoints"] = targets
    timeout = float(s.get("timeout", MOTION_TIMEOUT_S))
    req["timeout"] = timeout
    mo = {"request": req, "targets": targets, "blind_s": float(s.get("blind_s", 0.0))}
    return {"vx": 0.0, "vy": 0.0, "wz_deg": 0.0, "t": timeout, "stop": False, "motion": mo}


def has_motion(sc):
    return any("motion" in s for s in sc["segments"])


def duration(sc):
    """Seconds the scenario lasts at most (a motion segment counts its timeout)."""
    return sc["settle_s"] + sum(s["t"] for s in sc["segments"])


class Program:
    """The robot program of a scenario: velocity segments on the clock, motion segments (goto, path)
    sent once and waited for. request(dict) -> reply dict sends an API request; outcome() -> the
    supervisor's last motion outcome dict (or None); blind(a) blacks the camera out from a (s) and
    returns the [start, end] entry to end it (or blind is None).
    .targets records each motion: request, t_start, profile_time_s, outcome, t_end (scenario s)."""

    TAIL_S = 0.5  # standing still after the last segment

    def __init__(self, sc, request, outcome, blind=None):
        self.sc, self.request, self.outcome, self.blind = sc, request, outcome, blind
        self.k = -1
        self.t_seg = 0.0
        self.targets = []
        self.t_done = None

    def done(self, t):
        return self.t_done is not None and t >= self.t_done + self.TAIL_S

    def _next(self, t):
        self.k += 1
        self.t_seg = t
        if self.k >= len(self.sc["segments"]):
            self.t_done = t

    def step(self, t):
        """What the program does at t (s from the scenario's start)."""
        segs = self.sc["segments"]
        if self.k < 0:
            if t >= self.sc["settle_s"]:
                self._next(t)
            else:
                self.request({"op": "velocity", "vx": 0.0, "vy": 0.0, "wz": 0.0})
                return
        while self.k < len(segs):
            seg = segs[self.k]
            if "motion" in seg:
                if self._motion(seg["motion"], t):
                    return
            elif t - self.t_seg < seg["t"]:
                self.request({"op": "velocity", "vx": seg["vx"], "vy": seg["vy"],
                              "wz": math.radians(seg["wz_deg"])})  # fmt: skip
                return
            self._next(t)
        if self.t_done is not None:
            self.request({"op": "velocity", "vx": 0.0, "vy": 0.0, "wz": 0.0})

    def _motion(self, mo, t):
        """True while the motion segment goes on."""
        rec = self.targets[-1] if self.targets and self.targets[-1]["k"] == self.k else None
        if rec is None:
            rec = {"k": self.k, "request": mo["request"], "targets": mo["targets"], "t_start": t,
                   "outcome": None, "t_end": None}  # fmt: skip
            self.targets.append(rec)
            try:
                reply = self.request(dict(mo["request"]))
            except ValueError as e:
                reply = {"ok": False, "error": str(e)}
            if not reply.get("ok"):
                rec["outcome"] = {"state": "refused", "why": reply.get("error")}
                rec["t_end"] = t
                return False
            rec["id"], rec["profile_time_s"] = reply["id"], reply["profile_time_s"]
            if mo["blind_s"] > 0 and self.blind is not None:
                from pi.settings import motion_settings

                # Blind from blind_s before the earliest arrival (the profile time and the settle
                # time) until the supervisor declares its outcome.
                settle = motion_settings(self.sc["motion"]).settle_s
                rec["blind"] = self.blind(t + reply["profile_time_s"] + settle - mo["blind_s"])
            return True
        ev = self.outcome()
        if ev is not None and ev.get("id") == rec["id"]:
            rec["outcome"], rec["t_end"] = ev, t
            if rec.get("blind") is not None:
                rec["blind"][1] = t  # the camera sees again once the outcome is out
            return False
        if t - rec["t_start"] > mo["request"]["timeout"] + 2.0:  # the supervisor never answered
            rec["outcome"], rec["t_end"] = {"state": "lost", "why": "no outcome"}, t
            return False
        return True


def command_at(sc, t, segs=None):
    """Body twist (mm/s, mm/s, rad/s) the robot program asks for at t (s from the start);
    segs: an opponent's segments instead of ours."""
    t -= sc["settle_s"]
    if t < 0:
        return 0.0, 0.0, 0.0
    for s in sc["segments"] if segs is None else segs:
        if t < s["t"]:
            return s["vx"], s["vy"], s["wz_deg"] * 3.141592653589793 / 180.0
        t -= s["t"]
    return 0.0, 0.0, 0.0


def stop_times(sc):
    """Times (s) at which each stop segment begins, and the end of the scenario."""
    out, t = [], sc["settle_s"]
    for s in sc["segments"]:
        if s["stop"]:
            out.append(t)
        t += s["t"]
    return out
