"""`make bench`: every benchmark, printed as tables and written to out/bench/*.json (host).

python -m tools.bench [--only protocol] [--seconds 1.0]
"""

import argparse
import json
import pathlib
import platform
import subprocess
import sys

from tools.virtual_board import micropython_command

ROOT = pathlib.Path(__file__).resolve().parent.parent
OUT = ROOT / "out" / "bench"


def _table(title, header, rows):
    widths = [max(len(str(r[i])) for r in [header] + rows) for i in range(len(header))]
    print("\n" + title)
    for r in [header, ["-" * w for w in widths]] + rows:
        print("  ".join(str(c).rjust(w) for c, w in zip(r, widths)))


def _on_both(module, arg):
    """Results of a portable bench script under CPython (in-process) and the unix port."""
    import importlib

    results = [importlib.import_module("bench." + module).bench(arg)]
    r = subprocess.run([micropython_command(), "-X", "heapsize=64M", "bench/%s.py" % module,
                        str(arg)], cwd=ROOT, capture_output=True, text=True, timeout=600)  # fmt: skip
    if r.returncode:
        raise RuntimeError("micropython %s failed:\n%s" % (module, r.stderr))
    results.append(json.loads(r.stdout.strip().splitlines()[-1]))
    return results


def protocol(seconds):
    """Encode/decode throughput in messages/s on CPython and on the MicroPython unix port."""
    results = _on_both("protocol_bench", seconds)
    rows = []
    for res in results:
        for msg in ("chassis_cmd", "imu_sample"):
            rows.append(
                [
                    res["runtime"],
                    msg,
                    res[msg + "_frame_bytes"],
                    "%.0f" % res[msg + "_encode_per_s"],
                    "%.0f" % res[msg + "_decode_per_s"],
                ]
            )
    _table(
        "Protocol throughput (messages/s, one core of %s)" % platform.machine(),
        ["runtime", "message", "frame B", "encode/s", "decode/s"],
        rows,
    )
    return {"results": results, "machine": platform.machine(), "python": sys.version.split()[0]}


def imu(seconds):
    """BNO08x driver + framing against the emulator at 400 Hz: samples/s of wall time sustained."""
    results = _on_both("imu_bench", max(5.0, 20.0 * seconds))
    rows = [[r["runtime"], "%.0f" % r["sim_s"], r["samples"], r["lost"], "%.0f" % r["samples_per_s"],
             "%.0fx" % (r["samples_per_s"] / 400.0)] for r in results]  # fmt: skip
    _table(
        "IMU driver + link at 400 Hz (emulator included)",
        ["runtime", "sim s", "samples", "lost", "samples/s wall", "vs 400 Hz"],
        rows,
    )
    return {"results": results, "machine": platform.machine()}


def filters(seconds):
    """Our filters and FilterPy's EKF (the thesis model) on the same data: rates on this machine."""
    from bench.filter_bench import bench

    r = bench()
    k = lambda v: "%.0f" % v  # noqa: E731
    rows = [
        ["ekf (default, 150 ms late poses fused at capture)", k(r["ekf_stream_imu_per_s"]), "", "", ""],
        ["ekf_thesis (our code)", k(r["ekf_thesis_stream_imu_per_s"]), k(r["thesis_ours_predict_per_s"]),
         k(r["thesis_ours_update_per_s"]), k(r["thesis_ours_yaw_update_per_s"])],
        ["ekf_thesis in FilterPy ExtendedKalmanFilter", k(r["filterpy_thesis_stream_imu_per_s"]),
         k(r["thesis_filterpy_predict_per_s"]), k(r["thesis_filterpy_update_per_s"]),
         k(r["thesis_filterpy_yaw_update_per_s"])],
    ]  # fmt: skip
    _table(
        "Filter throughput (one core; stream = IMU 400 Hz + camera 30 Hz + commands 50 Hz)",
        ["filter", "stream IMU samples/s", "predict/s", "camera update/s", "yaw update/s"],
        rows,
    )
    from bench.supervisor_bench import bench as latency

    lat = latency()
    _table(
        "Supervisor latency: IMU frame into the pty -> pose update on the API socket",
        ["frames", "median ms", "p99 ms", "max ms"],
        [
            [
                lat["samples"],
                "%.2f" % lat["median_ms"],
                "%.2f" % lat["p99_ms"],
                "%.2f" % lat["max_ms"],
            ]
        ],
    )
    r["supervisor_latency"] = lat
    return r


def vision(seconds):
    """Detection speed and latency, ours vs a plain ArucoDetector, rendered and real frames
    (vision_server/bench.py)."""
    from vision_server.bench import bench, table

    r = bench()
    print()
    print("\n".join(table(r)))
    return r


SECTIONS = {"protocol": protocol, "imu": imu, "filter": filters, "vision": vision}


def main(argv=None):
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument("--only", choices=sorted(SECTIONS), action="append", help="run only these")
    ap.add_argument("--seconds", type=float, default=1.0, help="time per measurement (s)")
    args = ap.parse_args(argv)
    OUT.mkdir(parents=True, exist_ok=True)
    for name in args.only or list(SECTIONS):
        result = SECTIONS[name](args.seconds)
        path = OUT / (name + ".json")
        path.write_text(json.dumps(result, indent=1) + "\n")
        print("wrote", path.relative_to(ROOT))


if __name__ == "__main__":
    main()
