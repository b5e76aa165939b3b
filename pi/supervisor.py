"""The supervisor daemon on the Raspberry Pi: boards, camera poses, the filter, the robot-program API.

    python -m pi.supervisor --config /etc/holonomic-loc.toml      (systemd: deploy/*.service)

One thread, one select() loop. It reads the IMU stream and status of the lift/IMU board and the
status of the chassis board (both UART, pyserial), sends velocity commands to the chassis at cmd_hz
(what the robot program asked for, lapsing after cmd_timeout_s), receives camera poses on UDP
(bad, stale, unauthenticated, replayed and foreign datagrams rejected with counted reasons), runs
the filter at IMU rate, logs every input and estimate (pi.eventlog), and serves robot programs
through JSON lines on a local TCP port (pi/api.py holds the ops; see pi/client.py).

Each loop turn serves the boards first, then at most UDP_PER_TURN datagrams, then at most
REQUESTS_PER_TURN requests of each client, so no flood or burst delays the chassis commands.
Health (pi/health.py): a warning line the moment an input degrades, a summary every health_s.
"""

import argparse
import hmac
import json
import math
import os
import selectors
import signal
import socket
import sys
import time

from pi import api, live, models, motion, motion_api
from pi.api import ApiError
from pi.ekf import yaw_from_quaternion
from pi.health import Health
from pi.links import BoardPort, ClockMap
from pi.runner import feed
from pi.settings import SettingsError, check_config, load_toml, motion_settings
from portable import mecanum
from protocol import datagram, schema
from protocol.codec import as_dict

__all__ = ["ApiError", "Supervisor", "main"]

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
_F_CODE = schema.field_index(schema.FAULT, "code")
_F_NODE = schema.field_index(schema.FAULT, "node")
_F_DETAIL = schema.field_index(schema.FAULT, "detail")
_CAM = {name: schema.field_index(schema.CAMERA_POSE, name) for name in
        ("marker_id", "x", "y", "theta", "age_ms", "sigma_xy", "sigma_theta")}  # fmt: skip


class _Client:
    def __init__(self, sock, now):
        self.sock = sock
        self.buf = b""
        self.sub_period = None
        self.sub_next = 0.0
        self.last_rx = now


def read_key(path):
    """The shared HMAC key (protocol.datagram.read_key); SettingsError naming the setting."""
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
        self.s = check_config(cfg)
        s = self.s
        fs = models.from_config(s.model, cfg)
        self.filter = models.get(s.model).build(fs)
        key = read_key(s.hmac_key_file)
        if key is None and not s.insecure_udp:
            raise SettingsError(
                "[supervisor] no hmac_key_file: camera poses would be accepted from anyone on the "
                "network; make a key (python -m pi.keygen FILE) or set insecure_udp = true"
            )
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
        self.clockmap = ClockMap()
        os.makedirs(s.log_dir, exist_ok=True)
        stamp = time.strftime("%Y%m%d-%H%M%S")
        self.log_path = os.path.join(s.log_dir, "run-%s-%d.csv" % (stamp, os.getpid()))
        if os.path.exists(self.log_path):
            self.log_path = self.log_path[:-4] + "-%d.csv" % time.time_ns()
        # i18: the CSV and/or MCAP log and the Foxglove live view, from settings (pi/live.py)
        self.log, self.live = live.open_outputs(self, models.settings_dict(fs))
        self.sel = selectors.DefaultSelector()
        self.udp = self.api = None
        if sockets:
            self.udp = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            self.udp.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, UDP_RCVBUF)
            self.udp.bind((s.udp_bind, s.udp_port))
            self.udp.setblocking(False)
            self.sel.register(self.udp, selectors.EVENT_READ, "udp")
            self.api = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
            self.api.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
            self.api.bind((s.api_host, s.api_port))
            self.api.listen(64)
            self.api.setblocking(False)
            self.sel.register(self.api, selectors.EVENT_READ, "accept")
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
        self.faults = []  # (t, node, code, detail)
        self.counters = {"imu": 0, "poses": 0, "other_markers": 0, "api_errors": 0,
                         "api_internal": 0, "foreign_imu": 0, "unverified_imu": 0, "faults": 0,
                         "clients_evicted": 0, "clients_idle": 0}  # fmt: skip
        self._next_cmd = 0.0
        self._next_beat = 0.0
        self._running = True
        self._foreign = {}  # port name -> True while its board speaks another protocol
        self.health = Health(s, clock())
        # ---- motion (issue 16): goto/path controller on the output predictor's pose ----
        self.ms = motion_settings(cfg.get("motion"))
        self.motion = motion.Controller(self.ms, s.accel_lin, s.accel_ang)
        self.motion_owner = None  # the client that started the running motion (gets its events)
        self.seen = {}  # board name -> time (s) of its last message

    # ---- the loop --------------------------------------------------------------------------
    def close(self):
        if self.chassis.up:
            self.chassis.link.send(schema.CHASSIS_CMD, (0, 0, 0.0))  # leave the robot still
        for p in (self.chassis, self.lift):
            p.close()
        if self.live is not None:  # i18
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
        backlog = any(b"\n" in c.buf for c in self.clients)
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
            self.seen[port.name] = now  # motion (issue 16): link liveness
            if msg_id == schema.IMU_SAMPLE:
                self._imu(v, now)
            elif msg_id == schema.FAULT:
                code, node, detail = v[_F_CODE], v[_F_NODE], v[_F_DETAIL]
                self.faults.append((now, node, code, detail))
                del self.faults[:-100]
                self.counters["faults"] += 1
                print("supervisor: fault %d (%s) from node %d (%s), detail %d" % (
                    code, api.FAULT_NAMES.get(code, "?"), node, api.NODE_NAMES.get(node, "?"),
                    detail), flush=True)  # fmt: skip
            elif msg_id in (schema.CHASSIS_STATUS, schema.LIFT_STATUS, schema.IMU_STATUS):
                self.status[schema.BY_ID[msg_id][0]] = as_dict(msg_id, v)
        if port.link.mismatches and not port.link.peer_ok:
            self.status[port.name + "_protocol"] = port.link.mismatch_text()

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
            return "%s link is down (%s): nothing sent" % (port.name, port.path)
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
            if self.motion.active is not None:  # motion (issue 16)
                vx, vy, wz = self._motion_step(now, dt)
            if s.stop_on_imu_loss and self._imu_lost(now) and models.get(s.model).uses_imu:
                vx = vy = wz = 0.0
            if self.usable(self.chassis) is None:
                self.chassis.link.send(schema.CHASSIS_CMD, (vx, vy, wz))
            # The chassis scales what it is sent so no wheel exceeds wheel_max, ramps it, and its
            # wheels follow with a lag: mirror all three for the filter's commanded-twist prior. The
            # prior is the twist the wheels have now: what was just sent acts from now on, through
            # the lag (exact for a first-order motor held over dt).
            now_twist = self.expected
            ms = self.ms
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
            self._motion_events()  # motion (issue 16)
        if self.live is not None:  # the live view / MCAP scene, rate-limited inside
            self.live.update(now)
        for c in list(self.clients):
            if c.sub_period is not None and now >= c.sub_next:
                c.sub_next = now + c.sub_period
                self._send(c, self.pose_reply(now))
        self.health.tick(self, now)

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
        except (BlockingIOError, OSError):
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
        """Answer at most REQUESTS_PER_TURN complete lines of c's buffer."""
        for _ in range(REQUESTS_PER_TURN):
            i = c.buf.find(b"\n")
            if i < 0:
                return
            line, c.buf = c.buf[:i], c.buf[i + 1 :]
            if not line.strip():
                continue
            reply = api.answer(self, line, now, c)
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
        reply = {"ok": True, "pose": pose, **ages}
        if self.motion.active is not None:  # motion (issue 16): progress with every pose pushed
            reply["motion"] = self.motion.status(self.clock(), self._pose3())["active"]
        return reply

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
                               "lost_frames": p.link.decoder.lost} for p in self.ports()},
            "camera": {"accepted": self.validator.accepted, "rejected": dict(self.validator.rejected),
                       "other_markers": self.counters["other_markers"],
                       "age_s": self.camera_age(now), "rate_hz": h.camera_hz,
                       "authenticated": self.validator.key is not None},
            "filter": {"model": self.s.model, "gated": getattr(f, "rejected", 0),
                       "reinits": getattr(f, "reinits", 0), "too_old": getattr(f, "too_old", 0),
                       "bad_input": getattr(f, "bad_input", 0),
                       "accepted": getattr(f, "accepted", 0),
                       **(f.gate_status() if hasattr(f, "gate_status") else {}),
                       **self.delay_status()},
            "imu_samples": self.counters["imu"],
            "boards": {k: api.names(k, v) if isinstance(v, dict) else v
                       for k, v in self.status.items()},
            "faults": self.faults[-10:],
            "fault_log": [{"t": t, "node": n, "node_name": api.NODE_NAMES.get(n, "unknown"),
                           "code": c, "name": api.FAULT_NAMES.get(c, "unknown"), "detail": d}
                          for t, n, c, d in self.faults[-10:]],
            "opponents": {str(k): v for k, v in self.opponents.items()},
            "motion": self.motion.status(now, self._pose3()),
            "log": self.log_path,
            "health": {"ok": not h.active, "warnings": dict(h.active), "imu_hz": h.imu_hz,
                       "imu_age_s": self.imu_age(now), "imu_stale": self._imu_lost(now),
                       "camera_age_s": self.camera_age(now)},
            "counters": dict(self.counters),
            "clients": len(self.clients),
        }  # fmt: skip

    # ---- motion (issue 16) -------------------------------------------------------------------------
    def _pose3(self):
        """(x mm, y mm, theta rad) of the robot centre now, or None."""
        return None if self.pose is None else (self.pose[1], self.pose[2], self.pose[3])

    def _motion_problem(self, now):
        """Why a motion cannot start or go on now (text), or None."""
        if not self.chassis.up:
            return "chassis link down"
        seen = self.seen.get("chassis")
        if seen is None or now - seen > self.ms.link_timeout_s:
            return "chassis link down (silent for %.1f s)" % (now - (seen or 0.0))
        if self.pose is None:
            return "lost pose (no estimate yet)"
        if self._imu_lost(now) and models.get(self.s.model).uses_imu:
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
        return self.motion.update(now, self._pose3(), dt)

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


def main(argv=None):
    ap = argparse.ArgumentParser(
        prog="python -m pi.supervisor",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    ap.add_argument("--config", required=True, help="TOML file ([supervisor], [filter], [thesis])")
    ap.add_argument("--duration", type=float, help="stop after this many seconds (tests, demos)")
    args = ap.parse_args(argv)
    try:
        sup = Supervisor(load_toml(args.config))
    except SettingsError as e:
        print("supervisor: configuration error: %s" % e, file=sys.stderr)
        return 2
    except OSError as e:
        print("supervisor: cannot start: %s" % e, file=sys.stderr)
        return 2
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
