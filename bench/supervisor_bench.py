"""Supervisor latency: an IMU frame written to the lift/IMU pty -> the pose update on the API (host).

python -m bench.supervisor_bench [--live] [--compare]      (--compare: 7 rounds, ~2 min)

live=True: the Foxglove live view on (pi/live.py, 20 Hz) with a viewer connected and subscribed to
every topic, reading as fast as it can (bench/live_viewer.py, its own process); mcap=True: the MCAP
recording on as well. compare(): off and on in alternation, rounds times each (a shared machine is
noisy): median, p99 and max of all the runs' frames pooled, and the best run's median.
"""

import math
import socket
import tempfile
import threading
import time

import numpy as np

from pi.client import Client
from pi.supervisor import Supervisor
from protocol import datagram, schema
from protocol.link import Link
from sim.transports import PtyPair


def bench(n=400, live=False, mcap=False):
    tmp = tempfile.mkdtemp(prefix="supbench-")
    chassis, lift = PtyPair(), PtyPair()
    cfg = {"supervisor": {"chassis_port": chassis.path, "lift_port": lift.path, "udp_port": 0,
                          "api_port": 0, "log_dir": tmp, "marker_id": 3}}  # fmt: skip
    if live:  # i18
        cfg["supervisor"].update(live=1, live_host="127.0.0.1", live_port=0)
    if mcap:
        cfg["supervisor"]["log_format"] = "both"
    sup = Supervisor(cfg)
    th = threading.Thread(target=sup.run, args=(60.0,), daemon=True)
    th.start()
    viewer = None
    if live:
        from bench.live_viewer import Viewer

        viewer = Viewer(sup.live.sinks[0].port)
    board = Link(lift.uart.write, schema.NODE_LIFT_IMU)
    q = (0.0, 0.0, math.sin(0.15), math.cos(0.15))
    udp = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)

    def stamp():  # the fake sensor's clock runs with real time, as a real one does
        return int(time.monotonic() * 1e6) & 0xFFFFFFFF

    for k in range(100):  # warm up: IMU and camera until the filter runs
        board.send(schema.IMU_SAMPLE, (stamp(), 0.0, 0.0, 0.0) + q + (3, 0))
        if k % 6 == 0:
            udp.sendto(
                datagram.encode_pose((3, 1000.0, 700.0, 0.3, 10.0, 1.5, 0.01, k)),
                sup.udp.getsockname(),
            )
        time.sleep(0.005)
    api = Client("127.0.0.1", sup.api.getsockname()[1])
    api.request(op="subscribe", hz=1000.0)
    got = []

    def reader():
        last_t = None
        try:
            while len(got) < n:
                reply = api._line()
                pose = reply.get("pose")
                if pose and pose["t"] != last_t:
                    last_t = pose["t"]
                    got.append((pose["t"], time.monotonic()))
        except (OSError, ConnectionError, ValueError):
            pass

    rt = threading.Thread(target=reader, daemon=True)
    time.sleep(0.05)
    rt.start()
    sent = []
    for _ in range(n):
        sent.append(time.monotonic())
        board.send(schema.IMU_SAMPLE, (stamp(), 0.0, 0.0, 0.0) + q + (3, 0))
        time.sleep(0.005)
        lift.uart.read()
    rt.join(5)
    viewed = viewer.stop() if viewer is not None else None
    sup.stop()
    th.join(5)
    sup.close()
    api.close()
    # Match each pose to its IMU frame: the pose's t is the frame's sensor time mapped onto the
    # supervisor's monotonic clock at the smallest transit delay seen, so the frame is the last
    # one written before t (+ a margin well under the 5 ms frame spacing).
    sent_a = np.array(sent)
    lat = []
    for t, recv in got:
        i = int(np.searchsorted(sent_a, t + 0.001)) - 1
        if 0 <= i < len(sent_a) and recv >= sent_a[i]:
            lat.append((recv - sent_a[i]) * 1000.0)
    lat = np.array(lat[2:])
    p99 = float(np.percentile(lat, 99))
    r = {"samples": int(len(lat)), "median_ms": float(np.median(lat)), "p99_ms": p99,
         "max_ms": float(lat.max()), "latencies_ms": [float(v) for v in lat]}  # fmt: skip
    if viewed is not None:
        r["viewer_messages"] = viewed
    return r


def compare(rounds=3, n=400):
    """Latency with the live view off, on with a viewer, and on with the MCAP recording too."""
    cases = {"off": {}, "live": {"live": True}, "live+mcap": {"live": True, "mcap": True}}
    runs = {k: [] for k in cases}
    for _ in range(rounds):
        for k, kw in cases.items():
            runs[k].append(bench(n, **kw))
    out = {}
    for k, rs in runs.items():
        pooled = np.concatenate([r.pop("latencies_ms") for r in rs])
        out[k] = {"median_ms": float(np.median(pooled)), "p99_ms": float(np.percentile(pooled, 99)),
                  "max_ms": float(pooled.max()), "samples": int(len(pooled)),
                  "best_run_median_ms": float(min(r["median_ms"] for r in rs)), "runs": rs}  # fmt: skip
    out["live_minus_off_median_ms"] = out["live"]["median_ms"] - out["off"]["median_ms"]
    return out


if __name__ == "__main__":
    import sys

    if "--compare" in sys.argv[1:]:
        r = compare(rounds=7)
        for k in ("off", "live", "live+mcap"):
            print(k, {m: round(v, 3) for m, v in r[k].items() if m != "runs"},
                  "run medians", [round(x["median_ms"], 3) for x in r[k]["runs"]])  # fmt: skip
        print("live - off, median: %.3f ms" % r["live_minus_off_median_ms"])
    else:
        print(bench(live="--live" in sys.argv[1:]))
