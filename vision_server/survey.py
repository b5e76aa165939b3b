"""Table survey: where the table markers really are, from stills, by bundle adjustment (host).

Every table marker's pose on the table (x, y, yaw; flat, z = 0) and their printed size are fitted
jointly with one camera pose per image, on raw-pixel reprojection through the lens model, with a
robust loss (scipy.optimize.least_squares, soft L1): a marker knocked, a bad corner, cannot drag the
rest. The rules' layout is the starting point.

Gauge (what the images cannot tell and a tape can check): anchor marker A stays at its rule position,
marker B stays on the rule direction from A. The scale comes from the marker size when it is given
(measure a printed marker's black square), B then slides along that line and the fitted A-B distance
is printed for a tape check; without a size, B stays at its rule distance from A and the printed size
is fitted (and printed: compare it with a ruler); a tape-measured A-B distance replaces the rule one.
The A-B distance is the better scale: detected corners of a small marker sit a little inside it (blur,
sub-pixel refinement pulled by the inner cells), so a scale from the printed size comes out a few
percent small on markers ~25 px wide (rendered: 2 % at 720p); the fitted size absorbs that bias, and
locate, using the same detector, sees the same bias.
"""

import math

import numpy as np
from scipy.optimize import least_squares

from portable.angles import wrap
from vision_server import geometry as G

LOSS_SCALE_PX = 1.0  # soft L1: residuals beyond ~1 px count linearly (an outlier corner)
MAX_RMS_PX = 2.0  # a survey fitting worse than this (RMS) is not written
MAX_MARKER_PX = 1.5  # nor one with a marker in one image this far off (knocked between images?)
MAX_SIGMA_MM = 10.0  # a marker known worse than this (1 sigma) is undetermined: not written


class SurveyError(ValueError):
    """A survey that cannot be written; the message says what is missing or wrong."""


class MarkerFit:
    """One table marker after the survey: pose (mm, rad), size (mm), 1-sigma (mm), views, status."""

    def __init__(self, mid, x, y, yaw, size, rule, views, sigma_mm=0.0, status="fitted"):
        self.id, self.x, self.y, self.yaw, self.size = mid, x, y, yaw, size
        self.rule = rule  # field.TableMarker at its rule pose
        self.views = views
        self.sigma_mm = sigma_mm
        self.status = status  # fitted | anchor A | anchor B | not seen

    @property
    def moved_mm(self):
        return math.hypot(self.x - self.rule.x, self.y - self.rule.y)

    @property
    def turned_deg(self):
        return math.degrees(wrap(self.yaw - self.rule.yaw))


class Survey:
    """The result: markers {id: MarkerFit}, per-view cameras, RMS before/after (px), size, gauge."""

    def __init__(self):
        self.markers = {}
        self.cameras = []  # geometry.CameraPose per used view
        self.views_used = []  # indices into the views given
        self.skipped = []  # (view index, reason)
        self.rms_before = self.rms_after = float("nan")
        self.size_mm = float("nan")
        self.size_given = False
        self.anchor = (None, None)
        self.ab_mm = float("nan")
        self.gauge = ""
        self.converged = False
        self.message = ""


def _rms(r):
    r = np.asarray(r).reshape(-1, 2)
    return float(np.sqrt(np.mean(np.sum(r**2, axis=1)))) if len(r) else float("nan")


def survey(calib, field, views, marker_size_mm=None, anchor=None, ab_mm=None):
    """Survey from views [{marker id: corners (4, 2) raw px}] of the table markers of field.

    marker_size_mm: the measured printed size (fixes the scale), or None (fitted, scale from the
    A-B distance: ab_mm measured with a tape, or the rules'). anchor: (A, B) marker ids, or None
    (the lowest id seen, and the seen marker farthest from it in the rules). Raises SurveyError when
    nothing can be fitted; out.message says why a result must not be written."""
    if marker_size_mm is not None and ab_mm is not None:
        raise SurveyError("give one scale: the marker size or the A-B distance, not both")
    out = Survey()
    rules = field.markers
    used = []
    for k, v in enumerate(views):
        known = {i: np.asarray(c, np.float64).reshape(4, 2) for i, c in v.items() if i in rules}
        if len(known) < 2:
            out.skipped.append((k, "%d table markers (2 or more needed)" % len(known)))
            continue
        used.append((k, known))
    if not used:
        raise SurveyError("no image shows 2 or more table markers of %s" % field.name)
    seen = sorted({i for _k, v in used for i in v})
    for mid, m in rules.items():
        if mid not in seen:
            out.markers[mid] = MarkerFit(mid, m.x, m.y, m.yaw, m.size, m, 0, status="not seen")
    if anchor is None:
        a = seen[0]
        b = max(
            seen[1:], key=lambda i: math.hypot(rules[i].x - rules[a].x, rules[i].y - rules[a].y)
        )
    else:
        a, b = anchor
        for i in (a, b):
            if i not in seen:
                raise SurveyError("anchor marker %d is in no usable image" % i)
        if a == b:
            raise SurveyError("anchors A and B must be two markers")
    ra, rb = rules[a], rules[b]
    rule_ab = math.hypot(rb.x - ra.x, rb.y - ra.y)
    u = np.array([rb.x - ra.x, rb.y - ra.y]) / rule_ab
    tape = ab_mm is not None
    rule_ab = float(ab_mm) if tape else rule_ab
    out.anchor = (a, b)
    free_size = marker_size_mm is None
    out.size_given = not free_size

    # Parameter vector: per marker [x, y, yaw] (A: yaw; B: yaw, + distance if the size is given),
    # [log size factor] if free, then per view [rvec, tvec].
    layout = []  # (id, kind, offset)
    n = 0
    for mid in seen:
        kind = "A" if mid == a else "B" if mid == b else "free"
        layout.append((mid, kind, n))
        n += {"A": 1, "B": 1 if free_size else 2, "free": 3}[kind]
    i_size = n if free_size else None
    n += 1 if free_size else 0
    i_cam = n
    n += 6 * len(used)

    x0 = np.zeros(n)
    for mid, kind, o in layout:
        m = rules[mid]
        if kind == "A":
            x0[o] = m.yaw
        elif kind == "B":
            x0[o] = m.yaw
            if not free_size:
                x0[o + 1] = rule_ab
        else:
            x0[o : o + 3] = (m.x, m.y, m.yaw)
    base = {mid: rules[mid].size for mid in seen}
    scale_given = 1.0 if free_size else marker_size_mm / ra.size

    def markers_of(x):
        k = math.exp(x[i_size]) if free_size else scale_given
        pose = {}
        for mid, kind, o in layout:
            if kind == "A":
                pose[mid] = (ra.x, ra.y, x[o])
            elif kind == "B":
                d = rule_ab if free_size else x[o + 1]
                pose[mid] = (ra.x + d * u[0], ra.y + d * u[1], x[o])
            else:
                pose[mid] = tuple(x[o : o + 3])
        return pose, k

    def corners3d(x):
        pose, k = markers_of(x)
        return {
            mid: G.marker_corners(px, py, base[mid] * k, yaw) for mid, (px, py, yaw) in pose.items()
        }

    # Starting cameras: PnP of each view on the rule layout (at the given size).
    c0 = corners3d(x0)
    before = []
    for j, (_k, v) in enumerate(used):
        obj = np.vstack([c0[i] for i in v])
        img = np.vstack([v[i] for i in v])
        cam = G.solve_camera(calib, obj, img)
        if cam is None:
            raise SurveyError("view %d: no camera pose from the rule layout" % used[j][0])
        x0[i_cam + 6 * j : i_cam + 6 * j + 3] = cam.rvec
        x0[i_cam + 6 * j + 3 : i_cam + 6 * j + 6] = cam.tvec
        before.append((calib.project(obj, cam.rvec, cam.tvec) - img).ravel())
    out.rms_before = _rms(np.concatenate(before))

    obs = [(np.vstack([v[i] for i in v]), list(v)) for _k, v in used]

    def residuals(x):
        c3 = corners3d(x)
        r = []
        for j, (img, ids) in enumerate(obs):
            p = x[i_cam + 6 * j : i_cam + 6 * j + 6]
            r.append((calib.project(np.vstack([c3[i] for i in ids]), p[:3], p[3:]) - img).ravel())
        return np.concatenate(r)

    m_res = sum(8 * len(ids) for _img, ids in obs)
    if m_res <= n:
        raise SurveyError(
            "%d corner coordinates for %d unknowns: add images (each with 3 or more markers)"
            % (m_res, n)
        )
    sol = least_squares(residuals, x0, loss="soft_l1", f_scale=LOSS_SCALE_PX, x_scale="jac",
                        max_nfev=200 * n)  # fmt: skip
    out.converged = bool(sol.success and sol.status > 0)
    r = residuals(sol.x)
    out.rms_after = _rms(r)
    pose, k = markers_of(sol.x)
    out.size_mm = ra.size * k
    pb = pose[b]
    out.ab_mm = math.hypot(pb[0] - ra.x, pb[1] - ra.y)
    out.gauge = ("marker %d fixed at its rule position (%.0f, %.0f) mm, marker %d on the line to its "
                 "rule position (%.0f, %.0f); scale from %s") % (
        a, ra.x, ra.y, b, rb.x, rb.y,
        "the marker size given (%.1f mm): check the A-B distance, %.1f mm, with a tape"
        % (out.size_mm, out.ab_mm) if not free_size else
        "the %s A-B distance (%.1f mm): check the fitted marker size, %.1f mm, with a ruler"
        % ("measured" if tape else "rule", rule_ab, out.size_mm),
    )  # fmt: skip

    # Covariance of every parameter: (J^T J)^-1 scaled by the residual variance.
    J = sol.jac
    sv = np.linalg.svd(J, compute_uv=False)
    dof = len(r) - n
    s2 = max(float(r @ r) / dof, G.CORNER_NOISE_PX**2)
    if sv[-1] <= 1e-9 * sv[0]:
        cov = None
    else:
        cov = s2 * np.linalg.pinv(J.T @ J)
    views_of = {i: sum(i in ids for _img, ids in obs) for i in seen}
    undetermined = []
    for mid, kind, o in layout:
        if cov is None:
            sig = float("inf")
        elif kind == "A":
            sig = 0.0
        elif kind == "B":
            sig = 0.0 if free_size else math.sqrt(cov[o + 1, o + 1])
        else:
            sig = math.sqrt(cov[o, o] + cov[o + 1, o + 1])
        px, py, yaw = pose[mid]
        status = {"A": "anchor A", "B": "anchor B"}.get(kind, "fitted")
        out.markers[mid] = MarkerFit(mid, px, py, yaw, base[mid] * k, rules[mid], views_of[mid],
                                     sig, status)  # fmt: skip
        if not sig <= MAX_SIGMA_MM:
            undetermined.append("marker %d (sigma %.0f mm)" % (mid, sig))
    start = 0
    worst = (0.0, None, None)  # (RMS px, marker, image) of the worst marker in one image
    for j, (kk, _v) in enumerate(used):
        p = sol.x[i_cam + 6 * j : i_cam + 6 * j + 6]
        end = start + 8 * len(obs[j][1])
        out.cameras.append(G.CameraPose(p[:3], p[3:], _rms(r[start:end]), len(obs[j][1])))
        out.views_used.append(kk)
        for q, mid in enumerate(obs[j][1]):
            e = _rms(r[start + 8 * q : start + 8 * q + 8])
            worst = max(worst, (e, mid, kk), key=lambda w: w[0])
        start = end
    out.worst = worst
    if not out.converged:
        out.message = "the fit did not converge (%s)" % sol.message
    elif cov is None:
        out.message = "the images cannot determine the layout (singular fit): add views"
    elif undetermined:
        out.message = "not determined by these images: %s; add views showing them with others" % (
            ", ".join(undetermined)
        )
    elif worst[0] > MAX_MARKER_PX:
        out.message = (
            "image %d does not fit the others (its marker %d is %.1f px off, RMS of all %.2f px): "
            "a marker moved between images, or a bad detection; retake it or leave it out"
            % (worst[2], worst[1], worst[0], out.rms_after)
        )
    elif out.rms_after > MAX_RMS_PX:
        out.message = (
            "reprojection %.2f px after the fit (above %.1f): check the calibration and that no "
            "marker moved between images" % (out.rms_after, MAX_RMS_PX)
        )
    return out


def report(s):
    """Printable lines of a Survey."""
    lines = [
        "survey: %d images used%s" % (len(s.views_used), "".join(
            "; image %d skipped: %s" % (k, why) for k, why in s.skipped)),
        "survey: reprojection RMS %.2f px on the rule layout, %.2f px surveyed" % (s.rms_before, s.rms_after),
        "survey: table marker size %.1f mm (%s)" % (s.size_mm, "given" if s.size_given else "fitted"),
        "survey: gauge: %s" % s.gauge,
        "  id  status     views   x mm     y mm   yaw deg  moved mm  turned deg  sigma mm",
    ]  # fmt: skip
    for mid in sorted(s.markers):
        m = s.markers[mid]
        lines.append("  %2d  %-9s  %5d  %7.1f  %7.1f  %7.1f  %8.1f  %10.2f  %8.1f%s" % (
            mid, m.status, m.views, m.x, m.y, math.degrees(m.yaw) % 360, m.moved_mm, m.turned_deg,
            m.sigma_mm, "  (keeps its rule pose)" if m.status == "not seen" else ""))  # fmt: skip
    return lines


def field_text(field, s, note=""):
    """TOML text of field with the surveyed table markers: a file every command takes (--field)."""
    q = lambda t: '"%s"' % str(t).replace("\\", "/").replace('"', "'")  # noqa: E731
    lines = [
        "# Surveyed with `python -m vision_server survey` %s" % note,
        "# reprojection RMS %.2f px (rule layout: %.2f px); gauge: %s" % (s.rms_after, s.rms_before, s.gauge),
        "name = %s" % q(field.name + " (surveyed)"),
        "dictionary = %s" % q(field.dictionary_name),
        "table_x = %.1f" % field.size_mm[0],
        "table_y = %.1f" % field.size_mm[1],
        "table_marker_size = %.2f        # mm, black square side" % s.size_mm,
        "robot_marker_size = %.1f         # mm" % field.default_robot_size,
        "default_robot_height = %.1f     # mm" % field.default_height,
        "",
        "table_markers = [",
    ]  # fmt: skip
    for mid in sorted(s.markers):
        m = s.markers[mid]
        yaw = math.degrees(m.yaw) % 360.0
        lines.append("  { id = %d, x = %.1f, y = %.1f, yaw_deg = %.3f, size = %.2f },  # %s, "
                     "moved %.1f mm, sigma %.1f mm"
                     % (mid, m.x, m.y, yaw, m.size, m.status, m.moved_mm, m.sigma_mm))  # fmt: skip
    lines.append("]")
    lines.append("")
    lines.append("robots = [")
    for r in field.robots.values():
        lines.append("  { id = %d, height = %.1f, size = %.1f, offset_x = %.1f, offset_y = %.1f, "
                     "name = %s, ours = %s }," % (r.id, r.height, r.size, r.offset[0], r.offset[1],
                                                  q(r.name), "true" if r.ours else "false"))  # fmt: skip
    lines.append("]")
    return "\n".join(lines) + "\n"
