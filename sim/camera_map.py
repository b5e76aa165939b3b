"""Where the camera is weak: the vision server's error on a standing robot over the table (host).

    python -m sim.camera_map [--scenario motion_thesis] [--step 200] [--margin 200]
                             [--yaws 0,45,90,135] [--frames 2]
                             [--corners edges|opencv] [--supersample 4] [--out out/camera_map]

A grid of standing poses (every --step mm, --margin mm from the table's edges) at each yaw: frames
rendered by sim.camera.CameraRig (the scenario's camera, lens, robot marker height and body) go
through the real vision server Locator, and its poses are compared with the truth. Writes
map.json (every pose's mean errors) and map.png (yaw error by position, one panel a yaw, and the
position error) into --out, and prints the summary. --corners and --supersample reproduce the
vision server's and the renderer's former behaviour (opencv, 1) to compare.
"""

import argparse
import json
import math
import os
import sys

import numpy as np

from pi.progress import Progress
from portable.angles import wrap_deg
from sim import scenario
from sim.camera import CameraRig
from vision_server.locator import CORNER_METHODS, Locator
from vision_server.render import SUPERSAMPLE, Renderer

WARMUP_FRAMES = 10  # frames for the Locator's camera pose (table corners averaged) before measuring


class Standing:
    """The world as CameraRig reads it: a robot standing at (x, y) mm, yaw rad, on the table."""

    def __init__(self, x=0.0, y=0.0, th=0.0):
        self.x, self.y, self.th, self.z = x, y, th, 0.0

    def marker_pose(self):
        return self.x, self.y, self.th

    def table_twist(self):
        return (0.0, 0.0, 0.0)


def grid(size_mm, step_mm, margin_mm):
    """Grid points [(x, y)] mm over a table of size_mm, margin_mm from its edges, step_mm apart."""
    xs = np.arange(margin_mm, size_mm[0] - margin_mm + 1e-6, step_mm)
    ys = np.arange(margin_mm, size_mm[1] - margin_mm + 1e-6, step_mm)
    return [(float(x), float(y)) for y in ys for x in xs]


class Mapper:
    """The scenario's camera rig with the Locator (corners method) and Renderer (supersample) asked
    for; measure(x, y, yaw_deg, frames) -> the errors of a robot standing there."""

    def __init__(self, sc, corners="edges", supersample=SUPERSAMPLE, seed=1):
        self.rig = CameraRig(sc, np.random.default_rng(seed))
        rig = self.rig
        if supersample != rig.renderer.supersample:
            rig.renderer = Renderer(rig.field, rig.calib, rig.pose, supersample=supersample)
        rig.locator = Locator(rig.field, rig.calib, corners=corners)
        self.world = Standing(-1000.0, -1000.0)  # off the table while the camera is found
        self.t = 0.0
        self.period = 1.0 / sc["camera"]["fps"]
        for _ in range(WARMUP_FRAMES):
            self._frame()

    def _frame(self):
        self.t += self.period
        return self.rig.locator.process(self.rig.render(self.t, self.world), t=self.t)

    def camera_error(self):
        """(camera centre error mm, camera rotation error deg) of the Locator's camera pose."""
        import cv2

        est, true = self.rig.locator.camera, self.rig.pose
        if est is None:
            return None, None
        rot = cv2.Rodrigues(est.R @ true.R.T)[0]
        return float(np.linalg.norm(est.centre - true.centre)), float(
            np.degrees(np.linalg.norm(rot))
        )

    def measure(self, x, y, yaw_deg, frames=2):
        """Errors of the poses of a robot standing at (x, y) mm, yaw_deg over frames frames: dict of
        found (poses), yaw_deg (mean estimate minus truth), yaw_sd_deg, dx_mm, dy_mm (means),
        pos_mm (mean distance); None values when the marker was never found."""
        w = self.world
        w.x, w.y, w.th = x, y, math.radians(yaw_deg)
        self.rig.locator.tracks.clear()  # found anew at each pose, as after a kidnap
        mid = self.rig.sc["robot"]["marker_id"]
        e = []
        for _ in range(frames):
            for p in self._frame().robots:
                if p.id == mid:
                    e.append((p.x - x, p.y - y, wrap_deg(math.degrees(p.theta) - yaw_deg)))
        out = {"x": x, "y": y, "yaw": yaw_deg, "found": len(e)}
        if not e:
            return dict(out, yaw_deg=None, yaw_sd_deg=None, dx_mm=None, dy_mm=None, pos_mm=None)
        a = np.array(e)
        return dict(out, yaw_deg=float(a[:, 2].mean()), yaw_sd_deg=float(a[:, 2].std()),
                    dx_mm=float(a[:, 0].mean()), dy_mm=float(a[:, 1].mean()),
                    pos_mm=float(np.hypot(a[:, 0], a[:, 1]).mean()))  # fmt: skip


def summary(rows):
    """Figures over every pose found: yaw error mean, mean |.|, RMS, max |.| (deg); position error
    mean and max (mm); poses never found."""
    ok = [r for r in rows if r["found"]]
    if not ok:
        return {"poses": len(rows), "missed": len(rows)}
    y = np.array([r["yaw_deg"] for r in ok])
    p = np.array([r["pos_mm"] for r in ok])
    return {"poses": len(rows), "missed": len(rows) - len(ok),
            "yaw_mean_deg": float(y.mean()), "yaw_abs_mean_deg": float(np.abs(y).mean()),
            "yaw_rms_deg": float(np.sqrt(np.mean(y**2))), "yaw_abs_max_deg": float(np.abs(y).max()),
            "pos_mean_mm": float(p.mean()), "pos_max_mm": float(p.max())}  # fmt: skip


def plot(rows, yaws, size_mm, path, title, vmax=2.0):
    """Heatmaps: the yaw error (deg) at each grid point, one panel a yaw, and the position error
    (mm, mean over the yaws); written to path (PNG)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    n = len(yaws) + 1
    cols = min(n, 3)
    nrows = int(math.ceil(n / cols))
    fig, axes = plt.subplots(nrows, cols, figsize=(5.2 * cols, 3.8 * nrows), squeeze=False)
    xs = sorted({r["x"] for r in rows})
    ys = sorted({r["y"] for r in rows})

    def image(key, yaw=None, agg=np.nanmean):
        m = np.full((len(ys), len(xs)), np.nan)
        for i, yy in enumerate(ys):
            for j, xx in enumerate(xs):
                v = [r[key] for r in rows if r["x"] == xx and r["y"] == yy
                     and (yaw is None or r["yaw"] == yaw) and r[key] is not None]  # fmt: skip
                if v:
                    m[i, j] = agg(v)
        return m

    step = (xs[1] - xs[0]) if len(xs) > 1 else 200.0
    ext = (xs[0] - step / 2, xs[-1] + step / 2, ys[0] - step / 2, ys[-1] + step / 2)
    flat = [a for row in axes for a in row]
    for ax, yaw in zip(flat, yaws):
        im = ax.imshow(image("yaw_deg", yaw), origin="lower", extent=ext, cmap="RdBu_r",
                       vmin=-vmax, vmax=vmax)  # fmt: skip
        ax.set_title("yaw error (deg), robot yaw %g deg" % yaw, fontsize=9)
        fig.colorbar(im, ax=ax, shrink=0.8)
    ax = flat[len(yaws)]
    im = ax.imshow(image("pos_mm"), origin="lower", extent=ext, cmap="viridis", vmin=0)
    ax.set_title("position error (mm), mean over the yaws", fontsize=9)
    fig.colorbar(im, ax=ax, shrink=0.8)
    for ax in flat[: len(yaws) + 1]:
        ax.set_xlim(0, size_mm[0])
        ax.set_ylim(0, size_mm[1])
        ax.set_aspect("equal")
        ax.tick_params(labelsize=7)
    for ax in flat[len(yaws) + 1 :]:
        ax.axis("off")
    fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)


def run(sc, step=200.0, margin=200.0, yaws=(0.0, 45.0, 90.0, 135.0), frames=2, corners="edges",
        supersample=SUPERSAMPLE, progress=None):  # fmt: skip
    """(rows, summary, camera (centre error mm, rotation error deg), table size mm) of a map over
    the table; progress: print progress lines (stderr)."""
    m = Mapper(sc, corners, supersample, seed=sc["seed"])
    pts = grid(m.rig.field.size_mm, step, margin)
    rows = []
    prog = Progress("camera_map", len(pts) * len(yaws), "poses") if progress else None
    for k, (x, y) in enumerate(pts):
        for yaw in yaws:
            rows.append(m.measure(x, y, yaw, frames))
        if prog is not None and (k % 10 == 9 or k == len(pts) - 1):
            prog.done(len(rows) - prog.count, "at (%.0f, %.0f)" % (x, y))
    return rows, summary(rows), m.camera_error(), m.rig.field.size_mm


def _floats(text):
    try:
        return [float(v) for v in text.split(",") if v.strip()]
    except ValueError:
        raise argparse.ArgumentTypeError(
            "a comma-separated list of numbers, not %r" % text
        ) from None


def main(argv=None):
    ap = argparse.ArgumentParser(prog="python -m sim.camera_map", description=__doc__.split("\n")[0],
                                 formatter_class=argparse.RawDescriptionHelpFormatter,
                                 epilog=__doc__.split("\n\n", 2)[2])  # fmt: skip
    ap.add_argument("--scenario", default="motion_thesis",
                    help="the camera, lens and robot of this scenario (default motion_thesis)")  # fmt: skip
    ap.add_argument("--step", type=float, default=200.0, help="grid step (mm, 20-1000; 200)")
    ap.add_argument("--margin", type=float, default=200.0, help="from the table's edges (mm; 200)")
    ap.add_argument("--yaws", type=_floats, default=[0.0, 45.0, 90.0, 135.0],
                    help="robot yaws (deg, comma-separated; 0,45,90,135: measured, a square marker's yaw "
                         "error nearly repeats every 90)")  # fmt: skip
    ap.add_argument("--frames", type=int, default=2, help="frames a pose (1-100; 2)")
    ap.add_argument("--corners", choices=CORNER_METHODS, default="edges",
                    help="the vision server's corner method (edges; opencv: as before i16y)")  # fmt: skip
    ap.add_argument("--supersample", type=int, default=SUPERSAMPLE,
                    help="renderer samples a pixel along each axis (1-8; 1: as before i16y)")  # fmt: skip
    ap.add_argument("--out", default=os.path.join("out", "camera_map"), help="output folder")
    ap.add_argument("--vmax", type=float, default=2.0, help="colour scale of the yaw maps (deg)")
    args = ap.parse_args(argv)
    for name, v, lo, hi in (("--step", args.step, 20, 1000), ("--frames", args.frames, 1, 100),
                            ("--supersample", args.supersample, 1, 8),
                            ("--margin", args.margin, 0, 900)):  # fmt: skip
        if not lo <= v <= hi:
            ap.error("%s must be %g to %g, not %g" % (name, lo, hi, v))
    if not args.yaws:
        ap.error("--yaws: give at least one yaw")
    try:
        sc = scenario.load(args.scenario)
    except scenario.ScenarioError as e:
        sys.exit("camera_map: %s" % e)
    rows, summ, (cam_mm, cam_deg), size = run(sc, args.step, args.margin, args.yaws, args.frames,
                                        args.corners, args.supersample, progress=True)  # fmt: skip
    os.makedirs(args.out, exist_ok=True)
    settings = {"scenario": sc["name"], "step_mm": args.step, "margin_mm": args.margin,
                "yaws_deg": args.yaws, "frames": args.frames, "corners": args.corners,
                "supersample": args.supersample}  # fmt: skip
    result = {"settings": settings, "summary": summ, "camera_centre_err_mm": cam_mm,
              "camera_rot_err_deg": cam_deg, "poses": rows}  # fmt: skip
    with open(os.path.join(args.out, "map.json"), "w") as f:
        json.dump(result, f, indent=1)
    title = "%s camera, corners %s, supersample %d: |yaw err| mean %.2f max %.2f deg, pos %.2f mm" % (
        sc["name"], args.corners, args.supersample, summ.get("yaw_abs_mean_deg", float("nan")),
        summ.get("yaw_abs_max_deg", float("nan")), summ.get("pos_mean_mm", float("nan")))  # fmt: skip
    plot(rows, args.yaws, size, os.path.join(args.out, "map.png"), title, args.vmax)
    print("camera_map (%s): %d poses, %d missed" % (", ".join("%s %s" % kv for kv in settings.items()),
                                                    summ["poses"], summ["missed"]))  # fmt: skip
    if summ["missed"] < summ["poses"]:
        print("  yaw error: mean %+.3f deg, mean |.| %.3f, RMS %.3f, max |.| %.2f" % (
            summ["yaw_mean_deg"], summ["yaw_abs_mean_deg"], summ["yaw_rms_deg"],
            summ["yaw_abs_max_deg"]))  # fmt: skip
        print(
            "  position error: mean %.2f mm, max %.2f" % (summ["pos_mean_mm"], summ["pos_max_mm"])
        )
    print("  camera pose: centre %.2f mm off, rotation %.3f deg off" % (cam_mm, cam_deg))
    print(
        "wrote %s and %s" % (os.path.join(args.out, "map.json"), os.path.join(args.out, "map.png"))
    )


if __name__ == "__main__":
    main()
