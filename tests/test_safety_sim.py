"""The e-stop and the match end to end: the real firmware of both boards on the simulated machine,
the real supervisor on their simulated UARTs, the world moving the robot (lockstep, no camera: the
robot's true pose is the world's)."""

import json
import math

import pytest

from pi.links import BoardPort
from pi.supervisor import Supervisor
from protocol import schema
from sim import scenario
from sim.lockstep import UartSerial, supervisor_config
from sim.rig import Robot, machine

PROGRAM_S = 0.05  # the robot program's period (s)


class Bot:
    """Robot (firmware, world) + supervisor on one simulated clock; request() is the API."""

    def __init__(self, tmp_path, match=None, chassis=None):
        d = {"start": {"x": 800, "y": 800, "theta_deg": 0}, "segments": [{"stop": 1.0}]}
        if match is not None:
            d["match"] = match
        f = tmp_path / "sc.json"
        f.write_text(json.dumps(d))
        self.sc = scenario.load(str(f))
        self.tmp = tmp_path
        self.robot = Robot(self.sc, chassis)
        self.sup = self._supervisor()
        self.robot.start()
        self.robot.every(1000, lambda _dt: self.sup.pump(self.now()))
        self.pwm_log = []  # (t s, wheel duties u16 x 8, lift duty u16, servo duties u16 x 2)
        self.robot.every(1000, lambda _dt: self.pwm_log.append((self.now(), self.levels())))

    def _supervisor(self):
        r = self.robot
        ports = {"chassis": BoardPort("chassis", "sim", 0,
                                      opener=lambda *a, **k: UartSerial(r.chassis.uart)),
                 "lift_imu": BoardPort("lift_imu", "sim", 0,
                                       opener=lambda *a, **k: UartSerial(r.lift.uart))}  # fmt: skip
        cfg = supervisor_config(self.sc, str(self.tmp / "logs"))
        return Supervisor(cfg, clock=self.now, ports=ports, sockets=False)

    def restart_supervisor(self):
        """The supervisor process ends (it leaves a zero twist, as its close() does) and a new one
        starts on the same lines."""
        self.sup.close()
        self.sup = self._supervisor()

    def now(self):
        return self.robot.now()

    def levels(self):
        pwm = machine.sim_pwms
        wheels = tuple(pwm[p].duty_u16() for pair in self.robot.cs.motor_pins for p in pair)
        ls = self.robot.ls
        return wheels, pwm[ls.lift_pwm].duty_u16(), tuple(pwm[p].duty_u16() for p in ls.servo_pins)

    def request(self, **req):
        try:
            return self.sup.handle(req, self.now())
        except ValueError as e:  # the supervisor's ApiError, as a client gets it
            return {"ok": False, "error": str(e)}

    def run(self, seconds, program=None):
        """Advance seconds of simulated time; program(t) is called every PROGRAM_S."""
        n = int(round(seconds / PROGRAM_S))
        for _ in range(n):
            if program is not None:
                program(self.now())
            self.robot.clock.advance_us(int(PROGRAM_S * 1e6))

    def pose(self):
        w = self.robot.world
        return w.x, w.y, w.th

    def lift_mm(self):
        return self.robot.lift_rig.pos


def _moved(a, b):
    return math.hypot(a[0] - b[0], a[1] - b[1])


def _drive(bot, vx=300.0):
    return lambda t: bot.request(op="velocity", vx=vx, vy=0.0, wz=0.0)


def _everything(bot, replies):
    """A robot program that asks for every kind of motion in turn, keeping the replies."""
    k = [0]

    def program(t):
        reqs = ({"op": "velocity", "vx": 0.0, "vy": 0.0, "wz": 0.0},  # keepalive
                {"op": "velocity", "vx": 300.0, "vy": 0.0, "wz": 0.0},
                {"op": "goto", "x": 1500.0, "y": 800.0, "theta": 0.0},
                {"op": "lift", "mode": "home"},
                {"op": "gripper", "preset": "open"},
                {"op": "velocity", "vx": 0.0, "vy": 200.0, "wz": 1.0, "frame": "table"})  # fmt: skip
        req = reqs[k[0] % len(reqs)]
        k[0] += 1
        replies.append((req["op"], bot.request(**req)))

    return program


def test_an_estop_holds_through_10_s_of_requests_until_release(tmp_path):
    bot = Bot(tmp_path)
    bot.run(0.5)
    bot.run(1.0, _drive(bot))
    assert bot.robot.world.x > 900  # it drove
    reply = bot.request(op="estop")
    assert reply["ok"] and reply["latched"]
    bot.robot.clock.advance_us(10000)  # 10 ms later the wheels still turn: no release yet
    r = bot.request(op="release")
    assert not r["ok"] and "not standing" in r["error"], r
    bot.run(0.5)
    stood, lift0 = bot.pose(), bot.lift_mm()
    t0 = bot.now()
    replies = []
    bot.run(10.0, _everything(bot, replies))
    assert _moved(bot.pose(), stood) < 0.5 and abs(bot.pose()[2] - stood[2]) < 1e-3
    assert abs(bot.lift_mm() - lift0) < 0.01
    after = [lv for t, lv in bot.pwm_log if t > t0]
    assert all(w == (0,) * 8 for w, _l, _s in after), "a wheel was driven while latched"
    assert all(lv == 0 for _w, lv, _s in after), "the lift was driven while latched"
    assert len({s for _w, _l, s in after}) == 1, "a servo moved while latched"
    moving = [(op, r) for op, r in replies if op != "velocity" or "refused" in r.get("error", "")]
    assert moving and all(not r["ok"] and "e-stop latched" in r["error"] for _op, r in moving)
    st = bot.sup.status_reply(bot.now())
    assert (
        st["safety"]["latched"] and st["boards"]["chassis_status"]["state"] == schema.CHASSIS_ESTOP
    )
    assert bot.sup.pose_reply(bot.now())["safety"]["latched"]
    assert "e-stop LATCHED" in bot.sup.health.summary(bot.sup, bot.now())
    # Released, the same requests move the robot again.
    assert bot.request(op="release")["ok"]
    bot.run(1.0, _drive(bot))
    assert _moved(bot.pose(), stood) > 100


def test_the_boards_estop_button_latches_everything_and_holds_while_pressed(tmp_path):
    pin = 36  # input-only, no internal pull (an external pull-up); free on both simulated boards
    bot = Bot(tmp_path, chassis={"estop_pin": pin, "estop_pull": "none"})
    bot.run(0.5)
    bot.run(1.0, _drive(bot))
    t0 = bot.now()
    machine.sim_drive(pin, 1)  # pressed (its normally-closed contact opens)
    replies = []
    bot.run(1.0, _everything(bot, replies))
    stood = bot.pose()
    assert all(w == (0,) * 8 for t, (w, _l, _s) in bot.pwm_log if t > t0 + 0.015)
    g = bot.sup.guard
    assert g.latched and g.cause == "chassis board: the board's e-stop button"
    assert bot.robot.lift.safety.latch == schema.LATCH_OTHER_BOARD  # relayed to the lift board
    r = bot.request(op="release")
    assert not r["ok"] and "button of the chassis board is pressed" in r["error"]
    machine.sim_drive(pin, 0)
    bot.run(0.5, _everything(bot, replies))
    assert _moved(bot.pose(), stood) < 0.5
    assert bot.request(op="release")["ok"]
    bot.run(1.0, _drive(bot))
    assert _moved(bot.pose(), stood) > 100 and bot.robot.lift.safety.latch == schema.LATCH_NONE


def test_a_supervisor_restart_keeps_the_board_latched(tmp_path):
    bot = Bot(tmp_path)
    bot.run(0.5)
    bot.run(1.0, _drive(bot))
    bot.request(op="estop")
    bot.run(0.5)
    bot.restart_supervisor()
    stood = bot.pose()
    replies = []
    # Until a board's first safety_status (20 Hz) the new supervisor does not know the latch, and
    # the board refuses what it forwards; from then on the supervisor refuses it itself.
    bot.run(0.2, _everything(bot, []))
    bot.run(3.0, _everything(bot, replies))
    assert _moved(bot.pose(), stood) < 0.5
    assert bot.robot.chassis.safety.latch == schema.LATCH_PI  # the board kept it
    assert bot.sup.guard.latched and "board: e-stop asked through the API" in bot.sup.guard.cause
    refused = [r for op, r in replies if op == "goto" or (op == "velocity" and not r["ok"])]
    assert refused and all("e-stop latched" in r["error"] for r in refused)
    assert bot.request(op="release")["ok"]
    bot.run(1.0, _drive(bot))
    assert _moved(bot.pose(), stood) > 100


def test_the_match_end_stops_every_actuator_within_50_ms_and_nothing_moves_after(tmp_path):
    bot = Bot(tmp_path, match={"duration_s": 4.0})
    ends = {}  # board -> when it ended the match (s, the simulated clock every board runs on)

    def watch(_dt):
        for name, b in (("chassis", bot.robot.chassis), ("lift_imu", bot.robot.lift)):
            if name not in ends and b.safety.match == schema.MATCH_ENDED:
                ends[name] = bot.now()

    bot.robot.every(1000, watch)
    bot.run(0.3)
    assert bot.request(op="match", action="arm")["ok"]
    assert bot.request(op="lift", mode="home")["ok"]
    bot.run(0.2)
    bot.robot.pull_cord()  # the chassis board has the cord; the lift board gets the start relayed
    bot.run(2.5)
    assert bot.robot.lift.lift.homed and bot.robot.lift.safety.match == schema.MATCH_RUNNING
    assert bot.request(op="lift", mode="height", value=200.0)["ok"]
    assert bot.request(op="gripper", preset="close")["ok"]
    left = bot.request(op="match", action="status")["time_left_s"]
    assert 1.0 < left < 1.6, left
    events = []
    bot.run(1.7, _drive(bot))  # the end comes while it drives and lifts
    events += [e for e in bot.sup.guard.events]
    t_end = ends["chassis"]
    assert abs(t_end - (0.5 + 4.0)) < 0.05  # the cord's debounce after its pull, plus the match
    assert ends["lift_imu"] - t_end < 0.05
    log = bot.pwm_log
    just_before = [lv for t, lv in log if t_end - 0.05 <= t < t_end]
    assert all(any(w) and lift for w, lift, _s in just_before), "not moving before the end?"
    servos = [s for t, (_w, _l, s) in log if t <= t_end][-1]
    stopped = [lv for t, lv in log if t >= t_end + 0.05]
    assert all(w == (0,) * 8 and lift == 0 and s == servos for w, lift, s in stopped)
    # Whatever is asked after the end, released or not, nothing moves.
    bot.run(0.5)
    stood, lift0 = bot.pose(), bot.lift_mm()
    replies = []
    bot.run(1.5, _everything(bot, replies))
    assert bot.request(op="release")["ok"]
    bot.run(1.5, _everything(bot, replies))
    assert _moved(bot.pose(), stood) < 0.5 and abs(bot.lift_mm() - lift0) < 0.01
    assert all(
        w == (0,) * 8 and lift == 0 and s == servos for t, (w, lift, s) in log if t > t_end + 0.05
    )
    refused = [r for op, r in replies if op in ("goto", "lift", "gripper")]
    assert refused and all(not r["ok"] for r in refused)
    assert "the match is over" in refused[-1]["error"]
    st = bot.sup.status_reply(bot.now())["safety"]
    assert st["match"]["state"] == "ended" and st["match"]["time_left_s"] == 0.0


def test_safety_metrics_measure_true_displacement_after_the_latch_and_the_end():
    import numpy as np

    from sim.metrics import safety_metrics

    t = np.arange(0.0, 6.0, 0.001)
    x = np.where(t < 1.0, 300.0 * t, 300.0)  # drives, stops at once at 1.0 s
    x = x + np.where(t > 2.0, 0.002 * (t - 2.0), 0.0)  # creeps 2 um/s from 2.0 s on
    vx = np.where(t < 1.0, 300.0, 0.0) + np.where((t > 4.0) & (t < 4.2), 50.0, 0.0)
    truth = np.column_stack(
        [
            t,
            x,
            np.zeros_like(t),
            np.zeros_like(t),
            vx,
            0 * t,
            0 * t,
        ]
    )
    rec = {"latches": [[1.0, 3.0]], "match_end_t": 4.0, "requests": [(1.5, {"op": "goto"},
           {"ok": False, "error": "goto refused: e-stop latched"})]}  # fmt: skip
    m = safety_metrics(truth, rec, {"match": {"duration_s": 3.0}})
    assert abs(m["safety"]["moved_after_estop_mm"] - 0.002) < 1e-4  # from 1.5 s to the release
    assert m["safety"]["refused"] == [
        {"t": 1.5, "op": "goto", "error": "goto refused: e-stop latched"}
    ]
    assert abs(m["match"]["end_stop_s"] - 0.2) < 0.002  # standstill once the 50 mm/s ends
    assert abs(m["match"]["moved_after_end_mm"] - 0.002 * (6.0 - 4.2)) < 1e-4


def test_scenario_safety_events_are_checked_when_loaded(tmp_path):
    def load(d):
        f = tmp_path / "s.json"
        f.write_text(json.dumps(dict({"segments": [{"stop": 1}]}, **d)))
        return scenario.load(str(f))

    goto = {"op": "goto", "x": 1, "y": 2, "theta": 0}
    sc = load({"match": {"duration_s": 5}, "events": [{"t": 1, "cord_pull": {}},
               {"t": 2, "api": goto}, {"t": 3, "estop": {}}]})  # fmt: skip
    assert sc["match"] == {"duration_s": 5.0} and [e["kind"] for e in sc["events"]] == [
        "cord_pull", "api", "estop"]  # fmt: skip
    for bad, words in (({"events": [{"t": 1, "cord_pull": {}}]}, "cord_pull needs the scenario's match"),
                       ({"events": [{"t": 1, "api": {"vx": 1}}]}, "api must be one API request"),
                       ({"match": {"duration_s": 0}}, "match.duration_s must be a number within 1"),
                       ({"events": [{"t": 1, "estop": {"now": 1}}]}, "unknown keys")):  # fmt: skip
        with pytest.raises(scenario.ScenarioError, match=words):
            load(bad)


@pytest.mark.slow
def test_the_shipped_safety_match_holds_the_latch_and_stops_at_the_end(shipped_run):
    r = shipped_run("safety_match")  # shared with tests/test_sim.py and tests/test_results.py
    assert r["safety"]["estops"] == 2 and r["safety"]["moved_after_estop_mm"] < 1.0, r["safety"]
    assert len(r["safety"]["refused"]) >= 9  # every motion request while latched or after the end
    assert r["match"]["end_stop_s"] <= 0.3 and r["match"]["moved_after_end_mm"] < 1.0, r["match"]
