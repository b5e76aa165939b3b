"""A board's safety latch, its e-stop and start-cord inputs and the match clock, no I/O (MicroPython;
host tests and the simulator too).

Both boards run one Safety each. The latch is set by an ESTOP message, by the board's own e-stop
input or by the end of the match, and is ended only by ESTOP_RELEASE (refused while the e-stop input
is pressed): no command, zero or not, and no silence ends it. The match clock lives on the board, so
the match ends on time even if the Pi hangs: armed by MATCH_ARM, started by the cord (pulled after
it was seen in place) or by MATCH_START (the Pi relays the other board's start, also to a board that
restarted during the match), ended after
duration_ms of this board's time. A board that restarts has no latch but starts timed out (nothing
moves before a command), and the Pi, which holds its own latch, latches it again at once.
"""

from protocol import schema

IDLE = schema.MATCH_IDLE
ARMED = schema.MATCH_ARMED
RUNNING = schema.MATCH_RUNNING
ENDED = schema.MATCH_ENDED


class Input:
    """A debounced switch: read() gives the pin level; on is True once it read active_level for
    debounce_ms (and False again once it read the other level as long)."""

    def __init__(self, read, active_level, debounce_ms):
        self._read = read
        self._active = active_level
        self._debounce = debounce_ms
        self._ms = 0.0
        self.on = read() == active_level  # the level at boot counts at once

    def update(self, dt_ms):
        """Read the pin; returns on."""
        raw = self._read() == self._active
        if raw == self.on:
            self._ms = 0.0
        else:
            self._ms += dt_ms
            if self._ms >= self._debounce:
                self.on = raw
                self._ms = 0.0
        return self.on


def _state(inp):
    if inp is None:
        return schema.INPUT_NONE
    return schema.INPUT_ON if inp.on else schema.INPUT_OFF


class Safety:
    """estop_in, cord: Input or None (not wired). blocked() is True while nothing may move."""

    def __init__(self, estop_in=None, cord=None):
        self.estop_in = estop_in
        self.cord = cord
        self.latch = schema.LATCH_NONE
        self.match = IDLE
        self.elapsed_ms = 0.0
        self.duration_ms = 0
        self.refused = 0  # safety messages refused (release while pressed, arm while running...)
        self.changed = True  # a change the board reports at once (safety_status)
        self._cord_seen_in = False  # armed: the cord must be seen in place before its pull counts
        self._inputs = (_state(cord), _state(estop_in))
        if estop_in is not None and estop_in.on:
            self.trip(schema.LATCH_PIN)  # pressed at boot

    def blocked(self):
        """True while every actuator must stay still (latched, or the match is over)."""
        return self.latch != schema.LATCH_NONE or self.match == ENDED

    def trip(self, cause):
        """Latch (the first cause is kept until a release)."""
        if self.latch == schema.LATCH_NONE:
            self.latch = cause or schema.LATCH_PI
            self.changed = True

    def release(self):
        """End the latch; False (refused) while the e-stop input is pressed."""
        if self.estop_in is not None and self.estop_in.on:
            self.refused += 1
            return False
        if self.latch != schema.LATCH_NONE:
            self.latch = schema.LATCH_NONE
            self.changed = True
        return True

    def handle(self, msg_id, values, peer_ok):
        """Apply an ESTOP, ESTOP_RELEASE or MATCH message; False if msg_id is none of them. An
        ESTOP is honoured from any peer; a release or a match command only from ours (peer_ok)."""
        if msg_id == schema.ESTOP:
            self.trip(values[0])
        elif msg_id != schema.ESTOP_RELEASE and msg_id != schema.MATCH:
            return False
        elif not peer_ok:
            self.refused += 1
        elif msg_id == schema.ESTOP_RELEASE:
            self.release()
        else:
            self.command(values[0], values[1], values[2])
        return True

    def command(self, cmd, duration_ms, elapsed_ms):
        """A MATCH message; False (refused) if it does not fit the state."""
        if cmd == schema.MATCH_ARM and self.match != RUNNING and duration_ms > 0:
            self.match, self.duration_ms, self.elapsed_ms = ARMED, duration_ms, 0.0
            self._cord_seen_in = self.cord is not None and not self.cord.on
        elif cmd == schema.MATCH_DISARM and self.match == ARMED:
            self.match = IDLE
        elif cmd == schema.MATCH_START and self.match in (IDLE, ARMED) and duration_ms > 0:
            # IDLE too: a board that restarted during the match takes it up again from the Pi
            self.match, self.duration_ms, self.elapsed_ms = RUNNING, duration_ms, float(elapsed_ms)
        else:
            self.refused += 1
            return False
        self.changed = True
        return True

    def update(self, dt_ms):
        """Advance dt_ms: read the inputs, run the match clock, latch on the e-stop input or the end."""
        if self.estop_in is not None and self.estop_in.update(dt_ms):
            self.trip(schema.LATCH_PIN)
        started = False
        if self.cord is not None:
            pulled = self.cord.update(dt_ms)
            if self.match == ARMED:
                if not pulled:
                    self._cord_seen_in = True
                elif self._cord_seen_in:
                    self.match, self.elapsed_ms, self.changed, started = RUNNING, 0.0, True, True
        if self.match == RUNNING and not started:
            self.elapsed_ms += dt_ms
            if self.elapsed_ms >= self.duration_ms:
                self.match, self.changed = ENDED, True
                self.trip(schema.LATCH_MATCH_END)
        inputs = (_state(self.cord), _state(self.estop_in))
        if inputs != self._inputs:
            self._inputs = inputs
            self.changed = True

    def status(self):
        """The SAFETY_STATUS values."""
        return (self.latch, self.match, min(int(self.elapsed_ms), 0xFFFFFFFF), self.duration_ms,
                _state(self.cord), _state(self.estop_in))  # fmt: skip


def build_inputs(machine, s):
    """(estop Input or None, cord Input or None) on machine's pins from the board's settings."""
    pin = machine.Pin
    pulls = {"up": pin.PULL_UP, "down": pin.PULL_DOWN, "none": None}
    out = []
    for name in ("estop", "cord"):
        n = getattr(s, name + "_pin")
        if n < 0:
            out.append(None)
            continue
        p = pin(n, pin.IN, pulls[getattr(s, name + "_pull")])
        out.append(Input(p.value, getattr(s, name + "_active"), getattr(s, name + "_debounce_ms")))
    return out[0], out[1]
