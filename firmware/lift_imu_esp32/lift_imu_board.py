"""Lift/IMU board shell: BNO086 samples to the Pi, lift and gripper commands from it (MicroPython).

Each step: read what the IMU's INT announced (first: it is the time-critical part), queue the
samples (bounded, drops counted), read the Pi's frames, send queued samples, run the lift at
lift_hz, report. The link code is transport-agnostic: anything with any/read/write will do.
"""

import lift_settings
from bno08x import R_GAME_ROTATION_VECTOR, R_ROTATION_VECTOR, Bno08x
from lift import HEIGHT, STOP, Lift
from servo import Servos

from portable import boardloop
from portable.safety import Safety, build_inputs
from portable.settings import Settings, SettingsError, check_safety_inputs
from protocol import schema
from protocol.link import FaultReporter, Link

_SEND_PER_STEP = 16  # IMU frames written per step at most (27 bytes each)
_COUNTS_AFTER_MS = 1000  # lift_counts keep coming this long after a lift_test
_INFO_WAIT_MS = 500  # a product id request unanswered this long is reported as part 0


def load_settings(overrides=None):
    """Validated settings (defaults + lift_config.json or the overrides given)."""
    s = Settings(lift_settings.TABLE, lift_settings.overrides() if overrides is None else overrides)
    if s.imu_rotation not in ("game", "rotation"):
        raise SettingsError("setting imu_rotation must be 'game' or 'rotation'")
    if s.on_silence not in ("hold", "safe"):
        raise SettingsError("setting on_silence must be 'hold' or 'safe'")
    if s.servo_max_us <= s.servo_min_us:
        raise SettingsError("setting servo_max_us must be above servo_min_us")
    if s.lift_max_mm <= s.lift_min_mm:
        raise SettingsError("setting lift_max_mm must be above lift_min_mm")
    used = [
        s.lift_pwm,
        s.lift_dir,
        s.imu_int,
        s.imu_rst,
        s.i2c_sda,
        s.i2c_scl,
        s.uart_tx,
        s.uart_rx,
    ]
    check_safety_inputs(s, used + list(s.servo_pins) + [p for pair in s.enc_pins for p in pair])
    return s


class LiftImuBoard:
    """One step at a time; all peripherals passed in."""

    def __init__(self, s, uart, imu, lift_pwm, lift_dir, encoders, servos, safety=None):
        self.s = s
        self.safety = safety or Safety()  # latch, e-stop input, start cord, match clock
        self.uart = uart
        self.imu = imu
        self.lift_pwm = lift_pwm
        self.lift_dir = lift_dir
        self.encoders = encoders
        self.servos = servos
        self.link = Link(uart.write, schema.NODE_LIFT_IMU)
        self.faults_out = FaultReporter(self.link, schema.NODE_LIFT_IMU)
        self.lift = Lift(s)
        self.queue = []
        self.dropped = 0
        self.sent_samples = 0
        self.uptime_ms = 0.0
        self.silent = True
        self.refused = 0
        self._new = []
        self._since_rx_ms = 0.0
        self._lift_due = 0.0
        self._status_due = 0.0
        self._beat_due = 0.0
        self._rate_window_ms = 0.0
        self._rate_count = 0
        self.rate_hz = 0
        self.faults = 0
        self.duty_out = 0.0  # lift duty driven now (-1..1, + = up)
        self.test_duty = 0.0
        self.test_ms = 0.0  # > 0 while a lift_test drives the motors
        self._counts_ms = 0.0  # lift_counts are sent while > 0
        self._info_wait_ms = -1.0  # >= 0 while a product id request waits for its answer

    def safe(self):
        """Lift drivers off, servos limp."""
        self.lift_pwm.duty_u16(0)
        self.servos.release()

    def step(self, dt_ms):
        """Advance dt_ms (ms since the previous step)."""
        self.uptime_ms += dt_ms
        new = self._new
        self.imu.service(new)
        for sample in new:
            if len(self.queue) >= self.s.queue_len:
                self.queue.pop(0)  # keep the freshest: the filter needs the present
                self.dropped += 1
                self.faults |= 1 << schema.F_QUEUE_DROP
            self.queue.append(sample)
        self._rate_count += len(new)
        del new[:]
        self._receive(dt_ms)
        self.safety.update(dt_ms)
        self._guard()
        self._send_samples()
        self._lift_due -= dt_ms
        if self._lift_due <= 0:
            period = 1000.0 / self.s.lift_hz
            self._lift_due += period
            self._drive_lift(period)
        self._report(dt_ms)

    def _receive(self, dt_ms):
        self._since_rx_ms += dt_ms
        for msg_id, seq, values in self.link.poll(self.uart):
            self._handle(msg_id, values, seq)
        self.faults = (self.faults & ~(1 << schema.F_FINGERPRINT)) | self.link.peer_fault()
        silent = self._since_rx_ms > self.s.link_timeout_ms
        if silent and not self.silent and self.s.on_silence == "safe":
            self.lift.command(STOP, 0)
            self.servos.release()
        self.silent = silent

    def _guard(self):
        """While latched or after the match: the lift stopped, no test, servos held where they are."""
        if self.safety.blocked() and (self.lift.mode != STOP or self.test_ms > 0):
            self.lift.command(STOP, 0)
            self.test_ms = 0.0
            self.lift_pwm.duty_u16(0)
            self.duty_out = 0.0

    def _handle(self, msg_id, values, seq=0):
        if self.safety.handle(msg_id, values, self.link.peer_ok):  # e-stop, release, match
            self._guard()
            return
        if msg_id == schema.HEARTBEAT:
            if self.link.peer_ok:
                self._since_rx_ms = 0.0
            return
        if msg_id == schema.REQUEST:
            if values[0] == schema.IMU_INFO:
                self._request_info()
            return
        if msg_id != schema.LIFT_CMD and msg_id != schema.SERVO_CMD and msg_id != schema.LIFT_TEST:
            return
        if not self.link.peer_ok or self.safety.blocked():
            self.refused += 1
            if msg_id != schema.LIFT_TEST:  # no heartbeat with our fingerprint yet
                self._reply(msg_id, seq, schema.V_REFUSED, schema.F_FINGERPRINT, 0.0, 0.0)
            return
        self._since_rx_ms = 0.0
        if msg_id == schema.LIFT_TEST:
            duty, ms = values
            if abs(duty) > schema.TEST_DUTY_MAX or ms > schema.TEST_MS_MAX:
                self.refused += 1
                return
            self.lift.command(STOP, 0)  # afterwards the lift stays where the test left it
            self.test_duty = duty
            self.test_ms = ms
            self._counts_ms = ms + _COUNTS_AFTER_MS
            left, right = self._counts()
            self.link.send(schema.LIFT_COUNTS, (left, right, self.duty_out))  # the start
        elif msg_id == schema.LIFT_CMD:
            self.test_ms = 0.0  # a lift command ends a test
            if self.lift.command(values[0], values[1]):
                self._reply(msg_id, seq, schema.V_ACCEPTED, schema.NO_REASON, values[1], 0.0)
            else:
                self._reply(msg_id, seq, schema.V_REFUSED, self.lift.refusal, values[1], 0.0)
        else:
            if values[0] == schema.SERVO_ANGLES:
                asked = (values[1], values[2])
                got = self.servos.set(values[1], values[2])
            else:
                got = self.servos.preset(values[0])
                asked = got
            clamped = abs(got[0] - asked[0]) > 0.05 or abs(got[1] - asked[1]) > 0.05
            self._reply(msg_id, seq, schema.V_CLAMPED if clamped else schema.V_ACCEPTED,
                        schema.F_BAD_COMMAND if clamped else schema.NO_REASON, got[0], got[1])  # fmt: skip

    def _reply(self, msg_id, seq, verdict, reason, a, b):
        """The verdict on a command (lift_reply), values clamped to what the field carries."""
        a = -3000.0 if a < -3000.0 else 3000.0 if a > 3000.0 else a
        b = -3000.0 if b < -3000.0 else 3000.0 if b > 3000.0 else b
        self.link.send(schema.LIFT_REPLY, (msg_id, seq, verdict, reason, a, b))

    def _request_info(self):
        imu = self.imu
        if imu.product is not None or not imu.ready:
            self._send_info()
            return
        try:
            imu.request_product_id()
            self._info_wait_ms = 0.0
        except OSError:
            self._send_info()

    def _send_info(self):
        """imu_info from the driver's product id (part 0 when the sensor gave none)."""
        p = self.imu.product
        ready = 1 if self.imu.ready else 0
        if p is None:
            self.link.send(schema.IMU_INFO, (ready, 0, 0, 0, 0, 0, 0))
        else:
            self.link.send(schema.IMU_INFO, (ready, p[3], p[1], p[2], p[5], p[4], p[0]))
        self._info_wait_ms = -1.0

    def _send_samples(self):
        n = min(len(self.queue), _SEND_PER_STEP)
        for i in range(n):
            self.link.send(schema.IMU_SAMPLE, self.queue[i])
        if n:
            del self.queue[:n]
            self.sent_samples += n

    def _counts(self):
        inv = self.s.enc_invert
        left = self.encoders[0].value()
        right = self.encoders[1].value()
        return (-left if inv[0] else left), (-right if inv[1] else right)

    def _drive_lift(self, period_ms):
        left, right = self._counts()
        duty = self.lift.update(left, right, period_ms)
        if self.test_ms > 0:
            self.test_ms -= period_ms
            duty = self.test_duty if self.test_ms > 0 else 0.0
        self.duty_out = duty
        self.lift_dir.value(1 if duty > 0 else 0)
        self.lift_pwm.duty_u16(int(abs(duty) * 65535 + 0.5))

    def _report(self, dt_ms):
        imu = self.imu
        mask = self.faults | self.lift.faults
        if imu.resets:
            mask |= 1 << schema.F_IMU_RESET
        if imu.seq_gaps:
            mask |= 1 << schema.F_IMU_SEQ_GAP
        self.faults_out.update(mask, imu.resets)
        self._rate_window_ms += dt_ms
        if self._rate_window_ms >= 1000:
            self.rate_hz = int(self._rate_count * 1000 / self._rate_window_ms)
            self._rate_window_ms = 0.0
            self._rate_count = 0
        self._beat_due -= dt_ms
        if self._beat_due <= 0:
            self._beat_due += 1000.0 / self.s.heartbeat_hz
            self.link.heartbeat(self.uptime_ms, 1 if imu.ready else 0)
        if self._info_wait_ms >= 0:
            self._info_wait_ms += dt_ms
            if imu.product is not None or self._info_wait_ms > _INFO_WAIT_MS:
                self._send_info()
        self._status_due -= dt_ms
        due = self._status_due <= 0
        if due or self.safety.changed:
            self.safety.changed = False
            self.link.send(schema.SAFETY_STATUS, self.safety.status())
        if due:
            self._status_due += 1000.0 / self.s.status_hz
            lift = self.lift
            a = self.servos.angles
            self.link.send(schema.LIFT_STATUS, (
                max(-3000.0, min(3000.0, lift.height)),
                lift.target if lift.mode == HEIGHT else 0.0,
                lift.mode, 1 if lift.homed else 0, mask & 0xFFFF,
                -1.0 if a[0] is None else a[0], -1.0 if a[1] is None else a[1],
                self.link.decoder.bad_frames() & 0xFFFF,
            ))  # fmt: skip
            if self._counts_ms > 0:
                self._counts_ms -= 1000.0 / self.s.status_hz
                left, right = self._counts()
                self.link.send(schema.LIFT_COUNTS, (left, right, self.duty_out))
            self.link.send(schema.IMU_STATUS, (
                imu.samples & 0xFFFFFFFF, self.dropped & 0xFFFF, imu.seq_gaps & 0xFFFF,
                imu.resets & 0xFFFF, min(self.rate_hz, 65535),
            ))  # fmt: skip


def build(machine, s, clock):
    """LiftImuBoard on real (or simulated) machine peripherals; the IMU is reset by begin()."""
    pin = machine.Pin
    i2c = machine.I2C(s.i2c_id, scl=pin(s.i2c_scl), sda=pin(s.i2c_sda), freq=s.i2c_hz)
    rotation = R_GAME_ROTATION_VECTOR if s.imu_rotation == "game" else R_ROTATION_VECTOR
    imu = Bno08x(i2c, pin(s.imu_int, pin.IN, pin.PULL_UP), pin(s.imu_rst, pin.OUT, value=1), clock,
                 s.imu_addr, s.imu_interval_us, rotation, s.imu_stall_ms)  # fmt: skip
    lift_pwm = machine.PWM(pin(s.lift_pwm, pin.OUT, value=0), freq=s.lift_pwm_hz, duty_u16=0)
    lift_dir = pin(s.lift_dir, pin.OUT, value=0)
    encoders = [machine.Encoder(i, pin(a, pin.IN), pin(b, pin.IN), phases=4)
                for i, (a, b) in enumerate(s.enc_pins)]  # fmt: skip
    servos = Servos([machine.PWM(pin(n, pin.OUT, value=0), freq=50, duty_u16=0)
                     for n in s.servo_pins], s)  # fmt: skip
    uart = machine.UART(s.uart_id, baudrate=s.baud, tx=s.uart_tx, rx=s.uart_rx,
                        rxbuf=1024, txbuf=2048)  # fmt: skip
    estop_in, cord = build_inputs(machine, s)
    board = LiftImuBoard(s, uart, imu, lift_pwm, lift_dir, encoders, servos, Safety(estop_in, cord))
    imu.begin(timeout_ms=0)  # starts the reset; service() completes it inside the loop
    return board


def run(board, clock, wdt=None, duration_ms=None):
    """The loop (portable.boardloop) with a poll_us period; returns after duration_ms if given."""
    boardloop.run(board.step, clock, board.s.poll_us, wdt, duration_ms)


def main(clock=None, duration_ms=None):
    """Board entry point (main.py); clock and duration_ms are for simulation and tests."""
    import machine

    if clock is None:
        import time as clock
    return boardloop.board_main("lift_imu", machine, clock, load_settings, build,
                                lambda s: s.poll_us, duration_ms)  # fmt: skip
