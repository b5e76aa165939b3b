"""Vision speed: frames/s and per-frame latency (frame in -> datagram sent) on rendered frames, and on
real frames the plain ArucoDetector against ours side by side, with what each found (host).

    python -m vision_server bench [--real DIR] [--rounds 10]     (make bench runs it too)
"""

import json
import math
import os
import socket
import time

import cv2
import numpy as np

from vision_server.calibrate import image_paths
from vision_server.detect import Detector, plain_parameters
from vision_server.field import Field
from vision_server.lens import Calibration
from vision_server.locator import Locator
from vision_server.output import PoseSender
from vision_server.render import Renderer, look_at

LENS = Calibration(
    "pinhole",
    [[1000, 0, 960], [0, 1000, 540], [0, 0, 1]],
    [-0.12, 0.05, 0.0005, -0.0003, 0.0],
    (1920, 1080),
)
# The repository's real 2023 frames, when run from a clone (the package alone has none).
REAL_DIR = os.path.join(
    os.path.dirname(os.path.dirname(os.path.abspath(__file__))),
    "tests", "data", "real", "eurobot2023-robotx",
)  # fmt: skip
REAL_DICTIONARY = (
    "DICT_4X4_250"  # what the robotx team's markers use (tests/data/real/.../SOURCE.md)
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


def rendered(n=150):
    """Rendered 720p and 1080p: the plain detector, our Locator full frame and tracking, each frame
    given to the three in turn (their medians share the machine's load)."""
    out = {}
    sink = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sink.bind(("127.0.0.1", 0))
    for size in ((1280, 720), (1920, 1080)):
        field, calib, frames = _frames(size, n)
        key = "%dx%d" % size
        plain = cv2.aruco.ArucoDetector(field.dictionary, plain_parameters())
        sender = PoseSender(["127.0.0.1:%d" % sink.getsockname()[1]], key=b"0123456789abcdef")
        locs = {"full": Locator(field, calib, full_every=1),
                "tracking": Locator(field, calib, full_every=10)}  # fmt: skip
        lat = {m: [] for m in ("plain_default", "full", "tracking")}
        wall = dict.fromkeys(lat, 0.0)
        poses = dict.fromkeys(locs, 0)
        for k, f in enumerate(frames):
            s = time.perf_counter()
            plain.detectMarkers(f)
            lat["plain_default"].append((time.perf_counter() - s) * 1000)
            wall["plain_default"] += time.perf_counter() - s
            for mode, loc in locs.items():
                s = time.perf_counter()
                res = loc.process(f, t=k / 30.0)
                for p in res.robots:
                    sender.send(p, s)
                    poses[mode] += 1
                lat[mode].append((time.perf_counter() - s) * 1000)
                wall[mode] += time.perf_counter() - s
        for mode in lat:
            st = _stats(lat[mode], wall[mode])
            if mode in poses:
                st["poses_per_frame"] = poses[mode] / len(frames)
            out[key + "_" + mode] = st
        sender.close()
    sink.close()
    return out


def real(folder=REAL_DIR, dictionary=REAL_DICTIONARY, rounds=10):
    """Per real frame: ids found by the plain ArucoDetector (default parameters) and by ours (full
    frame, no tracking, no fallback), and their times interleaved frame by frame (same load)."""
    paths = image_paths(folder) if os.path.isdir(folder) else []
    imgs = [(os.path.basename(p), cv2.imread(p, cv2.IMREAD_GRAYSCALE)) for p in paths]
    imgs = [(n, g) for n, g in imgs if g is not None]
    d = cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, dictionary))
    plain = cv2.aruco.ArucoDetector(d, plain_parameters())
    ours = Detector(d)
    rows = []
    for name, g in imgs:
        tp, to, cp, co, found = [], [], [], [], {}
        for _ in range(rounds):
            for key, det, wall, cpu in (("plain", plain.detectMarkers, tp, cp),
                                        ("ours", ours.detect, to, co)):  # fmt: skip
                s, c = time.perf_counter(), time.process_time()
                ids = det(g)[1]
                wall.append((time.perf_counter() - s) * 1000)
                cpu.append((time.process_time() - c) * 1000)
                found[key] = [] if ids is None else ids.ravel().tolist()
        ip, io = sorted(found["plain"]), sorted(found["ours"])
        rows.append({"frame": name, "size": "%dx%d" % (g.shape[1], g.shape[0]),
                     "plain_ids": ip, "ours_ids": io, "missed": sorted(set(ip) - set(io)),
                     "plain_ms": float(np.median(tp)), "ours_ms": float(np.median(to)),
                     "plain_cpu_ms": float(np.median(cp)), "ours_cpu_ms": float(np.median(co)),
                     "speedup": float(np.median(tp) / np.median(to))})  # fmt: skip
    return {"folder": folder, "dictionary": dictionary, "threads": cv2.getNumThreads(),
            "frames": rows, "copies": copies(imgs, plain, ours)}  # fmt: skip


def _copies(g):
    """Copies of a real frame as another camera would give it: moved by a few px (edges
    reflected), and scaled by 0.9-1.1 (cropped or grey-padded back to the frame's size)."""
    h, w = g.shape
    pad = cv2.copyMakeBorder(g, 8, 8, 8, 8, cv2.BORDER_REFLECT)
    for dx, dy in ((0, 0), (1, 0), (0, 1), (1, 1), (2, 1), (3, 2), (5, 3), (7, 7)):
        yield pad[4 + dy : 4 + dy + h, 4 + dx : 4 + dx + w]
    for f in (0.9, 0.95, 1.05, 1.1):
        r = cv2.resize(
            g, None, fx=f, fy=f, interpolation=cv2.INTER_AREA if f < 1 else cv2.INTER_CUBIC
        )
        out = np.full((h, w), 128, np.uint8)
        out[: min(h, r.shape[0]), : min(w, r.shape[1])] = r[:h, :w]
        yield out


def copies(imgs, plain, ours):
    """Markers the plain detector finds on moved and rescaled copies of the frames, and the ones
    ours misses there ({"copies", "plain_markers", "missed": [[frame, copy, id]]})."""
    n, found, missed = 0, 0, []
    for name, g in imgs:
        for k, c in enumerate(_copies(g)):
            c = np.ascontiguousarray(c)
            ip = plain.detectMarkers(c)[1]
            io = ours.detect(c)[1]
            ip = set() if ip is None else set(ip.ravel().tolist())
            io = set() if io is None else set(io.ravel().tolist())
            n, found = n + 1, found + len(ip)
            missed += [[name, k, i] for i in sorted(ip - io)]
    return {"copies": n, "plain_markers": found, "missed": missed}


def bench(n=150, folder=REAL_DIR, rounds=10, dictionary=REAL_DICTIONARY):
    out = rendered(n)
    out["real"] = real(folder, dictionary, rounds=rounds)
    return out


def table(r):
    """Printable rows of a bench() result."""
    lines = []
    rows = []
    for size in ("1280x720", "1920x1080"):
        base = r[size + "_plain_default"]
        for mode, name in (
            ("plain_default", "ArucoDetector, default parameters"),
            ("full", "ours, full frame"),
            ("tracking", "ours, tracking (full frame every 10th)"),
        ):
            s = r[size + "_" + mode]
            rows.append((size, name, "%.0f" % s["fps"], "%.2f" % s["median_ms"],
                         "%.2f" % s["p99_ms"], "%.2fx" % (base["median_ms"] / s["median_ms"]),
                         "%.2fx" % (s["fps"] / base["fps"])))  # fmt: skip
    head = ("size", "detector", "frames/s", "median ms", "p99 ms", "vs plain (median)",
            "vs plain (frames/s)")  # fmt: skip
    lines.append("Rendered frames (one process, each frame to the three in turn; latency = frame "
                 "in -> datagrams sent)")  # fmt: skip
    lines += _columns(head, rows)
    rr = r.get("real", {}).get("frames", [])
    if rr:
        lines.append("")
        lines.append("Real frames, full frame, %s, %d OpenCV threads (median of interleaved runs)"
                     % (r["real"]["dictionary"], r["real"]["threads"]))  # fmt: skip
        head = ("frame", "plain found", "ours found", "missed", "plain ms", "ours ms",
                "plain cpu ms", "ours cpu ms", "speed-up")  # fmt: skip
        rows = [(x["frame"], len(x["plain_ids"]), len(x["ours_ids"]),
                 ",".join(map(str, x["missed"])) or "-", "%.1f" % x["plain_ms"],
                 "%.1f" % x["ours_ms"], "%.1f" % x["plain_cpu_ms"], "%.1f" % x["ours_cpu_ms"],
                 "%.2fx" % x["speedup"]) for x in rr]  # fmt: skip
        tp = sum(x["plain_ms"] for x in rr)
        to = sum(x["ours_ms"] for x in rr)
        rows.append(("all", sum(len(x["plain_ids"]) for x in rr), sum(len(x["ours_ids"]) for x in rr),
                     str(sum(len(x["missed"]) for x in rr)), "%.1f" % tp, "%.1f" % to,
                     "%.1f" % sum(x["plain_cpu_ms"] for x in rr),
                     "%.1f" % sum(x["ours_cpu_ms"] for x in rr), "%.2fx" % (tp / to)))  # fmt: skip
        lines += _columns(head, rows)
        cp = r["real"].get("copies")
        if cp:
            lines.append("Moved (1-7 px) and rescaled (0.9-1.1) copies: %d frames, the plain detector "
                         "finds %d markers, ours misses %d %s" % (
                             cp["copies"], cp["plain_markers"], len(cp["missed"]),
                             " ".join("%s#%d:id%d" % tuple(m) for m in cp["missed"])))  # fmt: skip
    else:
        lines.append("(no real frames: run from a clone of the repository, or give --real DIR)")
    return lines


def _columns(head, rows):
    w = [max(len(str(x[i])) for x in [head] + rows) for i in range(len(head))]
    return ["  ".join(str(c).rjust(wi) for c, wi in zip(row, w)) for row in [head] + rows]


def main(folder=REAL_DIR, rounds=10, out_dir="out/bench", dictionary=REAL_DICTIONARY):
    r = bench(folder=folder, rounds=rounds, dictionary=dictionary)
    print("\n".join(table(r)))
    os.makedirs(out_dir, exist_ok=True)
    path = os.path.join(out_dir, "vision.json")
    with open(path, "w") as f:
        json.dump(r, f, indent=1)
    print("wrote %s" % path)
    return 0
