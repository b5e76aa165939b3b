"""The fault campaign: attacks and mistakes against the real supervisor, one table row each (host).

    python -m tools.faults [--only NAME] [--timed]

The supervisor runs for real (pi.supervisor.Supervisor, in a thread or as `python -m pi.supervisor`)
with its boards faked on pseudo-terminals (IMU at 400 Hz, heartbeats), camera poses on a real UDP
socket and robot programs on real TCP. Each case prints: name, expected, observed, PASS/FAIL.
The deterministic cases are also tests (tests/test_faults.py); --timed adds the flood, burst and
latency figures of bench.supervisor_bench (loaded-machine numbers, not pass/fail tests).
"""

import argparse
import errno
import json
import math
import os
import resource
import socket
import subprocess
import sys
import tempfile
import threading
import time

from protocol import datagram, schema
from sim.harness import KEY, MARKER, ROOT, Boards, Rig, config_file, seq_of
from sim.transports import PtyPair


def _raw(sock, line, timeout=2.0):
    """Send one raw line on a connected socket; the reply dict, or the text of what happened."""
    sock.settimeout(timeout)
    try:
        sock.sendall(line)
        buf = b""
        while b"\n" not in buf:
            data = sock.recv(65536)
            if not data:
                return "connection closed"
            buf += data
        return json.loads(buf.split(b"\n", 1)[0])
    except OSError as e:
        return "socket error: %s" % e


def _tracked_pose(rig):
    """IMU on, then 0.6 s of our camera: the filter runs at our pose."""
    rig.imu_on.set()
    time.sleep(0.2)
    rig.camera(0.6)
    time.sleep(0.1)


# ---- 1: pose datagrams -----------------------------------------------------------------------
def case_default_config_hijack(tmp):
    """Without a key the supervisor must not start, or unsigned datagrams must not move it."""
    try:
        rig = Rig(tmp, key=None)
    except ValueError as e:
        return "insecure_udp" in str(e), "refused to start: %s" % str(e)[:90]
    try:
        _tracked_pose(rig)
        for i in range(12):
            rig.pose(2000.0, 1500.0, 0.0, seq=(1 << 64) - 12 + i, signed=False)
        time.sleep(0.3)
        p = rig.client().pose()
        moved = math.hypot(p["x_mm"] - 1200.0, p["y_mm"] - 800.0)
        return moved < 50.0, "started without a key; 12 unsigned datagrams moved it %.0f mm" % moved
    finally:
        rig.close()


def case_foreign_seq_blocks_ours(tmp):
    """A datagram with seq 2^64-1 for another marker must not make our poses replayed."""
    rig = Rig(tmp)
    try:
        _tracked_pose(rig)
        rig.pose(marker=7, seq=(1 << 64) - 1)
        rig.pose(marker=MARKER, seq=(1 << 64) - 1, x=1210.0)  # ours too, from a broken sender
        time.sleep(0.1)
        before = rig.sup.validator.rejected["replayed"]
        acc0 = rig.sup.counters["poses"]
        rig.camera(0.5)
        time.sleep(0.1)
        got = rig.sup.counters["poses"] - acc0
        replayed = rig.sup.validator.rejected["replayed"] - before
        return got >= 14 and replayed == 0, "%d of 15 later poses fused, %d replayed" % (
            got, replayed)  # fmt: skip
    finally:
        rig.close()


def case_reordered_by_one(tmp):
    """A datagram one step late is accepted; the same one again is a replay."""
    rig = Rig(tmp)
    try:
        _tracked_pose(rig)
        base = rig.count
        acc0 = rig.sup.counters["poses"]
        for c in (base + 1, base + 3, base + 2, base + 2):
            rig.pose(seq=seq_of(rig.epoch, c))
            time.sleep(0.02)
        time.sleep(0.1)
        got = rig.sup.counters["poses"] - acc0
        return got == 3, "%d of 3 distinct (one reordered) fused, then the duplicate %s" % (
            got, "rejected" if rig.sup.validator.rejected["replayed"] else "accepted")  # fmt: skip
    finally:
        rig.close()


def case_absurd_fields(tmp):
    """Signed datagrams with sigma 1e30 mm, sigma_theta 50 rad or theta 100 rad are refused."""
    rig = Rig(tmp)
    try:
        _tracked_pose(rig)
        acc0 = rig.sup.counters["poses"]
        rig.pose(sxy=1e30)
        rig.pose(sth=50.0)
        rig.pose(theta=100.0)
        time.sleep(0.1)
        got = rig.sup.counters["poses"] - acc0
        return got == 0, "%d of 3 fused (out_of_range %d)" % (
            got, rig.sup.validator.rejected["out_of_range"])  # fmt: skip
    finally:
        rig.close()


# ---- 2: requests that crash ------------------------------------------------------------------
KILLER_REQUESTS = (
    ("lift mode [1]", b'{"op":"lift","mode":[1]}\n'),
    ("100000 x '['", b"[" * 100000 + b"\n"),
    ("401-digit vx", b'{"op":"velocity","vx":' + b"9" * 401 + b"}\n"),
    ("gripper preset {}", b'{"op":"gripper","preset":{}}\n'),
    ("op as a list", b'{"op":["pose"]}\n'),
    ("NaN hz", b'{"op":"subscribe","hz":NaN}\n'),
    ("not UTF-8", b'{"op":"\xff\xfe"}\n'),
)


def case_killer_requests(tmp):
    """Each request gets ok: false and the supervisor keeps running with its estimate."""
    rig = Rig(tmp)
    try:
        _tracked_pose(rig)
        bad = []
        for name, line in KILLER_REQUESTS:
            s = socket.create_connection(rig.sup.api.getsockname(), timeout=2.0)
            reply = _raw(s, line)
            s.close()
            if not (isinstance(reply, dict) and reply.get("ok") is False and reply.get("error")):
                bad.append("%s: %s" % (name, reply if isinstance(reply, str) else "ok"))
            time.sleep(0.05)
        alive = rig.alive()
        pose = rig.client().pose() if alive else None
        ok = not bad and alive and pose is not None
        return ok, ("all %d answered ok:false, still running" % len(KILLER_REQUESTS)) if ok else (
            "%s; supervisor %s" % ("; ".join(bad) or "answered", "alive" if alive else "DEAD")
        )
    finally:
        rig.close()


# ---- 3: bursts and clients -------------------------------------------------------------------
def case_burst_one_turn(tmp):
    """One loop turn answers at most a few requests of a 1000-request burst (the rest waits)."""
    rig = Rig(tmp, thread=False)
    try:
        rig.sup.step(0.01)
        s = socket.create_connection(rig.sup.api.getsockname(), timeout=2.0)
        rig.sup.step(0.01)  # accept
        s.sendall(b"{}\n" * 1000)
        time.sleep(0.2)
        rig.sup.step(0.0)
        time.sleep(0.05)
        s.setblocking(False)
        try:
            n = s.recv(1 << 20).count(b"\n")
        except BlockingIOError:
            n = 0
        s.close()
        return 0 < n <= 16, "%d of 1000 requests answered in one loop turn" % n
    finally:
        rig.close()


def case_descriptor_exhaustion(tmp):
    """With 64 file descriptors, 100 idle clients must not lock a new robot program out."""
    boards = Boards()
    cfg, _udp, port = config_file(tmp, boards)

    def limit():
        resource.setrlimit(resource.RLIMIT_NOFILE, (64, 64))

    proc = subprocess.Popen([sys.executable, "-m", "pi.supervisor", "--config", cfg, "--duration",
                             "20"], cwd=ROOT, preexec_fn=limit, stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL)  # fmt: skip
    idle = []
    try:
        for _ in range(100):
            try:
                idle.append(socket.create_connection(("127.0.0.1", port), timeout=0.5))
                break
            except OSError:
                time.sleep(0.1)
        for _ in range(99):
            try:
                idle.append(socket.create_connection(("127.0.0.1", port), timeout=0.5))
            except OSError:
                pass
            time.sleep(0.005)
        try:
            s = socket.create_connection(("127.0.0.1", port), timeout=2.0)
        except OSError as e:
            return False, "a new client after 100 idle ones: %s" % e
        reply = _raw(s, b'{"op":"status"}\n', timeout=3.0)
        s.close()
        ok = isinstance(reply, dict) and reply.get("ok") is True
        return ok, ("a new client after 100 idle ones is answered (%s clients held)"
                    % reply.get("clients") if ok else "a new client after 100 idle ones: %s"
                    % (reply if isinstance(reply, str) else reply.get("error")))  # fmt: skip
    finally:
        for s in idle:
            s.close()
        proc.terminate()
        proc.wait(10)
        boards.close()


def case_idle_timeout(tmp):
    """A client that sends nothing for client_idle_s is closed; a subscriber is kept."""
    rig = Rig(tmp, extra={"client_idle_s": 1.0})
    try:
        idle = socket.create_connection(rig.sup.api.getsockname(), timeout=3.0)
        sub = rig.client()
        sub.request(op="subscribe", hz=1.0)
        got = b""
        try:
            while True:
                data = idle.recv(4096)
                if not data:
                    break
                got += data
            closed = True
        except OSError:
            closed = False
        try:  # the subscriber still gets its pushes after the idle client was closed
            sub.sock.settimeout(2.5)
            subscribed = "pose" in sub._line()
        except (OSError, ValueError):
            subscribed = False
        idle.close()
        sub.close()
        return closed and subscribed, "idle client %s, subscriber %s" % (
            "closed (%s)" % got.decode().strip() if closed else "still open after 3 s",
            "kept" if subscribed else "closed")  # fmt: skip
    finally:
        rig.close()


# ---- 4: health that tells the truth ----------------------------------------------------------
def case_imu_lost_pose_stale(tmp):
    """After the IMU stops, pose replies say imu_stale, imu_blackout and degraded."""
    rig = Rig(tmp)
    try:
        _tracked_pose(rig)
        rig.imu_on.clear()
        time.sleep(0.6)
        p = rig.client().pose()
        f = p.get("flags", {})
        ok = (
            p.get("imu_stale") is True
            and f.get("imu_blackout") is True
            and f.get("degraded") is True
        )
        return ok, "0.6 s after the IMU stopped: imu_stale %s, imu_blackout %s, degraded %s" % (
            p.get("imu_stale"), f.get("imu_blackout"), f.get("degraded"))  # fmt: skip
    finally:
        rig.close()


def case_estop_link_down(tmp):
    """With the chassis link down, estop still latches, and its answer warns that it was not sent."""
    rig = Rig(tmp, thread=False)
    try:
        for _ in range(20):
            rig.sup.step(0.01)
        s = socket.create_connection(rig.sup.api.getsockname(), timeout=2.0)
        rig.sup.chassis.close()  # the serial port went away
        rig.sup.chassis.path = os.path.join(tmp, "unplugged")
        s.sendall(b'{"op":"estop"}\n')
        for _ in range(20):
            rig.sup.step(0.01)
        reply = _raw(s, b"")
        s.close()
        ok = (
            isinstance(reply, dict)
            and reply.get("latched") is True
            and "down" in reply.get("warning", "")
            and rig.sup.guard.latched
        )
        return ok, "estop with the chassis link down: %s" % (
            reply if isinstance(reply, str) else json.dumps(reply)[:90])  # fmt: skip
    finally:
        rig.close()


def case_foreign_board(tmp):
    """A lift/IMU board with another schema fingerprint: its IMU not fused, commands refused."""
    rig = Rig(tmp, lift_fingerprint=schema.FINGERPRINT ^ 0x5A5A5A5A)
    try:
        rig.imu_on.set()
        time.sleep(0.3)
        rig.camera(0.5)
        time.sleep(0.1)
        fused = rig.sup.counters["imu"]
        c = rig.client()
        reply = _raw(c.sock, b'{"op":"lift","mode":"home"}\n')
        refused = isinstance(reply, dict) and reply.get("ok") is False
        st = c.status()
        ok = fused == 0 and refused and st["links"]["lift_imu"].get("foreign") is True
        return ok, "%d of %d foreign IMU samples fused; lift command %s" % (
            fused, rig.imu_sent, "refused" if refused else "answered ok")  # fmt: skip
    finally:
        rig.close()


# ---- 5: configuration ------------------------------------------------------------------------
CONFIG_MISTAKES = (
    ("[supervsor]", '[supervsor]\nmodel = "bogus"\n', "supervisor"),
    ("[filtr]", "[filtr]\ngate = 3.0\n", "filter"),
    ("marker_id = 1.5", "marker_id = 1.5\n", "marker_id"),
    ("reinit_after = 2.5", "[filter]\nreinit_after = 2.5\n", "reinit_after"),
    ("udp_port = 5005.5", "udp_port = 5005.5", "udp_port"),
    ("supervisor = 5", None, "supervisor"),
    ("thesis model, bad [filter]", 'model = "ekf_thesis"\n[filter]\ngate = -1.0\n', "gate"),
    ("cmd_hzz", "cmd_hzz = 50.0\n", "cmd_hz"),
    ("array for a number", "cmd_hz = [1, 2]\n", "cmd_hz"),
)


def case_config_mistakes(tmp):
    """Each mistake: exit 2, a message naming the key or the closest section, no traceback."""
    chassis, lift = PtyPair(), PtyPair()
    keyf = os.path.join(tmp, "key")
    with open(keyf, "wb") as f:
        f.write(KEY)
    base = ('[supervisor]\nchassis_port = "%s"\nlift_port = "%s"\nudp_port = 0\napi_port = 0\n'
            'log_dir = "%s"\nhmac_key_file = "%s"\n' % (chassis.path, lift.path,
            os.path.join(tmp, "logs"), keyf))  # fmt: skip
    bad = []
    try:
        for name, text, word in CONFIG_MISTAKES:
            cfg = os.path.join(tmp, "bad.toml")
            if text is None:
                body = "supervisor = 5\n"
            elif text.startswith("["):
                body = text + base
            elif text.startswith("udp_port"):
                body = base.replace("udp_port = 0", text)
            else:
                body = base + text
            with open(cfg, "w") as f:
                f.write(body)
            r = subprocess.run([sys.executable, "-m", "pi.supervisor", "--config", cfg,
                                "--duration", "0.3"], cwd=ROOT, capture_output=True, text=True,
                               timeout=60)  # fmt: skip
            if r.returncode != 2 or word not in r.stderr or "Traceback" in r.stderr:
                bad.append("%s: exit %d%s" % (name, r.returncode,
                           ", traceback" if "Traceback" in r.stderr else ""))  # fmt: skip
    finally:
        chassis.close()
        lift.close()
    return not bad, ("all %d refused, named, no traceback" % len(CONFIG_MISTAKES)) if not bad else (
        "; ".join(bad)
    )


# ---- 5b: the faults a match brings --------------------------------------------------------------
def case_lift_reboot(tmp):
    """The lift/IMU board reboots (its clocks restart at 0): the filter fuses its IMU again at once."""
    rig = Rig(tmp)
    try:
        _tracked_pose(rig)
        rig.camera(0.5)
        bad0 = rig.sup.filter.bad_input
        rig.boards.reboot("lift", 0.3)
        t_back = time.monotonic() + 0.3
        rig.camera(1.0)
        pose = rig.client().pose()
        st = rig.client().status()
        fused_again = rig.sup.last_imu is not None and rig.sup.last_imu > t_back
        refused = rig.sup.filter.bad_input - bad0
        ok = (fused_again and refused < 50 and not pose["imu_stale"]
              and not pose["flags"]["imu_blackout"]
              and st["links"]["lift_imu"].get("restarts", 0) == 1)  # fmt: skip
        return ok, "restart seen %d times, %d samples refused after it, imu_stale %s, blackout %s" % (
            st["links"]["lift_imu"].get("restarts", 0), refused, pose["imu_stale"],
            pose["flags"]["imu_blackout"])  # fmt: skip
    finally:
        rig.close()


def case_dead_board_open_port(tmp):
    """The chassis board hangs, its port open: down within 0.3 s, velocity refused (client exit 1)."""
    from pi import client

    rig = Rig(tmp, extra={"board_silent_s": 0.25})
    try:
        time.sleep(0.5)
        c = rig.client()
        c.velocity(100, 0, 0)
        rig.boards.hang("chassis")
        t0 = time.monotonic()
        down = None
        while time.monotonic() - t0 < 2.0:
            if c.status()["links"]["chassis"].get("silent_s") is not None:
                down = time.monotonic() - t0
                break
            time.sleep(0.01)
        with open(os.devnull, "w") as null:
            old, sys.stderr = sys.stderr, null
            try:
                code = client.main(["--port", str(rig.sup.api.getsockname()[1]), "velocity", "100",
                                    "0", "0", "--for", "0.1"], out=lambda _l: None)  # fmt: skip
            finally:
                sys.stderr = old
        # heartbeats every 0.1 s: the last one came up to 0.1 s before the hang
        ok = down is not None and down <= 0.3 and code == 1
        return ok, "reported down %s after the board fell silent; velocity exit %d" % (
            "never" if down is None else "%.2f s" % down, code)  # fmt: skip
    finally:
        rig.close()


def case_second_supervisor(tmp):
    """A second supervisor on the same serial ports: refuses to start, names the first, exit 75."""
    rig = Rig(tmp)
    try:
        time.sleep(0.3)
        cfg, _udp, _api = config_file(tmp, rig.boards)
        r = subprocess.run([sys.executable, "-m", "pi.supervisor", "--config", cfg, "--duration",
                            "2"], cwd=ROOT, capture_output=True, text=True, timeout=60)  # fmt: skip
        named = "pid %d" % os.getpid() in r.stderr
        ok = r.returncode == 75 and named and "Traceback" not in r.stderr
        return ok, "exit %d, the holder %s" % (r.returncode, "named" if named else "NOT named")
    finally:
        rig.close()


def _start(tmp, extra="", api_port=None):
    """Exit code and stderr of `python -m pi.supervisor` on fake boards with extra settings (and
    api_port instead of a free one)."""
    boards = Boards()
    try:
        cfg, _udp, api = config_file(tmp, boards, extra)
        if api_port is not None:
            with open(cfg) as f:
                text = f.read().replace("api_port = %d\n" % api, "api_port = %d\n" % api_port)
            with open(cfg, "w") as f:
                f.write(text)
        r = subprocess.run([sys.executable, "-m", "pi.supervisor", "--config", cfg, "--duration",
                            "0.5"], cwd=ROOT, capture_output=True, text=True, timeout=60)  # fmt: skip
        return r.returncode, r.stderr
    finally:
        boards.close()


def case_start_errors(tmp):
    """Start-up errors: 2 = fix the config, 75 = try again; each names its socket; no traceback."""
    rows = []
    # an address not up yet (TEST-NET-1 is nobody's): try again
    code, err = _start(tmp, 'udp_bind = "192.0.2.1"\n')
    rows.append(("udp_bind not up", code == 75 and "camera UDP socket" in err
                 and "Traceback" not in err, code))  # fmt: skip
    busy = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
    busy.bind(("127.0.0.1", 0))
    busy.listen(1)
    code, err = _start(tmp, api_port=busy.getsockname()[1])
    busy.close()
    rows.append(("API port in use", code == 75 and "API socket" in err
                 and "Traceback" not in err, code))  # fmt: skip
    code, err = _start(tmp, 'api_host = "not an address"\n')
    rows.append(
        ("bad api_host", code == 2 and "API socket" in err and "Traceback" not in err, code)
    )
    bad = [n for n, ok, _c in rows if not ok]
    return not bad, ", ".join("%s: exit %d" % (n, c) for n, _ok, c in rows)


class _FullFile:
    """A log file on a disk with `room` bytes left: writes beyond fail with ENOSPC."""

    def __init__(self, f, room):
        self._f = f
        self.room = room

    def write(self, data):
        if len(data) > self.room:
            raise OSError(errno.ENOSPC, "No space left on device")
        self.room -= len(data)
        return self._f.write(data)

    def __getattr__(self, name):
        return getattr(self._f, name)


def case_log_disk_full(tmp):
    """The log's disk fills while fusing: a warning, not logging, the filter and API go on."""
    rig = Rig(tmp, thread=False)
    try:
        log = rig.sup.log.inner
        log._f = _FullFile(log._f, 20000)
        th = threading.Thread(target=rig.sup.run, args=(30.0,), daemon=True)
        rig.thread = th
        th.start()
        _tracked_pose(rig)
        rig.camera(1.5)
        c = rig.client()
        st, pose = c.status(), c.pose()
        ok = (th.is_alive() and not st["storage"]["logging"] and "log_off" in
              st["health"]["warnings"] and not pose["imu_stale"] and pose["camera_age_s"] < 0.2)  # fmt: skip
        return ok, "alive %s, %s, pose current (camera age %.2f s)" % (
            th.is_alive(), st["health"]["warnings"].get("log_off"), pose["camera_age_s"])  # fmt: skip
    finally:
        rig.close()


def case_lift_no_verdict(tmp):
    """A lift command the board never answers fails (client exit 1) instead of printing 'sent'."""
    from pi import client

    rig = Rig(tmp)
    try:
        time.sleep(0.3)
        with open(os.devnull, "w") as null:
            old, sys.stderr = sys.stderr, null
            try:
                code = client.main(["--port", str(rig.sup.api.getsockname()[1]), "lift", "height",
                                    "1000"], out=lambda _l: None)  # fmt: skip
            finally:
                sys.stderr = old
        return code == 1, "lift height 1000 with no verdict: exit %d" % code
    finally:
        rig.close()


# ---- 6: latency and cost ---------------------------------------------------------------------
def case_nodelay(tmp):
    """API sockets have TCP_NODELAY (no Nagle + delayed-ACK stall when a client also sends)."""
    rig = Rig(tmp)
    try:
        c = rig.client()
        c.status()
        flags = [
            cl.sock.getsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY) for cl in rig.sup.clients
        ]
        c.close()
        return bool(flags) and all(flags), "TCP_NODELAY on the supervisor's API sockets: %s" % flags
    finally:
        rig.close()


def case_hmac_c(tmp):
    """The supervisor's MAC check runs in C on CPython (same bytes as the standard hmac module)."""
    import hmac

    rig = Rig(tmp, thread=False)
    try:
        v = rig.sup.validator
    finally:
        rig.close()
    msg = b"x" * 40
    ref = hmac.new(KEY, msg, "sha256").digest()
    mac = getattr(v, "mac", None)
    same = datagram.hmac_sha256(KEY, msg) == ref and (mac is None or mac.digest(msg) == ref)
    kind = getattr(mac, "kind", "pure Python")
    cmp_c = getattr(v, "same", None) is hmac.compare_digest
    return same and "C" in kind and cmp_c, "MAC via %s, compared by %s" % (
        kind, "hmac.compare_digest" if cmp_c else "a Python loop")  # fmt: skip


# ---- 7: a log cut by kill -9 ------------------------------------------------------------------
def case_kill9_replay(tmp, kills=4):
    """Supervisors killed with SIGKILL while fusing: each log replays to its last complete step."""
    from pi import replay

    results = []
    for k in range(kills):
        d = os.path.join(tmp, "k%d" % k)
        os.makedirs(d)
        boards = Boards()
        cfg, udp_port, _api = config_file(d, boards, "log_flush_s = 0.05\n")
        proc = subprocess.Popen([sys.executable, "-m", "pi.supervisor", "--config", cfg],
                                cwd=ROOT, stdout=subprocess.DEVNULL)  # fmt: skip
        udp = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        t_wait = time.monotonic() + 10.0  # a loaded machine starts Python slowly: wait for the log
        while not os.path.isdir(os.path.join(d, "logs")) and time.monotonic() < t_wait:
            time.sleep(0.02)
        try:
            boards.imu_on.set()
            for i in range(30 + 7 * k):  # about 1 to 1.7 s of camera at 30 Hz
                udp.sendto(datagram.encode_pose((MARKER, 1200.0, 800.0, 0.3, 10.0, 1.5, 0.01,
                           seq_of(9, i + 1)), KEY), ("127.0.0.1", udp_port))  # fmt: skip
                time.sleep(1 / 30)
        finally:
            proc.kill()
            proc.wait(10)
            udp.close()
            boards.close()
        logs = os.listdir(os.path.join(d, "logs"))
        with open(os.devnull, "w") as null:
            old = sys.stdout, sys.stderr
            sys.stdout = sys.stderr = null
            try:
                results.append(replay.main([os.path.join(d, "logs", logs[0])]))
            finally:
                sys.stdout, sys.stderr = old
    ok = all(r == 0 for r in results)
    return ok, "%d logs cut by kill -9: replay exit codes %s" % (kills, results)


CASES = (
    ("default_config_hijack", "refuses to start without a key (or unsigned poses ignored)",
     case_default_config_hijack),
    ("foreign_seq", "seq 2^64-1 from any marker does not block ours", case_foreign_seq_blocks_ours),
    ("reordered_by_one", "accepted once, duplicate rejected", case_reordered_by_one),
    ("absurd_fields", "theta/sigmas out of bounds rejected", case_absurd_fields),
    ("killer_requests", "ok:false each, loop survives", case_killer_requests),
    ("burst_one_turn", "<= 16 requests per loop turn", case_burst_one_turn),
    ("descriptor_exhaustion", "new client served after 100 idle ones", case_descriptor_exhaustion),
    ("idle_timeout", "idle client closed, subscriber kept", case_idle_timeout),
    ("imu_lost", "pose says imu_stale, imu_blackout, degraded", case_imu_lost_pose_stale),
    ("estop_link_down", "estop latches and warns", case_estop_link_down),
    ("foreign_board", "no foreign IMU fused, commands refused", case_foreign_board),
    ("config_mistakes", "exit 2, named, no traceback", case_config_mistakes),
    ("tcp_nodelay", "TCP_NODELAY on API sockets", case_nodelay),
    ("hmac_c", "MAC computed in C", case_hmac_c),
    ("kill9_replay", "each replays, exit 0", case_kill9_replay),
    ("lift_reboot", "IMU fused again at once, restart counted", case_lift_reboot),
    ("dead_board_open_port", "down within 0.3 s, velocity exit 1", case_dead_board_open_port),
    ("second_supervisor", "exit 75, the holder named", case_second_supervisor),
    ("start_errors", "2 config / 75 try again, socket named", case_start_errors),
    ("log_disk_full", "not logging, warned, still fusing", case_log_disk_full),
    ("lift_no_verdict", "no verdict: exit 1, not 'sent'", case_lift_no_verdict),
)  # fmt: skip


def run_case(name):
    """(passed, observed) of one case, in a fresh temporary directory."""
    fn = {n: f for n, _e, f in CASES}[name]
    with tempfile.TemporaryDirectory(prefix="faults-") as tmp:
        try:
            return fn(tmp)
        except Exception as e:  # noqa: BLE001 - a case that crashes is a failed row, not the end
            return False, "crashed: %s: %s" % (type(e).__name__, str(e)[:100])


def _table(rows):
    header = ("case", "expected", "observed", "result")
    widths = [max(len(r[i]) for r in rows + [header]) for i in range(4)]
    for r in [header, tuple("-" * w for w in widths)] + rows:
        print("  ".join(c.ljust(w) for c, w in zip(r, widths)).rstrip(), flush=True)


def main(argv=None):
    ap = argparse.ArgumentParser(prog="python -m tools.faults", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)  # fmt: skip
    ap.add_argument("--only", action="append", help="run only this case (repeat); default all")
    ap.add_argument("--timed", action="store_true", help="also the flood/burst/latency benchmark")
    args = ap.parse_args(argv)
    rows = []
    for name, expected, _fn in CASES:
        if args.only and name not in args.only:
            continue
        ok, observed = run_case(name)
        rows.append((name, expected, observed, "PASS" if ok else "FAIL"))
    if args.timed:
        from bench.supervisor_bench import hardening

        for name, expected, observed, ok in hardening():
            rows.append((name, expected, observed, "PASS" if ok else "FAIL"))
    _table(rows)
    return 0 if all(r[3] == "PASS" for r in rows) else 1


if __name__ == "__main__":
    sys.exit(main())
