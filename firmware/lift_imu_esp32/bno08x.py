"""BNO08x (BNO080/085/086) IMU over I2C, SHTP transport and SH-2 reports (MicroPython).

Pure parsing functions over bytes, and one class whose only I/O is _read/_write on the I2C bus
passed in. The INT interrupt only sets a flag and records ticks_us; all reading happens in service().

Time of a sample (SH-2, CEVA's convention): t = t_INT - 100 us * base_delta + 100 us * delay, where
base_delta comes from the 0xFB record that precedes the reports of a packet and delay from each
report's status and delay bytes. t_INT is unwrapped here, so sample times are monotonic for the
life of the board (sent as u32 us, wrapping every 71 min).

Quaternion order everywhere in this project: (i, j, k, real).
"""

import math
import struct

# SHTP channels
CH_COMMAND = 0
CH_EXECUTABLE = 1
CH_CONTROL = 2
CH_REPORTS = 3

# SH-2 report ids
R_LINEAR_ACCEL = 0x04  # Q8 m/s^2
R_ROTATION_VECTOR = 0x05  # Q14 quaternion + Q12 accuracy (rad), uses the magnetometer
R_GAME_ROTATION_VECTOR = 0x08  # Q14 quaternion, no magnetometer
R_BASE_TIMESTAMP = 0xFB
R_TIMESTAMP_REBASE = 0xFA
R_SET_FEATURE = 0xFD
R_GET_FEATURE_RESP = 0xFC
R_COMMAND_RESP = 0xF1
R_PRODUCT_ID_REQUEST = 0xF9
R_PRODUCT_ID_RESPONSE = 0xF8
EXEC_RESET_COMPLETE = 0x01

# Lengths of the channel-3 records this driver may meet; an unknown id ends the packet.
REPORT_LEN = {
    0x01: 10, 0x02: 10, 0x03: 10, 0x04: 10, 0x05: 14, 0x06: 10, 0x07: 16, 0x08: 12, 0x09: 14,
    0x0A: 16, 0x0F: 16, 0x2A: 14, 0xEF: 2, 0xF1: 16, 0xFA: 5, 0xFB: 5, 0xFC: 17,
}  # fmt: skip

_Q8 = 1.0 / 256.0
_Q12 = 1.0 / 4096.0
_Q14 = 1.0 / 16384.0
_RESET_LOW = 0
_WAIT_READY = 1
_RUNNING = 2
_RESET_PULSE_MS = 10
_READY_TIMEOUT_MS = 300
MAX_PACKET = 512  # bytes kept of one SHTP packet; longer ones are drained and dropped
READ_CHUNK = 128  # bytes per I2C read (header included); longer packets come as continuations


def parse_header(buf, offset=0):
    """(length incl. header, continuation flag, channel, sequence) of a 4-byte SHTP header."""
    raw = buf[offset] | (buf[offset + 1] << 8)
    return raw & 0x7FFF, (raw >> 15) & 1, buf[offset + 2], buf[offset + 3]


def set_feature_command(report_id, interval_us):
    """Cargo of the set-feature command (channel 2) enabling report_id every interval_us."""
    return struct.pack("<BBBHIII", R_SET_FEATURE, report_id, 0, 0, interval_us, 0, 0)


def parse_product_id(buf, offset=0):
    """(reset cause, sw major, sw minor, sw part number, sw build, sw patch) of a 0xF8 record."""
    part, build = struct.unpack_from("<II", buf, offset + 4)
    patch = struct.unpack_from("<H", buf, offset + 12)[0]
    return buf[offset + 1], buf[offset + 2], buf[offset + 3], part, build, patch


def shtp_packet(channel, seq, cargo):
    """Header + cargo, as the host sends it."""
    n = len(cargo) + 4
    return bytes([n & 0xFF, n >> 8, channel, seq & 0xFF]) + cargo


def parse_reports(data, start, end, t_int_us, out):
    """Append the samples in one channel-3 cargo to out; returns the number of records skipped.

    Each sample: (kind, t_us, a, b, c, d, accuracy, status, seq) where kind is the report id,
    (a, b, c) the acceleration (m/s^2) or (a, b, c, d) the quaternion (i, j, k, real),
    accuracy the rotation vector's estimate (rad, 0 if none), status bits 1:0 the SH-2 accuracy.
    """
    base = 0
    i = start
    skipped = 0
    while i < end:
        rid = data[i]
        n = REPORT_LEN.get(rid, 0)
        if n == 0 or i + n > end:
            return skipped + 1  # malformed or unknown: the rest of this cargo cannot be framed
        if rid == R_BASE_TIMESTAMP:
            base = struct.unpack_from("<i", data, i + 1)[0]
        elif rid == R_TIMESTAMP_REBASE:
            base -= struct.unpack_from("<i", data, i + 1)[0]
        elif rid == R_LINEAR_ACCEL or rid == R_GAME_ROTATION_VECTOR or rid == R_ROTATION_VECTOR:
            status = data[i + 2]
            delay = ((status >> 2) << 8) | data[i + 3]
            t = t_int_us + 100 * (delay - base)
            if rid == R_LINEAR_ACCEL:
                x, y, z = struct.unpack_from("<hhh", data, i + 4)
                out.append((rid, t, x * _Q8, y * _Q8, z * _Q8, 0.0, 0.0, status & 3, data[i + 1]))
            else:
                qi, qj, qk, qr = struct.unpack_from("<hhhh", data, i + 4)
                acc = 0.0
                if rid == R_ROTATION_VECTOR:
                    acc = struct.unpack_from("<h", data, i + 12)[0] * _Q12
                out.append(
                    (
                        rid,
                        t,
                        qi * _Q14,
                        qj * _Q14,
                        qk * _Q14,
                        qr * _Q14,
                        acc,
                        status & 3,
                        data[i + 1],
                    )
                )
        else:
            skipped += 1
        i += n
    return skipped


class Bno08x:
    """Driver: begin() resets and enables reports, service() reads what INT announced.

    i2c: machine.I2C; int_pin, rst_pin: machine.Pin; clock: the time module (or a simulated one).
    rotation: R_GAME_ROTATION_VECTOR (default, no magnetometer) or R_ROTATION_VECTOR.
    """

    def __init__(self, i2c, int_pin, rst_pin, clock, address=0x4A, interval_us=5000,
                 rotation=R_GAME_ROTATION_VECTOR, stall_ms=100):  # fmt: skip
        self._i2c = i2c
        self._int = int_pin
        self._rst = rst_pin
        self._clock = clock
        self.address = address
        self.interval_us = interval_us
        self.rotation = rotation
        self.stall_ms = stall_ms
        self._chunk = bytearray(READ_CHUNK)
        self._packet = bytearray(MAX_PACKET)
        self._flag = False
        self._t_irq = 0  # ticks_us at the last falling INT edge
        self._t_last = 0  # ticks_us of the last reference used
        self._t_unwrapped = 0  # us since begin(), monotonic
        self._last_data_ms = 0
        self._seq_out = [0] * 6
        self._seq_in = [-1] * 6
        self._report_seq = {}
        self._accel = (0.0, 0.0, 0.0)
        self._accel_t = None  # unwrapped us of that acceleration report
        self._rot = None  # (t_us, qi, qj, qk, qr) of the last rotation report
        self.samples = 0
        self.seq_gaps = 0
        self.malformed = 0
        self.resets = 0
        self.ready = False
        self.product = None  # parse_product_id() of the first product id response
        self._state = _WAIT_READY
        self._state_ms = 0

    # ---- the one I/O seam ---------------------------------------------------------------
    def _read(self, n):
        buf = self._chunk if n == READ_CHUNK else memoryview(self._chunk)[:n]
        self._i2c.readfrom_into(self.address, buf)
        return buf

    def _write(self, data):
        self._i2c.writeto(self.address, data)

    # ---- interrupt ----------------------------------------------------------------------
    def _irq(self, pin):
        # Soft IRQ on the ESP32: no allocation here (ticks_us returns a small int).
        self._flag = True
        self._t_irq = self._clock.ticks_us()

    # ---- start-up: a non-blocking reset sequence driven by service() ----------------------
    def begin(self, timeout_ms=1000):
        """Attach the interrupt, reset and wait (up to timeout_ms) until reports are enabled."""
        self._int.irq(handler=self._irq, trigger=self._int.IRQ_FALLING)
        self._t_last = self._clock.ticks_us()
        self.reset()
        waited = 0
        while not self.ready and waited < timeout_ms:
            self.service([])
            self._clock.sleep_ms(1)
            waited += 1
        return self.ready

    def reset(self):
        """Start a hard reset through RST; service() completes it without blocking the loop."""
        self.ready = False
        self._rst.value(0)
        self._state = _RESET_LOW
        self._state_ms = self._clock.ticks_ms()
        self._seq_in = [-1] * 6
        self._report_seq = {}

    def _advance_reset(self, now_ms):
        age = self._clock.ticks_diff(now_ms, self._state_ms)
        if self._state == _RESET_LOW and age >= _RESET_PULSE_MS:
            self._rst.value(1)
            self._state = _WAIT_READY
            self._state_ms = now_ms
        elif self._state == _WAIT_READY and age > _READY_TIMEOUT_MS:
            self.resets += 1
            self.reset()  # no reset-complete message: try again

    def _on_ready(self, now_ms):
        self.enable(R_LINEAR_ACCEL, self.interval_us)
        self.enable(self.rotation, self.interval_us)
        self._state = _RUNNING
        self.ready = True
        self._last_data_ms = now_ms

    def enable(self, report_id, interval_us):
        """Send set-feature for report_id at interval_us (channel 2)."""
        self._send(CH_CONTROL, set_feature_command(report_id, interval_us))

    def request_product_id(self):
        """Ask for the product id (channel 2); service() fills self.product when it answers."""
        self._send(CH_CONTROL, bytes([R_PRODUCT_ID_REQUEST, 0]))

    def _send(self, channel, cargo):
        self._write(shtp_packet(channel, self._seq_out[channel], cargo))
        self._seq_out[channel] = (self._seq_out[channel] + 1) & 0xFF

    # ---- reading ------------------------------------------------------------------------
    def _read_packet(self):
        """Read one SHTP packet into self._packet; (channel, cargo length), (-1, 0) if none."""
        hdr = self._read(4)
        length, _cont, channel, seq = parse_header(hdr)
        if length < 4:
            return -1, 0
        if channel > 5:
            self.malformed += 1
            return -1, 0
        self._count_seq(channel, seq)
        cargo = length - 4
        got = 0
        first = True
        while got < cargo:
            want = min(cargo - got + 4, READ_CHUNK)
            buf = self._read(want)
            n, cont, ch2, _s = parse_header(buf)
            if (not first and not cont) or ch2 != channel or n < 4:
                self.malformed += 1  # the packet was cut short: drop what we have
                return -1, 0
            first = False
            take = min(n - 4, want - 4, cargo - got)
            if take <= 0:
                self.malformed += 1
                return -1, 0
            if got + take <= MAX_PACKET:
                self._packet[got : got + take] = buf[4 : 4 + take]
            got += take
        if cargo > MAX_PACKET:
            self.malformed += 1
            return -1, 0
        return channel, cargo

    def _count_seq(self, channel, seq):
        last = self._seq_in[channel]
        if last >= 0 and seq != ((last + 1) & 0xFF):
            self.seq_gaps += 1
        self._seq_in[channel] = seq

    def _reference_us(self):
        """Unwrapped time (us) of the INT edge that announced the packet being read."""
        t = self._t_irq if self._flag else self._clock.ticks_us()
        self._t_unwrapped += self._clock.ticks_diff(t, self._t_last)
        self._t_last = t
        return self._t_unwrapped

    def service(self, out):
        """Read pending packets; append IMU samples (t_us, ax, ay, az, qi, qj, qk, qr, status, flags)."""
        now_ms = self._clock.ticks_ms()
        if self._state != _RUNNING:
            self._advance_reset(now_ms)
            if self._state == _RESET_LOW:
                return 0
        n_before = len(out)
        reads = 0
        while (self._flag or self._int.value() == 0) and reads < 8:
            t_ref = self._reference_us()
            self._flag = False
            reads += 1
            try:
                channel, cargo = self._read_packet()
            except OSError:
                self.malformed += 1
                break
            if channel == CH_REPORTS and self._state == _RUNNING:
                self._last_data_ms = now_ms
                self._samples_from(cargo, t_ref, out)
            elif (
                channel == CH_CONTROL
                and cargo >= 16
                and self._packet[0] == R_PRODUCT_ID_RESPONSE
                and self.product is None
            ):
                self.product = parse_product_id(self._packet)  # several follow: the first is SH-2's
            elif channel == CH_EXECUTABLE and cargo and self._packet[0] == EXEC_RESET_COMPLETE:
                if self._state == _RUNNING:
                    self.resets += 1  # it reset by itself: its features are gone
                self._on_ready(now_ms)
        if (
            self._state == _RUNNING
            and self._clock.ticks_diff(now_ms, self._last_data_ms) > self.stall_ms
        ):
            self.resets += 1  # INT stuck or the sensor hung: hard reset, re-enable on ready
            self._flag = False
            self.reset()
        return len(out) - n_before

    def _samples_from(self, cargo, t_ref, out):
        records = []
        self.malformed += parse_reports(self._packet, 0, cargo, t_ref, records)
        for rec in records:
            rid = rec[0]
            last = self._report_seq.get(rid, -1)
            if last >= 0 and rec[8] != ((last + 1) & 0xFF):
                self.seq_gaps += 1
            self._report_seq[rid] = rec[8]
            if rid == R_LINEAR_ACCEL:
                self._accel = (rec[2], rec[3], rec[4])
                self._accel_t = rec[1]
            else:
                self._emit(rec, out)

    def _emit(self, rec, out):
        """One sample per rotation report, with the latest linear acceleration, at the
        acceleration's own time: the two reports need not share an instant (enabled one after the
        other, their schedules are offset), and an acceleration stamped with the rotation's time
        would be up to one interval late. The quaternion is interpolated to that time between this
        rotation report and the one before (normalised linear interpolation)."""
        t_r = rec[1]
        q = (rec[2], rec[3], rec[4], rec[5])
        prev = self._rot
        self._rot = (t_r, q[0], q[1], q[2], q[3])
        t_a = self._accel_t
        t = t_r
        if t_a is not None and t_a <= t_r and (prev is None or t_a > prev[0]):
            t = t_a
            if prev is not None and t_a < t_r:
                f = (t_a - prev[0]) / (t_r - prev[0])
                # q and -q are the same rotation: interpolate towards the nearer one.
                dot = prev[1] * q[0] + prev[2] * q[1] + prev[3] * q[2] + prev[4] * q[3]
                sg = 1.0 if dot >= 0.0 else -1.0
                m = [prev[k + 1] + f * (sg * q[k] - prev[k + 1]) for k in range(4)]
                n = math.sqrt(m[0] * m[0] + m[1] * m[1] + m[2] * m[2] + m[3] * m[3])
                if n > 0.0:
                    q = (m[0] / n, m[1] / n, m[2] / n, m[3] / n)
        # Otherwise (no acceleration yet, or it is older than the last rotation report: one was
        # lost) the sample keeps the rotation's time.
        a = self._accel
        flags = 1 if rec[0] == R_ROTATION_VECTOR else 0
        out.append((t & 0xFFFFFFFF, a[0], a[1], a[2], q[0], q[1], q[2], q[3], rec[7], flags))
        self.samples += 1
