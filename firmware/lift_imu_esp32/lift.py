"""Lift position control, homing and stall cut-off, no I/O (MicroPython; host tests too).

Height is in mm above the bottom stop, found by homing: drive down until the encoders stop moving.
Counts come in already summed per encoder (hardware PCNT counters), duty goes out (-1..1, + = up).
"""

from protocol import schema

STOP = schema.LIFT_STOP
HEIGHT = schema.LIFT_HEIGHT
SPEED = schema.LIFT_SPEED
HOME = schema.LIFT_HOME


class Lift:
    """update(counts_left, counts_right, dt_ms) -> duty; command(mode, value) -> accepted."""

    def __init__(self, s):
        self.s = s
        self.mode = STOP
        self.target = 0.0  # mm (HEIGHT) or mm/s (SPEED)
        self.homed = False
        self.height = 0.0
        self.duty = 0.0
        self.faults = 0
        self._zero = 0.0  # mean count at the bottom stop
        self._ref_counts = 0.0  # count when the stall window began
        self._still_ms = 0
        self.refusal = schema.NO_REASON  # F_* code of the last refused command

    def command(self, mode, value):
        """Accept a lift command (schema.LIFT_*); False and a fault bit (also in .refusal) if refused."""
        s = self.s
        self.refusal = schema.NO_REASON
        if mode == HOME:
            self.mode = HOME
            self.homed = False
            self._still_ms = 0
            self.faults &= ~(1 << schema.F_LIFT_STALL)
            return True
        if mode == STOP:
            self.mode = STOP
            return True
        if not self.homed:
            self.faults |= 1 << schema.F_NOT_HOMED
            self.refusal = schema.F_NOT_HOMED
            return False
        if mode == HEIGHT:
            if value < s.lift_min_mm or value > s.lift_max_mm:
                self.faults |= 1 << schema.F_LIFT_LIMIT
                self.refusal = schema.F_LIFT_LIMIT
                return False
            self.target = value
        elif mode == SPEED:
            if abs(value) > s.speed_max:
                self.faults |= 1 << schema.F_LIFT_LIMIT
                self.refusal = schema.F_LIFT_LIMIT
                return False
            self.target = value
        else:
            self.refusal = schema.F_BAD_COMMAND
            return False
        self.faults &= ~((1 << schema.F_LIFT_LIMIT) | (1 << schema.F_LIFT_STALL))
        self.mode = mode
        self._still_ms = 0
        return True

    def update(self, counts_left, counts_right, dt_ms):
        """Duty for the lift drivers (+ = up) from the two encoder counts."""
        s = self.s
        mean = (counts_left + counts_right) / 2.0
        self.height = (mean - self._zero) / s.counts_per_mm
        duty = 0.0
        if self.mode == HOME:
            duty = -s.home_duty
        elif self.mode == HEIGHT:
            err = self.target - self.height
            if abs(err) > s.tolerance_mm:
                duty = s.kp * err
                mag = abs(duty)
                mag = s.min_duty if mag < s.min_duty else s.max_duty if mag > s.max_duty else mag
                duty = mag if err > 0 else -mag
        elif self.mode == SPEED:
            duty = self.target / s.speed_max * s.max_duty
            if (duty > 0 and self.height >= s.lift_max_mm) or (
                duty < 0 and self.height <= s.lift_min_mm
            ):
                duty = 0.0  # soft limit
                self.faults |= 1 << schema.F_LIFT_LIMIT
        # No encoder progress while driven: at the bottom when homing, a stall otherwise.
        if abs(duty) > s.stall_duty and abs(mean - self._ref_counts) < s.stall_counts:
            self._still_ms += dt_ms
        else:
            self._still_ms = 0
            self._ref_counts = mean
        if self._still_ms >= s.stall_ms:
            self._still_ms = 0
            if self.mode == HOME:
                self._zero = mean
                self.height = 0.0
                self.homed = True
                self.target = 0.0
                self.mode = HEIGHT
                self.faults &= ~(1 << schema.F_NOT_HOMED)
            else:
                self.faults |= 1 << schema.F_LIFT_STALL
                self.mode = STOP
            duty = 0.0
        self.duty = duty
        return duty
