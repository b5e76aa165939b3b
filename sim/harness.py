"""The real supervisor on faked boards, for the fault campaign, the benches and the tests (host).

Fake boards are the board end of a pseudo-terminal (sim.transports.PtyPair) speaking the real
protocol (heartbeats at 10 Hz, IMU samples at 400 Hz, what the supervisor sends recorded); Rig runs
the real pi.supervisor.Supervisor on them in a thread; config_file writes the TOML that `python -m
pi.supervisor` reads for them. supervisor_toml and free_port serve the simulator's realtime mode too.
"""

import json
import math
import os
import socket
import threading
import time

from pi.client import Client
from pi.supervisor import Supervisor
from protocol import datagram, schema
from protocol.link import Link
from sim.transports import PtyPair

KEY = b"fault-campaign-key-0123456789"
MARKER = 3
ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))  # the repository


def seq_of(epoch, counter):
    """A datagram seq: (boot epoch << 32) | counter (written out so the campaign also runs on
    older code)."""
    return (epoch << 32) | counter


class FakeBoard:
    """The board end of a pty: a Link that sends what it is told and records what arrives."""

    def __init__(self, node, fingerprint=schema.FINGERPRINT):
        self.pty = PtyPair()
        self.link = Link(self.pty.uart.write, node, fingerprint)
        self.got = []  # (arrival s, msg_id, values)

    def pump(self):
        try:
            data = self.pty.uart.read()
        except OSError:
            return
        if data:
            now = time.monotonic()
            self.got += [(now, m, v) for m, _s, v in self.link.receive(data)]

    def of(self, msg_id):
        return [(t, v) for t, m, v in self.got if m == msg_id]


class Boards:
    """Both fake boards on ptys: heartbeats at 10 Hz, IMU samples at imu_hz while imu_on is set,
    both lines read (what the supervisor sends is in .chassis.got / .lift.got)."""

    def __init__(self, lift_fingerprint=schema.FINGERPRINT, imu_hz=400.0):
        self.chassis = FakeBoard(schema.NODE_CHASSIS)
        self.lift = FakeBoard(schema.NODE_LIFT_IMU, lift_fingerprint)
        self.imu_on = threading.Event()
        self.imu_hz = imu_hz
        self.imu_sent = 0
        t0 = time.monotonic()
        self.boot = {"chassis": t0, "lift": t0}  # when each board (re)started: its clocks' zero
        self.off_until = {"chassis": 0.0, "lift": 0.0}  # a board sends nothing until then
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._loop, daemon=True)
        self._thread.start()

    def _loop(self):
        q = (0.0, 0.0, math.sin(0.15), math.cos(0.15))
        k = 0
        period = 1.0 / self.imu_hz
        t_next = time.monotonic()
        try:
            while not self._stop.is_set():
                now = time.monotonic()
                on = {n: now >= self.off_until[n] for n in ("chassis", "lift")}
                up_ms = {n: int((now - self.boot[n]) * 1000) for n in ("chassis", "lift")}
                if k % max(1, int(self.imu_hz / 10)) == 0:
                    if on["chassis"]:
                        self.chassis.link.heartbeat(up_ms["chassis"], 1)
                    if on["lift"]:
                        self.lift.link.heartbeat(up_ms["lift"], 1)
                if self.imu_on.is_set() and on["lift"]:
                    t_us = int((now - self.boot["lift"]) * 1e6) & 0xFFFFFFFF
                    self.lift.link.send(schema.IMU_SAMPLE, (t_us, 0.0, 0.0, 0.0) + q + (3, 0))
                    self.imu_sent += 1
                self.chassis.pump()
                self.lift.pump()
                k += 1
                t_next += period
                time.sleep(max(0.0, t_next - time.monotonic()))
        except OSError:
            pass  # the lines were closed

    def reboot(self, name, down_s=0.3):
        """Board name ("chassis", "lift") resets: silent for down_s, then its uptime and IMU clock
        start again at 0 (the port stays open, as a UART or a USB adapter powered apart does)."""
        now = time.monotonic()
        self.off_until[name] = now + down_s
        self.boot[name] = now + down_s

    def hang(self, name):
        """Board name stops sending (a hung loop, a brown-out that never recovers)."""
        self.off_until[name] = float("inf")

    def close(self):
        self._stop.set()
        self._thread.join(2)
        self.chassis.pty.close()
        self.lift.pty.close()


def free_port(kind=socket.SOCK_STREAM):
    with socket.socket(socket.AF_INET, kind) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def config_file(tmp, boards, extra=""):
    """A TOML file for `python -m pi.supervisor` on boards, keyed; returns (path, udp, api port)."""
    keyf = os.path.join(tmp, "key")
    with open(keyf, "wb") as f:
        f.write(KEY + b"\n")
    udp, api = free_port(socket.SOCK_DGRAM), free_port()
    path = os.path.join(tmp, "supervisor.toml")
    with open(path, "w") as f:
        f.write('[supervisor]\nchassis_port = "%s"\nlift_port = "%s"\nudp_port = %d\n'
                'api_port = %d\nlog_dir = "%s"\nhmac_key_file = "%s"\nmarker_id = %d\n%s'
                % (boards.chassis.pty.path, boards.lift.pty.path, udp, api,
                   os.path.join(tmp, "logs"), keyf, MARKER, extra))  # fmt: skip
    return path, udp, api


class Rig:
    """The real supervisor in a thread (or stepped by the caller) on two fake boards."""

    def __init__(self, tmp, extra=None, key=KEY, lift_fingerprint=schema.FINGERPRINT, imu_hz=400.0,
                 thread=True):  # fmt: skip
        self.tmp = tmp
        self.boards = Boards(lift_fingerprint, imu_hz)
        self.chassis, self.lift, self.imu_on = (
            self.boards.chassis,
            self.boards.lift,
            self.boards.imu_on,
        )
        # board_silent_s 1 s: a loaded machine can hold the fake boards' thread back 0.25 s
        sup = {"chassis_port": self.chassis.pty.path, "lift_port": self.lift.pty.path,
               "udp_port": 0, "api_port": 0, "log_dir": os.path.join(tmp, "logs"),
               "marker_id": MARKER, "reopen_s": 0.1,
               "board_silent_s": 1.0}  # fmt: skip
        if key:
            path = os.path.join(tmp, "key")
            with open(path, "wb") as f:
                f.write(key + b"\n")
            sup["hmac_key_file"] = path
        sup.update(extra or {})
        self.key = key
        try:
            self.sup = Supervisor({"supervisor": sup})
        except Exception:
            self.boards.close()
            raise
        self.thread = None
        if thread:
            self.thread = threading.Thread(target=self.sup.run, args=(120.0,), daemon=True)
            self.thread.start()
        self.udp = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.epoch, self.count = 0x5EED, 0

    @property
    def imu_sent(self):
        return self.boards.imu_sent

    def alive(self):
        return self.thread is None or self.thread.is_alive()

    def pose(self, x=1200.0, y=800.0, theta=0.3, marker=MARKER, seq=None, sxy=1.5, sth=0.01,
             signed=True):  # fmt: skip
        """Send one camera datagram (our next counter unless seq is given)."""
        if seq is None:
            self.count += 1
            seq = seq_of(self.epoch, self.count)
        data = datagram.encode_pose((marker, x, y, theta, 10.0, sxy, sth, seq),
                                    self.key if signed else None)  # fmt: skip
        self.udp.sendto(data, self.sup.udp.getsockname())

    def camera(self, seconds, hz=30.0, **kw):
        """Our camera at hz for seconds (real time)."""
        for _ in range(int(seconds * hz)):
            self.pose(**kw)
            time.sleep(1.0 / hz)

    def client(self):
        return Client("127.0.0.1", self.sup.api.getsockname()[1])

    def close(self):
        self.sup.stop()
        if self.thread is not None:
            self.thread.join(5)
        self.sup.close()
        self.udp.close()
        self.boards.close()


def supervisor_toml(cfg):
    """A config dict of sections as TOML text: strings quoted, booleans true/false, ints as ints,
    the rest as floats."""
    out = []
    for name, values in cfg.items():
        out.append("[%s]" % name)
        for k, v in values.items():
            if isinstance(v, str):
                out.append("%s = %s" % (k, json.dumps(v)))  # a TOML basic string
            elif isinstance(v, bool):
                out.append("%s = %s" % (k, "true" if v else "false"))
            elif isinstance(v, int):
                out.append("%s = %d" % (k, v))
            else:
                out.append("%s = %r" % (k, float(v)))
        out.append("")
    return "\n".join(out)
