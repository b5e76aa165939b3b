"""The phone's capture clock fitted from frame arrivals: period, phase, jitter, dropped frames (pure).

A phone's sensor captures on a steady clock; frames reach the laptop late by a latency that
scatters (Wi-Fi; MJPEG over TCP keeps their order, holds them and releases them in bursts).
FrameClock.arrive(t) is told every frame's arrival time (s, one time base, in order) and returns the
frame's stamp: T0 + k P, where k is the frame's capture index, P the period and T0 the lower
envelope of the window's residuals a - k P (a low quantile: late and held frames sit above the line
and never drag it). The stamp is the capture time plus the floor latency with the jitter taken out;
that floor is what the filter's cam_delay must be (pi learns it online).

k is the arrival order plus the frames skipped and the frames the phone dropped. Skipped frames are
known: they arrived, but the server was still busy with an older one and took the newest (a slow
or loaded laptop); the caller says how many, so they never have to be found. Dropped frames never
arrived. With a jitter larger than the period one frame cannot tell a drop; the run of frames
after it can: a drop shifts every later residual up by one period. A two-sided CUSUM on the
residuals (clipped, so bursts do not count) finds the shift, and the frames since it started are
re-indexed. The period is the median of slopes across half the window (Theil-Sen), robust to
bursts and to a frame indexed one off.
"""

WINDOW = 300  # frames in the fit (10 s at 30 fps): the phone's clock is steady
MIN_FIT = 8  # frames before the line is used
ENVELOPE_Q = 0.1  # quantile of the residuals the stamp line goes through (lower envelope)
CUSUM_H = 8.0  # CUSUM threshold (in residual sigmas) that declares a drop (or undoes one)
CUSUM_AFTER = 60  # frames in the window before drops are looked for (the line must be good)
CLIP = 2.5  # residuals are clipped to this many sigmas before the CUSUM (a burst is not a drop)
MIN_SIGMA = 0.002  # s: floor of the residual spread


def _median(v):
    s = sorted(v)
    n = len(s)
    if n == 0:
        return 0.0
    return s[n // 2] if n % 2 else 0.5 * (s[n // 2 - 1] + s[n // 2])


def _quantile(v, q):
    s = sorted(v)
    if not s:
        return 0.0
    return s[min(len(s) - 1, max(0, int(q * (len(s) - 1) + 0.5)))]


class FrameClock:
    """Fit of arrivals a_k = T0 + k P + lateness (>= 0). period_s: a first guess (s) or None."""

    def __init__(self, period_s=None, window=WINDOW, fixed=False):
        self.window = window
        self.period = period_s  # s, fitted (fixed: the nominal period is kept)
        self.fixed = fixed and period_s is not None
        self.t0 = None  # s: envelope arrival of frame 0 (the stamp line)
        self.t_med = None  # s: median line's intercept (the CUSUM's centre)
        self.jitter = 0.0  # s: robust spread (1.48 MAD) of the residuals
        self.frames = 0
        self.dropped = 0
        self.skipped = 0
        self._k = []  # capture indices in the window
        self._a = []  # their arrival times (s)
        self._last = None
        self._up = self._down = 0.0  # CUSUM sums (s)
        self._up_from = self._down_from = 0  # window position where each sum last left zero

    def arrive(self, t, skipped=0):
        """Frame arriving at t (s), skipped: frames that arrived since the last call and were not
        passed on; returns its stamp (s), t itself until the fit has started."""
        if self._last is not None and t < self._last:
            t = self._last  # an out-of-order clock reading: order is what we trust
        skipped = max(0, int(skipped)) if self._k else 0
        self.skipped += skipped
        k = self._k[-1] + 1 + skipped if self._k else 0
        self._k.append(k)
        self._a.append(t)
        self._last = t
        self.frames += 1
        if len(self._k) > self.window:
            del self._k[0], self._a[0]
            self._up_from = max(0, self._up_from - 1)
            self._down_from = max(0, self._down_from - 1)
        if len(self._k) >= CUSUM_AFTER:
            self._cusum(t - (self.t_med + k * self.period))
        self._fit()
        if self.t0 is None:
            return t
        return min(t, self.t0 + self._k[-1] * self.period)

    def _cusum(self, r):
        """Two-sided CUSUM for a one-period shift of the residual r (s); re-index when it trips."""
        p = self.period
        sig = max(self.jitter, MIN_SIGMA)
        z = max(-CLIP * sig, min(CLIP * sig, r))
        n = len(self._k)
        if self._up <= 0.0:
            self._up_from = n - 1
        if self._down <= 0.0:
            self._down_from = n - 1
        self._up = max(0.0, self._up + z - 0.5 * p)
        self._down = max(0.0, self._down - z - 0.5 * p)
        if self._up > CUSUM_H * sig:  # later frames arrive a period late: one was dropped
            for i in range(self._up_from, n):
                self._k[i] += 1
            self.dropped += 1
            self._up = self._down = 0.0
        elif self._down > CUSUM_H * sig:  # a period early: a drop counted too many
            floor = self._k[self._down_from - 1] + 1 if self._down_from > 0 else -(1 << 30)
            if self._k[self._down_from] - 1 >= floor:
                for i in range(self._down_from, n):
                    self._k[i] -= 1
                self.dropped = max(0, self.dropped - 1)
            self._up = self._down = 0.0

    def _fit(self):
        n = len(self._k)
        if n < 2:
            return
        ks, a = self._k, self._a
        if n < MIN_FIT:
            if self.period is None:
                self.period = (a[-1] - a[0]) / max(1, ks[-1] - ks[0])
            return
        h = n // 2
        slopes = [
            (a[i + h] - a[i]) / (ks[i + h] - ks[i]) for i in range(n - h) if ks[i + h] > ks[i]
        ]
        if slopes and not self.fixed:
            self.period = _median(slopes)
        p = self.period
        res = [a[i] - ks[i] * p for i in range(n)]
        self.t0 = _quantile(res, ENVELOPE_Q)
        self.t_med = _median(res)
        self.jitter = 1.4826 * _median([abs(r - self.t_med) for r in res])

    def status(self):
        """Fitted period (ms), fps, residual jitter (ms), frames seen, dropped (never arrived) and
        skipped (arrived while the server was busy)."""
        per = self.period * 1000.0 if self.period else float("nan")
        return {"period_ms": per, "fps": 1000.0 / per if self.period else 0.0,
                "jitter_ms": self.jitter * 1000.0, "frames": self.frames,
                "dropped": self.dropped, "skipped": self.skipped}  # fmt: skip

    def text(self):
        """One line for the status print and the preview."""
        st = self.status()
        text = "clock %.2f ms (%.2f fps), jitter %.1f ms, dropped %d" % (
            st["period_ms"], st["fps"], st["jitter_ms"], st["dropped"])  # fmt: skip
        if st["skipped"]:
            text += ", skipped %d (busy)" % st["skipped"]
        return text
