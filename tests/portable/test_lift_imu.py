"""Lift/IMU firmware: BNO08x driver on real bytes and on the emulator, lift, servos, board link.

Runs under pytest and under the MicroPython unix port.
"""

import math
import struct

import bno08x
import lift_imu_board
import machine
from bno086 import Bno086
from lift import HOME
from lift_rig import LiftRig
from servo import pulse_us
from simclock import SimClock

from protocol import schema
from protocol.link import Link
from tests.portable.helpers import Lcg, data_path


def _real_packets():
    """(header bytes, body bytes) of each line of the real BNO080 dump."""
    out = []
    with open(data_path("real/bno080-shtp-dump/bno080_shtp_dump_sparkfun_issue42.txt")) as f:
        for line in f:
            if not line.startswith("Header:"):
                continue
            head = line.split("Body:")[0].split("Header:")[1].split()
            body = line.split("Body:")[1].split("Length:")[0].split()
            out.append((bytes([int(h, 16) for h in head]), bytes([int(b, 16) for b in body])))
    return out


# ---- real bytes -----------------------------------------------------------------------------


def test_real_bno080_rotation_vectors_decode_to_the_stated_unit_quaternions():
    packets = [p for p in _real_packets() if p[0][2] == bno08x.CH_REPORTS]
    assert len(packets) == 6
    bases = []
    for head, body in packets:
        length, cont, channel, _seq = bno08x.parse_header(head)
        assert (length, cont, channel) == (23, 0, 3) and len(body) == length - 4
        bases.append(struct.unpack_from("<i", body, 1)[0])
        out = []
        assert bno08x.parse_reports(body, 0, len(body), 0, out) == 0
        assert len(out) == 1
        rid, t, qi, qj, qk, qr, acc, status, _rseq = out[0]
        assert rid == bno08x.R_ROTATION_VECTOR and status == 1
        assert abs(qi - 0.0546) < 5e-4 and abs(qj - 0.0735) < 5e-4
        assert abs(qk + 0.558) < 5e-4 and abs(qr - 0.825) < 5e-4
        assert abs(math.sqrt(qi * qi + qj * qj + qk * qk + qr * qr) - 1.0) < 2e-3
        assert abs(acc - 1.03) < 0.01
        assert t == -100 * bases[-1]  # delay 0: sample time = INT time - base delta
    assert bases == [-213, 21, 23, -48, -128, -132]


def test_real_advertisement_and_reset_messages_are_recognised():
    heads = [bno08x.parse_header(h) for h, _b in _real_packets()]
    assert (276, 0, bno08x.CH_COMMAND, 0) in heads
    _h, body = _real_packets()[-1]
    assert (
        bno08x.parse_header(_h)[2] == bno08x.CH_EXECUTABLE and body[0] == bno08x.EXEC_RESET_COMPLETE
    )


def test_game_rotation_vector_layout_from_the_datasheet_fields():
    # [id 0x08, seq, status (accuracy 2 | delay msb 1 << 2), delay lsb 0x10, i, j, k, real (Q14)]
    report = bytes([0x08, 7, 2 | (1 << 2), 0x10]) + struct.pack("<hhhh", 0, 0, 8192, 14189)
    cargo = bytes([0xFB]) + struct.pack("<i", 50) + report
    out = []
    bno08x.parse_reports(cargo, 0, len(cargo), 1000000, out)
    ((rid, t, qi, qj, qk, qr, _acc, status, seq),) = out
    assert (rid, status, seq) == (0x08, 2, 7)
    assert t == 1000000 + 100 * (0x110 - 50)
    assert (qi, qj, qk) == (0.0, 0.0, 0.5) and abs(qr - 14189 / 16384.0) < 1e-12


def test_set_feature_command_bytes():
    cmd = bno08x.set_feature_command(0x04, 2500)
    assert cmd == bytes([0xFD, 0x04, 0, 0, 0, 0xC4, 0x09, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0])


def test_malformed_report_ids_stop_parsing_without_raising():
    out = []
    assert bno08x.parse_reports(bytes([0x77, 1, 2, 3]), 0, 4, 0, out) == 1 and out == []
    cut = bytes([0x04, 1, 0, 0, 1, 2])  # a linear acceleration report cut short
    assert bno08x.parse_reports(cut, 0, len(cut), 0, out) == 1 and out == []


# ---- the driver against the emulator ---------------------------------------------------------


class Rig:
    """Emulated BNO086 on a simulated I2C bus and the driver in front of it."""

    def __init__(self, interval_us=2500, stall_ms=100, motion=None, phase_us=None):
        self.clock = machine.sim_reset(SimClock())
        self.i2c = machine.I2C(0, scl=machine.Pin(22), sda=machine.Pin(21))
        self.emu = Bno086(int_pin=4, rst_pin=5, motion=motion, phase_us=phase_us)
        self.i2c.sim_attach(0x4A, self.emu)
        self.emu.power_on()
        pin = machine.Pin
        self.drv = bno08x.Bno08x(self.i2c, pin(4, pin.IN, pin.PULL_UP), pin(5, pin.OUT, value=1),
                                 self.clock, interval_us=interval_us, stall_ms=stall_ms)  # fmt: skip
        self.out = []
        self.count = 0  # samples seen, including those not kept
        self.steps = set()  # distinct gaps between consecutive sample times (us)
        self.backwards = 0
        self._last_t = None

    def run(self, ms, poll_us=1000, keep=True):
        """Service the driver for ms; keep=False checks times on the fly and keeps no samples."""
        new = []
        for _ in range(int(ms * 1000 / poll_us)):
            self.drv.service(new)
            for sample in new:
                if self._last_t is not None:
                    self.steps.add(sample[0] - self._last_t)
                    self.backwards += sample[0] <= self._last_t
                self._last_t = sample[0]
            self.count += len(new)
            if keep:
                self.out += new
            del new[:]
            self.clock.sleep_us(poll_us)


def test_400hz_for_60s_loses_no_sample_and_times_are_exact_and_monotonic():
    r = Rig(interval_us=2500)
    assert r.drv.begin()
    r.run(60000, keep=False)  # a board keeps no history either: checked on the fly
    rv_made = r.emu.reports_made // 2  # linear acceleration + rotation each interval
    assert r.count >= rv_made - 1  # the last one may still sit in the emulator
    assert r.count >= 23990
    assert r.steps == {2500} and r.backwards == 0
    assert r.drv.seq_gaps == 0 and r.drv.malformed == 0 and r.drv.resets == 0


def test_sample_values_follow_the_motion_in_q_units():
    def motion(t):
        return (0.5, -1.25, 9.75), (0.0, 0.0, math.sin(t / 2), math.cos(t / 2))

    r = Rig(interval_us=5000, motion=motion)
    assert r.drv.begin()
    r.run(2000)
    t_us, ax, ay, az, qi, qj, qk, qr, status, flags = r.out[-1]
    assert (ax, ay, az) == (0.5, -1.25, 9.75)
    assert abs(qk - math.sin(t_us / 2e6)) < 1.0 / 16384 + 1e-9
    assert abs(qr - math.cos(t_us / 2e6)) < 1.0 / 16384 + 1e-9
    assert status == 3 and flags == 0


def test_offset_report_schedules_stamp_each_sample_at_its_accelerations_time():
    # A hub that samples the rotation 1.5 ms after the acceleration each interval: the sample is
    # stamped with the acceleration's time (ax = 100 t tells it), its yaw interpolated to that time
    # (3 rad/s: the rotation report's own yaw is 4.5 mrad further on).
    w = 3.0

    def motion(t):
        return (100.0 * t, 0.0, 9.8), (0.0, 0.0, math.sin(w * t / 2), math.cos(w * t / 2))

    r = Rig(interval_us=5000, motion=motion, phase_us={0x08: 1500})
    assert r.drv.begin()
    r.run(600)
    assert len(r.out) > 50 and r.backwards == 0
    for t_us, ax, _ay, _az, _qi, _qj, qk, qr, _st, _fl in r.out[2:]:
        t = t_us / 1e6
        assert abs(t - ax / 100.0) < 1e-4, (t, ax)
        yaw = 2.0 * math.atan2(qk, qr)
        assert abs(yaw - w * t) < 3e-4, (t, yaw, w * t)


def test_stuck_int_triggers_a_hard_reset_and_the_stream_resumes():
    r = Rig(interval_us=5000, stall_ms=100)
    assert r.drv.begin()
    r.run(1000)
    before = len(r.out)
    r.emu.inject_stuck()
    r.run(1000)
    assert r.drv.resets == 1
    assert len(r.out) > before + 100  # resumed after the reset (about 200 samples per second)
    ts = [s[0] for s in r.out]
    assert all(ts[i + 1] > ts[i] for i in range(len(ts) - 1))


def test_faults_are_counted_and_never_raise():
    r = Rig(interval_us=5000)
    assert r.drv.begin()
    r.run(200)
    r.emu.inject_garbage(30)
    r.run(100)
    r.emu.inject_truncated()
    r.run(100)
    r.emu.inject_seq_gap()
    r.run(100)
    r.emu.inject_reset()
    r.run(300)
    n = len(r.out)
    r.run(500)
    assert r.drv.malformed >= 2 and r.drv.seq_gaps >= 1 and r.drv.resets >= 1
    assert len(r.out) - n >= 90  # still streaming at 200 Hz


class _NoiseDevice:
    def __init__(self, seed):
        self.rng = Lcg(seed)

    def i2c_read(self, buf):
        for i in range(len(buf)):
            buf[i] = self.rng.byte()

    def i2c_write(self, data):
        pass


def test_random_bytes_on_the_bus_never_crash_the_driver():
    clock = machine.sim_reset(SimClock())
    i2c = machine.I2C(0)
    i2c.sim_attach(0x4A, _NoiseDevice(3))
    machine.sim_drive(4, 0)  # INT stuck low: the driver reads noise on every service()
    pin = machine.Pin
    drv = bno08x.Bno08x(i2c, pin(4, pin.IN, pin.PULL_UP), pin(5, pin.OUT, value=1), clock)
    drv.begin(timeout_ms=50)
    out = []
    for _ in range(500):
        drv.service(out)
        clock.sleep_us(500)
    for s in out:
        assert len(s) == 10


# ---- lift and servos --------------------------------------------------------------------------


class Board:
    """The whole lift/IMU board on the simulated machine, with the emulator and the lift rig."""

    def __init__(self, overrides=None, pi_fingerprint=schema.FINGERPRINT):
        self.clock = machine.sim_reset(SimClock())
        self.s = lift_imu_board.load_settings(overrides or {})
        self.rig = LiftRig(self.s)
        self.emu = Bno086(int_pin=self.s.imu_int, rst_pin=self.s.imu_rst)
        machine.sim_i2c_devices[self.s.i2c_id] = {self.s.imu_addr: self.emu}
        self.board = lift_imu_board.build(machine, self.s, self.clock)
        self.uart = machine.sim_uarts[self.s.uart_id]
        self.pi = Link(self.uart.sim_feed, schema.NODE_PI, fingerprint=pi_fingerprint)
        self.msgs = []

    def run(self, ms, beat=True):
        steps = int(ms / 10)
        for _ in range(steps):
            if beat:
                self.pi.heartbeat(0, 0)
            lift_imu_board.run(self.board, self.clock, None, 10)
            self.msgs += self.pi.receive(self.uart.sim_take())

    def status(self):
        return [v for m, _s, v in self.msgs if m == schema.LIFT_STATUS][-1]


def test_homing_then_move_to_height_and_report():
    b = Board()
    b.run(200)
    b.pi.send(schema.LIFT_CMD, (schema.LIFT_HEIGHT, 100.0))  # refused: not homed
    b.pi.send(schema.LIFT_CMD, (HOME, 0))
    b.run(2500)
    assert b.board.lift.homed and b.rig.pos < 0.5
    b.pi.send(schema.LIFT_CMD, (schema.LIFT_HEIGHT, 120.0))
    b.run(3000)
    assert abs(b.rig.pos - 120.0) <= b.s.tolerance_mm + 0.5
    st = b.status()
    assert abs(st[0] - 120.0) <= b.s.tolerance_mm + 0.5 and st[3] == 1
    imu = [v for m, _s, v in b.msgs if m == schema.IMU_SAMPLE]
    assert len(imu) > 1000  # 200 Hz of IMU samples flowed all along


def test_soft_limit_refused_and_stall_cuts_power():
    b = Board()
    b.run(100)
    b.pi.send(schema.LIFT_CMD, (HOME, 0))
    b.run(2500)
    b.pi.send(schema.LIFT_CMD, (schema.LIFT_HEIGHT, 3000.0))
    b.run(300)
    assert b.board.lift.faults & (1 << schema.F_LIFT_LIMIT)
    assert b.rig.pos < 0.5  # did not move
    b.rig.jam()
    b.pi.send(schema.LIFT_CMD, (schema.LIFT_HEIGHT, 150.0))
    b.run(1000)
    assert b.board.lift.faults & (1 << schema.F_LIFT_STALL)
    assert machine.sim_pwms[b.s.lift_pwm].duty_u16() == 0
    faults = [v[0] for m, _s, v in b.msgs if m == schema.FAULT]
    assert schema.F_LIFT_STALL in faults and schema.F_LIFT_LIMIT in faults


def test_servo_endpoints_clamp_and_presets():
    assert pulse_us(-20, 770, 2190, 130) == 770
    assert pulse_us(500, 770, 2190, 130) == 2190
    assert pulse_us(65, 770, 2190, 130) == 1480
    assert pulse_us(0, 770, 2190, 130, invert=True) == 2190
    b = Board()
    b.run(50)
    b.pi.send(schema.SERVO_CMD, (schema.SERVO_ANGLES, 400.0, -5.0))
    b.run(50)
    assert b.board.servos.angles == [130.0, 0.0]
    left = machine.sim_pwms[b.s.servo_pins[0]].duty_u16()
    assert abs(left - 2190 * 65535 / 20000) < 1
    b.pi.send(schema.SERVO_CMD, (schema.SERVO_CLOSE, 0, 0))
    b.run(50)
    assert b.board.servos.angles == [b.s.servo_close_deg, b.s.servo_close_deg]


def _replies(b):
    """(msg_id, seq, verdict, reason, a, b) of every lift_reply the board sent."""
    return [tuple(v) for m, _s, v in b.msgs if m == schema.LIFT_REPLY]


def test_every_lift_and_servo_command_gets_its_verdict_with_its_sequence_number():
    b = Board()
    b.run(100)
    seq = b.pi.send(schema.LIFT_CMD, (schema.LIFT_HEIGHT, 50.0))  # not homed yet
    b.run(20)
    assert _replies(b)[-1] == (schema.LIFT_CMD, seq, schema.V_REFUSED, schema.F_NOT_HOMED, 50.0,
                               0.0)  # fmt: skip
    seq = b.pi.send(schema.SERVO_CMD, (schema.SERVO_ANGLES, -90.0, 300.0))
    b.run(20)
    assert _replies(b)[-1] == (schema.SERVO_CMD, seq, schema.V_CLAMPED, schema.F_BAD_COMMAND, 0.0,
                               130.0)  # fmt: skip
    seq = b.pi.send(schema.LIFT_CMD, (HOME, 0))
    b.run(2500)
    assert _replies(b)[-1][:3] == (schema.LIFT_CMD, seq, schema.V_ACCEPTED)
    for mode, value in ((schema.LIFT_HEIGHT, 1000.0), (schema.LIFT_SPEED, 500.0)):
        seq = b.pi.send(schema.LIFT_CMD, (mode, value))
        b.run(20)
        assert _replies(b)[-1][:4] == (schema.LIFT_CMD, seq, schema.V_REFUSED, schema.F_LIFT_LIMIT)
    seq = b.pi.send(schema.LIFT_CMD, (schema.LIFT_HEIGHT, 120.0))
    b.run(20)
    assert _replies(b)[-1] == (schema.LIFT_CMD, seq, schema.V_ACCEPTED, schema.NO_REASON, 120.0,
                               0.0)  # fmt: skip


def test_a_command_from_a_pi_never_heard_is_refused_and_says_so():
    b = Board(pi_fingerprint=schema.FINGERPRINT ^ 3)
    b.run(50)
    seq = b.pi.send(schema.LIFT_CMD, (HOME, 0))
    b.run(20)
    assert _replies(b)[-1][:4] == (schema.LIFT_CMD, seq, schema.V_REFUSED, schema.F_FINGERPRINT)


def test_wrong_fingerprint_refused_and_silence_goes_safe_when_set():
    b = Board(pi_fingerprint=schema.FINGERPRINT ^ 3)
    b.run(50)
    b.pi.send(schema.SERVO_CMD, (schema.SERVO_OPEN, 0, 0))
    b.run(50)
    assert b.board.servos.angles == [None, None] and b.board.refused == 1
    b = Board({"on_silence": "safe"})
    b.run(50)
    b.pi.send(schema.SERVO_CMD, (schema.SERVO_OPEN, 0, 0))
    b.run(100)
    assert b.board.servos.angles[0] == b.s.servo_open_deg
    b.run(500, beat=False)
    assert b.board.servos.angles == [None, None]
    assert machine.sim_pwms[b.s.servo_pins[0]].duty_u16() == 0


# ---- bring-up: lift test, encoder counts, product id ------------------------------------------


def test_product_id_parses_the_sh2_layout():
    rec = struct.pack("<BBBBIIHH", 0xF8, 4, 3, 2, 10004563, 370, 7, 0)
    assert bno08x.parse_product_id(rec) == (4, 3, 2, 10004563, 370, 7)


def test_lift_test_moves_unhomed_and_reports_counts_both_ways():
    b = Board()
    b.run(100)
    start = b.rig.pos
    b.pi.send(schema.LIFT_TEST, (0.3, 200))
    b.run(600)
    up = b.rig.pos - start
    assert 3.0 < up < 15.0 and not b.board.lift.homed  # a few mm, no homing needed
    counts = [v for m, _s, v in b.msgs if m == schema.LIFT_COUNTS]
    assert counts and abs(counts[-1][0] - up * b.s.counts_per_mm) < 0.1 * up * b.s.counts_per_mm
    assert abs(counts[-1][0] - counts[-1][1]) <= 2 and counts[-1][2] == 0.0
    assert max(v[2] for v in counts) == 0.3  # the duty driven during the test
    b.pi.send(schema.LIFT_TEST, (-0.3, 200))
    b.run(600)
    assert abs(b.rig.pos - start) < 1.0
    b.pi.send(schema.LIFT_TEST, (0.9, 200))  # above TEST_DUTY_MAX: refused
    b.run(300)
    assert abs(b.rig.pos - start) < 1.0 and b.board.refused == 1


def test_imu_info_answers_with_the_product_id_or_says_the_sensor_is_silent():
    b = Board()
    b.run(200)
    b.pi.send(schema.REQUEST, (schema.IMU_INFO,))
    b.run(100)
    info = [v for m, _s, v in b.msgs if m == schema.IMU_INFO]
    assert info == [(1, Bno086.PRODUCT[0], 3, 2, 7, 370, 1)]
    # A board without a sensor on the bus: not ready, no part number; the stream is empty.
    clock = machine.sim_reset(SimClock())
    s = lift_imu_board.load_settings({})
    LiftRig(s)
    board = lift_imu_board.build(machine, s, clock)
    uart = machine.sim_uarts[s.uart_id]
    pi = Link(uart.sim_feed, schema.NODE_PI)
    msgs = []
    for k in range(150):
        pi.heartbeat(0, 0)
        if k == 100:
            pi.send(schema.REQUEST, (schema.IMU_INFO,))
        lift_imu_board.run(board, clock, None, 10)
        msgs += pi.receive(uart.sim_take())
    info = [v for m, _s, v in msgs if m == schema.IMU_INFO]
    assert info and info[0][0] == 0 and info[0][1] == 0
    assert not [v for m, _s, v in msgs if m == schema.IMU_SAMPLE]
    assert [v for m, _s, v in msgs if m == schema.IMU_STATUS][-1][3] >= 1  # resets counted


# ---- e-stop and match end ---------------------------------------------------------------------


def _lifting():
    """A homed lift board on its way up to 200 mm, the gripper closed; (board, lift PWM, servo PWM)."""
    b = Board({"poll_us": 1000})
    b.run(50)
    b.pi.send(schema.LIFT_CMD, (HOME, 0))
    b.run(2500)
    b.pi.send(schema.SERVO_CMD, (schema.SERVO_CLOSE, 0, 0))
    b.pi.send(schema.LIFT_CMD, (schema.LIFT_HEIGHT, 200.0))
    b.run(300)
    pwm, servo = machine.sim_pwms[b.s.lift_pwm], machine.sim_pwms[b.s.servo_pins[0]]
    assert pwm.duty_u16() > 0 and servo.duty_u16() > 0
    return b, pwm, servo


def _everything(b):
    b.pi.send(schema.LIFT_CMD, (schema.LIFT_HEIGHT, 100.0))
    b.pi.send(schema.LIFT_CMD, (HOME, 0))
    b.pi.send(schema.SERVO_CMD, (schema.SERVO_OPEN, 0, 0))
    b.pi.send(schema.LIFT_TEST, (0.3, 500))


def test_estop_stops_the_lift_holds_the_servos_and_refuses_all_until_release():
    b, pwm, servo = _lifting()
    held = servo.duty_u16()
    t0 = b.clock.now_us / 1000.0
    b.pi.send(schema.ESTOP, (schema.LATCH_PI,))
    for _ in range(30):  # 3 s of lift, servo and test commands
        _everything(b)
        b.run(100)
    assert pwm.duty_u16() == 0 and all(d == 0 for t, d in pwm.history if t > t0 + 2)
    assert servo.duty_u16() == held and all(t <= t0 for t, _d in servo.history[1:])
    st = [v for m, _s, v in b.msgs if m == schema.SAFETY_STATUS][-1]
    assert st[0] == schema.LATCH_PI and b.board.refused >= 120
    b.pi.send(schema.ESTOP_RELEASE, (schema.LATCH_PI,))
    b.pi.send(schema.LIFT_CMD, (schema.LIFT_HEIGHT, 200.0))
    b.run(200)
    assert pwm.duty_u16() > 0


def test_the_match_end_relayed_to_the_lift_board_stops_it_within_50_ms_of_its_clock():
    b, pwm, servo = _lifting()
    held = servo.duty_u16()
    b.pi.send(schema.MATCH, (schema.MATCH_ARM, 2000, 0))
    b.pi.send(schema.MATCH, (schema.MATCH_START, 2000, 1700))  # the cord was pulled 1.7 s ago
    t0 = b.clock.now_us / 1000.0
    b.run(250)
    assert pwm.duty_u16() > 0  # still lifting 50 ms before the end
    b.run(100)
    t_end = t0 + 300
    assert pwm.duty_u16() == 0 and all(d == 0 for t, d in pwm.history if t > t_end + 50)
    for _ in range(10):
        _everything(b)
        b.pi.send(schema.ESTOP_RELEASE, (0,))  # a release does not end the match's end
        b.run(100)
    assert all(d == 0 for t, d in pwm.history if t > t_end + 50)
    assert servo.duty_u16() == held
    st = [v for m, _s, v in b.msgs if m == schema.SAFETY_STATUS][-1]
    assert st[1] == schema.MATCH_ENDED and st[0] == schema.LATCH_NONE
