"""From a frame to poses: the camera from the table markers, every robot marker by ray-plane intersection.

No single-marker PnP anywhere, so no pose ambiguity: once the camera's pose is known from the table
markers' corners, each robot marker is known to lie flat at its robot's height, and each of its
corners is where its camera ray meets that plane. Robots are tracked and searched for in a predicted
region of the frame; the whole frame is searched when one is lost and every full_every frames.
"""

import math
import time

import cv2
import numpy as np

from vision_server import corners as edge_corners
from vision_server import geometry as G
from vision_server import sanity
from vision_server.detect import Detector, refine_parameters

CORNER_NOISE_PX = G.CORNER_NOISE_PX  # corner localisation noise assumed for the sigma of a pose
# How marker corners are measured: "edges" (lines fitted to the black border's sides, intersected:
# vision_server/corners.py) or "opencv" (the detector's sub-pixel corners alone: 0.6 px and 1-2 degrees
# of yaw off on small far markers, docs/vision.md).
CORNER_METHODS = ("edges", "opencv")
_COV_REUSE_MM = 100.0  # the camera's effect on a robot is recomputed when it moved this far
_FUTILE_SKIP = 5  # full searches without the plain detector after it found none of the missing
# A tracked marker not found in its region this many frames in a row: search the whole frame. One
# miss is mostly a marker that no search would find in that frame (small, far, turning: rendered 720p,
# the far robot, 16 of 150 frames, none of which the full search found either); the next frame's
# region is wider (it grows with the time since the marker was last seen).
ROI_MISSES = 2
ODD_FRAMES = 30  # a table marker seen off its average this many frames in a row: average it anew
# A table marker's patch correlating less than this with the last full frame's has changed. Measured
# on rendered frames (default camera): the camera moved 3 mm gives 0.89, 10 mm 0.46, 30 mm 0.2;
# sensor noise (2 grey levels) and a light step to x0.6 leave it at 1.00.
PATCH_NCC = 0.9
# A table marker detected within this of its last detection (px, every corner) keeps its last
# edge-measured corners. The detector's corners of a still marker vary by 0.05-0.2 px with sensor
# noise (rendered, 2 grey levels); a camera move of 3 px (moved_px) starts the averages anew.
REUSE_PX = 0.5
REUSE_VIEWS = 5  # ... once its average holds this many frames (reused corners are not averaged)


def _camera_moved(moved, seen):
    """The camera moved if at least two, and at least half, of the table markers seen moved."""
    return moved >= 2 and 2 * moved >= seen


def detector_parameters(kind="tuned"):
    """ArUco parameters: 'default' (OpenCV's), or 'tuned' (measured by `vision_server bench`):
    two adaptive-threshold windows (13 and 23 px) instead of three (3, 13, 23), and sub-pixel
    corners. A single 23 px window is faster still but misses foreshortened markers ~13 px tall."""
    p = cv2.aruco.DetectorParameters()
    if kind == "tuned":
        p.adaptiveThreshWinSizeMin = 13
        p.adaptiveThreshWinSizeMax = 23
        p.adaptiveThreshWinSizeStep = 10
        p.cornerRefinementMethod = cv2.aruco.CORNER_REFINE_SUBPIX
        p.cornerRefinementWinSize = 4
    return p


class RobotPose:
    """One robot in one frame: table-frame centre (mm), theta (rad), sigmas, quality figures."""

    def __init__(self, mid, x, y, theta, sigma_xy, sigma_theta, quality, ours):
        self.id, self.x, self.y, self.theta = mid, x, y, theta
        self.sigma_xy, self.sigma_theta = sigma_xy, sigma_theta
        self.quality = quality
        self.ours = ours

    def as_dict(self):
        return {"id": self.id, "x_mm": self.x, "y_mm": self.y, "theta_rad": self.theta,
                "sigma_xy_mm": self.sigma_xy, "sigma_theta_rad": self.sigma_theta, "ours": self.ours,
                **self.quality}  # fmt: skip


class Result:
    def __init__(self):
        self.camera = None  # geometry.CameraPose
        self.camera_updated = False
        self.markers = []  # ids seen
        self.table_markers = []
        self.robots = []  # RobotPose
        self.rejected = []  # (id, reason)
        self.full_frame = False
        self.ms = 0.0
        self.refused = None  # why the last camera pose solved was refused (sanity.camera_problem)


class _Track:
    def __init__(self, pose, t):
        self.pose = pose
        self.t = t
        self.vx = self.vy = 0.0
        self.misses = 0
        self.jumps = 0


class Locator:
    """process(gray, t) -> Result. field: field.Field; calib: lens.Calibration."""

    def __init__(self, field, calib, params="tuned", recheck_every=30, full_every=10, moved_px=3.0,
                 max_speed=3000.0, roi_margin_mm=60.0, table_check=True, corners="edges"):  # fmt: skip
        if corners not in CORNER_METHODS:
            raise ValueError(
                "corners must be one of %s, not %r" % (", ".join(CORNER_METHODS), corners)
            )
        self.corner_method = corners
        self.field = field
        self.calib = calib
        p = detector_parameters(params)
        if corners == "edges":  # the edges give the corners: OpenCV's sub-pixel step is spent time
            p.cornerRefinementMethod = cv2.aruco.CORNER_REFINE_NONE
        self.detector = cv2.aruco.ArucoDetector(field.dictionary, p)
        self.fast = Detector(field.dictionary)  # full-frame search (vision_server/detect.py)
        # When the fast search misses a marker expected: OpenCV's three threshold windows, as the
        # plain detector, with sub-pixel corners (finds what it finds).
        self.recall = cv2.aruco.ArucoDetector(field.dictionary, refine_parameters())
        self.camera = None
        self.recheck_every = recheck_every
        self.full_every = full_every
        self.max_speed = max_speed
        self.roi_margin = roi_margin_mm
        self.tracks = {}
        self._corners = {}  # table marker id -> [sum of corner pixels (4, 2), count]
        self.moved_px = moved_px  # a table marker this far from its average (px): the camera moved
        self.table_check = table_check  # between full frames, look at the table markers' regions
        self._patches = {}  # table marker id -> (x0, y0, x1, y1, normalised patch) at the last full frame
        self.frames = 0
        self.camera_moves = 0
        self.counts = {"full": 0, "roi": 0, "gated": 0, "no_camera": 0, "fallback": 0,
                       "kept_strong": 0, "table_moved": 0, "odd_markers": 0,
                       "edge_fallback": 0, "refused": 0, "edge_reused": 0}  # fmt: skip
        self._reused = set()  # table markers whose corners were reused this frame
        self._refined = {}  # table marker id -> (detected corners, edge-measured corners) (1, 4, 2)
        self.refused = None  # why the last camera pose solved was refused, None if it was used
        self._futile = (frozenset(), 0)  # markers the plain detector missed too, searches since
        self._cam_cov = {}  # robot id -> (x, y, 2x2 covariance mm^2 the camera pose adds there)

    # ---- camera ----------------------------------------------------------------------------------
    def table_points(self, corners, ids):
        obj, img, seen = [], [], []
        for c, i in zip(corners, ids):
            m = self.field.markers.get(int(i))
            if m is not None:
                obj.append(G.marker_corners(m.x, m.y, m.size, m.yaw))
                img.append(np.asarray(c, dtype=np.float64).reshape(4, 2))
                seen.append(int(i))
        return obj, img, seen

    def locate_camera(self, corners, ids, views=1):
        """CameraPose from the table markers among the detections, or None if fewer than 2; with its
        covariance and weak reasons. views: frames averaged into these corners (less noise)."""
        obj, img, seen = self.table_points(corners, ids)
        if len(seen) < 2:
            return None, seen
        floor = CORNER_NOISE_PX / np.sqrt(max(views, 1))
        pose = G.solve_camera(self.calib, np.vstack(obj), np.vstack(img), noise_floor_px=floor)
        if pose is not None:
            pose.n_markers = len(seen)
            centres = [(self.field.markers[i].x, self.field.markers[i].y) for i in seen]
            tx, ty = self.field.size_mm
            probe = (tx / 2.0, ty / 2.0, self.field.default_height)
            pose.weak_reasons = G.weak_reasons(pose, self.calib, centres, img, probe)
            pose.problem = sanity.camera_problem(pose, self.calib, self.field, seen)
        return pose, seen

    def _update_camera(self, corners, ids, res):
        """The camera is fixed: average each table marker's corners over the frames (less noise,
        and a pose from few markers stays put), and start again when they moved (the mast was bumped).

        The camera moved when at least two, and most, of the markers seen moved; one marker that
        moved alone is partly hidden (a robot in front of it) or misread, and this frame's corners
        of it are not used, unless it stays there for ODD_FRAMES frames (its average was the wrong one).
        """
        moved = {}
        seen = []
        fresh = False  # an average took a new view this frame
        for c, i in zip(corners, ids):
            i = int(i)
            if i not in self.field.markers:
                continue
            c = np.asarray(c, dtype=np.float64).reshape(4, 2)
            seen.append(i)
            acc = self._corners.get(i)
            if i in self._reused:
                acc[2] = 0  # the last measured corners again: nothing new to average
            elif acc is None:
                self._corners[i] = [c.copy(), 1, 0]
                fresh = True
            elif np.max(np.linalg.norm(acc[0] / acc[1] - c, axis=1)) > self.moved_px:
                moved[i] = c
            else:
                acc[0] += c
                acc[1] = min(acc[1] + 1, 10**6)
                acc[2] = 0
                fresh = True
        res.table_markers = seen
        camera_moved = _camera_moved(len(moved), len(seen))
        if camera_moved:
            # Most of what we see has moved: the camera did. Forget every average but this frame's.
            self.camera_moves += 1
            self._corners = {i: v for i, v in self._corners.items() if i in seen and v[1] == 1}
            self._corners.update({i: [c.copy(), 1, 0] for i, c in moved.items()})
        for i, c in moved.items() if not camera_moved else ():
            acc = self._corners[i]
            acc[2] += 1
            self.counts["odd_markers"] += 1
            if acc[2] >= ODD_FRAMES:
                self._corners[i] = [c.copy(), 1, 0]
        moved = camera_moved
        avg_ids = sorted(self._corners)
        if len(avg_ids) < 2:
            return
        # Averages move slowly: solve again only at a re-check, after a move, or while few views
        # and a new one came (reused corners bring none: solving again would give the same pose).
        if (
            self.camera is not None
            and not moved
            and self.frames % self.recheck_every
            and (self._corners[avg_ids[0]][1] > 5 or not fresh)
        ):
            return
        avg = [self._corners[i][0] / self._corners[i][1] for i in avg_ids]
        views = min(self._corners[i][1] for i in avg_ids)
        pose, _seen = self.locate_camera(avg, avg_ids, views)
        if pose is None:
            return
        if pose.problem:
            # Not physically possible: never used (the last plausible pose, if any, is kept).
            self.counts["refused"] += 1
            self.refused = res.refused = pose.problem
            return
        self.refused = None
        if pose.weak and self.camera is not None and not self.camera.weak and not moved:
            self.counts["kept_strong"] += 1  # the camera did not move: keep the strong pose
            return
        self.camera = pose
        self._cam_cov = {}
        res.camera_updated = True

    def _table_patches(self, gray):
        """Keep the image around each averaged table marker as it is now."""
        h, w = gray.shape[:2]
        self._patches = {}
        for i, (acc, n, _odd) in self._corners.items():
            c = acc / n
            x0, y0 = np.maximum(np.floor(c.min(axis=0)).astype(int) - 3, 0)
            x1, y1 = np.minimum(np.ceil(c.max(axis=0)).astype(int) + 3, (w, h))
            if x1 - x0 >= 8 and y1 - y0 >= 8:
                self._patches[i] = (x0, y0, x1, y1, gray[y0:y1, x0:x1].copy())

    def _table_moved(self, gray):
        """Between full frames: do most of the table markers' image patches no longer look as at the
        last full frame (normalised correlation under PATCH_NCC)? The mast may have been bumped: a
        full frame then decides. One patch alone changing is a robot passing in front of it."""
        changed = 0
        for x0, y0, x1, y1, ref in self._patches.values():
            # Normalised correlation (zero mean, unit spread) of the patch now and then: one call.
            if cv2.matchTemplate(gray[y0:y1, x0:x1], ref, cv2.TM_CCOEFF_NORMED)[0, 0] < PATCH_NCC:
                changed += 1
        return _camera_moved(changed, len(self._patches))

    # ---- frames ----------------------------------------------------------------------------------
    def process(self, gray, t=None):
        """Poses in one greyscale frame taken at t (s; wall time if None)."""
        t0 = time.perf_counter()
        t = time.monotonic() if t is None else t
        h, w = gray.shape[:2]
        self.calib.check_size(w, h)
        res = Result()
        self.frames += 1
        full = (self.camera is None or not self.tracks or self.frames % self.full_every == 0
                or any(tr.misses >= ROI_MISSES for tr in self.tracks.values())
                or self.frames % self.recheck_every == 0)  # fmt: skip
        dets = []
        if not full and self.table_check and self._table_moved(gray):
            self.counts["table_moved"] += 1
            full = True  # the camera moved: see the whole frame now, not at the next re-check
        if not full:
            for mid, tr in list(self.tracks.items()):
                found = self._detect_roi(gray, mid, tr, t)
                if found is None:
                    tr.misses += 1
                    full = full or tr.misses >= ROI_MISSES
                else:
                    dets.append(found)
        if full:
            self.counts["full"] += 1
            # A full frame measures the camera's effect on each robot afresh (its covariance where
            # the robot is), whether or not the camera pose was solved again.
            self._cam_cov = {}
            corners, ids = self.detect_full(gray)
            self._update_camera(corners, ids, res)
            if self.table_check:
                self._table_patches(gray)
            dets = [
                (int(i), c.reshape(4, 2))
                for c, i in zip(corners, ids)
                if int(i) not in self.field.markers
            ]
            for tr in self.tracks.values():
                tr.misses = 0
        else:
            self.counts["roi"] += 1
        res.full_frame = full
        res.camera = self.camera
        if self.camera is None:
            self.counts["no_camera"] += 1
        else:
            for mid, c in dets:
                self._robot(mid, c, t, res)
        res.refused = self.refused  # until a plausible pose replaces the refused one
        res.markers = sorted(set(res.table_markers) | {m for m, _c in dets})
        res.ms = (time.perf_counter() - t0) * 1000.0
        return res

    def detect_full(self, gray):
        """(corners, ids list) of the whole frame: the fast detector (frames it reduces, 1080p and up),
        and OpenCV's detector with the plain one's three windows as well when the fast one misses a
        marker expected (any table marker of the field, a tracked robot, one of ours): the fast one
        can lose small, foreshortened markers (docs/vision.md, "Detection")."""
        self._reused = set()
        fast = self.fast.reduces(gray.shape[1], gray.shape[0])
        if fast:
            corners, ids = self.fast.detect(gray)
        else:
            # Frames too small to reduce (720p): the tuned detector, as before. Measured: the plain
            # detector's extra finds there are small, oblique robot markers whose poses cost the
            # filter more than they give (sim far_camera, seeds 2 and 3: ekf RMSE 28.8/28.7 mm with
            # these, 31.2/33.0 with every marker the plain detector finds).
            corners, ids, _r = self.detector.detectMarkers(gray)
            corners = list(corners)
        ids = [] if ids is None else ids.ravel().tolist()
        ours = {m for m, r in self.field.robots.items() if r.ours}
        # Every table marker of the field is expected (the first frame too: a camera pose from two
        # markers where a third is there to be found is a weak one), and every robot seen before.
        expected = set(self.field.markers) | set(self._corners) | set(self.tracks) | ours
        missing = frozenset(expected) - set(ids)
        futile, since = self._futile
        if fast and missing and (missing != futile or since >= _FUTILE_SKIP):
            self.counts["fallback"] += 1
            c2, i2, _ = self.recall.detectMarkers(gray)
            have = set(ids)
            for c, i in zip(c2, [] if i2 is None else i2.ravel().tolist()):
                if i not in have:
                    corners.append(c)
                    ids.append(int(i))
            # The tuned detector did not see them either (hidden, off the table): not every frame.
            self._futile = (missing, 0) if not missing & set(ids) else (frozenset(), 0)
        else:
            self._futile = (futile, since + 1)
        return [self._refine(gray, c, i) for c, i in zip(corners, ids)], ids

    def _refine(self, gray, c, mid=None):
        """A detection's corners (1, 4, 2) float32, measured from its edges (corner_method "edges");
        the detector's own where the edges cannot be (counted as edge_fallback). A table marker
        (mid) whose detected corners are where they were (REUSE_PX) and whose image patch has not
        changed keeps its last measured corners: the camera is fixed, and edge fitting is most of a
        full frame's time."""
        if self.corner_method != "edges":
            return c
        c = np.asarray(c, np.float32).reshape(1, 4, 2)
        key = mid if mid is not None and mid in self.field.markers else None
        if key is not None:
            hit, acc = self._refined.get(key), self._corners.get(key)
            if (hit is not None and acc is not None and acc[1] >= REUSE_VIEWS
                    and np.max(np.abs(hit[0] - c)) <= REUSE_PX):  # fmt: skip
                self.counts["edge_reused"] += 1
                self._reused.add(key)
                return hit[1]
        out, ok = edge_corners.refine(gray, c, self.field.dictionary.markerSize, self.calib)
        if not ok:
            self.counts["edge_fallback"] += 1
            out = c
        out = np.asarray(out, np.float32).reshape(1, 4, 2)
        if key is not None:
            self._refined[key] = (c.copy(), out)
        return out

    def _detect_roi(self, gray, mid, tr, t):
        r = self.field.robot(mid)
        dt = max(0.0, t - tr.t)
        px, py = tr.pose.x + tr.vx * dt, tr.pose.y + tr.vy * dt
        m = r.size / 2.0 + self.roi_margin + min(self.max_speed * dt, 300.0) * 0.3
        box = np.array([[px - m - abs(r.offset[0]), py - m - abs(r.offset[1]), r.height],
                        [px + m + abs(r.offset[0]), py - m - abs(r.offset[1]), r.height],
                        [px + m + abs(r.offset[0]), py + m + abs(r.offset[1]), r.height],
                        [px - m - abs(r.offset[0]), py + m + abs(r.offset[1]), r.height]])  # fmt: skip
        pix = self.calib.project(box, self.camera.rvec, self.camera.tvec)
        h, w = gray.shape[:2]
        x0, y0 = np.maximum(np.floor(pix.min(axis=0)).astype(int), 0)
        x1, y1 = np.minimum(np.ceil(pix.max(axis=0)).astype(int), (w, h))
        if x1 - x0 < 8 or y1 - y0 < 8:
            return None
        corners, ids, _ = self.detector.detectMarkers(gray[y0:y1, x0:x1])
        if ids is None:
            return None
        for c, i in zip(corners, ids.ravel()):
            if int(i) == mid:
                c = c.reshape(1, 4, 2) + np.array([x0, y0], dtype=np.float32)
                return mid, self._refine(gray, c).reshape(4, 2)
        return None

    def _robot(self, mid, c, t, res):
        r = self.field.robot(mid)
        if r is None:
            return
        cam = self.camera
        pts = G.intersect_plane(cam, self.calib.normalized(c), r.height)
        centre, yaw, resid = G.square_fit(pts, r.size)
        cy, sy = math.cos(yaw), math.sin(yaw)
        x = centre[0] + cy * r.offset[0] - sy * r.offset[1]
        y = centre[1] + sy * r.offset[0] + cy * r.offset[1]
        side_px = float(np.mean(np.linalg.norm(c - np.roll(c, -1, axis=0), axis=1)))
        ray = cam.centre - np.array([centre[0], centre[1], r.height])
        view = math.degrees(math.acos(min(1.0, ray[2] / np.linalg.norm(ray))))
        mm_per_px = r.size / max(side_px, 1.0)
        sigma_xy = math.hypot(
            CORNER_NOISE_PX * mm_per_px / math.cos(math.radians(min(view, 75.0))), resid
        )
        sigma_xy = max(sigma_xy, 0.2)
        # Yaw comes from edges a marker side long, every corner voting: measured on rendered frames,
        # its spread is about sigma_xy / side (not / half side). A camera pose error moves the
        # marker's corners together, hardly turning it: yaw keeps the per-frame figure.
        sigma_th = max(sigma_xy / r.size, 0.003)
        # What the camera pose's own uncertainty does at this marker's height (weak poses: a lot).
        cc = self._cam_cov.get(mid)
        if cc is None or math.hypot(cc[0] - centre[0], cc[1] - centre[1]) > _COV_REUSE_MM:
            pc = cam.point_cov(self.calib, [centre[0], centre[1], r.height])
            cc = (centre[0], centre[1], float(np.max(np.linalg.eigvalsh(pc))))
            self._cam_cov[mid] = cc
        sigma_cam = math.sqrt(max(cc[2], 0.0))
        sigma_xy = math.hypot(sigma_xy, sigma_cam)
        q = {
            "residual_mm": resid,
            "side_px": side_px,
            "view_deg": view,
            "sigma_camera_mm": sigma_cam,
        }
        pose = RobotPose(mid, x, y, yaw, sigma_xy, sigma_th, q, r.ours)
        tr = self.tracks.get(mid)
        if tr is not None:
            dt = max(t - tr.t, 1e-3)
            jump = math.hypot(x - tr.pose.x, y - tr.pose.y)
            if jump > self.max_speed * dt + 50.0 and tr.jumps < 3:
                tr.jumps += 1  # a jump the robot cannot make: gate it, unless it persists
                self.counts["gated"] += 1
                res.rejected.append((mid, "jump %.0f mm" % jump))
                return
            tr.vx, tr.vy = (x - tr.pose.x) / dt, (y - tr.pose.y) / dt
            tr.pose, tr.t, tr.jumps, tr.misses = pose, t, 0, 0
        else:
            self.tracks[mid] = _Track(pose, t)
        res.robots.append(pose)
