"""The output predictor: the IMU-point position and velocity now, at IMU rate (host, numpy).

The EKF runs at a delayed horizon; this integrates each IMU sample at once from the EKF's latest
estimate and is shifted by the EKF's correction after every EKF step (PX4 EKF2's output predictor).
It keeps one row per IMU sample in a ring, so the correction is taken at the sample the EKF reached.
"""

import math

import numpy as np

from pi.filters import state as S
from portable.angles import wrap

PX, PY, VX, VY = range(4)  # the predictor's row: mm, mm, mm/s, mm/s (IMU point, table frame)
MAX_DT = 0.1  # s: a longer gap between IMU samples is not integrated


class OutputPredictor:
    """o: [px, py, vx, vy] now; t: its time (s, None before the first sample); ring: history."""

    def __init__(self, ring=1024):
        self.size = ring
        self.o = [0.0, 0.0, 0.0, 0.0]
        self.t = None
        self.ring = np.zeros((ring, 4))

    def reset(self, px, py, vx=0.0, vy=0.0):
        """At (px, py) mm moving at (vx, vy) mm/s, history included (filter (re-)initialisation)."""
        self.o = [px, py, vx, vy]
        self.ring[:] = self.o

    def step(self, t, k, bx, by, yaw, x, hold):
        """IMU sample k at t: body acceleration (bx, by) mm/s^2, IMU yaw (rad); x the EKF state
        (bias, psi); hold: standing still and told to, so the velocity is zero (no noise integrated);
        x None: not initialised, only the time moves."""
        o = self.o
        if self.t is not None and x is not None:
            dt = t - self.t
            if hold:
                o[VX] = o[VY] = 0.0
            elif 0.0 < dt < MAX_DT:
                th = wrap(yaw + x[S.PSI])
                c, s = math.cos(th), math.sin(th)
                ux, uy = bx - x[S.BX], by - x[S.BY]
                atx, aty = c * ux - s * uy, s * ux + c * uy
                o[PX] += o[VX] * dt + 0.5 * atx * dt * dt
                o[PY] += o[VY] * dt + 0.5 * aty * dt * dt
                o[VX] += atx * dt
                o[VY] += aty * dt
        self.t = t
        self.ring[k % self.size] = o

    def correct(self, x, k_ekf, k_in):
        """Shift output and history by the EKF state x at sample k_ekf minus the row kept for it."""
        if k_ekf < 1 or k_in - k_ekf >= self.size:
            return
        row = self.ring[(k_ekf - 1) % self.size]
        d = np.array([x[S.PX] - row[PX], x[S.PY] - row[PY], x[S.VX] - row[VX], x[S.VY] - row[VY]])
        self.ring += d
        o = self.o
        o[PX] += d[PX]
        o[PY] += d[PY]
        o[VX] += d[VX]
        o[VY] += d[VY]

    def blind(self, x, t, horizon):
        """Without IMU: the EKF state x at t carried horizon s to the present at constant velocity."""
        self.o = [x[S.PX] + x[S.VX] * horizon, x[S.PY] + x[S.VY] * horizon, x[S.VX], x[S.VY]]
        self.t = t + horizon
