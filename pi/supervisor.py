"""The supervisor daemon on the Raspberry Pi: boards, camera poses, the filter, the robot-program API.

    python -m pi.supervisor --config /etc/holonomic-loc.toml      (systemd: deploy/*.service)

One thread, one select() loop. It reads the IMU stream and status of the lift/IMU board and the
status of the chassis board (both UART, pyserial), sends velocity commands to the chassis at cmd_hz
(what the robot program asked for, lapsing after cmd_timeout_s), receives camera poses on UDP
(bad, stale, unauthenticated, replayed and foreign datagrams rejected with counted reasons), runs
the filter at IMU rate, logs every input and estimate (pi.logs.eventlog), and serves robot programs
through JSON lines on a local TCP port (pi/api.py holds the ops; see pi/client.py).

Each loop turn serves the boards first, then at most UDP_PER_TURN datagrams, then at most
REQUESTS_PER_TURN requests of each client, so no flood or burst delays the chassis commands.
Health (pi/health.py): a warning line the moment an input degrades, a summary every health_s.
"""

import argparse
import errno
import hmac
import json
import math
import os
import selectors
import signal
import socket
import stat
import sys
import time

from pi import api, clearance, motion, motion_api, names
from pi.api import ApiError
from pi.filters import registry
from pi.filters.ekf import yaw_from_quaternion
from pi.filters.runner import feed
from pi.health import Health
from pi.links import BoardPort, ClockMap
from pi.logs import live, logstore
from pi.safety import Guard
from pi.settings import SettingsError, load_toml, motion_settings
from portable import mecanum
from protocol import datagram, schema
from protocol.codec import as_dict

__all__ = ["ApiError", "Supervisor", "main"]

# The status messages each board sends (dropped when it restarts, aged out when it falls silent).
BOARD_STATUS = {"chassis": ("chassis_status",), "lift_imu": ("lift_status", "imu_status")}

UDP_PER_TURN = 256  # datagrams read per loop turn
REQUESTS_PER_TURN = 8  # requests handled per client per loop turn
CLIENT_BUFFER = 1 << 17  # bytes buffered per client before its socket is left unread
ACCEPT_PER_TURN = 16
UDP_RCVBUF = 1 << 20  # bytes: absorbs a burst of datagrams between two turns
SELECT_S = 0.005  # s: the longest a loop turn waits for input

_IMU_T = schema.field_index(schema.IMU_SAMPLE, "t_us")
_IMU_AX = schema.field_index(schema.IMU_SAMPLE, "ax")
_IMU_AY = schema.field_index(schema.IMU_SAMPLE, "ay")
_IMU_Q = schema.field_index(schema.IMU_SAMPLE, "qi")  # qi, qj, qk, qr follow in this order
_HB_UPTIME = schema.field_index(schema.HEARTBEAT, "uptime_ms")
_ODO_T = schema.field_index(schema.ODOMETRY, "t_us")
_ODO_N = schema.field_index(schema.ODOMETRY, "n")
_ODO_C = schema.field_index(schema.ODOMETRY, "c0")  # c0..c3 follow in this order
_ODO_CPR = schema.field_index(schema.ODOMETRY, "counts_per_rev")
ODO_GAP_S = 0.5  # s: encoder readings further apart than this are not differenced (a lost stretch)
_R_MSG = schema.field_index(schema.LIFT_REPLY, "msg_id")
_F_CODE = schema.field_index(schema.FAULT, "code")
_F_NODE = schema.field_index(schema.FAULT, "node")
_F_DETAIL = schema.field_index(schema.FAULT, "detail")
_CAM = {name: schema.field_index(schema.CAMERA_POSE, name) for name in
        ("marker_id", "x", "y", "theta", "age_ms", "sigma_xy", "sigma_theta")}  # fmt: skip


# Start-up errors that clear by themselves (the service is restarted): an address not up yet
# (Wi-Fi at boot), a port still held by the instance before, a full or failing disk.
TRY_AGAIN_ERRNO = {errno.EADDRNOTAVAIL, errno.EADDRINUSE, errno.ENETDOWN, errno.ENETUNREACH,
                   errno.ENODEV, errno.EAGAIN, errno.ENOSPC, errno.EIO, errno.EBUSY}  # fmt: skip
TRY_AGAIN_WHY = {
    errno.EADDRNOTAVAIL: " (the address is not up yet: its network comes later)",
    errno.EADDRINUSE: " (another process holds it: an earlier supervisor still running?)",
}
EXIT_CONFIG = (
    2  # fix the configuration (the systemd unit does not restart: RestartPreventExitStatus)
)
EXIT_RETRY = 75  # EX_TEMPFAIL: try again (the unit restarts the service after RestartSec)


class StartError(Exception):
    """A start-up failure: config True means fix the configuration, False means try again later."""

    def __init__(self, text, config):
        super().__init__(text)
        self.config = config


class _Client:
    def __init__(self, sock, now):
        self.sock = sock
        self.buf = b""
        self.sub_period = None
        self.sub_next = 0.0
        self.last_rx = now
        self.waiting = False  # a lift/gripper verdict is due: its next request waits for it


KEY_FILE_MAX = 4096  # bytes: a key file is a line of text, not /dev/zero


def read_key(path):
    """The shared HMAC key (protocol.datagram.read_key); SettingsError naming the setting. A FIFO,
    a device or a huge file is refused before it is read (it would hang or fill the memory)."""
    if path:
        try:
            st = os.stat(path)
        except OSError as e:
            raise SettingsError("[supervisor] hmac_key_file: key file %s: %s" % (
                path, e.strerror or e)) from None  # fmt: skip
        if not stat.S_ISREG(st.st_mode) or st.st_size > KEY_FILE_MAX:
            raise SettingsError(
                "[supervisor] hmac_key_file: %s is not a key file (a regular file of at most %d "
                "bytes; make one with python -m pi.keygen FILE)" % (path, KEY_FILE_MAX)
            )
    try:
        return datagram.read_key(path)
    except datagram.KeyFileError as e:
        raise SettingsError("[supervisor] hmac_key_file: %s" % e) from None


class Supervisor:
    """cfg: the parsed TOML (dict of sections). clock: seconds, monotonic."""

    def __init__(self, cfg, clock=time.monotonic, ports=None, sockets=True):
        """ports: {"chassis": BoardPort, "lift_imu": BoardPort} to use instead of serial ports;
        sockets=False binds no UDP or API socket (the lockstep simulator calls datagram() and
        handle() itself)."""
        self.clock = clock
        self.s = registry.check_config(cfg)
        s = self.s
        fs = registry.from_config(s.model, cfg)
        self.filter = registry.get(s.model).build(fs)
        key = read_key(s.hmac_key_file)
        if key is None and not s.insecure_udp:
            raise SettingsError(
                "[supervisor] no hmac_key_file: camera poses would be accepted from anyone on the "
                "network; make a key (python -m pi.keygen FILE) or set insecure_udp = true"
            )
        if s.api_host not in ("127.0.0.1", "localhost", "::1") and not s.api_host.startswith(
            "127."
        ):
            print("supervisor: WARNING api_host = %r: the robot-program API (it drives the robot) is "
                  "open to the network, not only this computer" % s.api_host, flush=True)  # fmt: skip
        self.validator = datagram.PoseValidator(
            key, s.max_pose_age_ms, clock=clock, compare=hmac.compare_digest
        )
        ports = ports or {}
        self.chassis = ports.get("chassis") or BoardPort(
            "chassis", s.chassis_port, s.baud, reopen_s=s.reopen_s
        )
        self.lift = ports.get("lift_imu") or BoardPort(
            "lift_imu", s.lift_port, s.baud, reopen_s=s.reopen_s
        )
        for port in (self.chassis, self.lift):
            port.silent_s = s.board_silent_s
        self.clockmap = ClockMap()
        self.odo_clock = ClockMap()  # the chassis board's clock (its odometry stamps)
        self._odo_last = None  # (local time s, counts) of the previous encoder reading
        self._odo_cpr = None  # counts per wheel revolution the chassis board last sent
        try:
            os.makedirs(s.log_dir, exist_ok=True)
        except OSError as e:
            raise StartError("log_dir %s: %s" % (s.log_dir, e.strerror or e), config=True) from None
        stamp = time.strftime("%Y%m%d-%H%M%S")
        self.log_path = os.path.join(s.log_dir, "run-%s-%d.csv" % (stamp, os.getpid()))
        if os.path.exists(self.log_path):
            self.log_path = self.log_path[:-4] + "-%d.csv" % time.time_ns()
        self.pruned = logstore.prune(s.log_dir, s.log_keep_mb * 1e6, s.log_keep_days * 86400.0)
        self._next_prune = clock() + logstore.PRUNE_S
        # the CSV and/or MCAP log and the Foxglove live view, from settings (pi/logs/live.py)
        self.mcap_path = self.recorder = None
        try:
            log, self.live = live.open_outputs(self, registry.settings_dict(fs))
            failed = None
        except OSError as e:  # a full or read-only disk: run, not logging (the live view off too)
            if getattr(e, "filename", None) is None:
                raise
            log, self.live = None, None
            failed = "cannot open the log in %s: %s" % (s.log_dir, e.strerror or e)
            print("supervisor: WARNING NOT LOGGING: %s" % failed, flush=True)
        self.log = logstore.GuardedLog(log, s.log_dir, s.log_min_free_mb * 1e6, failed,
                                       self._log_failed, clock)  # fmt: skip
        self.sel = selectors.DefaultSelector()
        self.udp = self.api = None
        if sockets:
            try:
                self._bind(s)
            except BaseException:
                self.log.close()
                if self.live is not None:
                    self.live.close()
                raise
        self.clients = []
        self.target = ("body", 0.0, 0.0, 0.0)
        self.target_t = -1e9
        self.ramped = (0.0, 0.0, 0.0)
        self.expected = (0.0, 0.0, 0.0)  # the twist the wheels are expected to have now
        self.pose = None
        self.last_imu = None
        self.last_cam = None  # arrival (s) of the newest accepted pose of our marker
        self.opponents = {}  # marker id -> (t, x, y, theta)
        self.status = {}  # latest status message per board, as dicts
        self.status_t = {}  # message name -> arrival (s) of that status
        self.restart_log = []  # (t, board name, why) of the board restarts seen
        self.faults = []  # (t, node, code, detail)
        self.counters = {"imu": 0, "poses": 0, "other_markers": 0, "api_errors": 0,
                         "api_internal": 0, "foreign_imu": 0, "unverified_imu": 0, "faults": 0,
                         "clients_evicted": 0, "clients_idle": 0,
                         "board_restarts": 0, "verdicts": 0, "refused_by_board": 0,
                         "verdict_timeouts": 0, "clients_unread": 0, "odo": 0, "odo_bad": 0}  # fmt: skip
        self.pending = {}  # (msg_id, seq) of a lift/gripper command -> (client, deadline s)
        self._next_cmd = 0.0
        self._next_beat = 0.0
        self._running = True
        self._foreign = {}  # port name -> True while its board speaks another protocol
        self.health = Health(s, clock())
        # ---- motion: goto/path controller on the output predictor's pose ----
        self.ms = motion_settings(cfg.get("motion"))
        self.motion = motion.Controller(self.ms, s.accel_lin, s.accel_ang)
        self.motion_owner = None  # the client that started the running motion (gets its events)
        self.tracks = clearance.Tracks(self.ms.opponent_stale_s)  # opponents motion gives way to
        self.seen = {}  # board name -> time (s) of its last message
        self.guard = Guard(s.match_s)  # the e-stop latch and the match (pi/safety.py)

    def _bind(self, s):
        """The camera UDP socket and the API's TCP socket; StartError naming the one that failed."""
        for what, kind, host, port in (("camera UDP socket (udp_bind, udp_port)", socket.SOCK_DGRAM,
                                        s.udp_bind, s.udp_port),
                                       ("API socket (api_host, api_port)", socket.SOCK_STREAM,
                                        s.api_host, s.api_port)):  # fmt: skip
            sock = socket.socket(socket.AF_INET, kind)
            try:
                if kind == socket.SOCK_DGRAM:
                    sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, UDP_RCVBUF)
                else:
                    sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
                sock.bind((host, port))
                if kind == socket.SOCK_STREAM:
                    sock.listen(64)
            except (OSError, OverflowError) as e:
                sock.close()
                for other in (self.udp, self.api):
                    if other is not None:
                        other.close()
                code = getattr(e, "errno", None)
                text = "%s %s:%d: %s" % (what, host, port, getattr(e, "strerror", None) or e)
                if code in TRY_AGAIN_ERRNO:
                    raise StartError(text + TRY_AGAIN_WHY.get(code, ""), config=False) from None
                raise StartError(text, config=True) from None
            sock.setblocking(False)
            if kind == socket.SOCK_DGRAM:
                self.udp = sock
                self.sel.register(sock, selectors.EVENT_READ, "udp")
            else:
                self.api = sock
                self.sel.register(sock, selectors.EVENT_READ, "accept")

    def _log_failed(self, why):
        """Logging stopped: the live view's MCAP frames stop too (its viewers stay served)."""
        self.recorder = None
        if self.live is not None:
            self.live.sinks = [k for k in self.live.sinks if not isinstance(k, live.McapSink)]
            self.live.event(self.clock(), "error", "NOT LOGGING: %s" % why)

    def storage(self):
        """The log's state for status: path, logging or why not, free space, what was pruned."""
        free = logstore.free_bytes(self.s.log_dir)
        return {"path": self.log_path, "logging": self.log.failed is None,
                "not_logging_why": self.log.failed, "write_errors": self.log.errors,
                "free_mb": None if free is None else free / 1e6, "log_dir": self.s.log_dir,
                "keep_mb": self.s.log_keep_mb, "keep_days": self.s.log_keep_days,
                "pruned": len(self.pruned)}  # fmt: skip

    # ---- the loop --------------------------------------------------------------------------
    def close(self):
        if self.chassis.up:
            self.chassis.link.send(schema.CHASSIS_CMD, (0, 0, 0.0))  # leave the robot still
        for p in (self.chassis, self.lift):
            p.close()
        if self.live is not None:
            self.live.close()
        self.log.close()
        for c in self.clients:
            c.sock.close()
        for sock in (self.udp, self.api):
            if sock is not None:
                sock.close()
        self.sel.close()

    def stop(self, *_):
        self._running = False

    def run(self, duration=None):
        """Loop until stop() (SIGTERM/SIGINT) or duration seconds."""
        t_end = None if duration is None else self.clock() + duration
        while self._running and (t_end is None or self.clock() < t_end):
            self.step(SELECT_S)

    def _register(self, fileobj, fd, data):
        """Watch fd for data, first forgetting whatever stale entry held that number (a port
        closed in this turn frees its number for the next socket)."""
        key = self.sel.get_map().get(fd)
        if key is not None:
            if key.data is data:
                return
            self.sel.unregister(key.fd)
        self.sel.register(fileobj, selectors.EVENT_READ, data)

    def _ports(self):
        """Keep select() watching each serial port's current file descriptor (ports reopen)."""
        for port in self.ports():
            fd = port.fileno()
            for k in list(self.sel.get_map().values()):
                if k.data is port and k.fd != fd:
                    self.sel.unregister(k.fd)
            if fd is not None:
                self._register(fd, fd, port)

    def ports(self):
        return (self.chassis, self.lift)

    def step(self, timeout=SELECT_S):
        """One select() round and the periodic work: boards, then camera, then clients."""
        now = self.clock()
        for port in self.ports():
            port.ensure_open(now)
        self._ports()
        backlog = any(b"\n" in c.buf and not c.waiting for c in self.clients)
        events = self.sel.select(0 if backlog else timeout)
        ready = {key.data for key, _mask in events if not isinstance(key.data, _Client)}
        for port in self.ports():
            if port in ready:
                self._board(port, self.clock())
        self._periodic(self.clock())
        if "udp" in ready:
            self._udp(self.clock())
            for port in self.ports():  # a flood must not hold the IMU back
                self._board(port, self.clock())
        if "accept" in ready:
            self._accept(self.clock())
        readable = {key.data for key, _mask in events if isinstance(key.data, _Client)}
        for c in list(self.clients):
            if c in readable:
                self._client_read(c, self.clock())
            if c in self.clients and c.buf:
                self._client_serve(c, self.clock())
        now = self.clock()
        self._periodic(now)
        self._idle_clients(now)

    # ---- boards ----------------------------------------------------------------------------
    def _board(self, port, now):
        for msg_id, _seq, v in port.poll(now):
            foreign = port.link.peer_fault() != 0
            if foreign != self._foreign.get(port.name, False):
                self._foreign[port.name] = foreign
                print("supervisor: %s board %s" % (port.name, "REFUSED: " + port.link.mismatch_text()
                      if foreign else "speaks our protocol again"), flush=True)  # fmt: skip
            if not port.link.peer_ok:  # nothing is used before a heartbeat with our fingerprint
                if msg_id == schema.IMU_SAMPLE:
                    self.counters["foreign_imu" if foreign else "unverified_imu"] += 1
                continue
            self.seen[port.name] = now  # motion: link liveness
            if msg_id == schema.HEARTBEAT:
                if port.heartbeat_uptime(v[_HB_UPTIME]):
                    self._restarted(port, now, "its uptime went back")
            elif msg_id == schema.IMU_SAMPLE:
                if self.clockmap.went_back(v[_IMU_T]):
                    self.lift.restarted()  # its next heartbeat is the first of this boot
                    self._restarted(self.lift, now, "its IMU clock went back")
                self._imu(v, now)
            elif msg_id == schema.ODOMETRY and port is self.chassis:
                self._odometry(v, now)
            elif msg_id == schema.FAULT:
                code, node, detail = v[_F_CODE], v[_F_NODE], v[_F_DETAIL]
                self.faults.append((now, node, code, detail))
                del self.faults[:-100]
                self.counters["faults"] += 1
                print("supervisor: fault %d (%s) from node %d (%s), detail %d" % (
                    code, names.fault(code), node, names.node(node),
                    detail), flush=True)  # fmt: skip
            elif msg_id == schema.SAFETY_STATUS:
                self.guard.on_status(port.name, as_dict(msg_id, v), now)
            elif msg_id == schema.LIFT_REPLY:
                self._verdict(v, now)
            elif msg_id in (schema.CHASSIS_STATUS, schema.LIFT_STATUS, schema.IMU_STATUS):
                self.status[schema.BY_ID[msg_id][0]] = as_dict(msg_id, v)
                self.status_t[schema.BY_ID[msg_id][0]] = now
        if port.link.mismatches and not port.link.peer_ok:
            self.status[port.name + "_protocol"] = port.link.mismatch_text()

    def _restarted(self, port, now, why):
        """A board rebooted (brown-out, watchdog, reset button): start its clock map over, re-arm
        the filter's IMU input, drop the status it sent before; logged, counted and warned of."""
        self.restart_log.append((now, port.name, why))
        del self.restart_log[:-20]
        self.counters["board_restarts"] += 1
        for name in BOARD_STATUS[port.name]:
            self.status.pop(name, None)
            self.status_t.pop(name, None)
        text = "%s board restarted (%s)" % (port.name, why)
        if port is self.chassis:
            self.odo_clock.restart()
            self._odo_last = None
        if port is self.lift:
            self.clockmap.restart()
            feed(self.filter, "imu_restart", (now,), self.log)
            text += ": IMU clock map started over, the filter's IMU input re-armed"
        print("supervisor: WARNING %s" % text, flush=True)
        if self.live is not None:
            self.live.event(now, "warning", text)

    def await_verdict(self, msg_id, seq, client, now):
        """The reply to a lift or gripper command sent as frame seq: deferred until the board's
        verdict (or verdict_timeout_s) for a socket client; in-process callers get 'sent'."""
        if client is None:
            return {"ok": True, "verdict": "sent"}
        self.pending[(msg_id, seq)] = (client, now + self.s.verdict_timeout_s)
        client.waiting = True
        return None

    def _verdict(self, v, now):
        msg_id, seq, verdict, reason, a, b = v[_R_MSG : _R_MSG + 6]
        self.counters["verdicts"] += 1
        if verdict == schema.V_REFUSED:
            self.counters["refused_by_board"] += 1
            print("supervisor: lift/IMU board refused %s: %s" % (
                schema.BY_ID.get(msg_id, ("?",))[0], api.REFUSAL_WHY.get(reason, "code %d" % reason)),
                flush=True)  # fmt: skip
        entry = self.pending.pop((msg_id, seq), None)
        if entry is None:
            return
        client = entry[0]
        client.waiting = False
        self._send(client, api.verdict_reply(msg_id, verdict, reason, a, b))

    def _verdicts_due(self, now):
        """Commands the board has not answered within verdict_timeout_s fail."""
        for key, (client, deadline) in list(self.pending.items()):
            if now >= deadline:
                del self.pending[key]
                client.waiting = False
                self.counters["verdict_timeouts"] += 1
                what = "lift" if key[0] == schema.LIFT_CMD else "gripper"
                self._send(client, {"ok": False, "verdict": "none", "error": "no verdict from the "
                                    "lift/IMU board within %g s: the %s command may or may not "
                                    "have been done" % (self.s.verdict_timeout_s, what)})  # fmt: skip

    def _imu(self, v, now):
        t = self.clockmap.to_local(v[_IMU_T], now)
        yaw = yaw_from_quaternion(*v[_IMU_Q : _IMU_Q + 4])
        self.counters["imu"] += 1
        self.last_imu = now
        pose = feed(self.filter, "imu", (t, v[_IMU_AX], v[_IMU_AY], yaw), self.log)
        if pose is not None:
            self.pose = pose
            self._publish(now)
        elif not getattr(self.filter, "initialized", True):
            self.pose = None  # it lost its numbers: nothing is published until it starts again

    def _odometry(self, v, now):
        """One encoder reading: the count differences since the previous one, in wheel revolutions,
        go to the filter (and the log) with the board's own interval."""
        if self.odo_clock.went_back(v[_ODO_T]):
            self.odo_clock.restart()
            self._odo_last = None
        t = self.odo_clock.to_local(v[_ODO_T], now)
        n, cpr = v[_ODO_N], v[_ODO_CPR]
        counts = v[_ODO_C : _ODO_C + min(n, schema.ODO_MAX)]
        last, self._odo_last = self._odo_last, (t, counts)
        self._odo_cpr = cpr
        if not cpr > 0 or n > schema.ODO_MAX:
            self.counters["odo_bad"] += 1
            return
        if last is None or not 0.0 < t - last[0] <= ODO_GAP_S or len(last[1]) != len(counts):
            return
        revs = [(((c - c0 + (1 << 31)) % (1 << 32)) - (1 << 31)) / cpr
                for c, c0 in zip(counts, last[1])]  # fmt: skip
        revs += [0.0] * (schema.ODO_MAX - len(revs))
        self.counters["odo"] += 1
        feed(self.filter, "odo", (t, t - last[0]) + tuple(revs), self.log)

    def _udp(self, now):
        for _ in range(UDP_PER_TURN):
            try:
                data = self.udp.recv(2048)
            except OSError:  # nothing more to read (BlockingIOError) or the socket went away
                return
            self.datagram(data, now)

    def datagram(self, data, now):
        """One camera datagram that arrived at now (s): validated, then fused if it is our robot's."""
        values, _why = self.validator.check(data, now)
        if values is None:
            return False
        marker, x, y, theta, age_ms, sxy, sth = (values[_CAM[k]] for k in _CAM)
        if marker != self.s.marker_id:
            self.counters["other_markers"] += 1
            self.opponents[marker] = (now, x, y, theta)
            # Tracked at the time the camera saw it: the datagram's age and the camera delay before now.
            delay = self.delay_status().get("cam_delay_s", 0.0)
            self.tracks.see(marker, now - age_ms / 1000.0 - delay, x, y)
            return False
        self.counters["poses"] += 1
        self.last_cam = now
        feed(self.filter, "camera", (now, x, y, theta, age_ms / 1000.0, sxy, sth), self.log)
        return True

    def pump(self, now):
        """Without select(): read both boards and do the periodic work (the lockstep simulator)."""
        for port in self.ports():
            self._board(port, now)
        self._periodic(now)

    def delay_status(self):
        """The camera delay the filter uses: learnt online or fixed (s), for status and health."""
        f = self.filter
        if not hasattr(f, "delay"):
            return {}
        d, sd = f.delay()
        learn = bool(getattr(f.s, "delay_learn", 0))
        state = getattr(f, "delay_state", lambda: "fixed")()
        return {"cam_delay_s": d, "cam_delay_sigma_s": sd, "cam_delay_learning": learn,
                "cam_delay_state": state, "cam_delay_setting_s": f.s.cam_delay,
                "horizon_s": f.horizon, "horizon_margin_s": getattr(f, "margin", lambda: 0.0)(),
                # What to write back to the config: [filter] cam_delay = the delay learnt.
                "cam_delay_config": "cam_delay = %.3f" % d}  # fmt: skip

    def camera_late(self, now):
        """Why camera poses that arrive are not fused, in words with the numbers and the fix (they
        come too late for the fusion horizon), or None."""
        f = self.filter
        late = f.late_status(now) if hasattr(f, "late_status") else None
        if not late:
            return None
        n, by, age = late
        # A pose is stamped arrival - age - delay and the horizon is delay + margin behind the
        # newest IMU sample: it is late when its age exceeds the margin (the delay cancels).
        return ("camera poses arrive %.0f ms later than the horizon allows (%d in the last %.1f s; "
                "their age %.0f ms, the horizon's margin %.0f ms): raise horizon_margin to %.3f, "
                "or shorten the vision server's processing" % (
                    by * 1e3, n, f.s.cam_timeout + f.horizon, age * 1e3, f.margin() * 1e3,
                    f.margin() + by + 0.02))  # fmt: skip

    def imu_age(self, now):
        """s since the newest IMU sample, None before the first."""
        return None if self.last_imu is None else now - self.last_imu

    def camera_age(self, now):
        """s since the newest accepted camera pose of our marker, None before the first."""
        return None if self.last_cam is None else now - self.last_cam

    def _imu_lost(self, now):
        return self.last_imu is None or now - self.last_imu > self.s.imu_lost_s

    def usable(self, port):
        """None if commands can go to port's board, else why not (words)."""
        if not port.up:
            if port.held_by:
                return "%s port %s is %s: nothing sent" % (port.name, port.path, port.held_by)
            return "%s link is down (%s): nothing sent" % (port.name, port.path)
        silent = port.silent(self.clock())
        if silent is not None:
            return "%s board silent for %.2f s (port %s open): nothing sent" % (
                port.name, silent, port.path)  # fmt: skip
        if port.link.peer_fault():
            return "%s board refused: %s; nothing sent" % (port.name, port.link.mismatch_text())
        return None

    def require(self, port):
        """ApiError unless commands can go to port's board."""
        why = self.usable(port)
        if why is not None:
            raise ApiError(why)

    def _periodic(self, now):
        s = self.s
        if now >= self._next_beat:
            self._next_beat = now + 1.0 / s.heartbeat_hz
            for port in self.ports():
                if port.up:
                    port.link.heartbeat(int(now * 1000), 1 if self.pose is not None else 0)
        if now >= self._next_cmd:
            dt = 1.0 / s.cmd_hz
            self._next_cmd = now + dt
            vx, vy, wz = self._body_target(now)
            if self.motion.active is not None:  # motion
                vx, vy, wz = self._motion_step(now, dt)
            if s.stop_on_imu_loss and self._imu_lost(now) and registry.get(s.model).uses_imu:
                vx = vy = wz = 0.0
            if self.guard.blocked():  # latched or the match is over: nothing moves
                if self.motion.active is not None:
                    self.motion_end_by("estop", now)
                vx = vy = wz = 0.0
            if self.chassis.silent(now) is not None:
                vx = vy = wz = 0.0  # a board we cannot hear is only told to stop
            self.guard.tick(self, now)  # while latched it sends ESTOP instead of the velocity
            if self.chassis.up and not self.chassis.link.peer_fault() and not self.guard.latched:
                self.chassis.link.send(schema.CHASSIS_CMD, (vx, vy, wz))
            # The chassis scales what it is sent so no wheel exceeds wheel_max, ramps it, and its
            # wheels follow with a lag: mirror all three for the filter's commanded-twist prior. The
            # prior is the twist the wheels have now: what was just sent acts from now on, through
            # the lag (exact for a first-order motor held over dt).
            now_twist = self.expected
            ms = self.ms
            if self.guard.latched:  # the board drops its ramp at once when it latches
                self.ramped = (0.0, 0.0, 0.0)
            self.ramped = mecanum.drive_step(self.ramped, (vx, vy, wz), s.accel_lin, s.accel_ang,
                                             dt, ms.wheel_radius, ms.half_wheelbase, ms.half_track,
                                             ms.wheel_max)  # fmt: skip
            # Driving nothing, the chassis leaves both bridge inputs low: the motors are shorted and
            # stop faster (brake_lag_s) than they follow a duty (motor_lag_s).
            lag = s.brake_lag_s if self.ramped == (0.0, 0.0, 0.0) else s.motor_lag_s
            k = 1.0 if lag <= 0 else 1.0 - math.exp(-dt / lag)
            self.expected = tuple(e + (r - e) * k for e, r in zip(self.expected, self.ramped))
            if (
                self.ramped == (0.0, 0.0, 0.0)
                and math.hypot(*self.expected[:2]) < 1.0
                and abs(self.expected[2]) < 0.005
            ):
                self.expected = (0.0, 0.0, 0.0)  # settled: standstill can be declared
            if self.chassis.up:
                feed(self.filter, "cmd", (now,) + tuple(now_twist), self.log)
            self._motion_events()  # motion
            self._guard_events()
        if self.live is not None:  # the live view / MCAP scene, rate-limited inside
            self.log.guard(self.live.update, now)
        self.log.check(now)
        if now >= self._next_prune:
            self._next_prune = now + logstore.PRUNE_S
            self.pruned += logstore.prune(self.s.log_dir, self.s.log_keep_mb * 1e6,
                                          self.s.log_keep_days * 86400.0,
                                          keep=(self.log_path, self.mcap_path))  # fmt: skip
        for c in list(self.clients):
            if c.sub_period is not None and now >= c.sub_next:
                c.sub_next = now + c.sub_period
                self._send(c, self.pose_reply(now))
        if self.pending:
            self._verdicts_due(now)
        self.health.tick(self, now)

    def _guard_events(self):
        """Push e-stop and match events to every client."""
        while self.guard.events:
            ev = self.guard.events.pop(0)
            for c in list(self.clients):
                self._send(c, ev)

    def moving(self):
        """Why the robot is not standing (words), or None: the release op needs it standing."""
        if self.expected != (0.0, 0.0, 0.0):
            return "its wheels are still expected to turn"
        ch = self.status.get("chassis_status")
        if ch and any(ch[k] for k in ("duty_fl", "duty_fr", "duty_rl", "duty_rr", "out_vx",
                                      "out_vy", "out_wz")):  # fmt: skip
            return "the chassis board still drives its wheels"
        return None

    def _body_target(self, now):
        frame, vx, vy, wz = self.target
        if now - self.target_t > self.s.cmd_timeout_s:
            return 0.0, 0.0, 0.0
        if frame == "table":
            th = self.pose[3] if self.pose is not None else 0.0
            vx, vy = mecanum.table_to_body(vx, vy, th)
        return vx, vy, wz

    # ---- API -------------------------------------------------------------------------------
    def _accept(self, now):
        for _ in range(ACCEPT_PER_TURN):
            try:
                sock, _addr = self.api.accept()
            except OSError:
                return
            if len(self.clients) >= self.s.max_clients:
                # Make room: close the longest-idle client, non-subscribers first.
                victim = min(self.clients, key=lambda c: (c.sub_period is not None, c.last_rx))
                self._send(victim, {"ok": False, "error": "closed: %d clients is the cap and this "
                                    "one was the longest idle" % self.s.max_clients})  # fmt: skip
                self._drop(victim)
                self.counters["clients_evicted"] += 1
            sock.setblocking(False)
            sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
            c = _Client(sock, now)
            self.clients.append(c)
            self._register(sock, sock.fileno(), c)

    def _idle_clients(self, now):
        for c in list(self.clients):
            if c.sub_period is None and now - c.last_rx > self.s.client_idle_s:
                self._send(
                    c, {"ok": False, "error": "closed: idle for %g s" % self.s.client_idle_s}
                )
                self._drop(c)
                self.counters["clients_idle"] += 1

    def _drop(self, c):
        try:
            self.sel.unregister(c.sock)
        except (KeyError, ValueError):
            pass
        c.sock.close()
        if c in self.clients:
            self.clients.remove(c)

    def _send(self, c, obj):
        if c not in self.clients:
            return
        try:
            c.sock.sendall((json.dumps(obj) + "\n").encode())
        except (BlockingIOError, OSError) as e:
            self.counters["clients_unread"] += 1
            print("supervisor: API client dropped: it does not read what it is sent (%s)"
                  % (getattr(e, "strerror", None) or type(e).__name__), flush=True)  # fmt: skip
            self._drop(c)

    def _client_read(self, c, now):
        if len(c.buf) >= CLIENT_BUFFER:
            return  # serve what is buffered first; TCP holds the rest back
        try:
            data = c.sock.recv(65536)
        except BlockingIOError:
            return
        except OSError:
            data = b""
        if not data:
            self._drop(c)
            return
        c.buf += data
        c.last_rx = now
        if len(c.buf) > api.MAX_LINE and b"\n" not in c.buf:
            self._send(c, {"ok": False, "error": "request longer than %d bytes" % api.MAX_LINE})
            self._drop(c)  # a client that never sends a newline

    def _client_serve(self, c, now):
        """Answer at most REQUESTS_PER_TURN complete lines of c's buffer (none while a verdict is
        due: replies keep the order of the requests)."""
        for _ in range(REQUESTS_PER_TURN):
            if c.waiting:
                return
            i = c.buf.find(b"\n")
            if i < 0:
                return
            line, c.buf = c.buf[:i], c.buf[i + 1 :]
            if not line.strip():
                continue
            reply = api.answer(self, line, now, c)
            if reply is None:  # deferred: the board's verdict answers it (await_verdict)
                return
            if not reply.get("ok"):
                self.counters["api_errors"] += 1
                if reply["error"].startswith("internal error"):
                    self.counters["api_internal"] += 1
            self._send(c, reply)
            if c not in self.clients:
                return

    def handle(self, req, now, client=None):
        """One API request (dict) -> reply (dict). Raises ApiError for a bad one."""
        return api.handle(self, req, now, client)

    def pose_reply(self, now):
        """The pose reply: the estimate, its flags, and how old its inputs are."""
        imu_age, cam_age = self.imu_age(now), self.camera_age(now)
        stale = self._imu_lost(now)
        ages = {"imu_stale": stale, "imu_age_s": imu_age, "camera_age_s": cam_age,
                "camera_stale": cam_age is None or cam_age > self.s.camera_warn_s}  # fmt: skip
        if self.pose is None:
            return {
                "ok": True,
                "pose": None,
                "initialized": False,
                "note": "no estimate yet (waiting for IMU and camera)",
                **ages,
                "safety": self._safety_brief(now),
            }
        t, x, y, th, cov, flags = self.pose
        cov = [[float(v) for v in row] for row in cov]
        flags = dict(flags)
        if stale:  # the filter is not running: say so whatever its last flags were
            flags["imu_blackout"] = True
            flags["degraded"] = True
        pose = {"t": t, "x_mm": x, "y_mm": y, "theta_rad": th, "cov": cov, "flags": flags,
                "age_s": now - t}  # fmt: skip
        pose.update(ages)
        reply = {"ok": True, "pose": pose, **ages, "safety": self._safety_brief(now)}
        if self.motion.active is not None:  # motion: progress with every pose pushed
            reply["motion"] = self.motion.status(self.clock(), self._pose3())["active"]
        return reply

    def _safety_brief(self, now):
        g = self.guard
        return {"latched": g.latched, "cause": g.cause, "match": names.match_state(g.match),
                "time_left_s": g.time_left_s(now)}  # fmt: skip

    def _publish(self, now):
        for c in list(self.clients):
            if c.sub_period is not None and now >= c.sub_next:
                c.sub_next = now + c.sub_period
                self._send(c, self.pose_reply(now))

    def status_reply(self, now):
        f = self.filter
        h = self.health
        return {
            "ok": True,
            "links": {p.name: {"up": p.up, "opens": p.opens, "losses": p.losses,
                               "peer_ok": p.link.peer_ok, "foreign": p.link.peer_fault() != 0,
                               "bad_frames": p.link.decoder.bad_frames(),
                               "lost_frames": p.link.decoder.lost,
                               "silent_s": p.silent(now), "held_by": p.held_by,
                               "heard_age_s": None if p.last_rx is None else now - p.last_rx,
                               "restarts": p.restarts,
                               "last_restart_age_s": next((now - t for t, n, _w in
                                                           reversed(self.restart_log)
                                                           if n == p.name), None)}
                      for p in self.ports()},
            "camera": {"accepted": self.validator.accepted, "rejected": dict(self.validator.rejected),
                       "other_markers": self.counters["other_markers"],
                       "age_s": self.camera_age(now), "rate_hz": h.camera_hz,
                       "authenticated": self.validator.key is not None},
            "filter": {"model": self.s.model, "gated": getattr(f, "rejected", 0),
                       "reinits": getattr(f, "reinits", 0), "too_old": getattr(f, "too_old", 0),
                       "bad_input": getattr(f, "bad_input", 0),
                       "bad_inputs": dict(getattr(f, "bad_inputs", {})),
                       "accepted": getattr(f, "accepted", 0),
                       **(f.gate_status() if hasattr(f, "gate_status") else {}),
                       **self.delay_status()},
            "imu_samples": self.counters["imu"],
            "boards": {k: self._aged(k, api.in_words(k, v), now) if isinstance(v, dict) else v
                       for k, v in self.status.items()},
            "faults": self.faults[-10:],
            "fault_log": [{"t": t, "node": n, "node_name": names.node(n),
                           "code": c, "name": names.fault(c), "detail": d}
                          for t, n, c, d in self.faults[-10:]],
            "opponents": {str(k): v for k, v in self.opponents.items()},
            "motion": self.motion.status(now, self._pose3()),
            "safety": self.guard.status(now),
            "clearance": self.clearance_report(now),
            "log": self.log_path,
            "storage": self.storage(),
            "health": {"ok": not h.active, "warnings": dict(h.active), "imu_hz": h.imu_hz,
                       "imu_age_s": self.imu_age(now), "imu_stale": self._imu_lost(now),
                       "camera_age_s": self.camera_age(now)},
            "counters": dict(self.counters),
            "clients": len(self.clients),
            "odometry": self.odometry_status(now),
        }  # fmt: skip

    def odometry_status(self, now):
        """The encoders as the status shows them: each one's count, the reading's age (s), the
        counts per revolution, readings fused and refused, the slip detector's and the IMU yaw
        drift's state (None without encoders)."""
        f = self.filter
        if self._odo_last is None and not self.counters["odo_bad"]:
            return None
        t, counts = self._odo_last if self._odo_last is not None else (None, ())
        slip, drift = getattr(f, "slip", None), getattr(f, "drift", None)
        return {"counts": list(counts), "age_s": None if t is None else now - t,
                "counts_per_rev": self._odo_cpr, "readings": self.counters["odo"],
                "bad": self.counters["odo_bad"],
                "slipping": bool(slip is not None and f.t is not None and slip.slipping(f.t)),
                "slips": getattr(slip, "events", 0), "slip_why": getattr(slip, "why", None),
                "imu_yaw_drift_rad_s": getattr(drift, "rate", None)}  # fmt: skip

    def _aged(self, name, d, now):
        """A board's status with its age (s) and stale: older than board_silent_s, it is what
        the board said last, not what it does now."""
        t = self.status_t.get(name)
        d["age_s"] = None if t is None else now - t
        d["stale"] = t is None or now - t > self.s.board_silent_s
        return d

    # ---- motion -------------------------------------------------------------------------
    def _pose3(self):
        """(x mm, y mm, theta rad) of the robot centre now, or None."""
        return None if self.pose is None else (self.pose[1], self.pose[2], self.pose[3])

    def _motion_problem(self, now):
        """Why a motion cannot start or go on now (text), or None."""
        if not self.chassis.up:
            return "chassis link down"
        seen = self.seen.get("chassis")
        if seen is None:
            return (
                "chassis link down (the chassis board not heard yet since the supervisor started)"
            )
        if now - seen > self.ms.link_timeout_s:
            return "chassis link down (silent for %.1f s)" % (now - seen)
        if self.pose is None:
            return "lost pose (no estimate yet)"
        if self._imu_lost(now) and registry.get(self.s.model).uses_imu:
            return "lost pose (IMU silent)"
        flags = self.pose[5]
        if flags.get("degraded"):
            late = self.camera_late(now)
            if late:
                return "lost pose (degraded: %s)" % late
            return "lost pose (degraded: no camera pose for too long)"
        return None

    def motion_op(self, req, now, client):
        if req.get("op") == "cancel":
            res = self.motion.cancel(now, self._pose3())
            return {"ok": True, "cancelled": None if res is None else res["id"]}
        try:
            goal = motion_api.parse(req, self.ms)
        except motion_api.MotionRequestError as e:
            raise ApiError(str(e)) from None
        why = self._motion_problem(now)
        if why:
            raise ApiError("cannot start a motion: %s" % why)
        mid = self.motion.start(now, self._pose3(), goal, self.ramped)
        self.motion_owner = client
        m = self.motion.active
        return {"ok": True, "id": mid, "profile_time_s": m["plan"].duration,
                "timeout_s": m["timeout"]}  # fmt: skip

    def motion_end_by(self, op, now):
        """A velocity or stop request cancels the running motion; an e-stop fails it."""
        if self.motion.active is not None:
            outcome = "failed" if op == "estop" else "cancelled"
            self.motion.finish(now, self._pose3(), outcome, "e-stop" if op == "estop" else op)

    def _motion_step(self, now, dt):
        why = self._motion_problem(now)
        if why:
            self.motion.fail(now, self._pose3(), why)
            return 0.0, 0.0, 0.0
        return self.motion.update(now, self._pose3(), dt, self.opponent_capsules(now))

    # ---- giving way to opponents (pi/clearance.py) ---------------------------------------------------
    def opponent_capsules(self, now):
        """[(marker, (ax, ay, bx, by, r))] of the opponents tracked now (pi.clearance.Tracks)."""
        ms = self.ms
        return self.tracks.capsules(now, ms.opponent_predict_s, ms.opponent_radius_mm)

    def clearance_report(self, now, twist=None):
        """The footprint check (JSON-ready): our footprint against the tracked opponents where the
        robot stands and, given a body twist (mm/s, mm/s, rad/s), along the way it drives for its
        stopping distance + lookahead_mm (at most 2 s): clearance_mm, opponents (tracked now),
        nearest_mm and nearest_marker (now), way_mm and way_marker (along the twist), warning."""
        ms = self.ms
        out = {"clearance_mm": ms.clearance_mm, "opponents": [
            {"marker": m, "x": x, "y": y, "vx": vx, "vy": vy, "age_s": age}
            for m, x, y, vx, vy, age in self.tracks.live(now)]}  # fmt: skip
        pose = self._pose3()
        caps = self.opponent_capsules(now)
        if pose is None or not caps:
            return out
        size = (ms.footprint_length_mm, ms.footprint_width_mm)
        d, k = clearance.footprint_clearance([pose], *size, [c for _m, c in caps])
        out["nearest_mm"], out["nearest_marker"] = float(d[0]), caps[int(k[0])][0]
        words = []
        if d[0] < ms.clearance_mm:
            words.append("opponent %s is %.0f mm from the footprint" % (caps[int(k[0])][0], d[0]))
        if twist is not None:
            v = math.hypot(twist[0], twist[1])
            a = ms.accel_frac * self.s.accel_lin
            horizon = min(2.0, (v * v / (2.0 * a) + ms.lookahead_mm) / max(v, 1e-9))
            way = clearance.twist_way(pose, twist, horizon)
            dw, kw = clearance.footprint_clearance(way, *size, [c for _m, c in caps])
            i = int(dw.argmin())
            out["way_mm"], out["way_marker"] = float(dw[i]), caps[int(kw[i])][0]
            if clearance.first_block(dw, ms.clearance_mm) is not None:
                words.append("this velocity takes the footprint within %.0f mm of opponent %s in "
                             "%.1f s" % (dw[i], caps[int(kw[i])][0], i * horizon / (len(way) - 1)))  # fmt: skip
        if words:
            out["warning"] = "; ".join(words) + " (clearance %.0f mm)" % ms.clearance_mm
        return out

    def _motion_events(self):
        """Push motion starts and outcomes to subscribers and to the client that asked."""
        while self.motion.events:
            ev = self.motion.events.pop(0)
            for c in list(self.clients):
                if c.sub_period is not None or c is self.motion_owner:
                    self._send(c, ev)
            if ev["state"] not in ("started",):
                print("supervisor: motion %d %s%s" % (ev["id"], ev["state"],
                      " (%s)" % ev["why"] if "why" in ev else ""), flush=True)  # fmt: skip


def _duration(text):
    """--duration: a finite number of seconds > 0."""
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError("%r is not a number of seconds" % text) from None
    if not (math.isfinite(v) and v > 0):
        raise argparse.ArgumentTypeError("must be a finite number of seconds > 0, not %s" % text)
    return v


def main(argv=None):
    """Exit 0: stopped (SIGTERM, --duration); 2 (EXIT_CONFIG): fix the configuration; 75
    (EXIT_RETRY): a condition that may clear (an address not up yet, a port held, a full disk)."""
    ap = argparse.ArgumentParser(
        prog="python -m pi.supervisor",
        description=__doc__ + "\nExit status: 0 stopped, %d configuration error (fix it, do not "
        "retry), %d temporary failure (try again)." % (EXIT_CONFIG, EXIT_RETRY),
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    ap.add_argument("--config", required=True, help="TOML file ([supervisor], [filter], [thesis])")
    ap.add_argument(
        "--duration", type=_duration, help="stop after this many seconds (tests, demos)"
    )
    args = ap.parse_args(argv)
    try:
        sup = Supervisor(load_toml(args.config))
    except SettingsError as e:
        print("supervisor: configuration error: %s" % e, file=sys.stderr)
        return EXIT_CONFIG
    except StartError as e:
        print("supervisor: cannot start: %s%s" % (e, "" if e.config else "; will try again"),
              file=sys.stderr)  # fmt: skip
        return EXIT_CONFIG if e.config else EXIT_RETRY
    except OSError as e:
        what = " %s:" % e.filename if getattr(e, "filename", None) else ""
        print("supervisor: cannot start:%s %s" % (what, e.strerror or e), file=sys.stderr)
        return EXIT_RETRY if e.errno in TRY_AGAIN_ERRNO else EXIT_CONFIG
    held = [p for p in sup.ports() if not p.ensure_open(sup.clock()) and p.held_by]
    if held:
        for p in held:
            print("supervisor: cannot start: %s port %s is %s (one supervisor per robot)"
                  % (p.name, p.path, p.held_by), file=sys.stderr)  # fmt: skip
        sup.close()
        return EXIT_RETRY
    signal.signal(signal.SIGTERM, sup.stop)
    signal.signal(signal.SIGINT, sup.stop)
    print("supervisor: running; API on %s:%d, camera on UDP %s:%d (%s), log %s, %s" % (
        sup.s.api_host, sup.api.getsockname()[1], sup.s.udp_bind, sup.udp.getsockname()[1],
        "HMAC key" if sup.validator.key else "UNSIGNED, insecure_udp", sup.log_path,
        live.describe(sup)), flush=True)  # fmt: skip
    try:
        sup.run(args.duration)
    finally:
        sup.close()
    return 0


if __name__ == "__main__":
    sys.exit(main())
