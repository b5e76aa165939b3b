"""A sandbox robot: the whole stack in realtime with no scenario program, for trying commands (host).

    python -m sim sandbox [--scenario sandbox] [--seed N] [--api-port 5006] [--live] [--out DIR]
    make sandbox [ARGS="--live"]

The real firmware of both boards on simulated hardware (pseudo-terminals for their UARTs), the
simulated camera through the real vision server (signed UDP), and the real supervisor, exactly as
`python -m sim run --mode realtime` starts them, but nothing drives the robot: `pi.client`,
`tools.check`, teleop or a robot program of your own do. Runs until Ctrl-C (or `quit`).

Typed into the sandbox's terminal (a line each), as on the robot's shell:
    stop     stop the supervisor (`sudo systemctl stop holonomic-loc`): the boards' ports are free
             for `python -m tools.check`
    start    start it again (`sudo systemctl start holonomic-loc`)
    quit     end the sandbox (as Ctrl-C)
"""

import argparse
import math
import os
import signal
import sys
import threading
import time

from sim import scenario
from sim.realtime import Stack, _port_free

DEFAULT_SCENARIO = os.path.join(os.path.dirname(os.path.abspath(__file__)), "sandbox.json")
API_PORT = 5006  # the supervisor's default api_port: pi.client finds it with no --port
POSE_WAIT_S = 60.0  # s the sandbox waits for its first fused pose before it gives up
# The sandbox renders its camera on the same CPU as everything else: smaller, slower frames than a
# realtime run; a fusion horizon and a pose age limit with room for a loaded laptop's processing
# time (a pose the supervisor would refuse as stale at 0.4 s old can still be fused; one older
# than the horizon is counted "too old" by the filter, whose status names the setting to raise);
# and 3 s without a camera pose before the pose is degraded (a busy laptop starves the vision
# server for a while).
CAMERA = {"resolution": [960, 540], "fps": 10.0}
FILTER = {"horizon_margin": 0.5, "cam_timeout": 3.0}  # s, s
SUPERVISOR = {"max_pose_age_ms": 1200.0}  # ms
# A busy laptop slows the camera first, not the world's physics or the supervisor; 5, not more: at
# 10 the scheduler's weights leave it about a tenth of a core beside a CPU-bound neighbour (a
# build, a test run) at niceness 0.
VISION_NICE = 5


def _link(target, path):
    """A symbolic link path -> target, replacing an old one."""
    try:
        os.unlink(path)
    except FileNotFoundError:
        pass
    os.symlink(target, path)


def banner(stack, out_dir):
    """What to type in another terminal, with this sandbox's addresses (lines of text)."""
    port = stack.api_port
    at = "" if port == API_PORT else " --port %d" % port
    cli = ".venv/bin/python -m pi.client" + at
    lines = [
        "sandbox: a simulated robot at (%.0f, %.0f) mm, heading %.0f deg, is up"
        % (stack.sc["start"]["x"], stack.sc["start"]["y"], stack.sc["start"]["theta_deg"]),
        "  robot API      127.0.0.1:%d (JSON lines over TCP)" % port,
        "  config         %s (for --config)" % stack.cfg_path,
        "  board ports    %s, %s"
        % (
            os.path.join(out_dir, "chassis.tty"),
            os.path.join(out_dir, "lift_imu.tty"),
        ),  # fmt: skip
        "  event logs     %s" % os.path.join(out_dir, "logs"),
    ]
    if stack.live_port:
        lines.append("  live view      ws://127.0.0.1:%d (Foxglove: Open connection; layout "
                     "deploy/foxglove-layout.json); ws://127.0.0.1:%d for viewers speaking "
                     "foxglove.websocket.v1 (Lichtblick <= 1.21)"
                     % (stack.live_port, stack.compat_port))  # fmt: skip
    lines += [
        "try, in another terminal:",
        "  %s status" % cli,
        "  %s watch" % cli,
        "  %s velocity 200 0 0 --for 1" % cli,
        "  %s goto 1500 1000 90 --wait" % cli,
        "  %s teleop" % cli,
        "type `stop` here to free the boards' ports for "
        "`.venv/bin/python -m tools.check --board chassis --port %s --yes`, `start` to start the "
        "supervisor again, `quit` or Ctrl-C to end" % os.path.join(out_dir, "chassis.tty"),
    ]
    return lines


def wait_ready(stack, client, out_dir):
    """Wait until the supervisor has a fused pose and hears the chassis board (True), or say why
    not after POSE_WAIT_S (False)."""
    t_wait = time.monotonic() + POSE_WAIT_S
    while True:
        st = client.status()
        heard = (st["links"].get("chassis") or {}).get("heard_age_s")
        if client.pose() is not None and heard is not None and heard < 0.5:
            return True
        if time.monotonic() > t_wait or stack.world.poll() is not None:
            print("sandbox: no fused pose after %.0f s: see the supervisor's warnings above and %s"
                  % (POSE_WAIT_S, os.path.join(out_dir, "vision_server.out")),
                  file=sys.stderr)  # fmt: skip
            return False
        time.sleep(0.2)


def _status_line(client):
    """One line: the fused pose and the health warnings, from the supervisor's API."""
    pose = client.pose()
    health = client.status()["health"]
    where = (
        "pose (%.0f, %.0f) mm, %.0f deg"
        % (pose["x_mm"], pose["y_mm"], math.degrees(pose["theta_rad"]))
        if pose
        else "no pose yet"
    )
    warn = ", ".join(sorted(health["warnings"])) or "no warnings"
    return "%s; %s" % (where, warn)


def main(argv=None):
    ap = argparse.ArgumentParser(
        prog="python -m sim sandbox",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    ap.add_argument("--scenario", default=DEFAULT_SCENARIO,
                    help="the world: start pose, camera, network, opponents (its segments are not "
                    "played; default: an empty table)")  # fmt: skip
    ap.add_argument("--seed", type=int, help="the world's seed (default: the scenario's)")
    ap.add_argument("--api-port", type=int, default=API_PORT,
                    help="the supervisor's API port (default: %(default)s, where pi.client looks; "
                    "0: any free port)")  # fmt: skip
    ap.add_argument("--live", action="store_true",
                    help="serve the Foxglove live view (needs the foxglove-sdk package)")  # fmt: skip
    ap.add_argument("--out", default=os.path.join("out", "sandbox"),
                    help="its config, logs and port links (default: %(default)s)")  # fmt: skip
    ap.add_argument("--status-s", type=float, default=10.0,
                    help="s between status lines here (0: none; default: %(default)s)")  # fmt: skip
    ap.add_argument("--duration", type=float,
                    help="end after this many seconds (default: run until Ctrl-C)")  # fmt: skip
    args = ap.parse_args(argv)
    try:
        sc = scenario.load(args.scenario, seed=args.seed)
    except (OSError, scenario.ScenarioError) as e:
        print("sandbox: %s" % e, file=sys.stderr)
        return 2
    port = args.api_port
    if port and not _port_free(port):
        print("sandbox: port %d is taken (another sandbox or a supervisor?): stop it, or give "
              "--api-port 0 for any free port" % port, file=sys.stderr)  # fmt: skip
        return 2
    out_dir = os.path.abspath(args.out)
    stop = threading.Event()
    signal.signal(signal.SIGTERM, lambda *_a: stop.set())
    print("sandbox: starting the boards, the vision server and the supervisor ...", flush=True)
    stack = Stack(sc, out_dir, None, api_port=port or None, live=args.live, camera=CAMERA,
                  filter_overrides=FILTER, supervisor_overrides=SUPERVISOR,
                  vision_nice=VISION_NICE)  # fmt: skip
    try:
        _link(stack.info["chassis"], os.path.join(out_dir, "chassis.tty"))
        _link(stack.info["lift_imu"], os.path.join(out_dir, "lift_imu.tty"))
        client = stack.client()
        print("sandbox: waiting for the first fused pose (the camera finds the table) ...",
              flush=True)  # fmt: skip
        if not wait_ready(stack, client, out_dir):
            return 1
        print("\n".join(banner(stack, out_dir)), flush=True)
        threading.Thread(target=_commands, args=(stack, stop), daemon=True).start()
        t_end = None if args.duration is None else time.monotonic() + args.duration
        next_status = time.monotonic() + (args.status_s or 1e18)
        while not stop.is_set() and (t_end is None or time.monotonic() < t_end):
            if stack.world.poll() is not None:
                print("sandbox: the world process ended (exit %s)" % stack.world.returncode,
                      file=sys.stderr)  # fmt: skip
                return 1
            if args.status_s and time.monotonic() >= next_status:
                next_status += args.status_s
                if stack.sup is not None:
                    try:
                        client = client or stack.client(tries=20)
                        print("sandbox: " + _status_line(client), flush=True)
                    except (OSError, RuntimeError, ValueError):
                        client = None
            stop.wait(0.2)
    except KeyboardInterrupt:
        pass
    finally:
        print("sandbox: ending", flush=True)
        stack.end()
        stack.close()
    return 0


def _commands(stack, stop):
    """Read `stop`, `start`, `quit` lines from stdin (EOF: keep running without commands)."""
    for line in sys.stdin:
        word = line.strip().lower()
        if word == "stop":
            if stack.sup is None:
                print("sandbox: the supervisor is not running", flush=True)
                continue
            stack.stop_supervisor()
            print("sandbox: supervisor stopped; the boards' ports are free (`start` to start it "
                  "again)", flush=True)  # fmt: skip
        elif word == "start":
            if stack.sup is not None:
                print("sandbox: the supervisor is running", flush=True)
                continue
            stack.start_supervisor()
            c = stack.client()
            ready = wait_ready(stack, c, stack.out_dir)
            c.close()
            print("sandbox: supervisor started%s; API on 127.0.0.1:%d"
                  % ("" if ready else " (no pose yet)", stack.api_port), flush=True)  # fmt: skip
        elif word in ("quit", "exit", "q"):
            stop.set()
            return
        elif word:
            print("sandbox: %r: type stop, start or quit" % word, flush=True)


if __name__ == "__main__":
    sys.exit(main())
