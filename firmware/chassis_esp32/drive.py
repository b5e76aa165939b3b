"""Chassis motion logic, no I/O: command checks, link timeout, e-stop, ramp, saturation, duties.

Runs on the board (MicroPython) and in host tests and the simulator. Time comes in as dt_ms.
"""

import math

from portable import mecanum
from protocol import schema

IDLE = schema.CHASSIS_IDLE
DRIVING = schema.CHASSIS_DRIVING
TIMEOUT = schema.CHASSIS_TIMEOUT
ESTOP = schema.CHASSIS_ESTOP
NO_PEER = schema.CHASSIS_NO_PEER

_ZERO = (0.0, 0.0, 0.0)


def _finite(v):
    return not (math.isnan(v) or math.isinf(v))


class Drive:
    """Turns body-twist commands into four wheel duties (-1..1, FL FR RL RR), safely.

    - a command refreshes the link timer only if finite and within the command limits;
    - silence for timeout_ms sets the target to zero (ramped stop);
    - estop() zeroes everything at once and latches until release() (the board calls it only on
      the protocol's estop_release: no command, zero or not, ends the latch);
    - the target is scaled so no wheel exceeds wheel_max (direction kept), then ramped.
    """

    def __init__(self, s):
        self.s = s
        self.target = _ZERO  # commanded twist, mm/s, mm/s, rad/s
        self.out = _ZERO  # ramped and saturated twist actually driven
        self.duties = (0.0, 0.0, 0.0, 0.0)
        self.cmd_age_ms = s.timeout_ms  # start as timed out: nothing moves before a command
        self.state = IDLE
        self.estopped = False
        self.faults = 0
        self.refused = 0

    def command(self, vx, vy, wz):
        """Accept a body twist (mm/s, mm/s, rad/s); False (and a fault bit) if refused."""
        s = self.s
        if not (_finite(vx) and _finite(vy) and _finite(wz)) or (
            math.sqrt(vx * vx + vy * vy) > s.cmd_limit_lin or abs(wz) > s.cmd_limit_ang
        ):
            self.refused += 1
            self.faults |= 1 << schema.F_BAD_COMMAND
            return False
        if self.estopped:
            if vx != 0 or vy != 0 or wz != 0:
                self.refused += 1
            return False
        self.target = (float(vx), float(vy), float(wz))
        self.cmd_age_ms = 0
        self.faults &= ~(1 << schema.F_LINK_TIMEOUT)
        return True

    def estop(self):
        """Stop at once, no ramp; latched until release()."""
        self.estopped = True
        self.target = _ZERO
        self.out = _ZERO
        self.duties = (0.0, 0.0, 0.0, 0.0)
        self.faults |= 1 << schema.F_ESTOP
        self.state = ESTOP

    def release(self):
        """End the latch; the drive starts again from standstill and timed out (a command first)."""
        if self.estopped:
            self.estopped = False
            self.faults &= ~(1 << schema.F_ESTOP)
            self.cmd_age_ms = self.s.timeout_ms + 1
            self.state = TIMEOUT

    def update(self, dt_ms):
        """Advance dt_ms; returns the wheel duties (FL, FR, RL, RR)."""
        s = self.s
        if self.cmd_age_ms < 65535:
            self.cmd_age_ms += dt_ms
        if self.estopped:
            self.state = ESTOP
            return self.duties
        timed_out = self.cmd_age_ms > s.timeout_ms
        if timed_out:
            self.target = _ZERO
            self.faults |= 1 << schema.F_LINK_TIMEOUT
        self.out = mecanum.drive_step(self.out, self.target, s.accel_lin, s.accel_ang,
                                      dt_ms / 1000.0, s.wheel_radius, s.half_wheelbase,
                                      s.half_track, s.wheel_max)  # fmt: skip
        w = mecanum.inverse(
            self.out[0], self.out[1], self.out[2], s.wheel_radius, s.half_wheelbase, s.half_track
        )
        self.duties = tuple(max(-1.0, min(1.0, wi / s.wheel_max)) for wi in w)  # float dust only
        moving = self.out != _ZERO
        if timed_out:
            self.state = TIMEOUT
        else:
            self.state = DRIVING if moving or self.target != _ZERO else IDLE
        return self.duties
