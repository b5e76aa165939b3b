"""Write the Foxglove layout of the live view, deploy/foxglove-layout.json, from the topic tables (host).

    python -m tools.foxglove_layout [--out deploy/foxglove-layout.json]

In the Foxglove app: Layouts, Import from file. The panels: the 3-D table (scene, robot, camera
poses, opponents, motion targets), the camera residual and gating, sigmas, delay and rates, link
health, the log. The file is generated so that it names only topics and fields the live view
publishes (pi/logs/scene.py); tests/test_live.py checks that the committed file is this output.
"""

import argparse
import json
import pathlib

from pi.logs import scene

ROOT = pathlib.Path(__file__).resolve().parent.parent
OUT = ROOT / "deploy" / "foxglove-layout.json"

PLOTS = (
    ("Plot!residual", "Camera minus estimate at capture (mm, deg)",
     ("residual_x_mm", "residual_y_mm", "residual_theta_deg")),
    ("Plot!sigma", "Estimate 1-sigma (mm, deg)", ("sigma_x_mm", "sigma_y_mm", "sigma_theta_deg")),
    ("Plot!gating", "Camera poses fused / gated, re-inits", ("accepted", "gated", "reinits")),
    ("Plot!nis", "Camera NIS (chi-square, 3 dof; gated above gate^2)", ("nis",)),
    ("Plot!delay", "Camera delay and age (ms)", ("camera_delay_ms", "camera_age_ms")),
    ("Plot!rates", "IMU and camera rates (Hz)", ("imu_hz", "camera_hz")),
    ("Plot!links", "Links: up, bad and lost frames", ("chassis_up", "lift_up", "bad_frames",
                                                      "lost_frames")),
)  # fmt: skip


def _plot(title, fields):
    return {
        "title": title,
        "paths": [
            {
                "value": "/diagnostics.%s" % f,
                "enabled": True,
                "timestampMethod": "receiveTime",
                "label": f,
            }
            for f in fields
        ],  # fmt: skip
        "showXAxisLabels": True,
        "showYAxisLabels": True,
        "showLegend": True,
        "legendDisplay": "floating",
        "isSynced": True,
        "xAxisVal": "timestamp",
        "followingViewWidth": 30,
    }


def layout():
    """The layout as a dict (the app's export format: configById + the mosaic tree)."""
    cfg = {
        "3D!table": {
            "followTf": scene.FRAME,
            "followMode": "follow-none",
            "cameraState": {
                "perspective": True,
                "distance": 4.0,
                "phi": 50.0,
                "thetaOffset": -90.0,
                "target": [1.5, 1.0, 0.0],
                "targetOffset": [0.0, 0.0, 0.0],
                "targetOrientation": [0.0, 0.0, 0.0, 1.0],
                "fovy": 45.0,
                "near": 0.01,
                "far": 100.0,
            },  # fmt: skip
            "scene": {"transforms": {"showLabel": True, "axisScale": 1.5}},
            "transforms": {"frame:%s" % scene.ROBOT_FRAME: {"visible": True}},
            "topics": {
                "/scene/table": {"visible": True},
                "/scene": {"visible": True},
                "/robot/pose": {"visible": True, "type": "arrow", "arrowScale": [0.25, 0.03, 0.03]},
                "/camera/pose": {"visible": True, "type": "arrow", "color": "#33ff4dff"},
            },
            "layers": {},
        },
        "Log!log": {"searchTerms": [], "minLogLevel": 1, "topicToRender": "/log"},
        "RawMessages!diagnostics": {
            "topicPath": "/diagnostics",
            "diffEnabled": False,
            "diffMethod": "custom",
            "diffTopicPath": "",
            "showFullMessageForDiff": False,
        },  # fmt: skip
    }
    for pid, title, fields in PLOTS:
        cfg[pid] = _plot(title, fields)
    plots = [pid for pid, _t, _f in PLOTS]

    def column(ids):
        if len(ids) == 1:
            return ids[0]
        return {"first": ids[0], "second": column(ids[1:]), "direction": "column",
                "splitPercentage": 100.0 / len(ids)}  # fmt: skip

    tree = {
        "direction": "row",
        "first": {
            "direction": "column",
            "first": "3D!table",
            "second": {
                "direction": "row",
                "first": "Log!log",
                "second": "RawMessages!diagnostics",
                "splitPercentage": 60,
            },
            "splitPercentage": 70,
        },  # fmt: skip
        "second": {"direction": "row", "first": column(plots[:3]), "second": column(plots[3:])},
        "splitPercentage": 50,
    }
    return {"configById": cfg, "globalVariables": {}, "userNodes": {},
            "playbackConfig": {"speed": 1.0}, "layout": tree}  # fmt: skip


def text():
    return json.dumps(layout(), indent=2) + "\n"


def main(argv=None):
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument("--out", default=str(OUT))
    args = ap.parse_args(argv)
    with open(args.out, "w") as f:
        f.write(text())
    print("foxglove_layout: wrote %s" % args.out)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
