"""The live view's messages as plain dicts in Foxglove's well-known schemas, JSON encoding (host).

Pure functions of the supervisor's state: no I/O, no foxglove-sdk. Foxglove works in metres and
quaternions; our state is in millimetres and radians in the table frame (origin at a table corner,
x along the 3000 mm side, counter-clockwise yaw), which is the frame "table" here.
"""

import math
import tomllib

import numpy as np

from portable.angles import wrap

FRAME = "table"
ROBOT_FRAME = "robot"
ROBOT_SIZE_M = (0.30, 0.30, 0.35)  # a Eurobot robot's footprint limit and a typical height
CHI2_95 = 5.991  # 2 degrees of freedom: the covariance ellipse holds 95 % of the probability

# schema name of each topic the live view publishes (the layout file and the tests use this table)
TOPICS = {
    "/scene/table": "foxglove.SceneUpdate",
    "/scene": "foxglove.SceneUpdate",
    "/robot/pose": "foxglove.PoseInFrame",
    "/tf": "foxglove.FrameTransform",
    "/camera/pose": "foxglove.PoseInFrame",
    "/diagnostics": "holonomic.Diagnostics",
    "/log": "foxglove.Log",
}
LOG_LEVEL = {"info": 2, "warning": 3, "error": 4}
DIAGNOSTICS = (
    ("residual_x_mm", "mm", "camera pose minus the estimate at its capture time, x"),
    ("residual_y_mm", "mm", "same, y"),
    ("residual_theta_deg", "deg", "same, yaw"),
    ("camera_age_ms", "ms", "age of the newest camera pose now (capture to now)"),
    ("camera_delay_ms", "ms", "the pose's own age plus the filter's cam_delay setting"),
    ("sigma_x_mm", "mm", "1-sigma of the estimate, x"),
    ("sigma_y_mm", "mm", "1-sigma of the estimate, y"),
    ("sigma_theta_deg", "deg", "1-sigma of the estimate, yaw"),
    ("accepted", "poses", "camera poses fused"),
    ("gated", "poses", "camera poses rejected by the gate"),
    (
        "nis",
        "",
        "normalised innovation squared of the newest camera pose (3 dof; gated above gate^2)",
    ),
    ("reinits", "", "re-initialisations of the filter"),
    ("imu_hz", "Hz", "IMU samples per second, last second"),
    ("camera_hz", "Hz", "camera poses per second, last second"),
    ("chassis_up", "0/1", "chassis board link open"),
    ("lift_up", "0/1", "lift/IMU board link open"),
    ("bad_frames", "frames", "corrupt frames from both boards"),
    ("lost_frames", "frames", "frames lost (sequence gaps) from both boards"),
    ("opponents", "", "opponents seen in the last 2 s"),
)


def stamp(t):
    """Foxglove time {sec, nsec} of t (s, >= 0)."""
    t = max(0.0, t)
    sec = int(t)
    nsec = min(999999999, int(round((t - sec) * 1e9)))
    return {"sec": sec, "nsec": nsec}


def quat(theta):
    """Quaternion {x, y, z, w} of a yaw (rad) about +z."""
    return {"x": 0.0, "y": 0.0, "z": math.sin(theta / 2), "w": math.cos(theta / 2)}


def pose(x_mm, y_mm, theta, z_m=0.0):
    return {
        "position": {"x": x_mm / 1000.0, "y": y_mm / 1000.0, "z": z_m},
        "orientation": quat(theta),
    }


def color(r, g, b, a=1.0):
    return {"r": r, "g": g, "b": b, "a": a}


def vec(x, y, z):
    return {"x": x, "y": y, "z": z}


def entity(eid, t, frame=FRAME, **prims):
    """A SceneEntity: id, timestamp, frame; prims: cubes=[...], lines=[...], texts=[...], ..."""
    e = {"timestamp": stamp(t), "frame_id": frame, "id": eid, "lifetime": {"sec": 0, "nsec": 0},
         "frame_locked": False, "metadata": []}  # fmt: skip
    for kind in (
        "arrows",
        "cubes",
        "spheres",
        "cylinders",
        "lines",
        "triangles",
        "texts",
        "models",
    ):
        e[kind] = prims.get(kind, [])
    return e


def text(x_mm, y_mm, z_m, s, size=12.0, col=None):
    return {"pose": pose(x_mm, y_mm, 0.0, z_m), "billboard": True, "font_size": size,
            "scale_invariant": True, "color": col or color(1, 1, 1), "text": s}  # fmt: skip


def line(points_m, col, thickness=0.01, kind=0):
    """LinePrimitive; kind 0 strip, 1 loop, 2 list; points (x, y, z) in metres."""
    return {"type": kind, "pose": pose(0.0, 0.0, 0.0), "thickness": thickness,
            "scale_invariant": False, "points": [vec(*p) for p in points_m], "color": col,
            "colors": [], "indices": []}  # fmt: skip


def read_field(path):
    """(table_x_mm, table_y_mm, [(id, x_mm, y_mm, yaw_rad, size_mm)]) from a vision_server field TOML."""
    with open(path, "rb") as f:
        d = tomllib.load(f)
    size = float(d.get("table_marker_size", 100.0))
    markers = [(int(m["id"]), float(m["x"]), float(m["y"]), math.radians(m.get("yaw_deg", 0.0)),
                float(m.get("size", size))) for m in d.get("table_markers", [])]  # fmt: skip
    return float(d.get("table_x", 3000.0)), float(d.get("table_y", 2000.0)), markers


def table_scene(t, table_x, table_y, markers):
    """SceneUpdate of the table: its surface, its border and the fixed markers with their ids."""
    border = [(0, 0, 0.001), (table_x / 1000, 0, 0.001), (table_x / 1000, table_y / 1000, 0.001),
              (0, table_y / 1000, 0.001)]  # fmt: skip
    surface = {"pose": pose(table_x / 2, table_y / 2, 0.0, -0.011),
               "size": vec(table_x / 1000, table_y / 1000, 0.02), "color": color(0.1, 0.35, 0.6)}  # fmt: skip
    cubes, texts = [surface], []
    for mid, x, y, yaw, size in markers:
        cubes.append({"pose": pose(x, y, yaw, 0.001), "size": vec(size / 1000, size / 1000, 0.002),
                      "color": color(0.05, 0.05, 0.05)})  # fmt: skip
        texts.append(text(x, y, 0.05, "marker %d" % mid, 11.0))
    ents = [
        entity("table", t, cubes=cubes, lines=[line(border, color(1, 1, 1), 0.01, 1)], texts=texts)
    ]
    return {"deletions": [], "entities": ents}


def ellipse_points(x_mm, y_mm, cov_xy, n=36, k2=CHI2_95):
    """Points (m) of the covariance ellipse {p : (p-c)' C^-1 (p-c) = k2} of a 2x2 covariance (mm^2)."""
    c = np.asarray(cov_xy, dtype=float)
    c = 0.5 * (c + c.T)
    w, v = np.linalg.eigh(c)
    w = np.sqrt(np.maximum(w, 0.0) * k2)
    a = np.linspace(0.0, 2 * math.pi, n, endpoint=False)
    pts = (v @ np.vstack([w[0] * np.cos(a), w[1] * np.sin(a)])).T
    return [((x_mm + px) / 1000.0, (y_mm + py) / 1000.0, 0.005) for px, py in pts]


def robot_scene(t, est, cameras=(), opponents=(), targets=None, path=None):
    """SceneUpdate of the moving things.

    est: (x_mm, y_mm, theta, cov 3x3 of x, y, theta) or None; cameras: [(t_capture, x, y, theta,
    age_s)]; opponents: [(id, x, y, theta, age_s)]; targets: [(x, y, theta)] of motion control and
    path: [(x, y)] of its planned path, when there are any.
    """
    ents = []
    dels = [{"timestamp": stamp(t), "type": 1, "id": ""}]  # replace the previous frame's entities
    if est is not None:
        x, y, th, cov = est
        sx, sy, sz = ROBOT_SIZE_M
        body = {
            "pose": pose(x, y, th, sz / 2),
            "size": vec(sx, sy, sz),
            "color": color(0.9, 0.6, 0.1, 0.6),
        }
        head = {"pose": pose(x, y, th, sz + 0.01), "shaft_length": 0.15, "shaft_diameter": 0.02,
                "head_length": 0.05, "head_diameter": 0.05, "color": color(1, 0.2, 0.1)}  # fmt: skip
        ell = line(ellipse_points(x, y, np.asarray(cov)[:2, :2]), color(1, 1, 0), 0.006, 1)
        ents.append(entity("robot", t, cubes=[body], arrows=[head], lines=[ell]))
    if cameras:
        arrows, texts = [], []
        n = len(cameras)
        for k, (_tc, x, y, th, _age) in enumerate(cameras):
            a = 0.3 + 0.7 * (k + 1) / n  # older poses fainter
            arrows.append({"pose": pose(x, y, th, 0.02), "shaft_length": 0.08,
                           "shaft_diameter": 0.01, "head_length": 0.03, "head_diameter": 0.03,
                           "color": color(0.2, 1, 0.3, a)})  # fmt: skip
        _tc, x, y, _th, age = cameras[-1]
        texts.append(
            text(x, y, 0.45, "camera %.0f ms ago" % (age * 1000), 11.0, color(0.2, 1, 0.3))
        )
        ents.append(entity("camera", t, arrows=arrows, texts=texts))
    for mid, x, y, th, age in opponents:
        cyl = {"pose": pose(x, y, th, 0.2), "size": vec(0.3, 0.3, 0.4), "bottom_scale": 1.0,
               "top_scale": 1.0, "color": color(0.9, 0.1, 0.2, 0.7)}  # fmt: skip
        label = text(x, y, 0.5, "opponent %d (%.1f s)" % (mid, age), 11.0, color(1, 0.4, 0.4))
        ents.append(entity("opponent-%d" % mid, t, cylinders=[cyl], texts=[label]))
    if targets:
        spheres = [{"pose": pose(x, y, th, 0.02), "size": vec(0.05, 0.05, 0.05),
                    "color": color(0.7, 0.3, 1)} for x, y, th in targets]  # fmt: skip
        lines = []
        pts = path if path else [(x, y) for x, y, _th in targets]
        if len(pts) > 1:
            lines.append(line([(px / 1000, py / 1000, 0.01) for px, py in pts], color(0.7, 0.3, 1)))
        ents.append(entity("motion", t, spheres=spheres, lines=lines))
    return {"deletions": dels, "entities": ents}


def pose_in_frame(t, x_mm, y_mm, theta, frame=FRAME):
    return {"timestamp": stamp(t), "frame_id": frame, "pose": pose(x_mm, y_mm, theta)}


def frame_transform(t, x_mm, y_mm, theta):
    """table -> robot transform at the fused pose."""
    return {"timestamp": stamp(t), "parent_frame_id": FRAME, "child_frame_id": ROBOT_FRAME,
            "translation": vec(x_mm / 1000.0, y_mm / 1000.0, 0.0), "rotation": quat(theta)}  # fmt: skip


def log_message(t, level, text_, name="supervisor"):
    return {"timestamp": stamp(t), "level": LOG_LEVEL[level], "message": text_, "name": name,
            "file": "", "line": 0}  # fmt: skip


def residual(cam, history):
    """Camera pose (t_capture, x, y, theta) minus the estimate interpolated at its capture time, or
    None when the history (rows t, x, y, theta of recent estimates) does not cover that time."""
    if len(history) < 2:
        return None
    h = np.asarray(history)
    tc = cam[0]
    if tc < h[0, 0] or tc > h[-1, 0]:
        return None
    ex = float(np.interp(tc, h[:, 0], h[:, 1]))
    ey = float(np.interp(tc, h[:, 0], h[:, 2]))
    eth = float(np.interp(tc, h[:, 0], np.unwrap(h[:, 3])))
    dth = wrap(cam[3] - eth)
    return cam[1] - ex, cam[2] - ey, dth
