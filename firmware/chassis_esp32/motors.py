"""Four DC motors through MC33886 H-bridges, each on two PWM inputs (MicroPython shell).

The PWM and Pin objects are passed in (built by chassis_board.build), so tests hand in mocks.
Forward: IN1 = PWM, IN2 = low; reverse: IN1 = low, IN2 = PWM. In the PWM off-phase both inputs are
low, which on the MC33886 shorts the motor through the low-side switches (slow decay).
"""

_FULL = 65535


def duty_to_u16(duty, deadband, min_duty):
    """Signed duty (-1..1, the share of wheel_max asked) to (sign, duty_u16); below the dead band 0.

    A DC motor turns at (level - min_duty) / (1 - min_duty) x wheel_max above its static friction
    min_duty, so level = min_duty + (1 - min_duty) x duty makes the wheel turn at duty x wheel_max."""
    a = abs(duty)
    if a <= deadband:
        return 0, 0
    if a > 1.0:
        a = 1.0
    level = min_duty + (1.0 - min_duty) * a
    return (1 if duty > 0 else -1), int(level * _FULL + 0.5)


class Mc33886Motors:
    """pwms: ((in1, in2) PWM pairs) FL, FR, RL, RR; enables: Pin list (may be empty)."""

    def __init__(self, pwms, enables, s):
        self._pwms = pwms
        self._enables = enables
        self._invert = s.motor_invert
        self._deadband = s.deadband
        self._min_duty = s.min_duty
        self._coast = s.stop_mode == "coast"
        self.levels = [0, 0, 0, 0]  # signed duty_u16 last written, for status and tests

    def drive(self, duties):
        """Write four signed duties (-1..1)."""
        any_on = False
        for i in range(4):
            d = -duties[i] if self._invert[i] else duties[i]
            sign, level = duty_to_u16(d, self._deadband, self._min_duty)
            in1, in2 = self._pwms[i]
            if sign > 0:
                in2.duty_u16(0)
                in1.duty_u16(level)
            elif sign < 0:
                in1.duty_u16(0)
                in2.duty_u16(level)
            else:
                in1.duty_u16(0)
                in2.duty_u16(0)
            self.levels[i] = sign * level
            any_on = any_on or sign != 0
        if self._coast:
            for en in self._enables:
                en.value(1 if any_on else 0)

    def stop(self):
        """All inputs low (brake), drivers disabled if enable pins are wired (coast)."""
        for in1, in2 in self._pwms:
            in1.duty_u16(0)
            in2.duty_u16(0)
        for en in self._enables:
            en.value(0)
        self.levels = [0, 0, 0, 0]
