"""BNO086 emulator on the simulated I2C bus: real SHTP bytes, INT and RST lines, faults.

Runs on CPython and the MicroPython unix port (the simulator and the firmware tests). Attach it with
i2c.sim_attach(0x4A, emu) after machine.sim_reset(); it drives the INT pin and watches RST through
the simulated machine module, and keeps time on machine.sim_clock.

What it does like the real part: after RST it sends an advertisement (channel 0) and a reset-complete
(channel 1); set-feature commands (0xFD) start reports at their interval, answered with a get-feature
response (0xFC); each input packet begins with a base-timestamp record (0xFB) and holds every report
pending since the last read, each with its delay; a read of n bytes returns a 4-byte header and up to
n - 4 cargo bytes, the rest coming as continuations; INT falls when a packet is ready.
"""

import struct

import machine

_ADVERT_HEAD = (
    b"\x00\x01\x04\x00\x00\x00\x00\x80\x06\x31\x2e\x30\x2e\x30\x00\x02"  # real BNO080 bytes
)
_MAX_CARGO = 240


def _q(v, scale, lo=-32768, hi=32767):
    w = int(round(v * scale))
    return lo if w < lo else hi if w > hi else w


class Bno086:
    """motion(t_s) -> ((ax, ay, az) m/s^2 in the sensor frame, (qi, qj, qk, qr)); None: at rest.

    phase_us: {report id: us} a report's schedule starts this much later than its interval after
    its set-feature (a sensor hub that samples its sensors at offset instants); none by default."""

    # Product id answer (part, major, minor, patch, build): example values, not a claim about a part.
    PRODUCT = (10004563, 3, 2, 7, 370)

    def __init__(self, int_pin, rst_pin, motion=None, accuracy=3, boot_ms=5, phase_us=None):
        self.int_pin = int_pin
        self.rst_pin = rst_pin
        self.motion = motion
        self.accuracy = accuracy
        self.boot_ms = boot_ms
        self.phase_us = phase_us or {}
        self.features = {}  # report id -> interval (us)
        self._gen = 0  # bumps on every reset: sampling events of an old life stop
        self._packets = []  # ready packets: [channel, cargo bytes]
        self._pending = []  # reports not yet in a packet: (t_sample_us, report bytes without delay)
        self._cur = None  # [channel, seq, cargo, delivered]
        self._seq = [0] * 6
        self._report_seq = {}
        self.in_reset = False
        self.stuck = False
        self._garbage = 0
        self._truncate = 0
        self._skip_seq = 0
        self.reads = 0
        self.reports_made = 0
        machine.sim_watch(rst_pin, self._on_rst)
        self._set_int(1)

    # ---- lines --------------------------------------------------------------------------------
    def _set_int(self, level):
        machine.sim_drive(self.int_pin, level)

    def _now(self):
        return machine.sim_clock.now_us

    def _on_rst(self, level):
        if level == 0:
            self.in_reset = True
            self._gen += 1
            self.features = {}
            self._packets = []
            self._pending = []
            self._cur = None
            self.stuck = False
            self._set_int(1)
        elif self.in_reset:
            self.in_reset = False
            gen = self._gen
            machine.sim_clock.at(self._now() + self.boot_ms * 1000, lambda: self._boot(gen))

    def power_on(self):
        """The sensor comes out of power-on reset by itself (no RST pulse needed)."""
        gen = self._gen
        machine.sim_clock.at(self._now() + self.boot_ms * 1000, lambda: self._boot(gen))

    def _boot(self, gen):
        if gen != self._gen or self.in_reset:
            return
        self._seq = [0] * 6
        advert = _ADVERT_HEAD + bytes(272 - len(_ADVERT_HEAD))
        self._queue(0, advert)
        self._queue(1, b"\x01")

    # ---- faults -------------------------------------------------------------------------------
    def inject_garbage(self, n=20):
        """The next input packet carries n random-looking bytes instead of reports."""
        self._garbage = n

    def inject_truncated(self):
        """The next input packet is cut off: the read of its cargo fails with a bus timeout."""
        self._truncate = 1

    def inject_stuck(self):
        """The sensor hangs: no more INT, no reports, until a reset through RST."""
        self.stuck = True
        self._gen += 1
        self._set_int(1)

    def inject_reset(self):
        """The sensor resets by itself: features are lost, a new reset-complete follows."""
        self._gen += 1
        self.features = {}
        self._pending = []
        self._boot(self._gen)

    def inject_seq_gap(self):
        """The next input packet skips one sequence number."""
        self._skip_seq = 1

    # ---- host writes: commands ----------------------------------------------------------------
    def i2c_write(self, data):
        if self.in_reset or len(data) < 5:
            return
        channel = data[2]
        cargo = data[4:]
        if channel == 2 and cargo[0] == 0xF9:
            part, major, minor, patch, build = self.PRODUCT
            # Reset cause 1 (power-on); the real part sends one response per firmware component.
            self._queue(2, struct.pack("<BBBBIIHH", 0xF8, 1, major, minor, part, build, patch, 0))
            return
        if channel == 2 and cargo[0] == 0xFD and len(cargo) >= 17:
            rid = cargo[1]
            interval = struct.unpack_from("<I", cargo, 5)[0]
            self.features[rid] = interval
            self._queue(2, b"\xfc" + bytes(cargo[1:17]))
            if interval:
                gen = self._gen
                t0 = self._now() + interval + self.phase_us.get(rid, 0)
                machine.sim_clock.at(t0, lambda: self._sample(rid, interval, gen, t0))

    # ---- sampling -----------------------------------------------------------------------------
    def _sample(self, rid, interval, gen, t):
        if gen != self._gen or self.features.get(rid) != interval or self.stuck:
            return
        nxt = t + interval
        machine.sim_clock.at(nxt, lambda: self._sample(rid, interval, gen, nxt))
        accel, quat = (
            self.motion(t / 1e6) if self.motion else ((0.0, 0.0, 0.0), (0.0, 0.0, 0.0, 1.0))
        )
        seq = self._report_seq.get(rid, 0)
        self._report_seq[rid] = (seq + 1) & 0xFF
        if rid == 0x04:
            body = struct.pack("<hhh", _q(accel[0], 256), _q(accel[1], 256), _q(accel[2], 256))
        else:
            body = struct.pack("<hhhh", _q(quat[0], 16384), _q(quat[1], 16384),
                               _q(quat[2], 16384), _q(quat[3], 16384))  # fmt: skip
            if rid == 0x05:
                body += struct.pack("<h", _q(0.05, 4096))
        self._pending.append((t, rid, seq, body))
        self.reports_made += 1
        # After every report due at this instant: they share one packet, as on the real part.
        machine.sim_clock.at(t, self._ready_next)

    # ---- packets ------------------------------------------------------------------------------
    def _queue(self, channel, cargo):
        self._packets.append([channel, cargo])
        self._ready_next()

    def _input_packet(self):
        """Channel-3 cargo from the pending reports, timed against now (the INT edge)."""
        now = self._now()
        base_t = self._pending[0][0]
        cargo = bytearray(struct.pack("<Bi", 0xFB, (now - base_t) // 100))
        used = 0
        for t, rid, seq, body in self._pending:
            if len(cargo) + 4 + len(body) > _MAX_CARGO:
                break
            delay = (t - base_t) // 100
            status = (self.accuracy & 3) | ((delay >> 8) << 2)
            cargo += bytes([rid, seq, status, delay & 0xFF]) + body
            used += 1
        self._pending = self._pending[used:]
        if self._garbage:
            n = self._garbage
            self._garbage = 0
            cargo = bytearray([(37 * i + 11) & 0xFF for i in range(n)])
        return cargo

    def _ready_next(self):
        """If the line is idle and something waits, put the next packet up and pull INT low."""
        if self._cur is not None or self.in_reset or self.stuck:
            return
        if self._packets:
            channel, cargo = self._packets.pop(0)
        elif self._pending:
            channel, cargo = 3, self._input_packet()
        else:
            return
        if self._skip_seq:
            self._skip_seq = 0
            self._seq[channel] = (self._seq[channel] + 1) & 0xFF
        seq = self._seq[channel]
        self._seq[channel] = (seq + 1) & 0xFF
        self._cur = [channel, seq, bytes(cargo), 0]
        self._set_int(0)

    # ---- host reads ---------------------------------------------------------------------------
    def i2c_read(self, buf):
        self.reads += 1
        n = len(buf)
        for i in range(n):
            buf[i] = 0
        cur = self._cur
        if cur is None or self.in_reset:
            return  # a zero-length header: nothing to send
        channel, seq, cargo, delivered = cur
        remaining = len(cargo) - delivered
        length = remaining + 4
        if delivered:
            length |= 0x8000
        buf[0] = length & 0xFF
        buf[1] = length >> 8
        buf[2] = channel
        buf[3] = seq
        take = min(n - 4, remaining)
        if self._truncate and channel == 3 and take > 0:
            # The bus times out mid-packet (the ESP32 gives up on clock stretching after ~13 ms):
            # the controller raises, and the packet is gone.
            self._truncate = 0
            self._cur = None
            self._set_int(1)
            self._ready_next()
            raise OSError(116)  # ETIMEDOUT
        if take > 0:
            buf[4 : 4 + take] = cargo[delivered : delivered + take]
            cur[3] += take
        if cur[3] >= len(cargo):
            self._cur = None
            self._set_int(1)
            self._ready_next()
