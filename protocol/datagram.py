"""Camera pose UDP datagram, optionally authenticated (runs on MicroPython and CPython).

Layout: MAGIC (2) | fingerprint u32 LE | camera_pose payload | HMAC-SHA256 (32, if keyed)
The HMAC covers everything before it, so another laptop on the same Wi-Fi cannot inject poses.

seq is (boot epoch << 32) | counter: the sender draws a random 32-bit epoch at start and counts
from 1. The receiver keeps one replay window per (marker, epoch) stream (ReplayGuard), so a
restart of either side needs no stored state and one sender's bad seq cannot block another's.
"""

import hashlib
import struct

from protocol.codec import CodecError, decode_payload, encode_payload
from protocol.schema import BY_ID, CAMERA_POSE, FINGERPRINT, field_index

# CPython's hash objects (C) can be copied; MicroPython's cannot. With copy() a key's inner and
# outer HMAC states are computed once and each MAC costs two copies and two short updates (about
# 2 us, faster than hmac.digest, which sets the key up on every call; no hmac import is needed).
_COPY = hasattr(hashlib.sha256(), "copy")

MAGIC = b"RP"
_HEAD = 6
_BODY = BY_ID[CAMERA_POSE][3]
PLAIN_SIZE = _HEAD + _BODY
MAC_SIZE = 32
_BLOCK = 64
_SEQ = field_index(CAMERA_POSE, "seq")
_AGE = field_index(CAMERA_POSE, "age_ms")
_SXY = field_index(CAMERA_POSE, "sigma_xy")
_STH = field_index(CAMERA_POSE, "sigma_theta")
_X = field_index(CAMERA_POSE, "x")
_Y = field_index(CAMERA_POSE, "y")
_TH = field_index(CAMERA_POSE, "theta")
_MARKER = field_index(CAMERA_POSE, "marker_id")
_CHARS = [f[1] for f in BY_ID[CAMERA_POSE][2]]
_MARKER_AT = _HEAD + struct.calcsize("<" + "".join(_CHARS[:_MARKER]))  # byte offsets in a datagram
_SEQ_AT = _HEAD + struct.calcsize("<" + "".join(_CHARS[:_SEQ]))
_PEEK = "<" + _CHARS[_MARKER]
_PEEK_SEQ = "<" + _CHARS[_SEQ]
KEY_MIN = 16  # bytes: the shortest key read_key accepts (pi.keygen writes 64 hex characters)
MAX_SIGMA_XY = 10000.0  # mm: a camera sigma above this is not a measurement
MAX_SIGMA_THETA = 3.1416  # rad
MAX_THETA = 6.2832  # rad: |theta| beyond one turn is not a pose
WINDOW = 64  # counters: how far behind the newest a datagram may arrive (reordering)
STREAMS_PER_MARKER = 4  # live (marker, epoch) streams kept per marker
STREAMS = 64  # live streams kept in all
STREAM_IDLE_S = 1.0  # a stream may be replaced by a new epoch after this long silent

REJECT_REASONS = (
    "bad_length",
    "bad_magic",
    "fingerprint",
    "unauthenticated",
    "unexpected_mac",
    "bad_mac",
    "bad_value",
    "out_of_range",
    "replayed",
    "stale",
)


class KeyFileError(ValueError):
    """A key file that cannot be read or is too short; the message names the file."""


def read_key(path):
    """The shared HMAC key of a file: its bytes with surrounding whitespace stripped, at least
    KEY_MIN (16) of them; None for an empty path. Raises KeyFileError."""
    if not path:
        return None
    try:
        with open(path, "rb") as f:
            key = f.read().strip()
    except OSError as e:
        raise KeyFileError("key file %s: %s" % (path, e.args[-1])) from None
    if len(key) < KEY_MIN:
        raise KeyFileError(
            "key file %s holds %d bytes, fewer than %d (make one with python -m pi.keygen)"
            % (path, len(key), KEY_MIN)
        )
    return key


def split_seq(seq):
    """(epoch, counter) of a datagram seq."""
    return seq >> 32, seq & 0xFFFFFFFF


def make_seq(epoch, counter):
    """The seq of the counter-th datagram (1, 2, ...) of the sender started with epoch (u32)."""
    return ((epoch & 0xFFFFFFFF) << 32) | (counter & 0xFFFFFFFF)


def hmac_sha256(key, msg):
    """RFC 2104 HMAC-SHA256 of msg (one message; Mac(key) for many)."""
    if _COPY:
        return Mac(key).digest(msg)
    return _hmac_pure(key, msg)


def _hmac_pure(key, msg):
    if len(key) > _BLOCK:
        key = hashlib.sha256(key).digest()
    key = bytes(key) + bytes(_BLOCK - len(key))
    inner = hashlib.sha256(bytes([b ^ 0x36 for b in key]))
    inner.update(msg)
    outer = hashlib.sha256(bytes([b ^ 0x5C for b in key]))
    outer.update(inner.digest())
    return outer.digest()


class Mac:
    """HMAC-SHA256 with one key, for checking many datagrams: on CPython the key's inner and outer
    hash states are computed once and copied per message (C hashlib); on MicroPython (no hash
    copy()) the whole HMAC per message."""

    def __init__(self, key):
        self.key = key
        self._inner = self._outer = None
        if _COPY:
            k = hashlib.sha256(key).digest() if len(key) > _BLOCK else bytes(key)
            k = k + bytes(_BLOCK - len(k))
            self._inner = hashlib.sha256(bytes([b ^ 0x36 for b in k]))
            self._outer = hashlib.sha256(bytes([b ^ 0x5C for b in k]))
        self.kind = "precomputed C hashlib" if self._inner is not None else "pure Python"

    def digest(self, msg):
        if self._inner is None:
            return _hmac_pure(self.key, msg)
        inner = self._inner.copy()
        inner.update(msg)
        outer = self._outer.copy()
        outer.update(inner.digest())
        return outer.digest()


def _same(a, b):
    """Constant-time comparison of two equal-length byte strings."""
    if len(a) != len(b):
        return False
    diff = 0
    for i in range(len(a)):
        diff |= a[i] ^ b[i]
    return diff == 0


def encode_pose(values, key=None, fingerprint=FINGERPRINT):
    """Datagram bytes from camera_pose values (see protocol.schema); key: bytes or None."""
    body = MAGIC + struct.pack("<I", fingerprint) + encode_payload(CAMERA_POSE, values)
    if key:
        body += hmac_sha256(key, body)
    return body


class ReplayGuard:
    """Replay windows per (marker, epoch) stream: each counter is accepted once, up to WINDOW
    behind the newest of its stream (small reordering passes). A new epoch opens a stream while
    there is room, or replaces the longest-silent stream of the marker once that one has been
    silent STREAM_IDLE_S; a replaced stream's epoch is retired and never accepted again.
    """

    def __init__(self, window=WINDOW, per_marker=STREAMS_PER_MARKER, streams=STREAMS,
                 idle_s=STREAM_IDLE_S, retired=1024):  # fmt: skip
        self.window = window
        self.per_marker = per_marker
        self.streams_max = streams
        self.idle_s = idle_s
        self.streams = {}  # (marker, epoch) -> [newest counter, bitmap of the window, last time]
        self.retired = {}
        self._retired_order = []
        self._retired_max = retired

    def verdict(self, marker, seq, now):
        """'replayed' if the datagram may not be accepted, else None (nothing is recorded)."""
        epoch, ctr = split_seq(seq)
        st = self.streams.get((marker, epoch))
        if st is None:
            if (marker, epoch) in self.retired or self._victim(marker, now) is False:
                return "replayed"
            return None
        d = st[0] - ctr
        if d < 0:
            return None
        if d >= self.window or (st[1] >> d) & 1:
            return "replayed"
        return None

    def accept(self, marker, seq, now):
        """Record an accepted datagram (verdict() said None)."""
        epoch, ctr = split_seq(seq)
        key = (marker, epoch)
        st = self.streams.get(key)
        if st is None:
            victim = self._victim(marker, now)
            if victim is not None:
                del self.streams[victim]
                self._retire(victim)
            self.streams[key] = [ctr, 1, now]
            return
        d = ctr - st[0]
        if d > 0:
            st[1] = ((st[1] << d) | 1) & ((1 << self.window) - 1) if d < self.window else 1
            st[0] = ctr
        else:
            st[1] |= 1 << -d
        st[2] = now

    def _victim(self, marker, now):
        """None: room for a new stream; a key: the stream it replaces; False: no room."""
        mine = [k for k in self.streams if k[0] == marker]
        pool = mine if len(mine) >= self.per_marker else None
        if pool is None:
            if len(self.streams) < self.streams_max:
                return None
            pool = list(self.streams)
        oldest = min(pool, key=lambda k: self.streams[k][2])
        if now - self.streams[oldest][2] < self.idle_s:
            return False
        return oldest

    def _retire(self, key):
        self.retired[key] = True
        self._retired_order.append(key)
        if len(self._retired_order) > self._retired_max:
            self.retired.pop(self._retired_order.pop(0), None)


class PoseValidator:
    """Checks datagrams and counts each reason for rejection (rejected[reason]).

    key: shared secret (bytes) or None; max_age_ms: older poses are stale;
    bounds_mm: (xmin, ymin, xmax, ymax) outside which a pose is out of range; clock: seconds
    for the replay streams; compare: a constant-time bytes comparison (a host passes
    hmac.compare_digest, C; the default is a pure loop, ~2 us on CPython).
    """

    def __init__(self, key=None, max_age_ms=500.0, bounds_mm=(-500.0, -500.0, 3500.0, 2500.0),
                 clock=None, compare=None):  # fmt: skip
        self.key = key or None
        self.mac = Mac(self.key) if self.key else None
        self.same = compare or _same
        self.max_age_ms = max_age_ms
        self.bounds_mm = bounds_mm
        self.guard = ReplayGuard()
        self._clock = clock
        self.accepted = 0
        self.rejected = {}
        for reason in REJECT_REASONS:
            self.rejected[reason] = 0

    def check(self, data, now=None):
        """(values, None) for a good datagram, (None, reason) otherwise; never raises.
        now: arrival time (s) for the replay streams; default the clock given, else time.time()."""
        if now is None:
            now = self._clock() if self._clock is not None else _time()
        reason = self._reason(data, now)
        if isinstance(reason, str):
            self.rejected[reason] += 1
            return None, reason
        self.guard.accept(reason[_MARKER], reason[_SEQ], now)
        self.accepted += 1
        return reason, None

    def _reason(self, data, now):
        n = len(data)
        if n != PLAIN_SIZE and n != PLAIN_SIZE + MAC_SIZE:
            return "bad_length"
        if data[0:2] != MAGIC:
            return "bad_magic"
        if struct.unpack_from("<I", data, 2)[0] != FINGERPRINT:
            return "fingerprint"
        # A seen (marker, seq) is refused before the MAC is computed, so a replay flood costs no
        # more than garbage; nothing is recorded until a datagram passes every check.
        marker = struct.unpack_from(_PEEK, data, _MARKER_AT)[0]
        seq = struct.unpack_from(_PEEK_SEQ, data, _SEQ_AT)[0]
        if self.guard.verdict(marker, seq, now) is not None:
            return "replayed"
        if self.key:
            if n != PLAIN_SIZE + MAC_SIZE:
                return "unauthenticated"
            if not self.same(self.mac.digest(data[:PLAIN_SIZE]), data[PLAIN_SIZE:]):
                return "bad_mac"
        elif n != PLAIN_SIZE:
            return "unexpected_mac"
        try:
            values = decode_payload(CAMERA_POSE, data, _HEAD, _BODY)
        except CodecError:
            return "bad_value"
        if values[_SXY] <= 0.0 or values[_STH] <= 0.0 or values[_AGE] < 0.0:
            return "bad_value"
        b = self.bounds_mm
        if not (b[0] <= values[_X] <= b[2] and b[1] <= values[_Y] <= b[3]):
            return "out_of_range"
        if (
            values[_SXY] > MAX_SIGMA_XY
            or values[_STH] > MAX_SIGMA_THETA
            or abs(values[_TH]) > MAX_THETA
        ):
            return "out_of_range"
        if values[_AGE] > self.max_age_ms:
            return "stale"
        return values


def _time():
    import time

    return time.time()
