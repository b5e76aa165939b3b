"""Client of the supervisor's API: a Python class for robot programs and the operator's command line.

    python -m pi.client status                  links, boards, faults, camera and filter, in words
    python -m pi.client pose                    the pose now
    python -m pi.client watch [--hz 2]          live pose, rates, link health, camera age (Ctrl-C ends)
    python -m pi.client stop | estop
    python -m pi.client lift home | height MM | speed MM_S | stop
    python -m pi.client gripper open | close | angles LEFT_DEG RIGHT_DEG
    python -m pi.client velocity VX VY WZ [--for S] [--frame body|table]   mm/s, mm/s, rad/s

Every command takes --host, --port (or --config FILE: the supervisor's TOML, for api_host/api_port)
and --json (the raw reply). Exit 0: done; 1: the supervisor refused (the message says why);
2: no supervisor to talk to.

As a library:

from pi.client import Client
bot = Client()                      # 127.0.0.1:5006
bot.velocity(200, 0, 0)             # body frame, mm/s, mm/s, rad/s; renew within 0.5 s
bot.velocity(0, 150, 0, frame="table")
print(bot.pose())                   # {'x_mm': ..., 'y_mm': ..., 'theta_rad': ..., 'cov': ..., 'flags': ...}
for pose in bot.subscribe(50): ...  # pose updates at 50 Hz
bot.lift("height", 120); bot.gripper("close"); bot.estop()
bot.goto(1500, 1000, 1.57)          # table frame, mm, mm, rad; closed loop on the fused pose
print(bot.wait())                   # {'state': 'arrived', 'final_err_mm': 0.8, ...} or failed/cancelled
bot.path([{"x": 800, "y": 600, "theta": 0}, {"x": 1500, "y": 1000, "theta": 1.57, "v_max": 300}])
"""

import argparse
import json
import math
import socket
import sys
import time

from pi import names


class ApiError(RuntimeError):
    """The supervisor refused a request; the message says why."""


class Client:
    def __init__(self, host="127.0.0.1", port=5006, timeout=2.0):
        self.sock = socket.create_connection((host, port), timeout=timeout)
        self.sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)  # no Nagle stall
        self._buf = b""
        self._events = {}  # motion id -> its outcome event, kept from lines read in between

    def close(self):
        self.sock.close()

    def _line(self):
        while b"\n" not in self._buf:
            data = self.sock.recv(65536)
            if not data:
                raise ConnectionError("supervisor closed the connection")
            self._buf += data
        line, self._buf = self._buf.split(b"\n", 1)
        return json.loads(line)

    def request(self, **req):
        """Send one request; the reply dict, or ApiError if it says ok: false."""
        self.sock.sendall((json.dumps(req) + "\n").encode())
        while True:
            reply = self._line()
            if "event" in reply:
                self._note(reply)
                continue  # a motion event in between
            if "pose" in reply and req.get("op") != "pose" and "subscribed_hz" not in reply:
                continue  # a subscription update in between
            if not reply.get("ok"):
                raise ApiError(reply.get("error", "refused"))
            return reply

    def velocity(self, vx, vy, wz, frame="body"):
        return self.request(op="velocity", vx=vx, vy=vy, wz=wz, frame=frame)

    def stop(self):
        return self.request(op="stop")

    def estop(self):
        return self.request(op="estop")

    def lift(self, mode, value=0.0):
        return self.request(op="lift", mode=mode, value=value)

    def gripper(self, preset=None, left=None, right=None):
        if preset is not None:
            return self.request(op="gripper", preset=preset)
        return self.request(op="gripper", left=left, right=right)

    def pose(self):
        return self.request(op="pose")["pose"]

    def status(self):
        return self.request(op="status")

    def goto(self, x, y, theta, **limits):
        """Drive to (x mm, y mm, theta rad) on the table; limits: v_max, w_max, a_max, alpha_max,
        timeout. Returns the motion's id (the reply also holds profile_time_s)."""
        return self.request(op="goto", x=x, y=y, theta=theta, **limits)["id"]

    def path(self, waypoints, **limits):
        """Drive through waypoints [{"x", "y", "theta"[, "v_max"]}, ...] without stopping between."""
        return self.request(op="path", waypoints=list(waypoints), **limits)["id"]

    def cancel(self):
        return self.request(op="cancel")

    def _note(self, ev):
        if ev.get("event") == "motion" and ev.get("state") != "started":
            self._events[ev["id"]] = ev

    def wait(self, motion_id=None, timeout=60.0, poll_s=0.05):
        """Block until the motion (default: the latest) ends; its outcome dict (state 'arrived' with
        final_err_mm and final_yaw_err_rad, 'cancelled' or 'failed' with why). TimeoutError if not."""
        t_end = time.monotonic() + timeout
        while time.monotonic() < t_end:
            m = self.request(op="status")["motion"]
            last, active = m.get("last"), m.get("active")
            want = motion_id
            if want is None:
                want = active["id"] if active else (last["id"] if last else None)
            if want is None:
                raise ValueError("no motion to wait for")
            if want in self._events:
                return self._events.pop(want)
            if last is not None and last["id"] == want:
                return last
            if motion_id is None:
                motion_id = want
            time.sleep(poll_s)
        raise TimeoutError("motion %s still running after %.0f s" % (motion_id, timeout))

    def subscribe(self, hz=50.0):
        """Yield pose dicts as the supervisor pushes them."""
        self.request(op="subscribe", hz=hz)
        while True:
            reply = self._line()
            if "pose" in reply:
                yield reply["pose"]


# ---- the operator's command line ---------------------------------------------------------------
def _f(v, fmt="%.1f"):
    return "-" if v is None else fmt % v


def pose_line(pose):
    """One line: centre x, y (mm, table frame), yaw (deg), 1-sigma position and yaw, flags."""
    if not pose:
        return "pose: none yet (waiting for the IMU and a camera pose)"
    cov = pose.get("cov") or [[0.0] * 3] * 3
    sxy = math.sqrt(max(0.0, (cov[0][0] + cov[1][1]) / 2.0))
    sth = math.degrees(math.sqrt(max(0.0, cov[2][2])))
    fl = pose.get("flags") or {}
    degraded = (
        "DEGRADED: camera poses too late" if fl.get("camera_late") else "DEGRADED: no camera pose"
    )
    words = [w for k, w in (("degraded", degraded),
                            ("imu_blackout", "IMU BLACKOUT"), ("standstill", "standstill"))
             if fl.get(k)]  # fmt: skip
    if fl and not fl.get("initialized", True):
        words.insert(0, "NOT INITIALISED")
    return "pose: x %.1f mm, y %.1f mm, theta %.1f deg (1-sigma %.1f mm, %.2f deg)%s" % (
        pose["x_mm"], pose["y_mm"], math.degrees(pose["theta_rad"]), sxy, sth,
        ("  [" + ", ".join(words) + "]") if words else "")  # fmt: skip


def link_line(name, ln):
    """One board link's health in words."""
    if not ln.get("up"):
        return "%-9s DOWN (port not open; reopened %d times, lost %d times)" % (
            name, ln.get("opens", 0), ln.get("losses", 0))  # fmt: skip
    peer = "protocol ok" if ln.get("peer_ok") else "NO HEARTBEAT with our protocol"
    return "%-9s up, %s, %d bad frames, %d lost frames, port lost %d times" % (
        name, peer, ln.get("bad_frames", 0), ln.get("lost_frames", 0), ln.get("losses", 0))  # fmt: skip


def status_lines(st, pose=None):
    """The status reply (and a pose reply's pose) in words, one fact per line."""
    out = []
    flt = st.get("filter", {})
    out.append("supervisor: model %s, log %s" % (flt.get("model", "?"), st.get("log", "?")))
    out.append(pose_line(pose))
    out.append("links:")
    for name, ln in sorted(st.get("links", {}).items()):
        out.append("  " + link_line(name, ln))
    boards = st.get("boards", {})
    for key, text in sorted(boards.items()):
        if key.endswith("_protocol"):
            out.append("  %s: %s" % (key[: -len("_protocol")], text))
    ch = boards.get("chassis_status")
    if ch:
        out.append("chassis board: %s; wheel duties FL %+.2f FR %+.2f RL %+.2f RR %+.2f; last "
                   "command %d ms ago; faults: %s" % (
                       names.chassis_state(ch["state"]), ch["duty_fl"], ch["duty_fr"],
                       ch["duty_rl"], ch["duty_rr"], ch["cmd_age_ms"],
                       names.fault_mask(ch["faults"])))  # fmt: skip
    else:
        out.append("chassis board: no status received")
    li = boards.get("lift_status")
    if li:
        grip = (
            "limp"
            if li["servo_left"] < 0
            else "%.0f / %.0f deg" % (li["servo_left"], li["servo_right"])
        )
        out.append("lift/IMU board: lift %s, %s, height %.1f mm%s; gripper %s; faults: %s" % (
            "homed" if li["homed"] else "NOT HOMED", names.lift_mode(li["mode"]), li["height"],
            (", target %.1f mm" % li["target"]) if li["mode"] == 1 else "", grip,
            names.fault_mask(li["faults"])))  # fmt: skip
    else:
        out.append("lift/IMU board: no status received")
    imu = boards.get("imu_status")
    if imu:
        out.append("IMU: %d Hz measured on the board, %d samples here, %d dropped, %d sequence "
                   "gaps, %d resets" % (imu["rate_hz"], st.get("imu_samples", 0), imu["dropped"],
                                        imu["seq_gaps"], imu["resets"]))  # fmt: skip
    else:
        out.append("IMU: no status received (%d samples here)" % st.get("imu_samples", 0))
    cam = st.get("camera", {})
    rej = ", ".join("%d %s" % (n, names.reject(r)) for r, n in sorted(cam.get("rejected", {}).items())
                    if n)  # fmt: skip
    out.append("camera: %d poses accepted; rejected: %s; %d of other markers" % (
        cam.get("accepted", 0), rej or "none", cam.get("other_markers", 0)))  # fmt: skip
    out.append("filter: %d poses gated, %d re-initialisations, %d too old, %d bad inputs" % (
        flt.get("gated", 0), flt.get("reinits", 0), flt.get("too_old", 0),
        flt.get("bad_input", 0)))  # fmt: skip
    if "gate_nis" in flt:
        med = flt.get("recent_nis_median")
        out.append("gate: NIS <= %.0f (chi-square, 3 dof); %.1f %% of all poses gated, %.1f %% of the "
                   "last %d; their median NIS %s (2.4 when the filter's doubt is right); stamp "
                   "jitter %.0f ms" % (flt["gate_nis"], 100.0 * flt.get("gated_share", 0.0),
                   100.0 * flt.get("recent_gated_share", 0.0), flt.get("recent_poses", 0),
                   "-" if med is None else "%.2f" % med, 1e3 * flt.get("stamp_sigma_s", 0.0)))  # fmt: skip
    if "cam_delay_s" in flt:
        out.append("camera delay: %.0f ms +- %.0f (%s); to keep it: [filter] %s" % (
            1e3 * flt["cam_delay_s"], 1e3 * flt.get("cam_delay_sigma_s", 0.0),
            flt.get("cam_delay_state", "learnt" if flt.get("cam_delay_learning") else "fixed"),
            flt.get("cam_delay_config", "cam_delay = %.3f" % flt["cam_delay_s"])))  # fmt: skip
    warn = st.get("health", {}).get("warnings", {})
    if warn.get("camera_late"):
        out.append("camera: " + warn["camera_late"])
    faults = st.get("faults", [])
    if faults:
        out.append("faults (latest last):")
        for f in faults:
            _t, nd, code, detail = f[:4]
            out.append("  %s: %s (detail %d)" % (names.node(nd), names.fault(code), detail))
    else:
        out.append("faults: none")
    for mid, o in sorted(st.get("opponents", {}).items()):
        out.append("opponent marker %s at (%.0f, %.0f) mm" % (mid, o[1], o[2]))
    return out


class Watch:
    """Rates and camera age from successive status replies (client-side clock, s)."""

    def __init__(self):
        self.prev = None  # (t, imu samples, camera accepted)
        self.cam_t = None  # when the accepted count last rose
        self.t_first = None  # the first refresh

    def update(self, t, st, pose):
        """Lines for one refresh: pose, rates, camera age, links, faults."""
        imu_n = st.get("imu_samples", 0)
        cam_n = st.get("camera", {}).get("accepted", 0)
        imu_hz = cam_hz = None
        age = "-"
        if self.prev is not None and t > self.prev[0]:
            dt = t - self.prev[0]
            imu_hz, cam_hz = (imu_n - self.prev[1]) / dt, (cam_n - self.prev[2]) / dt
            if cam_n > self.prev[2]:
                self.cam_t = t
                age = "< %.2f s" % dt  # a pose came since the last refresh
            elif self.cam_t is not None:
                age = "%.1f s" % (t - self.cam_t)  # none since then: at least this long
            elif cam_n:
                age = "> %.1f s" % (t - self.t_first)  # none since watching began
            else:
                age = "no pose yet"
        if self.t_first is None:
            self.t_first = t
        self.prev = (t, imu_n, cam_n)
        given = st.get("camera", {}).get("age_s")  # the supervisor's own figure when it gives one
        if given is not None:
            age = "%.2f s" % given
        links = st.get("links", {})
        health = ", ".join("%s %s" % (n, ("up" if ln.get("up") and ln.get("peer_ok") else
                                          "up, no peer" if ln.get("up") else "DOWN") +
                                      ("" if not ln.get("bad_frames") else
                                       " (%d bad frames)" % ln["bad_frames"]))
                           for n, ln in sorted(links.items()))  # fmt: skip
        ch = st.get("boards", {}).get("chassis_status")
        faults = st.get("faults", [])
        return [
            pose_line(pose),
            "rates: IMU %s Hz, camera %s Hz; camera age %s; %d poses rejected, %d gated"
            % (
                _f(imu_hz, "%.0f"),
                _f(cam_hz),
                age,
                sum(st.get("camera", {}).get("rejected", {}).values()),
                st.get("filter", {}).get("gated", 0),
            ),  # fmt: skip
            "links: %s; chassis %s"
            % (health or "none", names.chassis_state(ch["state"]) if ch else "silent"),  # fmt: skip
            "last fault: %s"
            % (
                ("%s: %s" % (names.node(faults[-1][1]), names.fault(faults[-1][2])))
                if faults
                else "none"
            ),  # fmt: skip
        ]


def _connect(args):
    host, port = args.host, args.port
    if args.config:
        from pi.settings import load_toml, supervisor_settings

        s = supervisor_settings(load_toml(args.config).get("supervisor"))
        host, port = s.api_host, s.api_port
    return Client(host, port)


def _cmd(bot, args, out):
    c = args.cmd
    if c == "status":
        st = bot.status()
        pose = bot.pose()
        if args.json:
            out(json.dumps({"status": st, "pose": pose}, indent=1))
        else:
            for line in status_lines(st, pose):
                out(line)
    elif c == "pose":
        pose = bot.pose()
        out(json.dumps(pose) if args.json else pose_line(pose))
    elif c == "watch":
        w = Watch()
        tty = sys.stdout.isatty() and not args.plain
        n = 0
        while args.count is None or n < args.count:
            st, pose = bot.status(), bot.pose()
            lines = w.update(time.monotonic(), st, pose)
            if args.json:
                out(json.dumps({"t": time.monotonic(), "status": st, "pose": pose}))
            elif tty:
                out("\x1b[H\x1b[J" + "holonomic-loc watch (Ctrl-C ends)\n" + "\n".join(lines))
            else:
                out(" | ".join(lines))
            n += 1
            if args.count is None or n < args.count:
                time.sleep(1.0 / args.hz)
    elif c in ("stop", "estop"):
        reply = bot.stop() if c == "stop" else bot.estop()
        out(json.dumps(reply) if args.json else "%s: sent%s" % (
            c, ("; " + reply["note"]) if reply.get("note") else ""))  # fmt: skip
    elif c == "lift":
        if args.mode in ("height", "speed") and args.value is None:
            raise ApiError(
                "lift %s needs a value (%s)"
                % (args.mode, "mm" if args.mode == "height" else "mm/s")
            )
        bot.lift(args.mode, args.value or 0.0)
        out("lift %s%s: sent" % (args.mode, "" if args.value is None else " %g" % args.value))
    elif c == "gripper":
        if args.preset == "angles":
            if args.left is None or args.right is None:
                raise ApiError("gripper angles needs LEFT_DEG and RIGHT_DEG")
            bot.gripper(left=args.left, right=args.right)
        else:
            bot.gripper(args.preset)
        out("gripper %s: sent" % args.preset)
    elif c == "velocity":
        t_end = time.monotonic() + args.for_s
        while True:  # renewed at 10 Hz: the supervisor lets a velocity lapse after cmd_timeout_s
            bot.velocity(args.vx, args.vy, args.wz, frame=args.frame)
            if time.monotonic() >= t_end:
                break
            time.sleep(0.1)
        bot.stop()
        out("velocity (%g, %g, %g) %s frame for %.1f s, then stop: sent" % (
            args.vx, args.vy, args.wz, args.frame, args.for_s))  # fmt: skip
    return 0


def main(argv=None, out=print):
    ap = argparse.ArgumentParser(
        prog="python -m pi.client",
        description=__doc__.split("\n\nAs a library")[0],
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    ap.add_argument(
        "--host", default="127.0.0.1", help="supervisor API host (default: %(default)s)"
    )
    ap.add_argument(
        "--port", type=int, default=5006, help="supervisor API port (default: %(default)s)"
    )
    ap.add_argument(
        "--config", help="read api_host/api_port from this supervisor TOML (default: none)"
    )
    ap.add_argument("--json", action="store_true", help="print the raw reply (default: words)")
    sub = ap.add_subparsers(dest="cmd", required=True, metavar="COMMAND")
    sub.add_parser("status", help="links, boards, faults, camera and filter, in words")
    sub.add_parser("pose", help="the pose now")
    w = sub.add_parser("watch", help="live pose, rates, link health, camera age")
    w.add_argument(
        "--hz", type=float, default=2.0, help="refreshes per second (default: %(default)s)"
    )
    w.add_argument(
        "--count", type=int, help="stop after this many refreshes (default: until Ctrl-C)"
    )
    w.add_argument("--plain", action="store_true", help="one line per refresh even on a terminal")
    sub.add_parser("stop", help="zero velocity")
    sub.add_parser("estop", help="immediate stop, latched on the board until a zero velocity")
    lf = sub.add_parser("lift", help="lift command")
    lf.add_argument("mode", choices=("home", "height", "speed", "stop"), help="what the lift does")
    lf.add_argument("value", type=float, nargs="?", help="mm (height) or mm/s (speed)")
    g = sub.add_parser("gripper", help="gripper servos")
    g.add_argument("preset", choices=("open", "close", "angles"), help="a preset or the angles")
    g.add_argument("left", type=float, nargs="?", help="deg, with angles")
    g.add_argument("right", type=float, nargs="?", help="deg, with angles")
    v = sub.add_parser("velocity", help="drive for a while, then stop")
    v.add_argument("vx", type=float, help="mm/s")
    v.add_argument("vy", type=float, help="mm/s")
    v.add_argument("wz", type=float, help="rad/s, counter-clockwise")
    v.add_argument("--for", dest="for_s", type=float, default=1.0, help="s (default: %(default)s)")
    v.add_argument(
        "--frame", choices=("body", "table"), default="body", help="(default: %(default)s)"
    )
    args = ap.parse_args(argv)
    if args.cmd == "watch" and not 0.1 <= args.hz <= 50:
        ap.error("--hz must be within 0.1 to 50")
    try:
        bot = _connect(args)
    except OSError as e:
        print("client: no supervisor at the API address (%s): is it running? "
              "(systemctl status holonomic-loc; journalctl -u holonomic-loc)" % (e.strerror or e),
              file=sys.stderr)  # fmt: skip
        return 2
    except ValueError as e:  # a bad --config
        print("client: %s" % e, file=sys.stderr)
        return 2
    try:
        return _cmd(bot, args, out)
    except ApiError as e:
        print("client: refused: %s" % e, file=sys.stderr)
        return 1
    except (ConnectionError, OSError) as e:
        print("client: lost the supervisor: %s" % e, file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        return 0
    finally:
        bot.close()


if __name__ == "__main__":
    sys.exit(main())
