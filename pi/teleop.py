"""Keyboard driving for bring-up (python -m pi.client teleop): keys step a body twist, renewed at 10 Hz.

    w / s   forward / back      (+x / -x body, mm/s)        arrow up / down do the same
    a / d   left / right        (+y / -y body, mm/s)        arrow left / right do the same
    j / l   turn left / right   (counter-clockwise / clockwise, rad/s)
    space   stop (every axis to zero); k does the same
    q       stop and quit; so do Ctrl-C, Ctrl-D, the end of the input and a lost terminal

Each press adds one step to its axis (clamped to the maximum), so the robot keeps the last speed
without a key held (terminals repeat keys late and unevenly). Every exit sends a stop; if this
process dies without one, the supervisor lets the velocity lapse after cmd_timeout_s. Velocities are
not blocked by opponents; the supervisor's footprint check is shown on the status line.
"""

import math
import os
import select
import signal
import sys
import time

from pi.robot import ApiError

RENEW_S = 0.1  # the velocity is sent again this often (the supervisor's cmd_timeout_s is 0.5 s)
AXIS_KEYS = {"w": (0, 1), "s": (0, -1), "a": (1, 1), "d": (1, -1), "j": (2, 1), "l": (2, -1),
             "\x1b[A": (0, 1), "\x1b[B": (0, -1), "\x1b[D": (1, 1), "\x1b[C": (1, -1)}  # fmt: skip
STOP_KEYS = (" ", "k")
QUIT_KEYS = ("q", "Q", "\x03", "\x04")  # q, Ctrl-C and Ctrl-D (cbreak mode passes them as keys)
HELP = ("teleop: w/s forward/back, a/d left/right, j/l turn, space stop, q quit "
        "(arrows move too); every exit stops")  # fmt: skip


class _Hangup(Exception):
    """The terminal went away (SIGHUP) or the process was asked to end (SIGTERM)."""


def keys(text):
    """The keys in text: single characters and the arrows' escape sequences."""
    out, i = [], 0
    while i < len(text):
        if text.startswith("\x1b[", i) and i + 2 < len(text):
            out.append(text[i : i + 3])
            i += 3
        else:
            out.append(text[i])
            i += 1
    return out


class Keys:
    """The twist the keys have asked for: step (mm/s), turn_step (rad/s), clamped to v_max and w_max."""

    def __init__(self, step, turn_step, v_max, w_max):
        self.step, self.turn_step, self.v_max, self.w_max = step, turn_step, v_max, w_max
        self.count = [0, 0, 0]  # steps asked per axis
        self.twist = [0.0, 0.0, 0.0]

    def press(self, key):
        """'quit', 'stop', 'move' or None (not a key of ours)."""
        if key in QUIT_KEYS or key in STOP_KEYS:
            self.count, self.twist = [0, 0, 0], [0.0, 0.0, 0.0]
            return "quit" if key in QUIT_KEYS else "stop"
        if key in AXIS_KEYS:
            axis, sign = AXIS_KEYS[key]
            step, top = (self.turn_step, self.w_max) if axis == 2 else (self.step, self.v_max)
            n = math.ceil(top / step - 1e-9)  # the last step may be short: it ends at the maximum
            self.count[axis] = max(-n, min(n, self.count[axis] + sign))
            self.twist[axis] = max(-top, min(top, self.count[axis] * step))
            return "move"
        return None


def run(bot, args, out=print, fd=None, write=None):
    """Drive from the keyboard until a quit key, the end of the input or a lost terminal; a stop is
    sent on every way out. fd: the input (default stdin); write: the terminal output. Returns 0."""
    fd = sys.stdin.fileno() if fd is None else fd
    raw_write = write or (lambda text: (sys.stdout.write(text), sys.stdout.flush()))

    def write(text):
        try:
            raw_write(text)
        except OSError:  # EIO: the terminal is gone
            raise _Hangup() from None

    tty_in = os.isatty(fd)
    saved = None
    if tty_in:
        import termios
        import tty

        saved = termios.tcgetattr(fd)
        tty.setcbreak(fd)  # keys as they are pressed, no echo; Ctrl-C still interrupts

    def hangup(*_):
        raise _Hangup()

    old = {sig: signal.signal(sig, hangup) for sig in (signal.SIGHUP, signal.SIGTERM)}
    k = Keys(args.step, args.turn_step, args.max, args.max_turn)
    why = "quit"
    try:
        write(HELP + "\n")
        next_send = 0.0
        while True:
            ready, _w, _x = select.select([fd], [], [], RENEW_S / 2)
            changed = False
            if ready:
                try:
                    data = os.read(fd, 64)
                except OSError:  # EIO: the terminal is gone
                    data = b""
                if not data:
                    why = "end of input"
                    break
                acts = [k.press(key) for key in keys(data.decode("utf-8", "ignore"))]
                if "quit" in acts:
                    why = "quit"
                    break
                changed = any(acts)
            now = time.monotonic()
            if changed or (now >= next_send and any(k.twist)):
                next_send = now + RENEW_S
                line = _send(bot, k.twist, args.frame)
                text = "vx %+5.0f  vy %+5.0f mm/s  wz %+5.2f rad/s  %s" % (*k.twist, line)
                write(("\r" + text + "\x1b[K") if tty_in else (text + "\n") if changed else "")
    except KeyboardInterrupt:
        why = "Ctrl-C"
    except _Hangup:
        why = "terminal lost or asked to end"
    finally:
        for sig in old:  # a second hangup must not cut the stop short
            signal.signal(sig, signal.SIG_IGN)
        stopped = _stop(bot)
        if saved is not None:
            import termios

            try:
                termios.tcsetattr(fd, termios.TCSADRAIN, saved)
            except termios.error:
                pass  # the terminal is gone
        for sig, h in old.items():
            signal.signal(sig, h)
    try:
        write(("\n" if tty_in else "") + "teleop: %s: %s\n" % (why, stopped))
    except _Hangup:
        pass
    return 0


def _send(bot, twist, frame):
    """Send the twist (a stop when it is zero); the status line's words."""
    try:
        if not any(twist):
            bot.stop()
            return "stopped"
        reply = bot.velocity(twist[0], twist[1], twist[2], frame=frame)
    except ApiError as e:
        return "REFUSED: %s" % e
    warn = (reply.get("clearance") or {}).get("warning")
    return ("WARNING: %s" % warn) if warn else "sent"


def _stop(bot):
    try:
        bot.stop()
        return "stop sent"
    except (ApiError, OSError, ConnectionError) as e:
        return "stop NOT sent (%s): the supervisor lets the last velocity lapse" % e
