"""Opponent robots: their own markers on their own masts, driving their own segments (host).

Kinematic, not simulated down to the wheels: the commanded body twist of each segment, followed
with a first-order lag, integrated into a pose; precomputed at 200 Hz over the scenario.
"""

import math

import numpy as np

from sim.scenario import command_at, duration

TAU_S = 0.15  # how fast an opponent's twist follows its segments, s
STEP_S = 0.005


class Opponent:
    """pose(t) -> (x mm, y mm, theta rad); twist(t) -> table-frame (vx mm/s, vy mm/s, wz rad/s)."""

    STEP = STEP_S  # s between rows of track

    def __init__(self, sc, o):
        self.marker_id = o["marker_id"]
        self.marker_height = float(o["marker_height_mm"])
        self.body_mm = tuple(float(v) for v in o["body_mm"])
        st = o["start"]
        x, y, th = float(st["x"]), float(st["y"]), math.radians(st["theta_deg"])
        n = int(math.ceil(duration(sc) / STEP_S)) + 2
        rows = np.zeros((n, 7))
        v = [0.0, 0.0, 0.0]
        k = min(1.0, STEP_S / TAU_S)
        for i in range(n):
            t = i * STEP_S
            c, s = math.cos(th), math.sin(th)
            rows[i] = (t, x, y, th, c * v[0] - s * v[1], s * v[0] + c * v[1], v[2])
            cmd = command_at(sc, t, o["segments"])
            v = [a + (b - a) * k for a, b in zip(v, cmd)]
            thm = th + 0.5 * v[2] * STEP_S
            x += (math.cos(thm) * v[0] - math.sin(thm) * v[1]) * STEP_S
            y += (math.sin(thm) * v[0] + math.cos(thm) * v[1]) * STEP_S
            th += v[2] * STEP_S
        self.track = rows  # t, x, y, theta, table-frame vx, vy, wz

    def _row(self, t):
        i = min(max(int(round(t / STEP_S)), 0), len(self.track) - 1)
        return self.track[i]

    def pose(self, t):
        r = self._row(t)
        return float(r[1]), float(r[2]), float(r[3])

    def twist(self, t):
        r = self._row(t)
        return float(r[4]), float(r[5]), float(r[6])
