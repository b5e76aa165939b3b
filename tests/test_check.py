"""Bring-up checks (tools.check) against the simulated robot: real firmware on the simulated machine,
the world and the BNO086 emulator (host). Wiring faults are made in the simulation; the answers to
the check's questions come from what the simulated wheels and lift really did."""

import threading
import time

import pytest

from sim import scenario
from sim.rig import Robot
from tools import check


class SimTransport:
    """One board's UART of the simulated robot, on its simulated clock; records what moved."""

    def __init__(self, robot, uart):
        self.robot = robot
        self.uart = uart
        self.moves = []  # (wheel speeds rad/s, lift mm) after each wait

    def write(self, data):
        self.uart.sim_feed(data)

    def read(self):
        return self.uart.sim_take()

    def wait(self, s):
        self.robot.clock.advance_us(int(s * 1e6))
        self.moves.append((list(self.robot.world.w), self.robot.lift_rig.pos))

    def now(self):
        return self.robot.now()


def observer(transport):
    """An ask() that answers from the simulation: which wheel turned which way, where the lift went."""
    state = {"from": 0}

    def ask(_question, wheel):
        moves = transport.moves[state["from"] :]
        state["from"] = len(transport.moves)
        if wheel is None:  # the lift: up first, then down?
            pos = [m[1] for m in moves]
            peak = max(pos) - pos[0] if pos else 0.0
            low = min(pos) - pos[0] if pos else 0.0
            return "y" if peak > 1.0 else "b" if low < -1.0 else "n"
        peaks = [max((m[0][i] for m in moves), key=abs, default=0.0) for i in range(4)]
        turned = max(range(4), key=lambda i: abs(peaks[i]))
        if abs(peaks[turned]) < 0.5:
            return "n"
        if turned != wheel:
            return "w"
        return "y" if peaks[wheel] > 0 else "b"

    return ask


def _robot(odometry=None):
    robot = Robot(scenario.load("thesis_static", seed=3, odometry=odometry))
    robot.start()
    return robot


def _run(board, fault=None, odometry=None):
    robot = _robot(odometry)
    if fault:
        fault(robot)
    uart = robot.chassis.uart if board == "chassis" else robot.lift.uart
    t = SimTransport(robot, uart)
    lines = []
    rep = check.run_checks(t, board, observer(t), out=lines.append)
    return rep, "\n".join(lines)


def test_a_correctly_wired_chassis_passes_every_check():
    rep, text = _run("chassis")
    assert rep.failures() == [], text
    assert text.count("turns forward") == 4 and "link up" in text and "0 bad here" in text


def test_the_check_finds_a_motor_wired_backwards():
    rep, text = _run("chassis", lambda r: r.reverse_motor(2))
    fails = rep.failures()
    assert len(fails) == 1 and fails[0].startswith("wheel RL (rear-left) turns backwards"), text
    assert '"motor_invert": [0, 0, 1, 0]' in text


def test_a_correctly_wired_lift_imu_board_passes_with_product_id_rates_and_counts():
    rep, text = _run("lift_imu")
    assert rep.failures() == [], text
    assert "product id: part 10004563" in text
    assert "the board measures 400 Hz" in text  # the scenario's IMU rate
    assert "left encoder counts with the lift" in text and "right encoder counts" in text


def test_the_check_finds_a_silent_imu():
    rep, text = _run("lift_imu", lambda r: r.unplug_imu())
    fails = rep.failures()
    assert any("does not answer on I2C" in f for f in fails), text
    assert any(f.startswith("IMU silent") for f in fails), text
    assert "SDA 21, SCL 22, INT 4, RST 5" in text
    assert not any("encoder" in f for f in fails)  # the lift is still fine


def test_the_check_finds_a_dead_encoder():
    def fault(r):
        r.robot_enc = r.lift.encoders[1]
        r.lift.encoders[1] = type("Dead", (), {"value": lambda self: 0})()

    rep, text = _run("lift_imu", fault)
    fails = rep.failures()
    assert len(fails) == 1 and fails[0].startswith("right encoder does not count"), text


def _pty_world(robot, pty, stop, for_s=None):
    """The simulated chassis on a pty, paced by the wall clock, until stop (or for_s s of wall
    time after the first bytes from the other end, so the check is mid-way on a loaded machine
    too: then the pty closes, as an unplugged board's port does)."""
    t0 = time.monotonic()
    t_first = None  # wall time of the first bytes the check sent
    while not stop.is_set() and (
        for_s is None or t_first is None or time.monotonic() - t_first < for_s
    ):
        target = int((time.monotonic() - t0) * 1e6)
        while robot.clock.now_us < target:
            robot.clock.advance_us(min(1000, target - robot.clock.now_us))
            data = pty.uart.read()
            if data:
                t_first = time.monotonic() if t_first is None else t_first
                robot.chassis.uart.sim_feed(data)
            out = robot.chassis.uart.sim_take()
            if out:
                pty.uart.write(out)
        time.sleep(0.0005)
    if for_s is not None:
        pty.close()


def test_the_command_line_over_a_pseudo_terminal(capsys):
    """python -m tools.check main() on a pty, the simulated board paced by the wall clock."""
    from sim.transports import PtyPair

    robot = _robot()
    robot.reverse_motor(1)
    pty = PtyPair()
    stop = threading.Event()
    th = threading.Thread(target=_pty_world, args=(robot, pty, stop), daemon=True)
    th.start()
    try:
        code = check.main(["--board", "chassis", "--port", pty.path, "--answers", "ybyy"])
    finally:
        stop.set()
        th.join(5)
        pty.close()
    out = capsys.readouterr().out
    assert code == 1 and "wheel FR (front-right) turns backwards" in out
    assert "check chassis: 1 failed" in out
    assert check.main(["--board", "chassis", "--port", "/nonexistent/tty"]) == 2
    with pytest.raises(SystemExit):
        check.main(["--board", "chassis", "--port", "x", "--answers", "yq"])


def test_a_port_that_vanishes_mid_check_is_exit_2_naming_it(capsys):
    """The board's USB cable pulled during the check: the pty's other end closes under it."""
    from sim.transports import PtyPair

    robot = _robot()
    pty = PtyPair()
    stop = threading.Event()
    # the board answers for 1.5 s of wall time after the check's first frame, then its port goes away
    th = threading.Thread(target=_pty_world, args=(robot, pty, stop, 1.5), daemon=True)
    th.start()
    try:
        code = check.main(["--board", "chassis", "--port", pty.path, "--yes"])
    finally:
        stop.set()
        th.join(5)
    err = capsys.readouterr().err
    assert code == 2, err
    assert "lost %s during the check" % pty.path in err and "Traceback" not in err


class _Reversed:
    """An encoder with its A and B wires swapped: it counts the other way."""

    def __init__(self, enc):
        self.enc = enc

    def sim_add(self, n):
        self.enc.sim_add(-n)


class _Dead:
    def sim_add(self, n):
        pass


def _wheels(fault):
    def f(r):  # the world counts into a rewired copy; the board reads its own encoders
        enc = list(r.world.odometry.encoders)
        fault(enc)
        r.world.odometry.encoders = enc

    return f


@pytest.mark.parametrize("fault, expect", [
    (None, None),
    (lambda e: e.__setitem__(1, _Reversed(e[1])), "encoder FR counts backwards"),
    (lambda e: e.__setitem__(2, _Dead()), "encoder RL counted nothing while its wheel turned"),
    (lambda e: e.__setitem__(slice(0, 4), [e[3], e[1], e[2], e[0]]),
     "the FL wheel's turn was counted by encoder RR"),
])  # fmt: skip
def test_the_check_finds_a_reversed_dead_or_swapped_drive_wheel_encoder(fault, expect):
    """The simulated wheels' encoders wired wrong (the world counts wheel i into encoder k): the
    check names the encoder and the setting; a good set passes with four encoder lines."""
    rep, text = _run("chassis", _wheels(fault) if fault else None, odometry={"kind": "wheels"})
    fails = rep.failures()
    if expect is None:
        assert fails == [], text
        assert text.count("counts with its wheel") == 4, text
        return
    assert fails and fails[0].startswith(expect), text
    assert not any("wheel" in f and "turns backwards" in f for f in fails), text  # motors fine
    if "backwards" in expect:
        assert '"odo_invert": [0, 1, 0, 0]' in text
