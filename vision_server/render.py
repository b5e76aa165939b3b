"""Camera frames rendered from known poses: the table with its markers, robot markers at height (host).

For tests and the simulator: a calibrated lens (pinhole with distortion, or fisheye) at a camera pose
looks at the table; every output pixel's ray is intersected with the table plane and with each
robot's marker plane, so perspective, parallax and lens distortion are exact. A sensor pixel
integrates the light over its area: the table and the marker plates are sampled at SUPERSAMPLE x
SUPERSAMPLE points a pixel and averaged (sampling each pixel's centre alone puts every edge on a pixel
boundary: a marker's corners came out up to 0.8 px off, its yaw 2 degrees, docs/vision.md). Then
blur, noise and JPEG compression as a phone stream would add them.
"""

import copy
import math

import cv2
import numpy as np

from vision_server.geometry import CameraPose

_TABLE_PX_MM = 0.5  # table texture resolution (mm per texture pixel)
_PLATE_PX_MM = 0.25
SUPERSAMPLE = 4  # samples a pixel along each axis, table and marker plates (area sampling)
_WINDOWS = (2, 3, 4, 6, 8, 12, 16, 24, 32)  # texels: half sides of the plate's min/max filters


def _offsets(n):
    """n x n sub-pixel sample offsets (px) over a pixel centred on 0: (dx, dy) pairs, one in each
    cell of an n x n grid and shifted within it so that all n^2 dx differ, and all n^2 dy (an edge
    along a pixel row or column is then resolved to 1/n^2 px, not 1/n)."""
    k = np.arange(n)
    return [(float((c * n + r + 0.5) / n**2 - 0.5), float((r * n + c + 0.5) / n**2 - 0.5))
            for r in k for c in k]  # fmt: skip


_VIEWS = {}  # Renderer._look's views, oldest first
_VIEWS_KEPT = 3  # a 1080p view holds ~60 MB


def _planes(a):
    """a (h, w, 3) as a view of three contiguous (h, w) planes: a[..., k] then runs along rows (the
    ray casts work on one component at a time)."""
    return np.ascontiguousarray(np.moveaxis(a, 2, 0)).transpose(1, 2, 0)


def _pick(a, rows, cols):
    """Values of a (a scalar, an (h, 1) per-row array or an (h, w) array) at pixels rows, cols."""
    if np.ndim(a) == 0:
        return a
    return a[rows, 0] if a.shape[1] == 1 else a[rows, cols]


def _ray_steps(rays):
    """Per pixel, the change of its ray (table frame) per pixel along x and along y: (du, dv), each
    the x, y, z arrays shaped like rays (h, w, 3) less its last axis; a sub-pixel sample's ray is
    rays + dx * du + dy * dv. Differenced a component at a time: contiguous arrays out."""
    g = [np.gradient(rays[..., k]) for k in range(3)]  # along rows (axis 0), columns (axis 1)
    return tuple(a[1] for a in g), tuple(a[0] for a in g)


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


def _turned(r, c, s):
    """Table-frame vectors r (..., 3), or their x, y, z arrays, in a frame turned by the angle of
    cosine c and sine s (scalars or arrays that broadcast): a tuple of its x, y, z arrays."""
    x, y, z = (r[..., 0], r[..., 1], r[..., 2]) if isinstance(r, np.ndarray) else r
    tx, ty, tmp = c * x, c * y, s * y
    tx += tmp  # in place: the values of c x + s y and -s x + c y
    ty += np.multiply(-s, x, out=tmp)
    return (tx, ty, z)


def _marker_image(dictionary, mid, side_px, border_px):
    m = cv2.aruco.generateImageMarker(dictionary, mid, side_px)
    return cv2.copyMakeBorder(
        m, border_px, border_px, border_px, border_px, cv2.BORDER_CONSTANT, value=255
    )


class Body:
    """A robot as the camera sees it: a box of its footprint (length x width, mm) and height (mm)
    centred on (x, y) mm with yaw rad, a mast up to the marker plate where the marker sits higher
    than the box, and the plate (marker id, at marker height mm) on top. v: table-frame twist
    (vx mm/s, vy mm/s, wz rad/s) for motion blur and the rolling shutter; z: mm off the table
    (a robot lifted by hand)."""

    def __init__(self, mid, x, y, yaw, height, footprint=(300.0, 300.0), body_height=300.0,
                 mast_mm=30.0, v=(0.0, 0.0, 0.0), grey=(150, 105, 85), z=0.0):  # fmt: skip
        self.mid, self.x, self.y, self.yaw, self.height = (
            int(mid),
            float(x),
            float(y),
            float(yaw),
            float(height),
        )
        self.footprint = (float(footprint[0]), float(footprint[1]))
        self.body_height = min(float(body_height), self.height)
        self.mast_mm = float(mast_mm)
        self.v = tuple(float(a) for a in v)
        self.grey = grey  # top, sides along the robot's x, sides along its y (grey levels)
        self.z = float(z)


def _slab(o, d, lo, hi):
    """Ray-box entry: (t_near, axis of the entry face) per ray; t_near = inf where the ray misses.
    o, d: three arrays each (x, y, z of origins and of directions, box frame); lo, hi: box corners."""
    near = far = axis = None
    with np.errstate(divide="ignore", invalid="ignore"):
        for k in range(3):
            t1 = np.divide(lo[k] - o[k], d[k])
            t2 = np.divide(hi[k] - o[k], d[k])
            a, b = np.minimum(t1, t2), np.maximum(t1, t2, out=t2)
            if near is None:
                near, far, axis = a, b, np.zeros(a.shape, np.int8)
            else:  # in place: the same values as the np.where and min/max of fresh arrays
                axis[a > near] = k
                np.maximum(near, a, out=near)
                np.minimum(far, b, out=far)
        miss = ~((near <= far) & (near > 0))
    near[miss] = np.inf
    return near, axis


def motion_kernel(dx_px, dy_px):
    """Normalised line kernel along an image displacement (px): the blur of a moving object
    exposed for the time it takes to move by (dx, dy). None if under half a pixel."""
    n = math.hypot(dx_px, dy_px)
    if n < 0.5:
        return None
    r = int(math.ceil(n / 2.0)) + 1
    k = np.zeros((2 * r + 1, 2 * r + 1), np.float32)
    steps = max(2, int(math.ceil(n * 4)))
    for i in range(steps + 1):
        f = i / steps - 0.5
        x, y = r + f * dx_px, r + f * dy_px
        x0, y0 = int(math.floor(x)), int(math.floor(y))
        ax, ay = x - x0, y - y0
        for xx, yy, w in ((x0, y0, (1 - ax) * (1 - ay)), (x0 + 1, y0, ax * (1 - ay)),
                          (x0, y0 + 1, (1 - ax) * ay), (x0 + 1, y0 + 1, ax * ay)):  # fmt: skip
            if 0 <= xx < k.shape[1] and 0 <= yy < k.shape[0]:
                k[yy, xx] += w
    return k / k.sum()


class Renderer:
    """Frames of field (vision_server.field.Field) through calib (lens.Calibration) from camera;
    supersample: samples a pixel along each axis for the table and the plates (1: the pixel's centre
    alone, as before area sampling)."""

    def __init__(self, field, calib, camera, table_grey=120, supersample=SUPERSAMPLE):
        self.supersample = max(1, int(supersample))
        self.field = field
        self.calib = calib
        self.camera = camera
        w, h = calib.size
        self.size = (w, h)
        self._table_grey = table_grey
        self._look(camera)
        self._plates = {}
        self._ranges = {}  # (id of a plate, r): the plate, its min and max over r texels around

    def with_field(self, field, table_grey=120):
        """The same camera and lens looking at another field's table (the rays are reused)."""
        r = copy.copy(self)
        r.field = field
        r._table_grey = table_grey
        r._look(r.camera)
        r._plates = {}
        r._ranges = {}
        return r

    def move_camera(self, camera):
        """The camera was moved (bumped): render from CameraPose camera from now on."""
        self._look(camera)

    def _look(self, camera):
        """Rays, table texture and the table as seen from camera: computed once per view in this
        process (the simulator's runs and the tests share lenses, camera poses and fields), kept
        read-only."""
        self.camera = camera
        self._centre = camera.centre
        c, f = self.calib, self.field
        key = (c.model, c.K.tobytes(), c.D.tobytes(), c.size, camera.rvec.tobytes(),
               camera.tvec.tobytes(), f.dictionary_name, tuple(f.size_mm),
               tuple((m.id, m.x, m.y, m.size, m.yaw) for m in f.markers.values()),
               self._table_grey, self.supersample)  # fmt: skip
        hit = _VIEWS.pop(key, None)
        if hit is None:
            w, h = self.size
            u, v = np.meshgrid(np.arange(w, dtype=np.float64), np.arange(h, dtype=np.float64))
            norm = c.normalized(np.column_stack([u.ravel(), v.ravel()]))
            self._rays = _planes(camera.rays(norm).reshape(h, w, 3))
            self._table = self._table_texture(self._table_grey)
            self._map_table()
            hit = (self._rays, self._table, self._table_img)
            for a in hit:
                a.flags.writeable = False
        while len(_VIEWS) >= _VIEWS_KEPT:
            _VIEWS.pop(next(iter(_VIEWS)))
        _VIEWS[key] = hit  # the most recent last
        self._rays, self._table, self._table_img = hit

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
        """Gaussian sensor noise of sigma grey levels (float32, the frame's shape): a view into a
        field of twice the frame's size drawn once per sigma, at a random offset each frame. Drawing
        2 million normals per frame would cost more than the rest of the render; h x w offsets of two
        fields keep frames' noise as good as independent for the detector and the averages."""
        key = round(float(sigma), 6)
        w, h = self.size
        if getattr(self, "_bank_key", None) != key:
            self._bank = [sigma * rng.standard_normal((2 * h, 2 * w), dtype=np.float32)
                          for _ in range(2)]  # fmt: skip
            self._bank_key = key
        k, oy, ox = (int(v) for v in rng.integers((2, h, w)))
        return self._bank[k][oy : oy + h, ox : ox + w]

    def _map_table(self):
        """The table as this camera sees it (uint8), each pixel the mean of SUPERSAMPLE^2 samples
        over its area: the table is fixed, so this is done once per camera pose and texture. A
        sample's texture position is its pixel centre's moved along the local texture steps."""
        c, d = self._centre, self._rays
        with np.errstate(divide="ignore", invalid="ignore"):
            lam = (0.0 - c[2]) / d[..., 2]
        bad = ~(lam > 0)
        mx = (c[0] + lam * d[..., 0]) / _TABLE_PX_MM - 0.5
        my = (self.field.size_mm[1] - (c[1] + lam * d[..., 1])) / _TABLE_PX_MM - 0.5
        mx[bad] = my[bad] = -1e6
        mx, my = mx.astype(np.float32), my.astype(np.float32)
        # Texture steps a pixel (texels); none across the horizon (rays that miss the table).
        (mxu, mxv), (myu, myv) = [
            [
                np.where(np.abs(g) < 1e3, g, 0).astype(np.float32)
                for g in np.gradient(a, axis=(1, 0))
            ]
            for a in (mx, my)
        ]
        acc = np.zeros(mx.shape, np.float32)
        for ox, oy in _offsets(self.supersample):
            sx, sy = mx + (ox * mxu + oy * mxv), my + (ox * myu + oy * myv)
            acc += cv2.remap(self._table, sx, sy, cv2.INTER_LINEAR, borderValue=25)
        self._table_img = np.clip(acc / self.supersample**2 + 0.5, 0, 255).astype(np.uint8)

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

    def frame(self, robots=(), blur_px=0.0, noise=0.0, jpeg_quality=0, rng=None, plate_mm=160.0,
              bodies=(), exposure_s=0.0, rolling_shutter_s=0.0, gain=1.0):  # fmt: skip
        """Greyscale uint8 frame. robots: (marker id, x mm, y mm, yaw rad, marker height mm) of each
        marker centre, drawn as plates alone; bodies: Body robots (box, mast, plate) that hide what
        lies behind them, each blurred along its image motion over exposure_s and seen through a
        rolling shutter of rolling_shutter_s (top to bottom row, s; 0 = global); gain: exposure
        factor on every grey level; blur_px: Gaussian sigma; noise: sigma in grey levels;
        jpeg_quality: 0 = none."""
        img = self._table_img.copy()
        for mid, x, y, yaw, height in robots:
            self._draw_plate(img, mid, x, y, yaw, height, plate_mm)
        c = self._centre
        for b in sorted(bodies, key=lambda b: -math.hypot(b.x - c[0], b.y - c[1])):
            self._draw_body(img, b, exposure_s, rolling_shutter_s, plate_mm)  # far ones first
        if gain != 1.0:
            img = np.clip(img.astype(np.float32) * gain + 0.5, 0, 255).astype(np.uint8)
        if blur_px > 0:
            img = cv2.GaussianBlur(img, (0, 0), blur_px)
        if noise > 0:
            rng = rng or np.random.default_rng()
            z = self._noise(noise, rng) + img
            img = np.clip(z, 0, 255, out=z).astype(np.uint8)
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
        du, dv = self._steps(x0, y0, x1, y1)
        cz = self._centre
        ox, oy = cz[0] - x, cz[1] - y  # the camera centre and the rays in the plate's frame
        o = (c * ox + s * oy, -s * ox + c * oy, cz[2])
        loc = [_turned(r, c, s) for r in (d, du, dv)]
        cover, col = self._plate_samples(plate, half, height, o, *loc)
        region = img[y0:y1, x0:x1].astype(np.float32)
        img[y0:y1, x0:x1] = np.clip(region * (1.0 - cover) + col + 0.5, 0, 255).astype(np.uint8)

    def _steps(self, x0, y0, x1, y1):
        """_ray_steps of the pixels [y0:y1, x0:x1], differenced with their neighbours in the frame."""
        h, w = self._rays.shape[:2]
        a0, b0, a1, b1 = max(x0 - 1, 0), max(y0 - 1, 0), min(x1 + 1, w), min(y1 + 1, h)
        r, c = slice(y0 - b0, y1 - b0), slice(x0 - a0, x1 - a0)
        return tuple(tuple(a[r, c] for a in g) for g in _ray_steps(self._rays[b0:b1, a0:a1]))

    def _plate_samples(self, plate, half, z, o, d, du, dv):
        """Coverage (0-1) and coverage-weighted grey of a plate image (half side half mm, centred on
        the origin of a local frame, at height z mm there) over each pixel: SUPERSAMPLE^2 rays a
        pixel from o (camera centre, local frame, mm) along d + dx du + dy dv (local frame).

        Adaptive, with the result of sampling every pixel: a pixel whose samples all fall outside
        the plate has coverage 0, one whose samples and their bilinear texels all lie on texels of
        one grey v has coverage 1 and grey v exactly (the mean of n^2 equal values); the samples
        are taken at the other pixels alone (the plate's outline, the marker's edges)."""
        shape = d[0].shape
        cover = np.zeros(shape, np.float32)
        grey = np.zeros(shape, np.float32)
        a0, a1, b0, b1, front = self._footprint(half, z, o, d, du, dv)
        # a: texture columns, b: texture rows (texels) the samples fall within where front.
        side = plate.shape[0]
        eps = 0.05  # texels: float rounding of the bounds and the maps, remap's 1/32 texel grid
        with np.errstate(invalid="ignore"):
            out = front & ((a1 < -0.5 - eps) | (a0 > side - 0.5 + eps) | (b1 < -0.5 - eps)
                           | (b0 > side - 0.5 + eps))  # fmt: skip
            inner = (
                front & (a0 >= eps) & (a1 < side - 1 - eps) & (b0 >= eps) & (b1 < side - 1 - eps)
            )
        uni = np.zeros(shape, bool)
        if inner.any():
            # Texels read: floor(a0 - eps) .. floor(a1 + eps) + 1 (bilinear), likewise rows.
            ia0, ia1 = np.floor(a0[inner] - eps), np.floor(a1[inner] + eps) + 1
            ib0, ib1 = np.floor(b0[inner] - eps), np.floor(b1[inner] + eps) + 1
            ic, jc = np.floor(0.5 * (ia0 + ia1)), np.floor(0.5 * (ib0 + ib1))
            need = np.maximum(np.maximum(ic - ia0, ia1 - ic), np.maximum(jc - ib0, ib1 - jc))
            r = next((k for k in _WINDOWS if k >= need.max()), _WINDOWS[-1])
            lo, hi = self._plate_range(plate, r)
            ic, jc = ic.astype(np.intp), jc.astype(np.intp)
            ok = (need <= r) & (lo[jc, ic] == hi[jc, ic])
            uni[inner] = ok
            cover[uni] = 1.0
            grey[uni] = lo[jc[ok], ic[ok]]
        rest = np.flatnonzero(~(out | uni))
        if len(rest):
            rows, cols = np.divmod(rest, shape[1])
            pick = [[_pick(a, rows, cols) for a in v] for v in (o, d, du, dv)]
            c, g = self._samples(plate, half, z, *pick)
            cover.flat[rest], grey.flat[rest] = c, g
        return cover, grey

    def _samples(self, plate, half, z, o, d, du, dv):
        """_plate_samples of pixels given as flat arrays, every sample taken: all samples at once,
        one row each (sums of 0/1 coverages and of integer greys are exact in any order)."""
        n = self.supersample
        off = np.array(_offsets(n))
        ox, oy = off[:, :1], off[:, 1:]
        dx, dy, dz = (d[k] + ox * du[k] + oy * dv[k] for k in range(3))
        with np.errstate(divide="ignore", invalid="ignore"):
            t = (z - o[2]) / dz
        lx, ly = o[0] + t * dx, o[1] + t * dy
        inside = (t > 0) & (np.abs(lx) < half) & (np.abs(ly) < half)
        mx = np.where(inside, (lx + half) / _PLATE_PX_MM - 0.5, 0).astype(np.float32)
        my = np.where(inside, (half - ly) / _PLATE_PX_MM - 0.5, 0).astype(np.float32)
        patch = cv2.remap(plate, mx, my, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
        cover = inside.sum(axis=0, dtype=np.float32)
        grey = np.where(inside, patch, 0).sum(axis=0, dtype=np.float32)
        return cover / float(n * n), grey / float(n * n)

    def _footprint(self, half, z, o, d, du, dv):
        """The plate-texture box (texels: columns a0..a1, rows b0..b1) holding all of each pixel's
        samples; front: all their rays meet the plate plane in front of the camera (else the box
        says nothing). A sample's ray d + a du + b dv (|a|, |b| <= e) meets it at t / (1 + q), q =
        (a du_z + b dv_z) / d_z, |q| <= r < 1: t (a du + b dv - q d) / (1 + q) off the centre's."""
        e = max(abs(v) for p in _offsets(self.supersample) for v in p)
        with np.errstate(divide="ignore", invalid="ignore"):
            t = (z - o[2]) / d[2]
            r = e * (np.abs(du[2]) + np.abs(dv[2])) / np.abs(d[2])
            front = (t > 0) & (r < 0.5)
            k = t / (1.0 - r)
            cx, cy = o[0] + t * d[0], o[1] + t * d[1]
            rx = k * (e * (np.abs(du[0]) + np.abs(dv[0])) + r * np.abs(d[0]))
            ry = k * (e * (np.abs(du[1]) + np.abs(dv[1])) + r * np.abs(d[1]))
        a0 = (cx - rx + half) / _PLATE_PX_MM - 0.5
        a1 = (cx + rx + half) / _PLATE_PX_MM - 0.5
        b0, b1 = (half - cy - ry) / _PLATE_PX_MM - 0.5, (half - cy + ry) / _PLATE_PX_MM - 0.5
        return a0, a1, b0, b1, front

    def _plate_range(self, plate, r):
        """Min and max of plate over the (2r + 1)^2 texels centred on each texel (cached)."""
        key = (id(plate), r)
        if key not in self._ranges:
            k = np.ones((2 * r + 1, 2 * r + 1), np.uint8)
            self._ranges[key] = (plate, cv2.erode(plate, k), cv2.dilate(plate, k))
        return self._ranges[key][1:]

    def _body_bbox(self, b, pad_mm, plate_mm):
        """Pixel box (x0, y0, x1, y1) holding body b with pad_mm around it, or None off-frame."""
        hl = max(0.5 * math.hypot(*b.footprint), 0.75 * plate_mm) + pad_mm
        pts = np.array([[b.x + sx * hl, b.y + sy * hl, z] for sx in (-1, 1) for sy in (-1, 1)
                        for z in (b.z, b.z + b.height)])  # fmt: skip
        pix = self.calib.project(pts, self.camera.rvec, self.camera.tvec)
        if not np.all(np.isfinite(pix)):
            return None
        w, h = self.size
        x0, y0 = np.floor(pix.min(axis=0)).astype(int) - 4
        x1, y1 = np.ceil(pix.max(axis=0)).astype(int) + 4
        x0, y0, x1, y1 = max(x0, 0), max(y0, 0), min(x1, w), min(y1, h)
        if x1 <= x0 or y1 <= y0:
            return None
        return x0, y0, x1, y1

    def _plate_bbox(self, b, pad_mm, plate_mm, box):
        """Pixel box (x0, y0, x1, y1) of body b's plate with pad_mm around it, within box, or None."""
        hl = 0.75 * plate_mm + pad_mm
        z = b.z + b.height
        pts = np.array([[b.x + sx * hl, b.y + sy * hl, z] for sx in (-1, 1) for sy in (-1, 1)])
        return self._pixel_rect(pts, 2, box)

    def _pixel_rect(self, pts, margin, box):
        """Pixel box (x0, y0, x1, y1) of table points pts (mm) seen from the camera, margin px
        around them, within box; box if a point does not project, None if nothing is left."""
        pix = self.calib.project(pts, self.camera.rvec, self.camera.tvec)
        if not np.all(np.isfinite(pix)):
            return box
        x0, y0 = np.floor(pix.min(axis=0)).astype(int) - margin
        x1, y1 = np.ceil(pix.max(axis=0)).astype(int) + margin
        x0, y0, x1, y1 = max(x0, box[0]), max(y0, box[1]), min(x1, box[2]), min(y1, box[3])
        if x1 <= x0 or y1 <= y0:
            return None
        return int(x0), int(y0), int(x1), int(y1)

    def _solid_rect(self, b, hx, hy, z0, z1, dts, box):
        """Pixel box (x0, y0, x1, y1) within box that holds a box of half sides hx, hy (mm, body b's
        frame) between heights z0 and z1 (mm) wherever b is over the times dts (s, first and last
        row's), or None: its yaw range widens it by at most its half diagonal times the angle."""
        vx, vy, wz = b.v
        c, s = abs(math.cos(b.yaw + wz * dts[0])), abs(math.sin(b.yaw + wz * dts[0]))
        turn = math.hypot(hx, hy) * abs(wz * (dts[1] - dts[0]))
        ex, ey = c * hx + s * hy + turn + 1.0, s * hx + c * hy + turn + 1.0
        xs = [b.x + vx * dts[0], b.x + vx * dts[1]]
        ys = [b.y + vy * dts[0], b.y + vy * dts[1]]
        pts = np.array([[x, y, z] for x in (min(xs) - ex, max(xs) + ex)
                        for y in (min(ys) - ey, max(ys) + ey) for z in (z0, z1)])  # fmt: skip
        return self._pixel_rect(pts, 4, box)

    def _draw_body(self, img, b, exposure_s, rolling_shutter_s, plate_mm):
        """Ray-cast body b (box, mast, plate; nearest surface wins) into img in place."""
        vx, vy, wz = b.v
        pad = math.hypot(vx, vy) * (abs(rolling_shutter_s) + exposure_s) + 10.0
        box = self._body_bbox(b, pad, plate_mm)
        if box is None:
            return
        x0, y0, x1, y1 = box
        d = self._rays[y0:y1, x0:x1]
        cz = self._centre
        # Rolling shutter: each row sees the robot where it is at that row's time.
        rows = np.arange(y0, y1, dtype=np.float64)
        dt = rolling_shutter_s * (rows / self.size[1] - 0.5)
        bx = (b.x + vx * dt)[:, None]
        by = (b.y + vy * dt)[:, None]
        yaw = (b.yaw + wz * dt)[:, None]
        cs, sn = np.cos(yaw), np.sin(yaw)
        ox, oy = cz[0] - bx, cz[1] - by
        # Camera centre and rays in the robot's frame (per row, for the rolling shutter).
        o = (cs * ox + sn * oy, -sn * ox + cs * oy, np.full_like(ox, cz[2] - b.z))
        length, width = b.footprint
        hb = b.body_height
        m = b.mast_mm / 2.0
        top, side_x, side_y = b.grey
        shade = np.array([side_x, side_y, top], np.float32)  # by the axis of the face hit
        # Box and mast at each pixel's centre (their outlines only hide what lies behind them),
        # ray-cast only over the pixels that can see them (the body box also holds the plate and
        # the motion pad; a ray elsewhere misses, t = inf as the slab would find).
        col = np.zeros(d.shape[:2], np.float32)
        hit = np.zeros(d.shape[:2], bool)
        dts = (float(dt[0]), float(dt[-1]))
        rb = self._solid_rect(b, length / 2.0, width / 2.0, b.z, b.z + hb, dts, box)
        rm = None
        if b.height - hb > 5.0:
            rm = self._solid_rect(b, m, m, b.z + hb, b.z + b.height, dts, box)
        pb = self._plate_bbox(b, pad, plate_mm, box)
        if pb is not None:  # as tight as its yaw lets (pixels outside see no plate: cover 0)
            zp = b.z + b.height
            pb = self._solid_rect(b, plate_mm / 2.0, plate_mm / 2.0, zp, zp, dts, pb)
        # The rays in the robot's frame, turned once over the pixels that need them: [uy0:, ux0:].
        need = [q for q in (rb, rm, pb) if q is not None]
        if need:
            ux0, uy0 = min(q[0] for q in need), min(q[1] for q in need)
            ux1, uy1 = max(q[2] for q in need), max(q[3] for q in need)
            r = slice(uy0 - y0, uy1 - y0)
            dl = _turned(d[r, ux0 - x0 : ux1 - x0], cs[r], sn[r])
        rects = [q for q in (rb, rm) if q is not None]
        if rects:
            sx0, sy0 = min(q[0] for q in rects), min(q[1] for q in rects)
            sx1, sy1 = max(q[2] for q in rects), max(q[3] for q in rects)
            t_box = np.full((sy1 - sy0, sx1 - sx0), np.inf)
            t_mast = np.full(t_box.shape, np.inf)
            ax_box = np.zeros(t_box.shape, np.int8)
            ax_mast = ax_box if rm is None else np.zeros(t_box.shape, np.int8)
            for q, lo, hi, t, ax in (
                (rb, (-length / 2, -width / 2, 0.0), (length / 2, width / 2, hb), t_box, ax_box),
                (rm, (-m, -m, hb), (m, m, b.height), t_mast, ax_mast),
            ):
                if q is None:
                    continue
                r, c = slice(q[1] - y0, q[3] - y0), slice(q[0] - x0, q[2] - x0)
                s_r, s_c = slice(q[1] - sy0, q[3] - sy0), slice(q[0] - sx0, q[2] - sx0)
                u_r, u_c = slice(q[1] - uy0, q[3] - uy0), slice(q[0] - ux0, q[2] - ux0)
                t[s_r, s_c], ax[s_r, s_c] = _slab([a[r] for a in o], [a[u_r, u_c] for a in dl],
                                                  lo, hi)  # fmt: skip
            best = np.minimum(t_box, t_mast)
            hit_s = np.isfinite(best)
            col_s = np.zeros(t_box.shape, np.float32)
            sel = hit_s & (t_box <= best)
            col_s[sel] = shade[ax_box[sel]]
            sel = hit_s & (t_mast <= best) & (t_box > best)
            col_s[sel] = 0.8 * shade[ax_mast[sel]]
            r, c = slice(sy0 - y0, sy1 - y0), slice(sx0 - x0, sx1 - x0)
            col[r, c], hit[r, c] = col_s, hit_s
        # ... the plate on top of them over each pixel's area (the marker's edges are measured).
        plate = self._plate(b.mid, self.field.robot(b.mid).size, plate_mm)
        cover = np.zeros(col.shape, np.float32)
        grey = np.zeros(col.shape, np.float32)
        if pb is not None:  # the plate's own pixels only: its samples are the costly part
            px0, py0, px1, py1 = pb
            r, c = slice(py0 - y0, py1 - y0), slice(px0 - x0, px1 - x0)
            du, dv = self._steps(px0, py0, px1, py1)
            u_r, u_c = slice(py0 - uy0, py1 - uy0), slice(px0 - ux0, px1 - ux0)
            loc = [[a[u_r, u_c] for a in dl]] + [_turned(a, cs[r], sn[r]) for a in (du, dv)]
            cover[r, c], grey[r, c] = self._plate_samples(plate, plate_mm / 2.0, b.height,
                                                          [a[r] for a in o], *loc)  # fmt: skip
        bare = (1.0 - cover) * hit  # in place below: the values of the plain expressions
        alpha = cover + bare
        bare *= col
        bare += grey
        col = np.divide(bare, np.maximum(alpha, 1e-6), out=bare)
        if exposure_s > 0:
            # The marker's image velocity times the exposure time: a line kernel along it.
            zm = b.z + b.height
            ends = np.array([[b.x, b.y, zm], [b.x + vx * exposure_s, b.y + vy * exposure_s, zm]])
            pix = self.calib.project(ends, self.camera.rvec, self.camera.tvec)
            k = motion_kernel(*(pix[1] - pix[0]))
            if k is not None:
                col = cv2.filter2D(col * alpha, -1, k, borderType=cv2.BORDER_CONSTANT)
                alpha = cv2.filter2D(alpha, -1, k, borderType=cv2.BORDER_CONSTANT)
                col = col / np.maximum(alpha, 1e-4)
        out = img[y0:y1, x0:x1].astype(np.float32)
        out *= 1.0 - alpha
        out += np.multiply(col, alpha, out=col)
        out += 0.5
        np.copyto(img[y0:y1, x0:x1], np.clip(out, 0, 255, out=out), casting="unsafe")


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
