"""The supervisor over real pseudo-terminals, UDP and TCP: boards faked at the byte level (CPython)."""

import math
import os
import subprocess
import sys
import threading
import time

import pytest

from pi import names
from pi.client import ApiError, Client
from pi.supervisor import Supervisor
from protocol import datagram, schema
from protocol.link import Link
from sim.transports import PtyPair

KEY = b"0123456789abcdef"


class FakeBoard:
    """The board end of a pty: a Link that sends what the test says and keeps what arrives."""

    def __init__(self, node):
        self.pty = PtyPair()
        self.link = Link(self.pty.uart.write, node)
        self.got = []

    def pump(self):
        data = self.pty.uart.read()
        if data:
            self.got += self.link.receive(data)

    def of(self, msg_id):
        return [v for m, _s, v in self.got if m == msg_id]


def running_supervisor(tmp_path, **settings):
    """(supervisor, chassis, lift) of a Supervisor running in a thread on two fake boards, a key
    file and ephemeral ports, with settings added to [supervisor]; stopped and closed after."""
    chassis, lift = FakeBoard(schema.NODE_CHASSIS), FakeBoard(schema.NODE_LIFT_IMU)
    key_file = tmp_path / "key"
    key_file.write_bytes(KEY + b"\n")
    cfg = {"supervisor": {"chassis_port": chassis.pty.path, "lift_port": lift.pty.path,
                          "udp_port": 0, "api_port": 0, "log_dir": str(tmp_path / "logs"),
                          "hmac_key_file": str(key_file), "marker_id": 3,
                          # a loaded test machine can hold a heartbeat thread back 0.25 s
                          "board_silent_s": 1.0, **settings}}  # fmt: skip
    sup = Supervisor(cfg)
    th = threading.Thread(target=sup.run, args=(20.0,), daemon=True)
    th.start()
    beats = threading.Event()
    threading.Thread(target=_chassis_alive, args=(chassis, beats), daemon=True).start()
    yield sup, chassis, lift
    beats.set()
    sup.stop()
    th.join(5)
    sup.close()
    chassis.pty.close()
    lift.pty.close()


def _chassis_alive(chassis, done, hz=10.0):
    """The chassis board's heartbeats (its own Link: the test's sends are not interleaved): a board
    silent for board_silent_s is down, its port open or not."""
    link = Link(chassis.pty.uart.write, schema.NODE_CHASSIS)
    k = 0
    while not done.wait(1.0 / hz):
        try:
            link.heartbeat(k * 100, 1)
        except OSError:
            return
        k += 1


@pytest.fixture
def rig(tmp_path):
    yield from running_supervisor(tmp_path, reopen_s=0.1)


def _stream_imu(lift, seconds, t0_us=1000, yaw=0.3, rate=200):
    """Send heartbeats and stationary IMU samples in real time."""
    n = int(seconds * rate)
    q = (0.0, 0.0, math.sin(yaw / 2), math.cos(yaw / 2))
    try:
        for k in range(n):
            if k % 40 == 0:
                lift.link.heartbeat(k, 1)
            lift.link.send(
                schema.IMU_SAMPLE, (t0_us + k * 1000000 // rate, 0.0, 0.0, 0.0) + q + (3, 0)
            )
            lift.pump()
            time.sleep(1.0 / rate)
    except OSError:
        pass  # the test ended and closed the line


def _poses(sup, udp, n, seq0, x=1200.0, y=800.0, theta=0.8, key=KEY, marker=3):
    for i in range(n):
        udp.sendto(datagram.encode_pose((marker, x, y, theta, 20.0, 1.5, 0.01, seq0 + i), key),
                   sup.udp.getsockname())  # fmt: skip


def test_end_to_end_pose_commands_and_rejections(rig):
    import socket

    sup, chassis, lift = rig
    udp = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    api = Client("127.0.0.1", sup.api.getsockname()[1])
    threading.Thread(target=_stream_imu, args=(lift, 2.5), daemon=True).start()
    time.sleep(0.3)
    for k in range(30):  # 1 s of camera at 30 Hz
        _poses(sup, udp, 1, 100 + k)
        time.sleep(1 / 30)
    udp.sendto(b"garbage", sup.udp.getsockname())
    _poses(sup, udp, 1, 500, key=b"not-our-key-at-all")
    _poses(sup, udp, 1, 501, marker=7)  # an opponent
    time.sleep(0.3)
    pose = api.pose()  # the robot stands still at the camera's pose
    assert pose is not None and abs(pose["x_mm"] - 1200.0) < 3 and abs(pose["y_mm"] - 800.0) < 3
    assert abs(pose["theta_rad"] - 0.8) < 0.02
    api.velocity(250, -100, 0.5)
    time.sleep(0.3)  # within cmd_timeout_s (0.5 s): at 0.5 s the velocity may just have lapsed
    chassis.pump()
    cmds = chassis.of(schema.CHASSIS_CMD)
    assert cmds and cmds[-1] == (250, -100, 0.5)
    st = api.status()
    assert st["camera"]["rejected"]["bad_length"] == 1 and st["camera"]["rejected"]["bad_mac"] == 1
    assert st["camera"]["other_markers"] == 1 and "7" in st["opponents"]
    assert st["links"]["chassis"]["up"] and st["links"]["lift_imu"]["peer_ok"]
    assert len(chassis.of(schema.HEARTBEAT)) >= 2
    with pytest.raises(ApiError, match="frame"):
        api.velocity(1, 2, 3, frame="moon")
    with pytest.raises(ApiError, match="finite"):
        api.request(op="velocity", vx=float("nan"))
    with pytest.raises(ApiError, match="unknown op"):
        api.request(op="fly")
    # The velocity lapses when the program stops renewing it: the robot stops.
    time.sleep(0.8)
    chassis.pump()
    assert chassis.of(schema.CHASSIS_CMD)[-1] == (0, 0, 0.0)
    api.estop()
    time.sleep(0.1)
    chassis.pump()
    assert chassis.of(schema.ESTOP)
    api.close()
    udp.close()


def test_lost_imu_holds_the_robot_and_a_missing_port_is_reopened(tmp_path):
    chassis = FakeBoard(schema.NODE_CHASSIS)
    link_path = tmp_path / "ttyLIFT"
    cfg = {"supervisor": {"chassis_port": chassis.pty.path, "lift_port": str(link_path),
                          "udp_port": 0, "api_port": 0, "log_dir": str(tmp_path / "logs"),
                          "reopen_s": 0.1, "insecure_udp": True,
                          "board_silent_s": 1.0}}  # fmt: skip
    sup = Supervisor(cfg)
    th = threading.Thread(target=sup.run, args=(20.0,), daemon=True)
    th.start()
    beats = threading.Event()
    threading.Thread(target=_chassis_alive, args=(chassis, beats), daemon=True).start()
    try:
        api = Client("127.0.0.1", sup.api.getsockname()[1])
        time.sleep(0.3)
        assert not api.status()["links"]["lift_imu"]["up"]
        for _ in range(10):
            api.velocity(300, 0, 0)
            time.sleep(0.05)
        chassis.pump()
        assert chassis.of(schema.CHASSIS_CMD)[-1] == (0, 0, 0.0)  # no IMU: held still
        lift = FakeBoard(schema.NODE_LIFT_IMU)
        os.symlink(lift.pty.path, link_path)  # the board is plugged in
        time.sleep(0.4)
        assert api.status()["links"]["lift_imu"]["up"]
        streamer = threading.Thread(target=_stream_imu, args=(lift, 1.0), daemon=True)
        streamer.start()
        for _ in range(12):
            api.velocity(300, 0, 0)
            time.sleep(0.05)
        chassis.pump()
        assert chassis.of(schema.CHASSIS_CMD)[-1] == (300, 0, 0.0)  # IMU back: it drives
        streamer.join()
        api.close()
        lift.pty.close()
    finally:
        beats.set()
        sup.stop()
        th.join(5)
        sup.close()
        chassis.pty.close()


def test_configuration_errors_name_the_key(tmp_path):
    cfg = tmp_path / "bad.toml"
    cfg.write_text("[supervisor]\ncmd_hz = 5000.0\n")
    r = subprocess.run([sys.executable, "-m", "pi.supervisor", "--config", str(cfg)],
                       capture_output=True, text=True, timeout=60)  # fmt: skip
    assert r.returncode == 2 and "cmd_hz" in r.stderr and "[supervisor]" in r.stderr
    cfg.write_text('[supervisor]\nhmac_key_file = "%s"\n' % (tmp_path / "nokey"))
    r = subprocess.run([sys.executable, "-m", "pi.supervisor", "--config", str(cfg)],
                       capture_output=True, text=True, timeout=60)  # fmt: skip
    assert r.returncode == 2 and "nokey" in r.stderr
    r = subprocess.run([sys.executable, "-m", "pi.supervisor", "--config", str(tmp_path / "none.toml")],
                       capture_output=True, text=True, timeout=60)  # fmt: skip
    assert r.returncode == 2 and "not found" in r.stderr


def test_the_example_config_passes_every_check():
    from pi.settings import check_config, load_toml

    s = check_config(load_toml(os.path.join(os.path.dirname(__file__), "..", "deploy",
                                            "supervisor.example.toml")))  # fmt: skip
    assert s.hmac_key_file and s.insecure_udp is False


def test_keygen_writes_a_key_the_reader_accepts_and_refuses_to_overwrite(tmp_path):
    from pi import keygen

    path = tmp_path / "k"
    assert keygen.main([str(path)]) == 0
    assert len(datagram.read_key(str(path))) == 64 and (path.stat().st_mode & 0o777) == 0o600
    assert keygen.main([str(path)]) == 2
    path.write_bytes(b"short\n")
    with pytest.raises(datagram.KeyFileError, match="fewer than 16"):
        datagram.read_key(str(path))


def test_health_warns_when_inputs_degrade_and_status_has_words(tmp_path, capsys):
    from sim.harness import Rig

    rig = Rig(str(tmp_path), extra={"health_s": 0.5})
    try:
        rig.imu_on.set()
        time.sleep(0.2)
        rig.camera(0.5)
        st0 = (0,) * 10 + (schema.CHASSIS_IDLE, 1 << schema.F_ESTOP, 0, 0)
        rig.chassis.link.send(schema.CHASSIS_STATUS, st0)
        time.sleep(1.3)  # the camera is silent now
        rig.imu_on.clear()
        time.sleep(0.4)
        api = rig.client()
        st = api.status()
        pose = api.pose()
        api.close()
    finally:
        rig.close()
    out = capsys.readouterr().out
    assert "WARNING no camera pose of marker 3" in out and "WARNING no IMU sample" in out
    assert "supervisor: health imu" in out and "degraded: camera_silent" in out
    assert set(st["health"]["warnings"]) == {"camera_silent", "imu_silent"}
    cs = st["boards"]["chassis_status"]
    assert cs["state"] == 0 and cs["state_name"] == names.chassis_state(schema.CHASSIS_IDLE)
    assert cs["fault_names"] == [names.fault(schema.F_ESTOP)]
    assert st["health"]["imu_stale"] and pose["imu_stale"] and pose["camera_stale"]
    assert st["links"]["chassis"]["up"] and not st["links"]["chassis"]["foreign"]


def test_no_toml_value_in_any_setting_raises_anything_but_a_settings_error():
    import datetime

    from pi.settings import SECTIONS, SettingsError, check_config

    odd = ("", "x", 0, -1, 1 << 70, 2.5, float("nan"), float("inf"), True, [], [1, "a"], {},
           {"a": 1}, datetime.datetime(2026, 1, 1), datetime.time(1, 2))  # fmt: skip
    checked = 0
    for section, table in SECTIONS.items():
        for row in table:
            for value in odd:
                try:
                    check_config({section: {row[0]: value}})
                except SettingsError:
                    pass
                checked += 1
    assert checked == sum(len(t) for t in SECTIONS.values()) * len(odd)
