"""Vision speed: frames/s and per-frame latency (frame in -> datagram sent), ours vs a plain detector.

python -m vision_server bench     (or make bench; writes out/bench/vision.json)
"""

import json
import math
import os
import socket
import time

import cv2
import numpy as np

from vision_server.field import Field
from vision_server.lens import Calibration
from vision_server.locator import Locator, detector_parameters
from vision_server.output import PoseSender
from vision_server.render import Renderer, look_at

LENS = Calibration(
    "pinhole",
    [[1000, 0, 960], [0, 1000, 540], [0, 0, 1]],
    [-0.12, 0.05, 0.0005, -0.0003, 0.0],
    (1920, 1080),
)


def _frames(size, n):
    field = Field.load("eurobot2025")
    calib = LENS.scaled(*size)
    r = Renderer(field, calib, look_at((1500, -400, 1900), (1500, 1000, 0)))
    rng = np.random.default_rng(0)
    frames = []
    for k in range(n):
        t = k / 30.0
        robots = [
            (1, 700 + 500 * t, 600 + 250 * math.sin(t), 0.4 * t, 360.0),
            (7, 2300 - 300 * t, 1300.0, -0.2 * t, 430.0),
        ]  # an opponent too
        frames.append(r.frame(robots, blur_px=0.6, noise=2.0, rng=rng))
    return field, calib, frames


def _stats(lat_ms, wall):
    lat = np.array(lat_ms)
    return {
        "fps": len(lat) / wall,
        "median_ms": float(np.median(lat)),
        "p99_ms": float(np.percentile(lat, 99)),
    }


def bench(n=150):
    out = {}
    sink = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sink.bind(("127.0.0.1", 0))
    for size in ((1280, 720), (1920, 1080)):
        field, calib, frames = _frames(size, n)
        key = "%dx%d" % size
        plain = cv2.aruco.ArucoDetector(field.dictionary, detector_parameters("default"))
        lat, t0 = [], time.perf_counter()
        for f in frames:
            s = time.perf_counter()
            plain.detectMarkers(f)
            lat.append((time.perf_counter() - s) * 1000)
        out[key + "_plain_default"] = _stats(lat, time.perf_counter() - t0)
        sender = PoseSender(["127.0.0.1:%d" % sink.getsockname()[1]], key=b"0123456789abcdef")
        for mode, full_every, check in (("full", 1, True), ("tracking", 10, True),
                                        ("tracking_no_table_check", 10, False)):  # fmt: skip
            loc = Locator(field, calib, full_every=full_every, table_check=check)
            lat, t0, poses = [], time.perf_counter(), 0
            for k, f in enumerate(frames):
                s = time.perf_counter()
                res = loc.process(f, t=k / 30.0)
                for p in res.robots:
                    sender.send(p, s)
                    poses += 1
                lat.append((time.perf_counter() - s) * 1000)
            st = _stats(lat, time.perf_counter() - t0)
            st["poses_per_frame"] = poses / len(frames)
            out[key + "_" + mode] = st
        sender.close()
    # Real frames (busier than rendered ones: people, robots, cables): full-frame detection only.
    real = "tests/data/real/eurobot2023-robotx/"
    imgs = [
        cv2.imread(real + n, cv2.IMREAD_GRAYSCALE)
        for n in ("CoordsDetection_test.png", "LocatorNet_2.png", "LocatorNet_img.png")
    ]
    if all(i is not None for i in imgs):
        field = Field.load("eurobot2023")
        for mode in ("default", "tuned"):
            det = cv2.aruco.ArucoDetector(field.dictionary, detector_parameters(mode))
            lat, t0 = [], time.perf_counter()
            for k in range(30):
                s = time.perf_counter()
                det.detectMarkers(imgs[k % 3])
                lat.append((time.perf_counter() - s) * 1000)
            out["real1080_" + mode] = _stats(lat, time.perf_counter() - t0)
    sink.close()
    return out


def main():
    r = bench()
    rows = []
    for size in ("1280x720", "1920x1080"):
        base = r[size + "_plain_default"]["fps"]
        for mode in ("plain_default", "full", "tracking", "tracking_no_table_check"):
            s = r[size + "_" + mode]
            rows.append(
                (
                    size,
                    {
                        "plain_default": "ArucoDetector, default parameters",
                        "full": "ours, full frame",
                        "tracking": "ours, tracking (full frame every 10th)",
                        "tracking_no_table_check": "ours, tracking, no camera check between",
                    }[mode],
                    "%.0f" % s["fps"],
                    "%.2f" % s["median_ms"],
                    "%.2f" % s["p99_ms"],
                    "%.1fx" % (s["fps"] / base),
                )
            )
    if "real1080_default" in r:
        base = r["real1080_default"]["fps"]
        for mode, name in (
            ("default", "ArucoDetector, default parameters"),
            ("tuned", "ours (tuned), full frame"),
        ):
            s = r["real1080_" + mode]
            rows.append(
                (
                    "real 1920x1080",
                    name,
                    "%.0f" % s["fps"],
                    "%.2f" % s["median_ms"],
                    "%.2f" % s["p99_ms"],
                    "%.1fx" % (s["fps"] / base),
                )
            )
    w = [max(len(str(x[i])) for x in rows) for i in range(6)]
    print("\nVision speed (one process; latency = frame in -> datagrams sent)")
    head = ("size", "detector", "frames/s", "median ms", "p99 ms", "vs plain")
    for row in [head] + rows:
        print("  ".join(str(c).rjust(max(wi, len(h))) for c, wi, h in zip(row, w, head)))
    os.makedirs("out/bench", exist_ok=True)
    with open("out/bench/vision.json", "w") as f:
        json.dump(r, f, indent=1)
    print("wrote out/bench/vision.json")
    return 0


if __name__ == "__main__":
    main()
