"""Lockstep mode: every part in one process on one simulated clock, seeded and deterministic (host).

The real chassis and lift/IMU firmware run on the simulated machine module; the BNO086 emulator and
the world answer them; rendered frames go through the real vision server's Locator; the real
supervisor (no sockets: its board links are the boards' simulated UARTs) fuses everything and
commands the chassis. Faster than real time.
"""

import math
import os
import time

from pi.filters import registry
from pi.links import BoardPort
from pi.supervisor import Supervisor
from protocol import schema
from sim import events
from sim.camera import CameraRig
from sim.opponents import Opponent
from sim.rig import Robot
from sim.scenario import MATCH_ARM_S, Program, duration


class UartSerial:
    """The Pi's end of a simulated UART, with the pyserial calls BoardPort uses; down(): True while
    the line is broken (reads, writes and opens fail like a pulled USB adapter)."""

    def __init__(self, uart, down=None):
        self._uart = (
            uart if callable(uart) else (lambda: uart)
        )  # a board that reboots: its new UART
        self.down = down or (lambda: False)
        if self.down():
            raise OSError("simulated link down")

    def read(self, n=4096):
        if self.down():
            raise OSError("simulated link down")
        return self._uart().sim_take()

    def write(self, data):
        if self.down():
            raise OSError("simulated link down")
        self._uart().sim_feed(data)
        return len(data)

    def fileno(self):
        return None

    def close(self):
        pass


def supervisor_config(sc, log_dir):
    """The supervisor's configuration for a scenario: the filter knows the robot, and its camera
    delay setting is the true one (pi.tune learns it from logs)."""
    cam, net, rb = sc["camera"], sc["network"], sc["robot"]
    filt = {
        "imu_x": rb["imu_mm"][0],
        "imu_y": rb["imu_mm"][1],
        "cam_delay": (cam["latency_ms"] + net["delay_ms"]) / 1000.0,
    }
    if sc.get("odometry"):
        from sim import odometry
        from sim.rig import chassis_board

        filt.update(odometry.filter_overrides(sc["odometry"], chassis_board.load_settings({})))
    filt.update(sc["filter"])
    sup = {
        # The simulated network is inside this process: unsigned poses (insecure_udp) are fine.
        "marker_id": rb["marker_id"],
        "log_dir": log_dir,
        "log_flush_s": 5.0,
        "insecure_udp": True,
        "log_format": "both",  # an MCAP recording beside the CSV
    }
    if sc.get("match"):
        sup["match_s"] = sc["match"]["duration_s"]
    return {
        "supervisor": sup,
        registry.section_of("ekf"): filt,  # the supervisor runs the default filter
        "motion": motion_config(sc),
    }


def motion_config(sc):
    """The supervisor's [motion] for a scenario: its overrides, and, unless they set them, our
    footprint from the robot's body and the opponents' disc from the largest opponent (half its
    diagonal), as a team sets them for its robot and the one it meets."""
    mo = dict(sc["motion"])
    body = sc["robot"]["body_mm"]
    if body is not None:
        mo.setdefault("footprint_length_mm", float(body[0]))
        mo.setdefault("footprint_width_mm", float(body[1]))
    if sc["opponents"]:
        r = max(0.5 * math.hypot(o["body_mm"][0], o["body_mm"][1]) for o in sc["opponents"])
        mo.setdefault("opponent_radius_mm", round(r, 1))
    return mo


def board_ports(robot, chassis_down=None):
    """The supervisor's BoardPorts on the simulated boards' UARTs (chassis_down() breaks that line)."""
    return {
        "chassis": BoardPort(
            "chassis", "sim", 0, opener=lambda *a, **k: UartSerial(robot.chassis.uart, chassis_down)
        ),  # fmt: skip
        "lift_imu": BoardPort(
            "lift_imu", "sim", 0, opener=lambda *a, **k: UartSerial(lambda: robot.lift.uart)
        ),
    }


class SafetyWatch:
    """Each simulated ms: when the supervisor's latch was on ([start, end] s), when the chassis board
    ended the match (s, its own clock), and every request the scenario's events sent."""

    def __init__(self, robot, sup):
        self.robot, self.sup = robot, sup
        self.latches = []
        self.match_end_t = None
        self.requests = []  # (t s, request, reply)

    def tick(self, _dt):
        t = self.robot.now()
        on = self.sup.guard.latched
        if on and (not self.latches or self.latches[-1][1] is not None):
            self.latches.append([t, None])
        elif not on and self.latches and self.latches[-1][1] is None:
            self.latches[-1][1] = t
        if self.match_end_t is None and self.robot.chassis.safety.match == schema.MATCH_ENDED:
            self.match_end_t = t

    def record(self):
        return {"latches": self.latches, "match_end_t": self.match_end_t,
                "requests": self.requests}  # fmt: skip


def run(sc, out_dir, progress=print, record=None):
    """Run a scenario; returns (truth array, supervisor log path, camera rig, wall seconds, the
    program's motion records). record (a dict) gets "safety": SafetyWatch.record() and "status":
    the supervisor's status at the end."""
    wall0 = time.perf_counter()
    robot = Robot(sc)
    clock, world, emu = robot.clock, robot.world, robot.emu
    now = robot.now
    down = sc["links"]["chassis_down"]

    def chassis_down():
        return any(a <= now() < b for a, b in down)

    ports = board_ports(robot, chassis_down)
    os.makedirs(out_dir, exist_ok=True)
    cfg = supervisor_config(sc, os.path.join(out_dir, "logs"))
    sup = Supervisor(cfg, clock=now, ports=ports, sockets=False)
    camera = CameraRig(sc, robot.rng, opponents=[Opponent(sc, o) for o in sc["opponents"]])
    robot.start()
    robot.every(1000, lambda dt: sup.pump(now()))
    watch = SafetyWatch(robot, sup)
    robot.every(1000, watch.tick)

    def request(req):
        try:
            return sup.handle(req, now())
        except ValueError as e:  # the supervisor's ApiError: what a client would get back
            return {"ok": False, "error": str(e)}

    def act(req):  # a request of a scenario event, recorded with its reply
        reply = request(req)
        watch.requests.append((now(), req, reply))
        return reply

    events.schedule(sc, clock, world, emu, camera, request=act, robot=robot)
    if sc.get("match"):
        clock.at(int(MATCH_ARM_S * 1e6), lambda: act({"op": "match", "action": "arm"}))

    sc["camera"]["blackouts"] = list(sc["camera"]["blackouts"])

    def blind(a):
        sc["camera"]["blackouts"].append([a, 1e9])
        return sc["camera"]["blackouts"][-1]

    prog = Program(sc, request, lambda: sup.motion.last, blind)
    robot.every(50000, lambda _dt: prog.step(now()))

    def shoot(_dt):
        t = now()
        if camera.due(t):
            for t_del, data in camera.capture(t, world):
                clock.at(int(t_del * 1e6), lambda data=data, t_del=t_del: sup.datagram(data, t_del))

    robot.every(camera.period_us(), shoot)  # the phone's own steady clock (period drift)
    total = duration(sc)
    blackouts = sc["imu"]["blackouts"]
    step_s = 0.25  # the program may end early (motion segments): look every quarter second
    t = 0.0
    while t < total and not prog.done(t):
        dt = min(step_s, total - t)
        for a, _b in blackouts:  # the IMU's INT line stays quiet: the driver resets it
            if t <= a < t + dt:
                clock.at(int(a * 1e6), emu.inject_stuck)
        clock.advance_us(int(dt * 1e6))
        t += dt
        if progress and (int(t) != int(t - dt) or t >= total):
            progress(
                "  lockstep %s: %4.1f / %.1f s simulated (%.1f s wall)"
                % (sc["name"], t, total, time.perf_counter() - wall0)
            )
    truth = world.truth_array()
    if sup.recorder is not None:  # ground truth as its own topic of the MCAP recording
        sup.recorder.truth(truth)
    if record is not None:
        record["status"] = sup.status_reply(now())
    sup.close()
    if record is not None:
        record["safety"] = watch.record()
    return truth, sup.log_path, camera, time.perf_counter() - wall0, prog.targets
