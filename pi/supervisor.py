"""The supervisor daemon on the Raspberry Pi: boards, camera poses, the filter, the robot-program API.

    python -m pi.supervisor --config /etc/holonomic-loc.toml      (systemd: deploy/*.service)

One thread, one select() loop. It reads the IMU stream and status of the lift/IMU board and the
status of the chassis board (both UART, pyserial), sends velocity commands to the chassis at cmd_hz
(what the robot program asked for, lapsing after cmd_timeout_s), receives camera poses on UDP
(bad, stale, unauthenticated, replayed and foreign datagrams rejected with counted reasons), runs
the filter at IMU rate, logs every input and estimate (pi.eventlog), and serves robot programs
through JSON lines on a local TCP port (see pi/client.py and the README's API table).
"""

import argparse
import json
import math
import os
import selectors
import signal
import socket
import sys
import time

from pi import live, models  # live: i18
from pi.ekf import yaw_from_quaternion
from pi.links import BoardPort, ClockMap
from pi.runner import feed
from pi.settings import SettingsError, load_toml, supervisor_settings
from portable import mecanum
from protocol import datagram, schema
from protocol.codec import as_dict

LIFT_MODES = {"stop": schema.LIFT_STOP, "height": schema.LIFT_HEIGHT, "speed": schema.LIFT_SPEED,
              "home": schema.LIFT_HOME}  # fmt: skip
PRESETS = {"open": schema.SERVO_OPEN, "close": schema.SERVO_CLOSE}


class ApiError(ValueError):
    """A request the API cannot honour; the message goes back to the client."""


class _Client:
    def __init__(self, sock):
        self.sock = sock
        self.buf = b""
        self.sub_period = None
        self.sub_next = 0.0


def read_key(path):
    """The shared HMAC key from a file (bytes, stripped); SettingsError naming the file."""
    if not path:
        return None
    try:
        with open(path, "rb") as f:
            key = f.read().strip()
    except OSError as e:
        raise SettingsError("[supervisor] hmac_key_file %s: %s" % (path, e.strerror)) from None
    if len(key) < 8:
        raise SettingsError("[supervisor] hmac_key_file %s holds fewer than 8 bytes" % path)
    return key


class Supervisor:
    """cfg: the parsed TOML (dict of sections). clock: seconds, monotonic."""

    def __init__(self, cfg, clock=time.monotonic, ports=None, sockets=True):
        """ports: {"chassis": BoardPort, "lift_imu": BoardPort} to use instead of serial ports;
        sockets=False binds no UDP or API socket (the lockstep simulator calls datagram() and
        handle() itself)."""
        self.clock = clock
        self.s = supervisor_settings(cfg.get("supervisor"))
        s = self.s
        section = "thesis" if s.model == "ekf_thesis" else "filter"
        self.filter = models.make(s.model, cfg.get(section))
        fs = models.settings_for(s.model, cfg.get(section))
        self.validator = datagram.PoseValidator(read_key(s.hmac_key_file), s.max_pose_age_ms)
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
            self.udp.bind((s.udp_bind, s.udp_port))
            self.udp.setblocking(False)
            self.sel.register(self.udp, selectors.EVENT_READ, "udp")
            self.api = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
            self.api.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
            self.api.bind((s.api_host, s.api_port))
            self.api.listen(8)
            self.api.setblocking(False)
            self.sel.register(self.api, selectors.EVENT_READ, "accept")
        self.clients = []
        self.target = ("body", 0.0, 0.0, 0.0)
        self.target_t = -1e9
        self.ramped = (0.0, 0.0, 0.0)
        self.expected = (0.0, 0.0, 0.0)  # the twist the wheels are expected to have now
        self.pose = None
        self.last_imu = None
        self.opponents = {}  # marker id -> (t, x, y, theta)
        self.status = {}  # latest status message per board, as dicts
        self.faults = []  # (t, node, code, detail)
        self.counters = {"imu": 0, "poses": 0, "other_markers": 0, "api_errors": 0}
        self._next_cmd = 0.0
        self._next_beat = 0.0
        self._running = True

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
            self.step(0.005)

    def _ports(self):
        """Keep select() watching each serial port's current file descriptor (ports reopen)."""
        for port in (self.chassis, self.lift):
            fd = port.fileno()
            key = self.sel.get_map().get(fd) if fd is not None else None
            if fd is not None and key is None:
                self.sel.register(fd, selectors.EVENT_READ, port)
            for k in list(self.sel.get_map().values()):
                if k.data is port and k.fd != fd:
                    self.sel.unregister(k.fd)

    def step(self, timeout):
        """One select() round and the periodic work."""
        now = self.clock()
        for port in (self.chassis, self.lift):
            port.ensure_open(now)
        self._ports()
        for key, _mask in self.sel.select(timeout):
            now = self.clock()
            if key.data == "udp":
                self._udp(now)
            elif key.data == "accept":
                self._accept()
            elif isinstance(key.data, _Client):
                self._client_read(key.data, now)
            else:
                self._board(key.data, now)
        now = self.clock()
        self._periodic(now)

    # ---- boards ----------------------------------------------------------------------------
    def _board(self, port, now):
        for msg_id, _seq, v in port.poll(now):
            if msg_id == schema.IMU_SAMPLE:
                self._imu(v, now)
            elif msg_id == schema.FAULT:
                self.faults.append((now, v[1], v[0], v[2]))
                del self.faults[:-100]
                print(
                    "supervisor: fault %d from node %d (detail %d)" % (v[0], v[1], v[2]), flush=True
                )
            elif msg_id in (schema.CHASSIS_STATUS, schema.LIFT_STATUS, schema.IMU_STATUS):
                self.status[schema.BY_ID[msg_id][0]] = as_dict(msg_id, v)
        if port.link.mismatches and not port.link.peer_ok:
            self.status[port.name + "_protocol"] = port.link.mismatch_text()

    def _imu(self, v, now):
        t = self.clockmap.to_local(v[0], now)
        yaw = yaw_from_quaternion(v[4], v[5], v[6], v[7])
        self.counters["imu"] += 1
        self.last_imu = now
        pose = feed(self.filter, "imu", (t, v[1], v[2], yaw), self.log)
        if pose is not None:
            self.pose = pose
            self._publish(now)

    def _udp(self, now):
        for _ in range(64):
            try:
                data = self.udp.recv(2048)
            except OSError:  # nothing more to read (BlockingIOError) or the socket went away
                return
            self.datagram(data, now)

    def datagram(self, data, now):
        """One camera datagram that arrived at now (s): validated, then fused if it is our robot's."""
        values, _why = self.validator.check(data)
        if values is None:
            return False
        marker, x, y, theta, age_ms, sxy, sth, _seq = values
        if marker != self.s.marker_id:
            self.counters["other_markers"] += 1
            self.opponents[marker] = (now, x, y, theta)
            return False
        self.counters["poses"] += 1
        feed(self.filter, "cam", (now, x, y, theta, age_ms / 1000.0, sxy, sth), self.log)
        return True

    def pump(self, now):
        """Without select(): read both boards and do the periodic work (the lockstep simulator)."""
        for port in (self.chassis, self.lift):
            self._board(port, now)
        self._periodic(now)

    def _imu_lost(self, now):
        return self.last_imu is None or now - self.last_imu > 0.2

    def _periodic(self, now):
        s = self.s
        if now >= self._next_beat:
            self._next_beat = now + 1.0 / s.heartbeat_hz
            for port in (self.chassis, self.lift):
                if port.up:
                    port.link.heartbeat(int(now * 1000), 1 if self.pose is not None else 0)
        if now >= self._next_cmd:
            dt = 1.0 / s.cmd_hz
            self._next_cmd = now + dt
            vx, vy, wz = self._body_target(now)
            if s.stop_on_imu_loss and self._imu_lost(now) and s.model != "vision_only":
                vx = vy = wz = 0.0
            if self.chassis.up:
                self.chassis.link.send(schema.CHASSIS_CMD, (vx, vy, wz))
            # The chassis ramps what it is sent and its wheels follow with a lag: mirror both for the
            # filter's commanded-twist prior.
            self.ramped = mecanum.ramp(self.ramped, (vx, vy, wz), s.accel_lin, s.accel_ang, dt)
            k = 1.0 if s.motor_lag_s <= 0 else min(1.0, dt / s.motor_lag_s)
            self.expected = tuple(e + (r - e) * k for e, r in zip(self.expected, self.ramped))
            if (
                self.ramped == (0.0, 0.0, 0.0)
                and math.hypot(*self.expected[:2]) < 1.0
                and abs(self.expected[2]) < 0.005
            ):
                self.expected = (0.0, 0.0, 0.0)  # settled: standstill can be declared
            if self.chassis.up:
                feed(self.filter, "cmd", (now,) + tuple(self.expected), self.log)
        if self.live is not None:  # i18: the live view / MCAP scene, rate-limited inside
            self.live.update(now)
        for c in self.clients:
            if c.sub_period is not None and now >= c.sub_next:
                c.sub_next = now + c.sub_period
                self._send(c, self._pose_reply())

    def _body_target(self, now):
        frame, vx, vy, wz = self.target
        if now - self.target_t > self.s.cmd_timeout_s:
            return 0.0, 0.0, 0.0
        if frame == "table":
            th = self.pose[3] if self.pose is not None else 0.0
            vx, vy = mecanum.table_to_body(vx, vy, th)
        return vx, vy, wz

    # ---- API -------------------------------------------------------------------------------
    def _accept(self):
        try:
            sock, _addr = self.api.accept()
        except OSError:
            return
        sock.setblocking(False)
        c = _Client(sock)
        self.clients.append(c)
        self.sel.register(sock, selectors.EVENT_READ, c)

    def _drop(self, c):
        try:
            self.sel.unregister(c.sock)
        except (KeyError, ValueError):
            pass
        c.sock.close()
        if c in self.clients:
            self.clients.remove(c)

    def _send(self, c, obj):
        try:
            c.sock.sendall((json.dumps(obj) + "\n").encode())
        except (BlockingIOError, OSError):
            self._drop(c)

    def _client_read(self, c, now):
        try:
            data = c.sock.recv(65536)
        except (BlockingIOError, OSError):
            data = b""
        if not data:
            self._drop(c)
            return
        c.buf += data
        if len(c.buf) > 1 << 20:
            self._drop(c)  # a client that never sends a newline
            return
        while b"\n" in c.buf:
            line, c.buf = c.buf.split(b"\n", 1)
            if not line.strip():
                continue
            try:
                req = json.loads(line)
                if not isinstance(req, dict):
                    raise ApiError("a request is one JSON object per line")
                reply = self.handle(req, now, c)
            except (ValueError, ApiError) as e:
                self.counters["api_errors"] += 1
                reply = {"ok": False, "error": str(e)}
            self._send(c, reply)

    def _num(self, req, key, default=None):
        v = req.get(key, default)
        if v is None:
            raise ApiError("missing %r" % key)
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
            raise ApiError("%r must be a finite number" % key)
        return float(v)

    def handle(self, req, now, client=None):
        """One API request (dict) -> reply (dict). Raises ApiError for a bad one."""
        op = req.get("op")
        s = self.s
        if op == "velocity":
            frame = req.get("frame", "body")
            if frame not in ("body", "table"):
                raise ApiError("frame must be 'body' or 'table'")
            vx, vy, wz = (
                self._num(req, "vx", 0.0),
                self._num(req, "vy", 0.0),
                self._num(req, "wz", 0.0),
            )
            k = min(1.0, s.speed_limit / max(math.hypot(vx, vy), 1e-9))
            wz = max(-s.omega_limit, min(s.omega_limit, wz))
            self.target = (frame, vx * k, vy * k, wz)
            self.target_t = now
            return {"ok": True, "expires_s": s.cmd_timeout_s}
        if op == "stop":
            self.target = ("body", 0.0, 0.0, 0.0)
            self.target_t = now
            return {"ok": True}
        if op == "estop":
            self.target = ("body", 0.0, 0.0, 0.0)
            self.target_t = now
            self.chassis.link.send(schema.ESTOP, (1,))
            return {"ok": True, "note": "latched on the board until a zero velocity is sent"}
        if op == "lift":
            mode = LIFT_MODES.get(req.get("mode"))
            if mode is None:
                raise ApiError("mode must be one of %s" % ", ".join(sorted(LIFT_MODES)))
            value = self._num(req, "value", 0.0)
            if abs(value) > 3000:
                raise ApiError("value must be within +-3000 (mm or mm/s)")
            self.lift.link.send(schema.LIFT_CMD, (mode, value))
            return {"ok": True}
        if op == "gripper":
            if "preset" in req:
                preset = PRESETS.get(req["preset"])
                if preset is None:
                    raise ApiError("preset must be 'open' or 'close'")
                self.lift.link.send(schema.SERVO_CMD, (preset, 0.0, 0.0))
            else:
                left, right = self._num(req, "left"), self._num(req, "right")
                if not (-360 <= left <= 360 and -360 <= right <= 360):
                    raise ApiError("angles must be within +-360 deg")
                self.lift.link.send(schema.SERVO_CMD, (schema.SERVO_ANGLES, left, right))
            return {"ok": True}
        if op == "pose":
            return self._pose_reply()
        if op == "subscribe":
            hz = self._num(req, "hz", 50.0)
            if not 0.1 <= hz <= 1000:
                raise ApiError("hz must be within 0.1 to 1000")
            if client is not None:
                client.sub_period = 1.0 / hz
                client.sub_next = now
            return {"ok": True, "subscribed_hz": hz}
        if op == "status":
            return self._status(now)
        raise ApiError(
            "unknown op %r (velocity, stop, estop, lift, gripper, pose, subscribe, status)" % op
        )

    def _pose_reply(self):
        if self.pose is None:
            return {
                "ok": True,
                "pose": None,
                "note": "no estimate yet (waiting for IMU and camera)",
            }
        t, x, y, th, cov, flags = self.pose
        cov = [[float(v) for v in row] for row in cov]
        return {
            "ok": True,
            "pose": {"t": t, "x_mm": x, "y_mm": y, "theta_rad": th, "cov": cov, "flags": flags},
        }

    def _publish(self, now):
        for c in self.clients:
            if c.sub_period is not None and now >= c.sub_next:
                c.sub_next = now + c.sub_period
                self._send(c, self._pose_reply())

    def _status(self, now):
        f = self.filter
        return {
            "ok": True,
            "links": {p.name: {"up": p.up, "opens": p.opens, "losses": p.losses,
                               "peer_ok": p.link.peer_ok, "bad_frames": p.link.decoder.bad_frames(),
                               "lost_frames": p.link.decoder.lost} for p in (self.chassis, self.lift)},
            "camera": {"accepted": self.validator.accepted, "rejected": dict(self.validator.rejected),
                       "other_markers": self.counters["other_markers"]},
            "filter": {"model": self.s.model, "gated": getattr(f, "rejected", 0),
                       "reinits": getattr(f, "reinits", 0), "too_old": getattr(f, "too_old", 0),
                       "bad_input": getattr(f, "bad_input", 0)},
            "imu_samples": self.counters["imu"],
            "boards": self.status,
            "faults": self.faults[-10:],
            "opponents": {str(k): v for k, v in self.opponents.items()},
            "log": self.log_path,
        }  # fmt: skip


def main(argv=None):
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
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
    print(
        "supervisor: running; API on %s:%d, camera on UDP %d, log %s, %s"
        % (sup.s.api_host, sup.s.api_port, sup.s.udp_port, sup.log_path, live.describe(sup)),
        flush=True,
    )
    try:
        sup.run(args.duration)
    finally:
        sup.close()
    return 0


if __name__ == "__main__":
    sys.exit(main())
