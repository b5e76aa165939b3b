"""Camera frames rendered from known poses: the table with its markers, robot markers at height (host).

For tests and the simulator: a calibrated lens (pinhole with distortion, or fisheye) at a camera pose
looks at the table; every output pixel's ray is intersected with the table plane and with each
robot's marker plane, so perspective, parallax and lens distortion are exact; then blur, noise and
JPEG compression as a phone stream would add them.
"""

import copy
import math

import cv2
import numpy as np

from vision_server.geometry import CameraPose

_TABLE_PX_MM = 0.5  # table texture resolution (mm per texture pixel)
_PLATE_PX_MM = 0.25


def look_at(position, target, up_hint=(0.0, 1.0, 0.0)):
    """CameraPose of a camera at position (mm) looking at target (camera x right, y down, z ahead)."""
    pos = np.asarray(position, dtype=np.float64)
    z = np.asarray(target, dtype=np.float64) - pos
    z /= np.linalg.norm(z)
    up = np.array([0.0, 0.0, 1.0])
    x = np.cross(z, up)
    if np.linalg.norm(x) < 1e-6:  # looking straight down: let the hint say where image-up points
        x = np.cross(z, -np.asarray(up_hint, dtype=np.float64))
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    R = np.vstack([x, y, z])
    rvec, _ = cv2.Rodrigues(R)
    return CameraPose(rvec.ravel(), -R @ pos)


def _marker_image(dictionary, mid, side_px, border_px):
    m = cv2.aruco.generateImageMarker(dictionary, mid, side_px)
    return cv2.copyMakeBorder(
        m, border_px, border_px, border_px, border_px, cv2.BORDER_CONSTANT, value=255
    )


class Renderer:
    """Frames of field (vision_server.field.Field) through calib (lens.Calibration) from camera."""

    def __init__(self, field, calib, camera, table_grey=120):
        self.field = field
        self.calib = calib
        self.camera = camera
        w, h = calib.size
        self.size = (w, h)
        u, v = np.meshgrid(np.arange(w, dtype=np.float64), np.arange(h, dtype=np.float64))
        norm = calib.normalized(np.column_stack([u.ravel(), v.ravel()]))
        self._rays = camera.rays(norm).reshape(h, w, 3)
        self._centre = camera.centre
        self._table = self._table_texture(table_grey)
        self._map_table()
        self._plates = {}

    def with_field(self, field, table_grey=120):
        """The same camera and lens looking at another field's table (the rays are reused)."""
        r = copy.copy(self)
        r.field = field
        r._table = r._table_texture(table_grey)
        r._plates = {}
        return r

    def _table_texture(self, grey):
        tx, ty = self.field.size_mm
        tex = np.full((int(ty / _TABLE_PX_MM), int(tx / _TABLE_PX_MM)), grey, np.uint8)
        # A little printed texture, so the table is not a flat colour.
        rng = np.random.default_rng(0)
        blobs = cv2.resize(
            rng.integers(-12, 12, (40, 60)).astype(np.int16), (tex.shape[1], tex.shape[0])
        )
        tex = np.clip(tex.astype(np.int16) + blobs, 0, 255).astype(np.uint8)
        cv2.rectangle(tex, (0, 0), (tex.shape[1] - 1, tex.shape[0] - 1), 40, 16)
        for m in self.field.markers.values():
            side = int(round(m.size / _TABLE_PX_MM))
            img = _marker_image(self.field.dictionary, m.id, side, side // 6)
            k = int(round(math.degrees(m.yaw) / 90.0)) % 4
            img = np.rot90(img, k)  # counter-clockwise seen from above (texture rows run down -y)
            cx = int(round(m.x / _TABLE_PX_MM))
            cy = int(round((self.field.size_mm[1] - m.y) / _TABLE_PX_MM))
            hh, ww = img.shape
            tex[cy - hh // 2 : cy - hh // 2 + hh, cx - ww // 2 : cx - ww // 2 + ww] = img
        return tex

    def _noise(self, sigma, rng):
        """Gaussian sensor noise (int16 grey levels): a bank of fields drawn once, picked and shifted
        at random each frame (drawing 2 million normals per frame would cost more than the render)."""
        key = round(float(sigma), 3)
        if getattr(self, "_bank_key", None) != key:
            h, w = self.size[1], self.size[0]
            self._bank = [
                np.round(sigma * rng.standard_normal((h, w))).astype(np.int16) for _ in range(4)
            ]
            self._bank_key = key
        n = self._bank[int(rng.integers(len(self._bank)))]
        return np.roll(
            n, (int(rng.integers(n.shape[0])), int(rng.integers(n.shape[1]))), axis=(0, 1)
        )

    def _map_table(self):
        c, d = self._centre, self._rays
        with np.errstate(divide="ignore", invalid="ignore"):
            lam = (0.0 - c[2]) / d[..., 2]
        x = c[0] + lam * d[..., 0]
        y = c[1] + lam * d[..., 1]
        bad = ~(lam > 0)
        mx = (x / _TABLE_PX_MM - 0.5).astype(np.float32)
        my = ((self.field.size_mm[1] - y) / _TABLE_PX_MM - 0.5).astype(np.float32)
        mx[bad] = -1e6
        my[bad] = -1e6
        self._tmx, self._tmy = mx, my

    def _plate(self, mid, marker_size, plate_mm):
        key = (mid, marker_size, plate_mm)
        if key not in self._plates:
            side = int(round(marker_size / _PLATE_PX_MM))
            border = side // 5
            img = _marker_image(self.field.dictionary, mid, side, border)
            n = int(round(plate_mm / _PLATE_PX_MM))
            plate = np.full((n, n), 70, np.uint8)
            o = (n - img.shape[0]) // 2
            plate[o : o + img.shape[0], o : o + img.shape[1]] = img
            self._plates[key] = plate
        return self._plates[key]

    def frame(self, robots=(), blur_px=0.0, noise=0.0, jpeg_quality=0, rng=None, plate_mm=160.0):
        """Greyscale uint8 frame. robots: (marker id, x mm, y mm, yaw rad, marker height mm) of each
        marker centre; blur_px: Gaussian sigma; noise: sigma in grey levels; jpeg_quality: 0 = none."""
        img = cv2.remap(self._table, self._tmx, self._tmy, cv2.INTER_LINEAR, borderValue=25)
        for mid, x, y, yaw, height in robots:
            self._draw_plate(img, mid, x, y, yaw, height, plate_mm)
        if blur_px > 0:
            img = cv2.GaussianBlur(img, (0, 0), blur_px)
        if noise > 0:
            rng = rng or np.random.default_rng()
            img = np.clip(
                img + noise * rng.standard_normal(img.shape, dtype=np.float32), 0, 255
            ).astype(np.uint8)
        if jpeg_quality:
            ok, buf = cv2.imencode(".jpg", img, [cv2.IMWRITE_JPEG_QUALITY, int(jpeg_quality)])
            img = cv2.imdecode(buf, cv2.IMREAD_GRAYSCALE)
        return img

    def _draw_plate(self, img, mid, x, y, yaw, height, plate_mm):
        r = self.field.robot(mid)
        plate = self._plate(mid, r.size, plate_mm)
        half = plate_mm / 2.0
        c, s = math.cos(yaw), math.sin(yaw)
        corners = np.array(
            [
                [x + c * px - s * py, y + s * px + c * py, height]
                for px, py in ((-half, -half), (half, -half), (half, half), (-half, half))
            ]
        )
        pix = self.calib.project(corners, self.camera.rvec, self.camera.tvec)
        w, h = self.size
        x0, y0 = np.floor(pix.min(axis=0)).astype(int) - 2
        x1, y1 = np.ceil(pix.max(axis=0)).astype(int) + 2
        x0, y0, x1, y1 = max(x0, 0), max(y0, 0), min(x1, w), min(y1, h)
        if x1 <= x0 or y1 <= y0:
            return
        d = self._rays[y0:y1, x0:x1]
        cz = self._centre
        lam = (height - cz[2]) / d[..., 2]
        px = cz[0] + lam * d[..., 0] - x
        py = cz[1] + lam * d[..., 1] - y
        lx = c * px + s * py  # into the plate's frame
        ly = -s * px + c * py
        mx = ((lx + half) / _PLATE_PX_MM - 0.5).astype(np.float32)
        my = ((half - ly) / _PLATE_PX_MM - 0.5).astype(np.float32)
        inside = (lam > 0) & (np.abs(lx) < half) & (np.abs(ly) < half)
        patch = cv2.remap(plate, mx, my, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
        region = img[y0:y1, x0:x1]
        region[inside] = patch[inside]


def render_board(
    texture, mm_per_px, R_board, t_board, calib, background=90, blur_px=0.0, noise=0.0, rng=None
):
    """A planar target (texture, mm_per_px) at pose (R_board, t_board: board -> camera, mm) seen by
    calib from the camera origin; board x along texture columns, y along rows. Greyscale uint8."""
    w, h = calib.size
    u, v = np.meshgrid(np.arange(w, dtype=np.float64), np.arange(h, dtype=np.float64))
    norm = calib.normalized(np.column_stack([u.ravel(), v.ravel()]))
    d = np.column_stack([norm, np.ones(len(norm))])
    n = R_board[:, 2]
    lam = (n @ t_board) / (d @ n)
    p = (lam[:, None] * d - t_board) @ R_board  # into the board frame
    mx = (p[:, 0] / mm_per_px - 0.5).reshape(h, w).astype(np.float32)
    my = (p[:, 1] / mm_per_px - 0.5).reshape(h, w).astype(np.float32)
    bad = ~(lam > 0).reshape(h, w)
    mx[bad] = -1e6
    img = cv2.remap(
        texture, mx, my, cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT, borderValue=background
    )
    if blur_px > 0:
        img = cv2.GaussianBlur(img, (0, 0), blur_px)
    if noise > 0:
        rng = rng or np.random.default_rng()
        img = np.clip(img + rng.normal(0, noise, img.shape), 0, 255).astype(np.uint8)
    return img
