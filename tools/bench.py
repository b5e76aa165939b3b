"""`make bench`: every benchmark, printed as tables and written to out/bench/*.json (host).

python -m tools.bench [--only protocol] [--seconds 1.0]
Each JSON keeps the tables as printed; `python -m tools.results --update` puts them in the docs.
"""

import argparse
import io
import json
import pathlib
import platform
import subprocess
import sys
import time

from pi.progress import clock_text
from sim.report import run_meta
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
    x = lambda name: "%.2fx ekf, %.0fx 400 Hz" % (r[name + "_vs_ekf"], r[name + "_vs_400hz"])  # noqa: E731
    rows = [
        ["ekf (default, 150 ms late poses fused at capture)", k(r["ekf_stream_imu_per_s"]), "", "", "",
         x("ekf")],
        ["ukf (same model, unscented)", k(r["ukf_stream_imu_per_s"]), "", "", "", x("ukf")],
        ["pf (%d particles)" % r["pf_particles"], k(r["pf_stream_imu_per_s"]), "", "", "", x("pf")],
        ["ekf_thesis (our code)", k(r["ekf_thesis_stream_imu_per_s"]), k(r["thesis_ours_predict_per_s"]),
         k(r["thesis_ours_update_per_s"]), k(r["thesis_ours_yaw_update_per_s"]), x("ekf_thesis")],
        ["ekf_thesis in FilterPy ExtendedKalmanFilter", k(r["filterpy_thesis_stream_imu_per_s"]),
         k(r["thesis_filterpy_predict_per_s"]), k(r["thesis_filterpy_update_per_s"]),
         k(r["thesis_filterpy_yaw_update_per_s"]), ""],
    ]  # fmt: skip
    _table(
        "Filter throughput (one core, CPU time for the stream column; stream = IMU 400 Hz + camera"
        " 30 Hz + commands 50 Hz)",
        ["filter", "stream IMU samples/s", "predict/s", "camera update/s", "yaw update/s", "ratio"],
        rows,
    )
    from bench.supervisor_bench import compare

    lat = compare(rounds=2)  # off, live view with a viewer, and live view + MCAP recording
    _table(
        "Supervisor latency: IMU frame into the pty -> pose update on the API socket (2 runs pooled)",
        ["live view", "frames", "median ms", "p99 ms", "max ms", "viewer messages"],
        [
            [
                k,
                lat[k]["samples"],
                "%.2f" % lat[k]["median_ms"],
                "%.2f" % lat[k]["p99_ms"],
                "%.2f" % lat[k]["max_ms"],
                sum(r.get("viewer_messages", 0) for r in lat[k]["runs"]),
            ]
            for k in ("off", "live", "live+mcap")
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


def supervisor(seconds):
    """Floods, a 1 MB request burst and latency while a client sends (bench/supervisor_bench.py)."""
    from bench.supervisor_bench import hardening

    rows = hardening()
    _table(
        "Supervisor under load (50k datagrams/s floods to 127.0.0.1, 1 MB of requests)",
        ["case", "target", "observed", "met"],
        [[n, e, o, "yes" if ok else "NO"] for n, e, o, ok in rows],
    )
    return {n: {"target": e, "observed": o, "met": bool(ok)} for n, e, o, ok in rows}


SECTIONS = {"protocol": protocol, "imu": imu, "filter": filters, "vision": vision,
            "supervisor": supervisor}  # fmt: skip


def main(argv=None):
    ap = argparse.ArgumentParser(
        prog="python -m tools.bench",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    ap.add_argument(
        "--only",
        choices=sorted(SECTIONS),
        action="append",
        help="run only these sections (default: all)",
    )
    ap.add_argument(
        "--seconds", type=float, default=1.0, help="s per measurement (default: %(default)s)"
    )
    args = ap.parse_args(argv)
    OUT.mkdir(parents=True, exist_ok=True)
    names = args.only or list(SECTIONS)
    # time left from the previous run's section times (out/bench/*.json), else from this run's
    before = {n: _last_wall(OUT / (n + ".json")) for n in names}
    t0 = time.monotonic()
    meta = run_meta()  # the commit, date and machine of these figures
    for k, name in enumerate(names):
        left = [before[n] for n in names[k:]]
        if all(v is not None for v in left):
            eta = "about %s left (the last run's times)" % clock_text(sum(left))
        elif k:
            eta = "about %s left" % clock_text((time.monotonic() - t0) * (len(names) - k) / k)
        else:
            eta = "time left known after this section"
        print("bench [%d/%d] %s: %s" % (k + 1, len(names), name, eta), file=sys.stderr, flush=True)
        t1 = time.monotonic()
        with _Tee(sys.stdout) as printed:
            result = SECTIONS[name](args.seconds)
        result["printed"] = printed.getvalue()  # the tables as printed: docs/results.md shows them
        result["wall_s"] = time.monotonic() - t1
        result["meta"] = meta
        path = OUT / (name + ".json")
        path.write_text(json.dumps(result, indent=1) + "\n")
        print("wrote", path.relative_to(ROOT))


class _Tee(io.StringIO):
    """Within `with`: what is printed goes to the terminal and is kept (getvalue())."""

    def __init__(self, out):
        super().__init__()
        self._out = out

    def write(self, text):
        self._out.write(text)
        return super().write(text)

    def __enter__(self):
        self._saved, sys.stdout = sys.stdout, self
        return self

    def __exit__(self, *exc):
        sys.stdout = self._saved
        return False


def _last_wall(path):
    try:
        return float(json.loads(path.read_text())["wall_s"])
    except (OSError, ValueError, KeyError, TypeError):
        return None


if __name__ == "__main__":
    main()
