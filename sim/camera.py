"""The simulated overhead camera: rendered frames from the true pose, through the real vision server's
Locator, into pose datagrams that cross a lossy, late network (host).

Our robot and the opponents are bodies (box, mast, marker plate) that hide table markers and each
other; with an exposure time they blur along their image motion; the mast can be bumped (bump())
and the light can change (gain).
"""

import math

import cv2
import numpy as np

from portable.angles import wrap
from protocol import datagram
from vision_server.field import Field, Robot
from vision_server.frameclock import FrameClock
from vision_server.geometry import CameraPose
from vision_server.lens import Calibration
from vision_server.locator import Locator
from vision_server.render import Body, Renderer, look_at


def lens_for(cam):
    """The scenario camera's Calibration (pinhole or fisheye) from resolution and field of view."""
    w, h = cam["resolution"]
    f = (w / 2.0) / math.tan(math.radians(cam["hfov_deg"]) / 2.0)
    K = [[f, 0, w / 2.0 - 0.5], [0, f, h / 2.0 - 0.5], [0, 0, 1]]
    if cam["lens"] == "fisheye":
        return Calibration("fisheye", K, cam["distortion"][:4], (w, h))
    return Calibration("pinhole", K, cam["distortion"], (w, h))


def bumped(pose, dx_mm=0.0, dy_mm=0.0, dz_mm=0.0, yaw_deg=0.0, pitch_deg=0.0):
    """CameraPose of a camera whose centre moved by (dx, dy, dz) mm (table frame), turned by yaw_deg
    about the vertical through its centre and tilted by pitch_deg about its own x axis."""
    a, b = math.radians(yaw_deg), math.radians(pitch_deg)
    Rz = np.array([[math.cos(a), -math.sin(a), 0], [math.sin(a), math.cos(a), 0], [0, 0, 1]])
    Rx = np.array([[1, 0, 0], [0, math.cos(b), -math.sin(b)], [0, math.sin(b), math.cos(b)]])
    R = Rx @ pose.R @ Rz.T  # world -> camera: turn the world under it, then tilt the camera
    c = pose.centre + np.array([dx_mm, dy_mm, dz_mm], dtype=np.float64)
    rvec, _ = cv2.Rodrigues(R)
    return CameraPose(rvec.ravel(), -R @ c)


class CameraRig:
    """capture(t, world) renders a frame and returns the datagrams with their delivery times (s)."""

    def __init__(self, sc, rng, field_name="eurobot2025", key=None, opponents=()):
        """opponents: sim.opponents.Opponent of the scenario (their truth, for bodies and metrics)."""
        self.sc = sc
        cam = sc["camera"]
        rb = sc["robot"]
        self.field = Field.load(field_name, [Robot(rb["marker_id"], rb["marker_height_mm"], 70.0)])
        self.calib = lens_for(cam)
        self.pose = look_at(cam["position_mm"], cam["look_at_mm"])
        self.renderer = Renderer(self.field, self.calib, self.pose)
        self.locator = Locator(self.field, self.calib)
        self.rng = rng
        self.key = key
        self.opponents = {o.marker_id: o for o in opponents}
        self.gain = 1.0
        self.seq = 0
        self.frames = 0
        self.dropped = 0  # frames the phone never delivered
        self.log = []  # (t_capture, true x, y, th, est x, y, th, t_delivery, age s) per pose
        self.opp_log = []  # (t_capture, marker id, true x, y, est x, y) per opponent pose
        self.mistaken = 0  # poses sent as ours that were an opponent's marker
        self.cam_log = []  # (t, vision server's camera centre error mm, camera moves seen)
        self.clock = FrameClock() if cam["frame_clock"] else None  # the vision server's fit
        self._last_arrival = -1.0
        self._hold = (-1.0, -1.0)  # [start, end) s: frames reaching the server now are held

    def period_us(self):
        """The phone's capture period (us): 1/fps off by period_drift_ppm."""
        cam = self.sc["camera"]
        return int(round(1e6 / cam["fps"] * (1.0 + cam["period_drift_ppm"] * 1e-6)))

    def latency(self, t_c):
        """Glass-to-server latency (s) of a frame captured at t_c: normal jitter, exponential tail,
        the scenario's steps; MJPEG over TCP keeps order and releases held frames together."""
        cam = self.sc["camera"]
        ms = cam["latency_ms"] + cam["jitter_ms"] * self.rng.standard_normal()
        if cam["latency_tail_ms"] > 0:
            ms += self.rng.exponential(cam["latency_tail_ms"])
        for t_step, add_ms in cam["latency_steps"]:
            if t_c >= t_step:
                ms += add_ms
        t_a = t_c + max(0.0, ms) / 1000.0
        if cam["burst_every_s"] > 0 and t_a >= self._hold[1]:
            # The next hold starts after an exponential wait (mean burst_every_s).
            if self.rng.random() < (1.0 / cam["fps"]) / cam["burst_every_s"]:
                self._hold = (t_a, t_a + cam["burst_hold_ms"] / 1000.0)
        if self._hold[0] <= t_a < self._hold[1]:
            t_a = self._hold[1]
        t_a = max(t_a, self._last_arrival + 0.0005)  # in order, 0.5 ms apart at least
        self._last_arrival = t_a
        return t_a - t_c

    def bump(self, dx_mm=0.0, dy_mm=0.0, dz_mm=0.0, yaw_deg=0.0, pitch_deg=0.0):
        """The mast moved (see bumped()): render from there from now on."""
        self.pose = bumped(self.pose, dx_mm, dy_mm, dz_mm, yaw_deg, pitch_deg)
        self.renderer.move_camera(self.pose)

    def bodies(self, t, world):
        """Body of our robot (as the world has it now; none if robot.body_mm is null) and of each
        opponent at t (s)."""
        rb = self.sc["robot"]
        out = []
        if rb["body_mm"] is not None:
            x, y, th = world.marker_pose()
            length, width, height = rb["body_mm"]
            out.append(Body(rb["marker_id"], x, y, th, rb["marker_height_mm"], (length, width),
                            height, v=world.table_twist(), z=world.z))  # fmt: skip
        for o in self.opponents.values():
            ox, oy, oth = o.pose(t)
            length, width, height = o.body_mm
            out.append(Body(o.marker_id, ox, oy, oth, o.marker_height, (length, width), height,
                            v=o.twist(t), grey=(135, 95, 75)))  # fmt: skip
        return out

    def render(self, t, world):
        """The frame captured at t (s) of the world as it is now. Without a body our robot is its
        marker plate alone, as the renderer drew it before bodies."""
        cam, rb = self.sc["camera"], self.sc["robot"]
        plates = []
        if rb["body_mm"] is None:
            x, y, th = world.marker_pose()
            plates = [(rb["marker_id"], x, y, th, rb["marker_height_mm"] + world.z)]
        return self.renderer.frame(plates, bodies=self.bodies(t, world), blur_px=cam["blur_px"],
                                   noise=cam["noise"], rng=self.rng, gain=self.gain,
                                   exposure_s=cam["exposure_ms"] / 1000.0,
                                   rolling_shutter_s=cam["rolling_shutter_ms"] / 1000.0)  # fmt: skip

    def due(self, t):
        return not any(a <= t < b for a, b in self.sc["camera"]["blackouts"])

    def capture(self, t_c, world):
        """Datagrams [(t_delivery, bytes)] of a frame captured at t_c (s) of the world as it is now."""
        cam, net, rb = self.sc["camera"], self.sc["network"], self.sc["robot"]
        if cam["drop"] > 0 and self.rng.random() < cam["drop"]:
            self.dropped += 1  # the phone skipped it: never rendered, never arrives
            return []
        x, y, th = world.marker_pose()
        img = self.render(t_c, world)
        self.frames += 1
        t_arrival = t_c + self.latency(t_c)  # the frame reaches the vision server
        res = self.locator.process(img, t=t_arrival)
        # The vision server's stamp: its arrival, or with the frame clock the fitted capture clock.
        stamp = self.clock.arrive(t_arrival) if self.clock is not None else t_arrival
        cam_est = self.locator.camera
        err_c = (
            None if cam_est is None else float(np.linalg.norm(cam_est.centre - self.pose.centre))
        )
        self.cam_log.append((t_c, err_c, self.locator.camera_moves))
        out = []
        for p in res.robots:
            if p.id != rb["marker_id"]:
                o = self.opponents.get(p.id)
                if o is not None:
                    ox, oy, _oth = o.pose(t_c)
                    self.opp_log.append((t_c, p.id, ox, oy, p.x, p.y))
            self.seq += 1
            age = cam["processing_ms"] + (t_arrival - stamp) * 1000.0
            data = datagram.encode_pose(
                (p.id, p.x, p.y, p.theta, age, p.sigma_xy, p.sigma_theta, self.seq), self.key
            )
            lost = self.rng.random() < net["loss"]
            d = max(0.0, net["delay_ms"] + net["jitter_ms"] * self.rng.standard_normal()) / 1000.0
            t_del = t_arrival + cam["processing_ms"] / 1000.0 + d  # sent after processing
            if p.id != rb["marker_id"]:
                if not lost:
                    out.append((t_del, data))
                continue
            self.log.append((t_c, x, y, th, p.x, p.y, p.theta, None if lost else t_del, age / 1e3))
            if not lost and self._nearer_an_opponent(t_c, p, x, y):
                self.mistaken += 1
            if not lost:
                out.append((t_del, data))
        return out

    def _nearer_an_opponent(self, t, p, x, y):
        """A pose sent as ours that lies nearer an opponent than our robot (and 50 mm off ours)."""
        d = math.hypot(p.x - x, p.y - y)
        for o in self.opponents.values():
            ox, oy, _ = o.pose(t)
            if d > 50.0 and math.hypot(p.x - ox, p.y - oy) < d:
                return True
        return False

    def opponent_stats(self):
        """Per opponent: poses, the vision server's tracking RMSE against its truth (mm)."""
        out = {}
        for mid in self.opponents:
            rows = [r for r in self.opp_log if r[1] == mid]
            err = np.array([math.hypot(r[4] - r[2], r[5] - r[3]) for r in rows])
            out[str(mid)] = {"poses": len(rows),
                             "rmse_mm": float(np.sqrt(np.mean(err**2))) if len(err) else None,
                             "max_mm": float(err.max()) if len(err) else None}  # fmt: skip
        return out

    def stats(self):
        """Camera figures against the truth at capture time."""
        if not self.log:
            return {
                "poses": 0,
                "frames": self.frames,
                "flip_rate": 0.0,
                "pos_mean_err_mm": None,
                "latency_ms": None,
            }
        a = np.array([r[:7] for r in self.log])
        err = np.hypot(a[:, 4] - a[:, 1], a[:, 5] - a[:, 2])
        dth = np.abs(wrap(a[:, 6] - a[:, 3]))
        # A flip (the thesis' word) is a pose that jumped away from the robot: 20 mm off or more.
        flips = err > 20.0
        good = err[~flips]
        lat = [r[7] - r[0] for r in self.log if r[7] is not None]
        # The delay the filter's cam_delay must be: capture to arrival less the datagram's age.
        dly = [r[7] - r[8] - r[0] for r in self.log if r[7] is not None]
        return {"poses": int(len(self.log)), "frames": self.frames, "flip_rate": float(flips.mean()),
                "pos_mean_err_mm": float(good.mean()) if len(good) else None,
                "yaw_mean_err_deg": float(np.degrees(dth.mean())),
                "latency_ms": float(np.mean(lat) * 1000.0) if lat else None,
                "delay_ms": float(np.median(dly) * 1000.0) if dly else None,
                "dropped": self.dropped,
                "clock": self.clock.status() if self.clock is not None else None}  # fmt: skip
