"""Full-frame marker detection: a cheap candidate search on a reduced image, then OpenCV's own
detector at full resolution in a mosaic of the candidates' regions (host).

Where the time goes in cv2.aruco at 1080p: tracing the contours of three thresholded full-size images
(tens of thousands of contours in a busy room). The candidate pass does that once, on an image scaled
by `scale` (0.42 of the pixels at 0.65 on 1080p; smaller frames are reduced less, 720p not at all:
their markers are already few pixels), blurred by about half a reduced pixel first (the 1-2-1
kernel and a bilinear resize: as anti-aliased as INTER_AREA and a fifth of its time), read as two
bands on two threads (OpenCV traces contours on one) that overlap by a twelfth of its height each
side of the cut, and a coarse pass on half that image again (a 2 x 2 mean; run on the top band's
thread after it, the cut being above the middle; where a blurred, dim or unevenly lit border's
edge is steep enough for the 3 px window, and where a marker taller than the bands' overlap is
found whole: the plain detector
sees it with its 13 and 23 px windows). Both accept quads loosely (corners 4 % of the perimeter
off the contour, sides down to 0.7 of the plain detector's smallest): they only propose. Every quad
they find, decoded or rejected, is cut out of
the full-resolution frame with a margin, except the plain blobs (a quad one grey inside, like a
chessboard's squares: every marker has white and black bits), and the tiles are packed into one
small mosaic that full-resolution ArucoDetectors read: the 13 and 23 px windows first, then the 3 px
window over the tiles whose candidates the first pass did not explain. Ids and corners therefore
come from OpenCV at full resolution, as the plain detector's do; what can be lost is a small marker
whose quad the reduced image does not show (a 25 px robot marker with a 1-2 px white margin merges
with the robot behind it at some sampling phases: `make bench` counts these on shifted and rescaled
copies of the real frames), and a marker over the cut taller than a sixth of the frame with a
margin too thin for the coarse pass. Quads that decode in the reduced image at >= 8 px a cell are taken from it,
their corners refined at full resolution. The Locator falls back to the tuned detector when this
one misses a marker it knows is there.
"""

import math
from concurrent.futures import ThreadPoolExecutor

import cv2
import numpy as np

# Candidate pass: image scale and adaptive-threshold windows (px of the reduced image). Measured on
# the real 2023 frames and 36 shifted/rescaled copies of them (`make bench`): 0.65 misses 2 of the
# plain detector's 146 markers on the copies, 0.6 misses 3, 0.55 7, 0.5 11 (all small robot
# markers); the finest window alone gives the quads, each further window costs a third more.
# With the coarse pass and the looser quads: 1 of 146 on the copies (a 25 px robot marker at one
# shift), and of the table markers on the frames blurred by 2 px or dimmed to half, none (2 and 1
# before). Their cost, CPU time against the plain detector on the three real frames, quiet machine:
# 2.59x before, 1.84x now; without the coarse pass 2.23x; with it but the plain quads' rules (0.03,
# smallest side 1.0) 2.16x (then 2 of 146 missed on the copies, as before).
WINDOWS = (3,)
SCALE = 0.65
MIN_FRACTION = 0.7  # candidate quads down to this fraction of the plain detector's smallest side
APPROX = 0.04  # candidate quads' corners may be this far off their contour (of its length): 0.05
# finds no more on the copies and costs a fifth more time (more quads to read), 0.03 misses one more
COARSE = 0.5  # the coarse pass's scale, of the candidate pass's image
_DIRECT = 0.9  # a candidate scale above this saves too little: read the frame itself
_BIG_PX = 48  # a quad this large (reduced px, 8 px a cell) is decoded as well as at full size
_SUBPIX_STOP = (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_COUNT, 30, 0.01)
_GAP = 6  # px of flat grey between mosaic tiles
# Of the reduced image's height, each side of the cut between its two bands: a marker up to a
# sixth of the frame tall over the cut is wholly in one band; a taller one is found by the coarse
# pass (>= 55 px there). 1/6 read a third of the image twice; 1/12 misses none more on the copies.
_OVERLAP = 1 / 12
_CUT = 0.4  # where the cut is, of the reduced image's height (the top band's thread has the coarse pass too)
_MIN_SIDE_PX = 14.4  # smallest marker side the plain detector accepts at 1920 px (0.03 * 1920 / 4)


def plain_parameters():
    """OpenCV's default ArUco parameters: the reference every detection here is checked against."""
    return cv2.aruco.DetectorParameters()


def refine_parameters(subpix=True, windows=(3, 13, 23)):
    """Parameters of a full-resolution pass: OpenCV's defaults but the adaptive-threshold windows
    (px), sub-pixel corners if subpix; the smallest marker perimeter is set per mosaic so that it is
    the plain detector's in pixels."""
    p = cv2.aruco.DetectorParameters()
    p.adaptiveThreshWinSizeMin, p.adaptiveThreshWinSizeMax = windows[0], windows[-1]
    p.adaptiveThreshWinSizeStep = windows[1] - windows[0] if len(windows) > 1 else 10
    if subpix:
        p.cornerRefinementMethod = cv2.aruco.CORNER_REFINE_SUBPIX
        p.cornerRefinementWinSize = 4
    return p


def candidate_parameters(windows=WINDOWS):
    """Parameters of the candidate passes on reduced images: OpenCV's defaults but the adaptive-
    threshold windows (px), and quads accepted more loosely (they are only proposals, read again at
    full resolution): corners off the contour by APPROX of its length (a small marker's corners are
    rounded by the reduction), up to 1 px from the image's edge. The smallest perimeter is set
    per image (0.7 of the plain detector's smallest marker)."""
    p = refine_parameters(False, windows)
    p.polygonalApproxAccuracyRate = APPROX
    p.minDistanceToBorder = 1
    return p


class Detector:
    """detect(gray) -> (corners [(1, 4, 2) float32], ids (N, 1) int32 or None), like detectMarkers."""

    def __init__(self, dictionary, scale=SCALE, subpix=True, windows=WINDOWS):
        self.scale = float(scale)
        # The reduced image's top and bottom bands (one detector per thread).
        self.coarse = [
            cv2.aruco.ArucoDetector(dictionary, candidate_parameters(windows)) for _ in range(2)
        ]
        self.dictionary = dictionary
        self.coarse2 = cv2.aruco.ArucoDetector(dictionary, candidate_parameters((3,)))
        # Two passes over the mosaic: the 13 and 23 px windows first (their contours start the
        # sub-pixel corners better: rendered fisheye 1.39 mm mean against 1.48 with the 3 px window's),
        # then the 3 px window for what only it sees (a thin white margin): the plain detector's three.
        self.fine = [
            (cv2.aruco.ArucoDetector(dictionary, p), p)
            for p in (refine_parameters(subpix, (13, 23)), refine_parameters(subpix, (3,)))
        ]

    def scale_for(self, w, h):
        """Candidate pass scale for w x h frames: `scale` at 1920 px wide, never a reduced image
        narrower than that gives (1248 px): smaller frames show the same table in fewer pixels."""
        return min(1.0, self.scale * 1920.0 / max(w, h))

    def reduces(self, w, h):
        """True if w x h frames get the reduced candidate pass (1080p does, 720p does not)."""
        return self.scale_for(w, h) < _DIRECT

    def candidates(self, gray):
        """Quads (N, 4, 2) in full-frame pixels from the reduced-image pass, and their ids (-1:
        rejected). The reduced image is read as two overlapping bands on two threads (contour
        tracing is one thread's work in OpenCV): a quad over the cut is wholly in one band unless it
        is taller than 2 x the overlap - 6 px (a sixth of the frame's height; OpenCV drops quads
        within 3 px of an image's edge); the coarse pass sees the taller ones whole."""
        s = self.scale_for(gray.shape[1], gray.shape[0])
        small = gray if s >= 1.0 else reduce(gray, s)
        s2 = s * COARSE
        tiny = reduce(small, COARSE)
        hs = small.shape[0]
        ov, cut = max(int(hs * _OVERLAP), 16), int(hs * _CUT)
        side = MIN_FRACTION * _MIN_SIDE_PX * max(gray.shape) / 1920.0  # full px
        for det, img_s, img_px in ((self.coarse[0], s, max(small.shape[1], cut + ov)),
                                   (self.coarse[1], s, max(small.shape[1], hs - cut + ov)),
                                   (self.coarse2, s2, max(tiny.shape))):  # fmt: skip
            p = det.getDetectorParameters()
            p.minMarkerPerimeterRate = 4 * side * img_s / img_px
            det.setDetectorParameters(p)
        # The worker reads the bottom band while this thread reads the top one and then the coarse
        # pass's image (the cut is above the middle so that both threads have as many pixels).
        bottom = _BAND_WORKER.submit(self.coarse[1].detectMarkers, small[cut - ov :])
        found = [(0, self.coarse[0].detectMarkers(small[: cut + ov]))]
        # The coarse pass: half the reduced image, where a blurred, dim or unevenly lit border's
        # edge is steep enough for the 3 px window (the plain detector's 13 and 23 px windows see
        # it at full size). Its quads are read at full resolution (never decoded here).
        corners, _cid, rejected = self._coarse2(tiny)
        found.append((cut - ov, bottom.result()))
        quads, ids = [], []
        for y0, (cs, cid, rej) in found:
            cid = [] if cid is None else cid.ravel().tolist()
            for q, i in zip(list(cs) + list(rej), cid + [-1] * len(rej)):
                # Pixel centres: a reduced pixel i covers full pixels [i/s, (i+1)/s).
                quads.append((np.asarray(q, np.float32).reshape(4, 2) + (0.5, y0 + 0.5)) / s - 0.5)
                ids.append(i)
        for q in list(corners) + list(rejected):
            quads.append((np.asarray(q, np.float32).reshape(4, 2) + 0.5) / s2 - 0.5)
            ids.append(-1)
        if not quads:
            return np.zeros((0, 4, 2), np.float32), []
        return np.array(quads, np.float32), ids

    def _coarse2(self, img):
        """The coarse pass's quads in img, down to 0.7 of the plain detector's smallest marker."""
        return self.coarse2.detectMarkers(img)

    def detect(self, gray):
        """Markers in a full greyscale frame: ids and full-resolution corners (px)."""
        h, w = gray.shape[:2]
        s = self.scale_for(w, h)
        if not self.reduces(w, h):  # little to gain from a reduced pass: two passes on the frame
            return self._dedupe(self._read(gray, w, h))
        quads, qids = self.candidates(gray)
        qids = np.array(qids, np.int64)
        # Decoded in the reduced image at >= 8 px a cell: corners refined here. A large quad that
        # did not decode (a plate around a marker, a marker seen obliquely) goes to the mosaic, and
        # so does every other quad but the plain blobs (a chessboard's squares: no marker).
        big = (qids >= 0) & (np.ptp(quads, axis=1).max(axis=1) * s > _BIG_PX)
        plain = (qids < 0) & uniform(gray, quads, self.dictionary.markerSize)
        out_c, out_i = [], []
        for k in np.flatnonzero(big):
            c = quads[k].reshape(-1, 1, 2).astype(np.float32)
            cv2.cornerSubPix(gray, c, (5, 5), (-1, -1), _SUBPIX_STOP)
            out_c.append(c.reshape(4, 2))
            out_i.append(int(qids[k]))
        rest = quads[~big & ~plain]
        boxes = _merge(_boxes(rest, w, h))
        centres = rest.mean(axis=1)
        for fine in self.fine:  # the second pass reads only tiles the first left unexplained
            if not boxes:
                break
            mosaic, offsets = _mosaic(gray, boxes)
            got = []
            for c, i in self._pass(fine, mosaic, w, h):
                ctr = c.mean(axis=0)
                for mx, my, bx, by, bw, bh in offsets:
                    if mx <= ctr[0] < mx + bw and my <= ctr[1] < my + bh:
                        got.append((c - (mx, my) + (bx, by), int(i)))
                        break
            out_c += [c for c, _ in got]
            out_i += [i for _, i in got]
            boxes = [b for b, done in zip(boxes, _explained(boxes, centres, got)) if not done]
        return self._dedupe(zip(out_c, out_i))

    def _read(self, img, w, h):
        """[(corners (4, 2), id)] of the full-resolution passes over img (the frame of w x h px)."""
        return [f for fine in self.fine for f in self._pass(fine, img, w, h)]

    @staticmethod
    def _pass(fine, img, w, h):
        """[(corners (4, 2), id)] of one full-resolution pass over img (a mosaic or the frame of
        w x h px), with the plain detector's smallest and largest perimeter in pixels."""
        det, p = fine
        p.minMarkerPerimeterRate = 4 * _MIN_SIDE_PX * max(w, h) / 1920.0 / max(img.shape)
        p.maxMarkerPerimeterRate = 4.0 * max(w, h) / max(img.shape)
        det.setDetectorParameters(p)
        corners, ids, _rej = det.detectMarkers(img)
        return [
            (c.reshape(4, 2), int(i)) for c, i in zip(corners, [] if ids is None else ids.ravel())
        ]

    @staticmethod
    def _dedupe(found):
        """(corners list, ids) like detectMarkers, one of each marker (the first pass's first)."""
        keep_c, keep_i = [], []
        for c, i in found:
            ctr = c.mean(axis=0)
            if any(
                i == j and np.linalg.norm(ctr - o.mean(0)) < 0.5 * _side(o)
                for o, j in zip(keep_c, keep_i)
            ):
                continue  # the same marker from two overlapping tiles
            keep_c.append(np.asarray(c, np.float32))
            keep_i.append(i)
        if not keep_i:
            return [], None
        return [c.reshape(1, 4, 2) for c in keep_c], np.array(keep_i, np.int32).reshape(-1, 1)


# The one worker thread (started at the first submit) that reads the bottom band of every
# Detector's reduced image.
_BAND_WORKER = ThreadPoolExecutor(1, thread_name_prefix="detect-band")


def reduce(gray, s):
    """gray scaled by s < 1, anti-aliased: a 2 x 2 (3 x 3 ...) mean where 1 / s is a whole number
    (OpenCV's fast INTER_AREA path), else a blur of about half a reduced pixel and bilinear
    sampling. Down to a scale of 0.6 the blur is the 1-2-1 kernel (sigma 0.71 full px where half a
    reduced pixel is 0.77 at 0.65: OpenCV's fixed 3-tap path, a fifth of a 5-tap Gaussian's time at
    1080p), below it a Gaussian of sigma 0.5 / s."""
    inv = 1.0 / s
    if abs(inv - round(inv)) < 1e-9:
        return cv2.resize(gray, None, fx=s, fy=s, interpolation=cv2.INTER_AREA)
    if s >= 0.6:
        blurred = cv2.GaussianBlur(gray, (3, 3), 0)
    else:
        sigma = 0.5 / s
        k = 2 * int(math.ceil(2.5 * sigma)) + 1
        blurred = cv2.GaussianBlur(gray, (k, k), sigma)
    return cv2.resize(blurred, None, fx=s, fy=s, interpolation=cv2.INTER_LINEAR)


def uniform(gray, quads, bits):
    """Per quad (N, 4, 2 full-frame px): True if it is a plain blob at full resolution (a
    chessboard square, a shadow, a light patch): its inner bits region all one grey, standing out
    from its surroundings (no sample a third of the way to their grey). Every marker of every
    ArUco dictionary has white and black bits (DICT_4X4_250: at least 2 of 16 white), so a
    marker's own quad never is one."""
    q = np.asarray(quads, np.float64).reshape(-1, 4, 2)
    if not len(q):
        return np.zeros(0, bool)
    cell = 1.0 / (bits + 2)
    g = np.linspace(cell * 1.2, 1 - cell * 1.2, 2 * bits)  # the inner bits, 2 x 2 samples a cell
    ui, vi = [a.ravel() for a in np.meshgrid(g, g)]
    r = np.linspace(0.1, 0.9, 4)  # a ring of samples 0.7 cells outside the quad
    o, e = np.full(4, -0.7 * cell), np.full(4, 1 + 0.7 * cell)
    inner = _sample(gray, q, ui, vi)
    outer = _sample(gray, q, np.concatenate([r, e, r, o]), np.concatenate([o, r, e, r]))
    mid = np.median(inner, axis=1)
    contrast = np.median(outer, axis=1) - mid  # > 0: a dark blob, < 0: a light one
    toward = np.where(contrast > 0, inner.max(axis=1) - mid, mid - inner.min(axis=1))
    return (np.abs(contrast) > 20) & (toward < np.abs(contrast) / 3)


def _sample(gray, q, u, v):
    """Grey levels (N, M) at bilinear quad coordinates (u, v) in [0, 1] of each quad (N, 4, 2),
    corners in OpenCV's order (u along corner 0 -> 1, v along 0 -> 3)."""
    u, v = u[None, :, None], v[None, :, None]
    c0, c1, c2, c3 = (q[:, None, k] for k in range(4))
    p = (1 - u) * (1 - v) * c0 + u * (1 - v) * c1 + u * v * c2 + (1 - u) * v * c3
    x = np.clip(np.rint(p[..., 0]).astype(np.intp), 0, gray.shape[1] - 1)
    y = np.clip(np.rint(p[..., 1]).astype(np.intp), 0, gray.shape[0] - 1)
    return gray[y, x].astype(np.float64)


def _side(q):
    """Largest extent (px) of a quad (4, 2)."""
    return float(max(np.ptp(q[:, 0]), np.ptp(q[:, 1])))


def _boxes(quads, w, h):
    """Integer boxes [x0, y0, x1, y1] around each quad (N, 4, 2) with a margin for the threshold
    windows; quads below 0.7 of the plain detector's smallest marker get none."""
    q = np.asarray(quads, np.float64).reshape(-1, 4, 2)
    lo, hi = q.min(axis=1), q.max(axis=1)
    side = (hi - lo).max(axis=1)
    keep = side >= 0.7 * _MIN_SIDE_PX * max(w, h) / 1920.0
    m = (12 + 0.25 * side[keep])[:, None]  # the 23 px threshold window sees the surroundings
    b = np.hstack([np.maximum((lo[keep] - m).astype(np.int64), 0),
                   np.minimum((hi[keep] + m).astype(np.int64) + 1, (w, h))])  # fmt: skip
    return b.tolist()


def _merge(boxes):
    """Boxes that mostly overlap merged into their union (one tile for the contours of one marker):
    each round joins every group of boxes linked by such overlaps, until none is left."""
    b = np.array(boxes, np.int64).reshape(-1, 4)
    while len(b) > 1:
        iw = np.minimum(b[:, None, 2], b[None, :, 2]) - np.maximum(b[:, None, 0], b[None, :, 0])
        ih = np.minimum(b[:, None, 3], b[None, :, 3]) - np.maximum(b[:, None, 1], b[None, :, 1])
        area = (b[:, 2] - b[:, 0]) * (b[:, 3] - b[:, 1])
        small = np.minimum(area[:, None], area[None, :])
        hit = (iw > 0) & (ih > 0) & (iw * ih > 0.5 * small)
        np.fill_diagonal(hit, False)
        if not hit.any():
            break
        group = np.arange(len(b))  # the smallest index linked to each box, by repeated hops
        while True:
            nxt = np.where(hit, group[None, :], group[:, None]).min(axis=1)
            if np.array_equal(nxt, group):
                break
            group = nxt
        keys = np.unique(group)
        b = np.array([np.concatenate([b[group == k, :2].min(axis=0), b[group == k, 2:].max(axis=0)])
                      for k in keys])  # fmt: skip
    return b.tolist()


def _explained(boxes, centres, found):
    """Per box (x0, y0, x1, y1): True if every candidate centre (N, 2) in it lies within a quarter
    side of a marker found [(corners (4, 2), id)]."""
    if not found:
        return [False] * len(boxes)
    c = np.array([f[0] for f in found], np.float64)  # (M, 4, 2)
    m = 0.25 * np.ptp(c, axis=1).max(axis=1)[:, None]
    lo, hi = c.min(axis=1) - m, c.max(axis=1) + m  # (M, 2)
    on = ((centres[:, None, :] >= lo[None]) & (centres[:, None, :] <= hi[None])).all(-1).any(-1)
    b = np.array(boxes, np.float64).reshape(-1, 1, 4)
    inside = (centres[None] >= b[..., :2]).all(-1) & (centres[None] < b[..., 2:]).all(-1)  # (B, N)
    return (~inside | on[None]).all(axis=1).tolist()


def _mosaic(gray, boxes):
    """One image of the boxes' pixels on shelves, grey between them; offsets (mx, my, x0, y0, w, h)."""
    boxes = sorted(boxes, key=lambda b: b[3] - b[1], reverse=True)
    width = max(max(b[2] - b[0] for b in boxes), 640) + 2 * _GAP
    x = y = _GAP  # a border all round too: OpenCV drops quads within 3 px of the image's edge
    shelf = 0
    place = []
    for b in boxes:
        bw, bh = b[2] - b[0], b[3] - b[1]
        if x + bw + _GAP > width:
            x, y, shelf = _GAP, y + shelf + _GAP, 0
        place.append((x, y, b[0], b[1], bw, bh))
        x += bw + _GAP
        shelf = max(shelf, bh)
    mosaic = np.full((y + shelf + _GAP, width), 128, np.uint8)
    for mx, my, bx, by, bw, bh in place:
        mosaic[my : my + bh, mx : mx + bw] = gray[by : by + bh, bx : bx + bw]
    return mosaic, place
