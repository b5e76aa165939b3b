"""Pictures of runs: the table with trajectories, error over time, a tuning loss (host, matplotlib)."""

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

TABLE_MM = (3000.0, 2000.0)
# Every estimator (pi.filters.registry.MODELS) in a colour of its own, none shared with the camera's poses,
# the truth or the motion targets (tab:purple).
COLORS = {"truth": "k", "ekf": "tab:blue", "ukf": "tab:brown", "pf": "tab:pink",
          "ekf_thesis": "tab:red", "vision_only": "tab:olive", "imu_only": "tab:orange",
          "camera": "tab:green", "logged": "k", "replayed": "tab:blue"}  # fmt: skip


def trajectory_plot(
    path, estimates, truth=None, camera=None, title=None, errors=None, targets=None, waypoints=None
):
    """Table view of each estimate (dict name -> array t, x, y, ...), truth and camera poses.

    errors: optional dict name -> (t, err_mm) for a second panel of error over time.
    targets: optional motion targets [{"x", "y", "theta_deg"}, ...] (mm, deg), drawn with headings;
    waypoints: optional inner path waypoints [[x, y, theta_deg], ...], drawn smaller.
    """
    panels = 2 if errors else 1
    fig, axes = plt.subplots(1, panels, figsize=(7.5 * panels, 5.2), squeeze=False)
    ax = axes[0][0]
    ax.add_patch(plt.Rectangle((0, 0), *TABLE_MM, fill=False, lw=1.5, color="0.4"))
    if truth is not None:
        ax.plot(truth[:, 0], truth[:, 1], "-", color="k", lw=2.0, label="ground truth", zorder=5)
    if camera is not None and len(camera):
        ax.plot(
            camera[:, 1], camera[:, 2], ".", color=COLORS["camera"], ms=2.5, label="camera poses"
        )
    for i, tg in enumerate(targets or []):
        a = np.radians(tg["theta_deg"])
        ax.plot(tg["x"], tg["y"], "x", color="tab:purple", ms=9, mew=2, zorder=7,
                label="motion targets" if i == 0 else None)  # fmt: skip
        ax.arrow(tg["x"], tg["y"], 80 * np.cos(a), 80 * np.sin(a), color="tab:purple",
                 width=4, zorder=7)  # fmt: skip
        ax.annotate(str(i), (tg["x"], tg["y"]), xytext=(6, 6), textcoords="offset points",
                    color="tab:purple", fontsize=8)  # fmt: skip
    if waypoints:
        w = np.array(waypoints).reshape(-1, 3)
        ax.plot(w[:, 0], w[:, 1], "o", mfc="none", color="tab:purple", ms=7, zorder=7,
                label="path waypoints")  # fmt: skip
    for name, est in estimates.items():
        if len(est):
            ax.plot(est[:, 1], est[:, 2], "-", lw=1.2, color=COLORS.get(name), label=name, zorder=6)
    pts = [a[:, 1:3] for a in estimates.values() if len(a)]
    if truth is not None:
        pts.append(truth[:, :2])
    if pts:
        allp = np.vstack(pts)
        lo, hi = allp.min(axis=0) - 150, allp.max(axis=0) + 150
        ax.set_xlim(lo[0], hi[0])
        ax.set_ylim(lo[1], hi[1])
    ax.set_aspect("equal")
    ax.set_xlabel("x (mm, table)")
    ax.set_ylabel("y (mm, table)")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8, loc="best")
    if title:
        ax.set_title(title)
    if errors:
        ax2 = axes[0][1]
        for name, (t, err) in errors.items():
            ax2.plot(t, err, lw=1.0, color=COLORS.get(name), label=name)
        ax2.set_yscale("log")
        ax2.set_xlabel("time (s)")
        ax2.set_ylabel("position error (mm)")
        ax2.grid(alpha=0.3, which="both")
        ax2.legend(fontsize=8)
        ax2.set_title("error over time")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def loss_plot(path, history, ylabel):
    """The loss of each evaluation of a tuning run (pi.tune); non-finite values left out."""
    fig, ax = plt.subplots(figsize=(7, 4))
    h = np.array([v if np.isfinite(v) else np.nan for v in history])
    ax.plot(h, ".-", lw=0.8)
    ax.set_xlabel("evaluation (delay scan, then L-BFGS-B)")
    ax.set_ylabel(ylabel)
    ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def summary_plot(path, results):
    """`make eval`'s picture: position RMSE and yaw RMSE per scenario and estimator (bars, log axis)."""
    names = [r["scenario"] for r in results]
    ests = list(results[0]["estimators"]) if results else []
    fig, axes = plt.subplots(2, 1, figsize=(max(8.0, 1.3 * len(names) + 3), 7.5), sharex=True)
    w = 0.8 / max(1, len(ests))
    x = np.arange(len(names))
    for ax, key, label in (
        (axes[0], "pos_rmse_mm", "position RMSE (mm)"),
        (axes[1], "yaw_rmse_deg", "yaw RMSE (deg)"),
    ):
        for k, e in enumerate(ests):
            v = [r["estimators"][e][key] for r in results]
            v = [np.nan if a is None else max(a, 1e-3) for a in v]
            bars = ax.bar(x + (k - (len(ests) - 1) / 2) * w, v, w, label=e, color=COLORS.get(e))
            for b, a in zip(bars, v):
                if np.isfinite(a):
                    ax.text(b.get_x() + b.get_width() / 2, a * 1.08, "%.0f" % a if a >= 100 else "%.3g" % a,
                            ha="center", va="bottom", fontsize=6, rotation=90)  # fmt: skip
        ax.set_yscale("log")
        top = [r["estimators"][e][key] for r in results for e in ests]
        top = [a for a in top if a is not None]
        if top:
            ax.set_ylim(top=max(top) * 6.0)  # room for the labels
        ax.set_ylabel(label)
        ax.grid(True, axis="y", which="both", alpha=0.3)
    axes[0].legend(ncol=len(ests), fontsize=8, loc="upper left")
    axes[0].set_title(
        "Every shipped scenario in lockstep: errors against ground truth (lower is better)"
    )
    axes[1].set_xticks(x)
    axes[1].set_xticklabels(names, rotation=20, ha="right", fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
