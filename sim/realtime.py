"""Realtime mode: the parts as separate processes over real transports, on the wall clock (host).

world process        the firmware of both boards + the world + the BNO086 emulator, paced by the
                     wall clock; each board's UART on a pseudo-terminal; camera frames served as
                     MJPEG over HTTP on loopback, late by the scenario's glass-to-glass latency
vision server        `python -m vision_server run --source http://127.0.0.1:PORT/ ...`
network              a UDP relay here: delay, jitter and loss on the way to the supervisor
supervisor           `python -m pi.supervisor --config ...` on the two pseudo-terminals
robot program        this process, through the supervisor's API (pi.client)
"""

import json
import os
import signal
import socket
import subprocess
import sys
import threading
import time

import numpy as np

from pi.filters import registry
from pi.keygen import keygen
from sim.harness import free_port, supervisor_toml
from sim.lockstep import supervisor_config
from sim.scenario import Program, duration

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
FPS_MAX = 15.0  # Hz: realtime runs render at most this many camera frames per second
RESOLUTION = [1280, 720]  # px: realtime runs render at this size (a 2-core machine keeps up)


# ---- the world process ---------------------------------------------------------------------------
def world_main(args):
    """Run the boards and the world on the wall clock; print the ptys and the MJPEG port as JSON."""
    import cv2  # noqa: F401 - fail early if OpenCV is missing

    from sim import scenario as scmod
    from sim.camera import CameraRig
    from sim.opponents import Opponent
    from sim.rig import Robot
    from sim.transports import PtyPair
    from vision_server.preview import MjpegServer

    sc = scmod.load(args.scenario, seed=args.seed)
    sc["camera"].update(json.loads(args.camera_override or "{}"))
    robot = Robot(sc)
    clock, world, rng = robot.clock, robot.world, robot.rng
    chassis, lift = robot.chassis, robot.lift
    ptys = {"chassis": PtyPair(), "lift_imu": PtyPair()}
    uarts = {"chassis": chassis.uart, "lift_imu": lift.uart}
    # Opponents drive on the world's clock (from this process' start, a few seconds before ours).
    camera = CameraRig(sc, rng, opponents=[Opponent(sc, o) for o in sc["opponents"]])
    if sc["events"]:
        print(
            "sim realtime: events are played in lockstep mode only; ignored here", file=sys.stderr
        )
    mjpeg = MjpegServer(0)
    camera.calib.save(args.calib_out)
    print(
        json.dumps(
            {
                "chassis": ptys["chassis"].path,
                "lift_imu": ptys["lift_imu"].path,
                "mjpeg": mjpeg.port,
            }
        ),
        flush=True,
    )

    robot.start()
    pending = []  # (t_publish_s, frame) waiting out the glass-to-glass latency
    t0_mono = time.monotonic()  # wall time of simulated time 0 (s): the loop below paces to it

    def shoot(_dt):
        t = clock.now_us / 1e6
        if camera.due(t):
            x, y, th = world.marker_pose()
            img = camera.render(t, world)
            lat = (
                max(
                    0.0,
                    sc["camera"]["latency_ms"] + sc["camera"]["jitter_ms"] * rng.standard_normal(),
                )
                / 1000.0
            )
            pending.append((t + lat, img))
            camera.log.append((t + t0_mono, x, y, th, np.nan, np.nan, np.nan, None))

    robot.every(int(round(1e6 / sc["camera"]["fps"])), shoot)
    t_end = [t0_mono + args.duration]
    # SIGTERM: the robot program is done early (motion segments): stop and write the truth.
    signal.signal(signal.SIGTERM, lambda *_a: t_end.__setitem__(0, 0.0))
    while time.monotonic() < t_end[0]:
        target = int((time.monotonic() - t0_mono) * 1e6)
        while clock.now_us < target:
            clock.advance_us(min(1000, target - clock.now_us))
            for name, pty in ptys.items():
                data = pty.uart.read()
                if data:
                    uarts[name].sim_feed(data)
                out = uarts[name].sim_take()
                if out:
                    pty.uart.write(out)
        t_sim = clock.now_us / 1e6
        while pending and pending[0][0] <= t_sim:
            _tp, img = pending.pop(0)
            mjpeg.publish(img)
        time.sleep(0.0005)
    truth = world.truth_array()
    truth[:, 0] += t0_mono  # monotonic time, the supervisor's time base
    np.save(args.truth_out, truth)
    with open(args.truth_out + ".camera.json", "w") as f:
        json.dump([list(r[:4]) for r in camera.log], f)
    mjpeg.close()
    for p in ptys.values():
        p.close()
    return 0


# ---- the network between the vision server and the supervisor ----------------------------------------
class Relay:
    """UDP in on a loopback port, out to target after delay +- jitter, with loss (seeded)."""

    def __init__(self, target, delay_ms, jitter_ms, loss, seed):
        self.rx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.rx.bind(("127.0.0.1", 0))
        self.rx.settimeout(0.05)
        self.port = self.rx.getsockname()[1]
        self.tx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.target = target
        self.rng = np.random.default_rng(seed)
        self.delay, self.jitter, self.loss = delay_ms / 1000.0, jitter_ms / 1000.0, loss
        self.queue = []
        self.stop = False
        self.passed = self.dropped = 0
        self.thread = threading.Thread(target=self._run, daemon=True)
        self.thread.start()

    def _run(self):
        while not self.stop:
            # Wake for the next delivery, not only for the next arrival.
            wait = 0.05 if not self.queue else max(0.0005, self.queue[0][0] - time.monotonic())
            self.rx.settimeout(wait)
            try:
                data = self.rx.recv(4096)
                if self.rng.random() < self.loss:
                    self.dropped += 1
                else:
                    d = max(0.0, self.delay + self.jitter * self.rng.standard_normal())
                    self.queue.append((time.monotonic() + d, data))
                    self.queue.sort(key=lambda q: q[0])
            except TimeoutError:
                pass
            except OSError:
                return
            now = time.monotonic()
            while self.queue and self.queue[0][0] <= now:
                _t, data = self.queue.pop(0)
                self.tx.sendto(data, self.target)
                self.passed += 1

    def close(self):
        self.stop = True
        self.thread.join(2)
        self.rx.close()
        self.tx.close()


def _spawn(argv, env, merge_stderr=True, out=subprocess.PIPE, nice=0):
    """`python -m argv...` in the repository root, stdout to out (piped by default; None: ours; or
    an open file), stderr with it unless merge_stderr is False (then it goes to ours). Ctrl-C is
    ignored in the part (a program that sets its own SIGINT handler, the supervisor, still gets it):
    the caller ends the parts in order with SIGTERM."""
    return subprocess.Popen(
        [sys.executable, "-m"] + [str(a) for a in argv],
        stdout=out,
        stderr=subprocess.STDOUT if merge_stderr else None,
        text=True,
        cwd=ROOT,
        env=env,
        preexec_fn=lambda: (signal.signal(signal.SIGINT, signal.SIG_IGN), nice and os.nice(nice)),
    )


def _port_free(port):
    s = socket.socket()
    try:
        s.bind(("127.0.0.1", port))
        return True
    except OSError:
        return False
    finally:
        s.close()


class Stack:
    """The world, the network relay, the supervisor and the vision server of one realtime run, each
    its own process on real transports; the supervisor can be stopped and started again (as
    `systemctl stop` does on the robot) while the boards keep running."""

    def __init__(self, sc, out_dir, duration_s, api_port=None, live=False, supervisor=True,
                 camera=None, filter_overrides=None, supervisor_overrides=None,
                 vision_nice=0):  # fmt: skip
        """Start every part; duration_s: s of wall time the parts run for (None: until close());
        api_port: the supervisor's API port (None: any free one); camera: {"resolution": [w, h],
        "fps": Hz} for the rendered frames (default RESOLUTION, at most FPS_MAX); filter_overrides:
        [filter] settings over the scenario's; supervisor_overrides: [supervisor] settings over the
        run's; vision_nice: the vision server's niceness (a
        starved CPU then slows the camera, not the world's physics or the supervisor's loop)."""
        os.makedirs(out_dir, exist_ok=True)
        self.sc, self.out_dir, self.live = sc, out_dir, live
        self.filter_overrides = dict(filter_overrides or {})
        self.supervisor_overrides = dict(supervisor_overrides or {})
        self.env = dict(os.environ, PYTHONPATH=ROOT)
        self.duration_s = duration_s
        self.calib = os.path.join(out_dir, "sim_camera.toml")
        self.truth_path = os.path.join(out_dir, "truth.npy")
        self.cfg_path = os.path.join(out_dir, "supervisor.toml")
        self.sup = self.vis = self.relay = self._vis_out = None
        self.procs = []
        forever = 1e9  # s: "until stopped" for the parts' --duration
        cam_over = {"resolution": RESOLUTION, "fps": min(FPS_MAX, sc["camera"]["fps"])}
        cam_over = json.dumps(dict(cam_over, **(camera or {})))
        self.world = _spawn(["sim.realtime", "world", "--scenario", sc["path"], "--seed", sc["seed"],
                             "--duration", forever if duration_s is None else duration_s + 3.0,
                             "--calib-out", self.calib, "--truth-out", self.truth_path,
                             "--camera-override", cam_over], self.env, merge_stderr=False)  # fmt: skip
        self.procs.append(self.world)
        try:
            self.info = json.loads(self.world.stdout.readline())
            self._configure(api_port)
            if supervisor:
                self.start_supervisor()
            net, rb = sc["network"], sc["robot"]
            self.relay = Relay(("127.0.0.1", self.udp_port), net["delay_ms"], net["jitter_ms"],
                               net["loss"], sc["seed"])  # fmt: skip
            vis = ["vision_server", "run", "--source", "http://127.0.0.1:%d/" % self.info["mjpeg"],
                   "--calib", self.calib, "--field", "eurobot2025",
                   "--robot", "%d:%r" % (rb["marker_id"], float(rb["marker_height_mm"])),
                   "--send", "127.0.0.1:%d" % self.relay.port, "--key-file", self.key_path,
                   "--report-s", "5"]  # fmt: skip
            if duration_s is not None:
                vis += ["--duration", duration_s + 1.0]
            if duration_s is None:  # until closed: its reports to a file, not to an unread pipe
                self._vis_out = open(os.path.join(self.out_dir, "vision_server.out"), "w")
                self.vis = _spawn(vis, self.env, out=self._vis_out, nice=vision_nice)
            else:
                self.vis = _spawn(vis, self.env, nice=vision_nice)
            self.procs.append(self.vis)
        except BaseException:
            self.close()
            raise

    def _configure(self, api_port):
        """Write the supervisor's TOML (signed camera poses, the boards' ptys) and its key."""
        sc = self.sc
        self.udp_port = free_port()
        self.api_port = free_port() if api_port is None else api_port
        cfg = supervisor_config(sc, os.path.join(self.out_dir, "logs"))
        cfg[registry.section_of("ekf")].update(self.filter_overrides)
        sup_cfg = cfg["supervisor"]
        sup_cfg.pop("log_flush_s")  # the default: a realtime run flushes like the robot
        sup_cfg.pop("insecure_udp")  # separate processes sign their datagrams like on the robot
        self.key_path = os.path.join(self.out_dir, "camera.key")
        keygen(self.key_path, force=True)
        sup_cfg.update(chassis_port=self.info["chassis"], lift_port=self.info["lift_imu"],
                       udp_port=self.udp_port, api_port=self.api_port, reopen_s=0.2,
                       hmac_key_file=self.key_path)  # fmt: skip
        sup_cfg.update(self.supervisor_overrides)
        self.live_port = self.compat_port = None
        if self.live:  # the Foxglove live view and an MCAP recording
            self.live_port = 8765 if _port_free(8765) else free_port()
            self.compat_port = 8766 if _port_free(8766) else free_port()
            sup_cfg.update(live=1, live_port=self.live_port, live_compat_port=self.compat_port,
                           log_format="both")  # fmt: skip
        with open(self.cfg_path, "w") as f:
            f.write(supervisor_toml(cfg))

    def start_supervisor(self):
        """Start `python -m pi.supervisor` on the boards' ptys (its output to ours if the stack
        runs until closed, else piped)."""
        argv = ["pi.supervisor", "--config", self.cfg_path]
        if self.duration_s is not None:
            argv += ["--duration", self.duration_s + 2.0]
        out = subprocess.PIPE if self.duration_s is not None else None
        self.sup = _spawn(argv, self.env, out=out)
        self.procs.append(self.sup)

    def stop_supervisor(self, timeout_s=10.0):
        """SIGTERM to the supervisor; waits for it to close its ports and log."""
        if self.sup is None:
            return
        self.sup.send_signal(signal.SIGTERM)
        try:
            self.sup.wait(timeout_s)
        except subprocess.TimeoutExpired:
            self.sup.kill()
            self.sup.wait()
        self.procs.remove(self.sup)
        self.sup = None

    def client(self, tries=100):
        """A pi.client Client on the supervisor's API, once it listens."""
        from pi.client import Client

        for _ in range(tries):
            try:
                return Client("127.0.0.1", self.api_port)
            except OSError:
                if self.sup is not None and self.sup.poll() is not None:
                    break
                time.sleep(0.1)
        raise RuntimeError("the supervisor did not open its API on port %d" % self.api_port)

    def end(self, timeout_s=30.0):
        """SIGTERM to every part (the world writes its truth), then wait for each."""
        for p in self.procs:
            if p.poll() is None:
                p.send_signal(signal.SIGTERM)
        for p in self.procs:
            p.wait(timeout_s)

    def close(self):
        """Stop the relay and any part still running."""
        if self.relay is not None:
            self.relay.close()
            self.relay = None
        if self._vis_out is not None:
            self._vis_out.close()
            self._vis_out = None
        for p in self.procs:
            if p.poll() is None:
                p.terminate()
                try:
                    p.wait(5)
                except subprocess.TimeoutExpired:
                    p.kill()


def run(sc, out_dir, progress=print, live=False):
    """Run a scenario in realtime; live: the supervisor serves the Foxglove live view (port 8765 if
    free) and records MCAP.

    Returns (truth, supervisor log path, supervisor status, camera log, t_start, wall s, the
    program's motion records): truth and the log in monotonic time, t_start the monotonic time of
    the scenario's start (s).
    """
    from pi.client import ApiError

    wall0 = time.perf_counter()
    total = duration(sc)
    warm = 4.0  # s before the scenario starts: processes start, the camera finds the table
    stack = Stack(sc, out_dir, total + warm, live=live)
    try:
        if live:
            print("  live view: open ws://127.0.0.1:%d in Foxglove (layout: deploy/foxglove-"
                  "layout.json)" % stack.live_port, flush=True)  # fmt: skip
        client = stack.client()
        t_warm_end = time.monotonic() + warm
        while time.monotonic() < t_warm_end:
            client.request(op="stop")
            time.sleep(0.1)
        t_start = time.monotonic()
        next_report = 0.0

        def request(req):
            try:
                return client.request(**req)
            except ApiError as e:
                return {"ok": False, "error": str(e)}

        prog = Program(sc, request, lambda: client.status()["motion"]["last"])
        while True:
            t = time.monotonic() - t_start
            if t > total or prog.done(t):
                break
            prog.step(t)
            if progress and t >= next_report:
                pose = client.pose()
                progress(
                    "  realtime %s: %4.1f / %.1f s%s"
                    % (
                        sc["name"],
                        t,
                        total,
                        ""
                        if pose is None
                        else "  pose (%.0f, %.0f) mm" % (pose["x_mm"], pose["y_mm"]),
                    )
                )
                next_report += 2.0
            time.sleep(0.05)
        status = client.status()
        client.request(op="stop")
        client.close()
        if t <= total:  # ended early: the world writes its truth on SIGTERM, the supervisor closes
            stack.end()
        for p in stack.procs:
            p.wait(30)
        truth = np.load(stack.truth_path)
        cam_log = json.load(open(stack.truth_path + ".camera.json"))
        log_path = status["log"]
        return truth, log_path, status, cam_log, t_start, time.perf_counter() - wall0, prog.targets
    finally:
        stack.close()


def main(argv=None):
    import argparse

    ap = argparse.ArgumentParser(description="the world process of the realtime simulator")
    sub = ap.add_subparsers(dest="cmd", required=True)
    w = sub.add_parser("world")
    w.add_argument("--scenario", required=True)
    w.add_argument("--seed", type=int)
    w.add_argument("--duration", type=float, required=True)
    w.add_argument("--calib-out", required=True)
    w.add_argument("--truth-out", required=True)
    w.add_argument("--camera-override")
    args = ap.parse_args(argv)
    return world_main(args)


if __name__ == "__main__":
    sys.exit(main())
