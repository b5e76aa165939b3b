"""Scenario files: what the robot is asked to do and the world it does it in (host).

A scenario is a JSON or TOML file; every key is optional except segments. See the README's
"Scenarios" section for the keys and their units.
"""

import copy
import json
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
        # A phone as it really delivers (issue 14); the defaults are an ideal camera.
        "period_drift_ppm": 0.0,  # capture period = 1/fps x (1 + this x 1e-6)
        "latency_tail_ms": 0.0,  # mean of an exponential tail added to latency_ms (skew)
        "latency_steps": [],  # [[t s, add ms], ...] latency_ms changes by add from t on
        "burst_every_s": 0.0,  # mean s between MJPEG holds (0: none)
        "burst_hold_ms": 0.0,  # a hold: frames reaching the server in it are released at its end
        "drop": 0.0,  # fraction of frames the phone never delivers
        "frame_clock": False,  # the vision server stamps poses with its fitted capture clock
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
    "slip": 0.03,  # fraction of wheel speed lost and thrown sideways; more when braking hard
    "network": {"delay_ms": 5.0, "jitter_ms": 2.0, "loss": 0.0},
    "robot": {"marker_id": 1, "marker_height_mm": 360.0, "imu_mm": [120.0, 140.0]},
    "filter": {},  # [filter] overrides for the supervisor (cam_delay defaults to the true delay)
}


class ScenarioError(ValueError):
    """A scenario file that cannot be run; the message names the file and the key."""


def _merge(base, over, where):
    out = copy.deepcopy(base)
    for k, v in over.items():
        if k not in base:
            raise ScenarioError(
                "%s: unknown key %r (known: %s)" % (where, k, ", ".join(sorted(base)))
            )
        if isinstance(base[k], dict) and k not in ("filter",):
            if not isinstance(v, dict):
                raise ScenarioError("%s: %r must be a table" % (where, k))
            out[k] = _merge(base[k], v, where + "." + k)
        else:
            out[k] = v
    return out


def names():
    return sorted(
        f.rsplit(".", 1)[0] for f in os.listdir(SCENARIO_DIR) if f.endswith((".json", ".toml"))
    )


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
    segs = []
    for i, s in enumerate(sc["segments"]):
        if "stop" in s:
            segs.append({"vx": 0.0, "vy": 0.0, "wz_deg": 0.0, "t": float(s["stop"]), "stop": True})
        elif "t" in s:
            unknown = set(s) - {"vx", "vy", "wz_deg", "t"}
            if unknown:
                raise ScenarioError(
                    "%s: segment %d has unknown keys %s" % (path, i, sorted(unknown))
                )
            segs.append({"vx": float(s.get("vx", 0.0)), "vy": float(s.get("vy", 0.0)),
                         "wz_deg": float(s.get("wz_deg", 0.0)), "t": float(s["t"]), "stop": False})  # fmt: skip
        else:
            raise ScenarioError("%s: segment %d needs t (s) or stop (s)" % (path, i))
    if not segs:
        raise ScenarioError("%s: no segments" % path)
    sc["segments"] = segs
    sc["path"] = path
    return sc


def duration(sc):
    return sc["settle_s"] + sum(s["t"] for s in sc["segments"])


def command_at(sc, t):
    """Body twist (mm/s, mm/s, rad/s) the robot program asks for at t (s from the start)."""
    t -= sc["settle_s"]
    if t < 0:
        return 0.0, 0.0, 0.0
    for s in sc["segments"]:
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
