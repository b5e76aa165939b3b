"""The operator's motion commands (python -m pi.client goto, path, cancel, teleop) against a real
supervisor on pseudo-terminals, UDP and TCP, the boards faked at the byte level (tests/test_supervisor.py);
teleop in its own process on a pseudo-terminal, as a person at a keyboard drives it."""

import fcntl
import os
import socket
import subprocess
import sys
import termios
import threading
import time

import pytest

from pi import client, teleop
from tests.test_supervisor import _poses, _stream_imu, rig  # noqa: F401 - rig is a fixture


def _run(port, *argv):
    lines = []
    code = client.main(["--port", str(port), *argv], out=lines.append)
    return code, "\n".join(lines)


@pytest.fixture
def live(rig):  # noqa: F811 - the fixture
    """The rig with a robot standing at (1200, 800) mm seen by the camera, the chassis alive."""
    sup, chassis, lift = rig
    udp = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    stop = threading.Event()

    def camera_and_chassis():
        k = 0
        while not stop.is_set():
            _poses(sup, udp, 1, 100 + k)
            if k % 5 == 0:
                chassis.link.heartbeat(k, 1)
            k += 1
            time.sleep(1 / 30)

    threading.Thread(target=_stream_imu, args=(lift, 8.0), daemon=True).start()
    threading.Thread(target=camera_and_chassis, daemon=True).start()
    time.sleep(1.2)
    yield sup
    stop.set()


def test_goto_path_and_cancel_from_the_command_line(live, capsys):
    sup = live
    port = sup.api.getsockname()[1]
    # The fake robot never moves: a goto with a short timeout fails, and --wait says so (exit 1).
    code, text = _run(
        port, "goto", "1300", "800", "45", "--timeout", "0.6", "--v-max", "300", "--wait"
    )
    assert code == 1, text
    assert "goto 1: started to (1300, 800) mm, 45.0 deg" in text and "goto 1: failed after" in text
    assert "timeout" in text or "blocked" in text, text
    # Without --wait it returns once started; cancel ends it.
    code, text = _run(port, "path", "1300,900,0", "1350,950,90,200")
    assert code == 0 and "path 2: started to 2 waypoints to (1350, 950) mm, 90.0 deg" in text, text
    assert sup.motion.active is not None and sup.motion.active["kind"] == "path"
    wp = sup.motion.active["plan"].goal
    assert abs(wp[0] - 1350) < 1e-6 and abs(wp[1] - 950) < 1e-6
    code, text = _run(port, "cancel")
    assert code == 0 and text == "cancel: motion 2 cancelled", text
    assert sup.motion.active is None and sup.motion.last["state"] == "cancelled"
    code, text = _run(port, "cancel")
    assert code == 0 and text == "cancel: no motion was running"
    # Refused by the supervisor: a target off the table (exit 1, the reason on stderr).
    capsys.readouterr()
    code, _text = _run(port, "goto", "50", "800", "0")
    assert code == 1 and "outside the table" in capsys.readouterr().err
    # A bad command line: exit 2, before anything is sent.
    for argv in (
        ["path", "1300,900"],
        ["path", "a,b,c"],
        ["goto", "1", "2", "3", "--timeout", "0"],
    ):
        with pytest.raises(SystemExit) as e:
            _run(port, *argv)
        assert e.value.code == 2
    assert "is not X,Y,THETA_DEG[,V_MAX]" in capsys.readouterr().err


def test_an_opponent_holds_a_goto_and_is_told_to_velocity_and_status(live, capsys):
    sup = live
    port = sup.api.getsockname()[1]
    udp = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    stop = threading.Event()

    def opponent():  # marker 7 stands 600 mm ahead of the robot (1200, 800), seen at 30 Hz
        k = 0
        while not stop.is_set():
            _poses(sup, udp, 1, 5000 + k, x=1800.0, y=800.0, theta=0.0, marker=7)
            k += 1
            time.sleep(1 / 30)

    threading.Thread(target=opponent, daemon=True).start()
    try:
        time.sleep(0.5)
        # The robot's yaw is 0.8 rad: a goto to x 2100 runs into marker 7's disc (220 mm) + 100 mm.
        c = client.Client("127.0.0.1", port)
        mid = c.goto(2100.0, 800.0, 0.8)
        assert _until(lambda: (sup.motion.active or {}).get("wait_since") is not None)
        act = c.status()["motion"]["active"]
        assert act["id"] == mid and act["phase"] == "waiting", act
        assert act["giving_way"]["marker"] == 7 and abs(act["giving_way"]["x"] - 1800) < 5
        code, text = _run(port, "status")
        assert code == 0 and "giving way to opponent 7 at (1800, 800) mm for" in text, text
        assert "opponents tracked: 7 at (1800, 800) mm, 0 mm/s; nearest" in text, text
        c.cancel()
        # A velocity toward it is sent, not blocked, and the footprint check is told.
        reply = c.velocity(300.0, 0.0, 0.0, frame="table")
        cl = reply["clearance"]
        assert cl["nearest_marker"] == 7 and cl["way_marker"] == 7
        assert cl["way_mm"] < cl["clearance_mm"] < cl["nearest_mm"], cl
        assert "this velocity takes the footprint within" in cl["warning"], cl
        assert sup.target == ("table", 300.0, 0.0, 0.0)
        away = c.velocity(-300.0, 0.0, 0.0, frame="table")["clearance"]
        assert "warning" not in away and away["way_mm"] >= away["nearest_mm"] - 1.0, away
        c.stop()
        capsys.readouterr()
        code, _text = _run(port, "velocity", "300", "0", "0", "--frame", "table", "--for", "0.2")
        assert code == 0 and "client: warning: this velocity takes" in capsys.readouterr().err
        c.close()
    finally:
        stop.set()
    # Stale: no pose of marker 7 for opponent_stale_s (1 s), it is forgotten.
    assert _until(lambda: sup.clearance_report(sup.clock())["opponents"] == [], timeout=3.0)


def test_waypoints_and_outcomes_in_words():
    assert client.waypoint("500,500,90") == {"x": 500.0, "y": 500.0, "theta": 1.5707963267948966}
    assert client.waypoint("1,2,0,300")["v_max"] == 300.0
    for bad in ("1,2", "1,2,3,4,5", "1,2,nan", "1,,2"):
        with pytest.raises(Exception, match="is not X,Y,THETA_DEG"):
            client.waypoint(bad)
    ev = {"kind": "goto", "id": 3, "state": "arrived", "time_s": 2.5, "profile_time_s": 2.3,
          "final_err_mm": 0.8, "final_yaw_err_rad": -0.002, "given_way_s": 1.25}  # fmt: skip
    assert client.outcome_line(ev) == ("goto 3: arrived in 2.50 s (profile 2.30 s, 1.2 s of it giving "
                                       "way to opponents), 0.8 mm and 0.11 deg off the target")  # fmt: skip
    ev = {"kind": "path", "id": 4, "state": "failed", "elapsed_s": 6.0,
          "why": "blocked by an opponent for 5.0 s (marker 6 at (1500, 1000) mm)"}  # fmt: skip
    assert client.outcome_line(ev) == ("path 4: failed after 6.0 s: blocked by an opponent for 5.0 s "
                                       "(marker 6 at (1500, 1000) mm)")  # fmt: skip


def test_teleop_keys_step_each_axis_clamp_and_stop():
    k = teleop.Keys(100.0, 0.3, 250.0, 0.5)
    assert teleop.keys("ww\x1b[Ajq") == ["w", "w", "\x1b[A", "j", "q"]
    for key in "wwwa":
        assert k.press(key) == "move"
    k.press("\x1b[D")  # left arrow: +y
    assert k.twist == [250.0, 200.0, 0.0]  # 3 x 100 clamped to 250
    k.press("j"), k.press("j")
    assert k.twist[2] == 0.5
    k.press("l"), k.press("d"), k.press("s")  # one step back from each maximum
    assert k.twist == [200.0, 100.0, 0.3]
    assert k.press("x") is None and k.press(" ") == "stop" and k.twist == [0.0, 0.0, 0.0]
    k.press("w")
    assert k.press("\x04") == "quit" and k.twist == [0.0, 0.0, 0.0]


class _Terminal:
    """python -m pi.client teleop in its own session, a pseudo-terminal its controlling terminal;
    what it writes is read all along (a full terminal buffer would block it)."""

    def __init__(self, port):
        self.master, slave = os.openpty()

        def own_terminal():
            os.setsid()
            fcntl.ioctl(0, termios.TIOCSCTTY, 0)

        self.proc = subprocess.Popen(
            [sys.executable, "-m", "pi.client", "--port", str(port), "teleop", "--step", "100"],
            stdin=slave, stdout=slave, stderr=slave, preexec_fn=own_terminal, close_fds=True,
            cwd=os.path.dirname(os.path.dirname(os.path.abspath(__file__))),
        )  # fmt: skip
        os.close(slave)
        self.out = b""
        self.open = True
        threading.Thread(target=self._drain, daemon=True).start()

    def _drain(self):
        while self.open:
            try:
                data = os.read(self.master, 4096)
            except OSError:
                return
            if not data:
                return
            self.out += data

    def text(self):
        return self.out.decode(errors="replace")

    def hang_up(self):
        self.open = False
        os.close(self.master)


def _until(cond, timeout=8.0):
    t_end = time.monotonic() + timeout
    while time.monotonic() < t_end:
        if cond():
            return True
        time.sleep(0.02)
    return False


@pytest.mark.parametrize("how", ["q", "ctrl-c", "hangup"])
def test_teleop_on_a_terminal_drives_each_axis_and_every_exit_stops(live, how):
    sup = live
    term = _Terminal(sup.api.getsockname()[1])
    m = term.master
    try:
        assert _until(lambda: "teleop: w/s" in term.text()), term.text()
        os.write(m, b"ww")
        assert _until(lambda: sup.target == ("body", 200.0, 0.0, 0.0)), sup.target
        os.write(m, b"a\x1b[Dj")  # a, the left arrow (+y both), j (turn left)
        assert _until(lambda: sup.target[1:3] == (200.0, 200.0) and abs(sup.target[3] - 0.3) < 1e-9)
        os.write(m, b" ")
        assert _until(lambda: sup.target == ("body", 0.0, 0.0, 0.0)), sup.target
        os.write(m, b"wd")
        assert _until(lambda: sup.target == ("body", 100.0, -100.0, 0.0)), sup.target
        t_sent = sup.target_t
        assert _until(lambda: sup.target_t > t_sent + 0.15)  # renewed while no key is pressed
        assert "vx  +100  vy  -100 mm/s" in term.text()
        if how == "q":
            os.write(m, b"q")
        elif how == "ctrl-c":
            os.write(m, b"\x03")  # the terminal turns it into SIGINT
        else:
            term.hang_up()  # the terminal goes away: SIGHUP
        assert term.proc.wait(10) == 0
        assert sup.target == ("body", 0.0, 0.0, 0.0)  # stopped on the way out
        if how != "hangup":
            want = {"q": "teleop: quit: stop sent", "ctrl-c": "teleop: Ctrl-C: stop sent"}[how]
            assert _until(lambda: want in term.text()), term.text()
    finally:
        if term.proc.poll() is None:
            term.proc.kill()
        if term.open:
            term.hang_up()


def test_teleop_reading_a_pipe_stops_at_the_end_of_its_input(live):
    sup = live
    port = sup.api.getsockname()[1]
    proc = subprocess.Popen(
        [sys.executable, "-m", "pi.client", "--port", str(port), "teleop"], stdin=subprocess.PIPE,
        stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
        cwd=os.path.dirname(os.path.dirname(os.path.abspath(__file__))),
    )  # fmt: skip
    proc.stdin.write(b"ws w")
    proc.stdin.flush()
    assert _until(lambda: sup.target == ("body", 100.0, 0.0, 0.0)), sup.target
    proc.stdin.close()  # end of input
    assert proc.wait(10) == 0
    assert sup.target == ("body", 0.0, 0.0, 0.0)
    assert "teleop: end of input: stop sent" in proc.stdout.read().decode()
