"""The supervisor's e-stop latch and the match, kept beside the boards' own (host).

The rule: an e-stop holds until a person releases it. The supervisor latches on the API's estop,
on a board that reports a latch (its e-stop input, the match's end, or a latch it kept while this
supervisor restarted) and on the end of the match; while latched it sends ESTOP to both boards at
cmd_hz instead of velocities (a board that restarted is latched again within one period), refuses
every request that would move anything with an error that says why, and ends the latch only on the
release op, only while the robot stands and no board's e-stop input is pressed. Once the match has
ended nothing moves until a new match is armed, released or not.

The match clock lives on the boards (portable/safety.py): the board with the cord starts it, the
supervisor relays the start to the other board (MATCH_START with the elapsed time; also to a board
that restarted during the match), and each board ends it on its own clock, so the match ends on
time even if the Pi hangs.
"""

from pi import names
from pi.api import ApiError
from protocol import schema

RELEASE_S = 1.0  # s after a release in which boards still reporting their latch get it again
STATUS_STALE_S = 1.0  # s: a board's safety_status older than this is not trusted for a relay
_ORDER = (schema.MATCH_IDLE, schema.MATCH_ARMED, schema.MATCH_RUNNING, schema.MATCH_ENDED)


class Guard:
    """tick(sup, now) at cmd_hz; on_status(board, values dict, now) for each safety_status."""

    def __init__(self, match_s):
        self.match_s = match_s
        self.code = schema.LATCH_NONE  # LATCH_* of the latch held, LATCH_NONE if none
        self.cause = None  # words
        self.since = None  # s, supervisor clock
        self.boards = {}  # board name -> (arrival s, safety_status dict)
        self.match = schema.MATCH_IDLE
        self.match_end_t = None  # s, when the supervisor learnt the match ended
        self.events = []  # {"event": "estop" | "match", ...} for the clients, oldest first
        self._release_until = -1.0

    # ---- state -------------------------------------------------------------------------------
    @property
    def latched(self):
        return self.code != schema.LATCH_NONE

    def blocked(self):
        """Why nothing may move now (words), or None."""
        if self.latched:
            return "e-stop latched (%s): release it with `python -m pi.client release` once the " \
                   "robot stands" % self.cause  # fmt: skip
        if self.match == schema.MATCH_ENDED:
            return "the match is over: nothing moves until a new match is armed " \
                   "(`python -m pi.client match arm`)"  # fmt: skip
        return None

    def check(self, what):
        """ApiError naming what was refused and why, while nothing may move."""
        why = self.blocked()
        if why is not None:
            raise ApiError("%s refused: %s" % (what, why))

    def trip(self, now, code, cause):
        """Latch (the first cause is kept until a release)."""
        if self.latched:
            return
        self.code, self.cause, self.since = code or schema.LATCH_PI, cause, now
        self.events.append({"event": "estop", "state": "latched", "cause": cause, "t": now})
        print("supervisor: E-STOP latched: %s" % cause, flush=True)

    def _source(self):
        """(board name, arrival, status) of the board with the most advanced match, or None."""
        best = None
        for name, (t, d) in self.boards.items():
            if d["match"] in _ORDER and (
                best is None or _ORDER.index(d["match"]) > _ORDER.index(best[2]["match"])
            ):
                best = (name, t, d)  # fmt: skip
        return best

    def time_left_s(self, now):
        """Seconds of match left (board clock, carried forward to now), None when none is armed."""
        src = self._source()
        if src is None or src[2]["match"] == schema.MATCH_IDLE:
            return None
        _name, t, d = src
        dur = d["duration_ms"] / 1000.0
        if d["match"] == schema.MATCH_ARMED:
            return dur
        if d["match"] == schema.MATCH_ENDED:
            return 0.0
        return max(0.0, dur - d["elapsed_ms"] / 1000.0 - (now - t))

    def status(self, now):
        """The latch and the match, for status and pose replies."""
        src = self._source()
        return {
            "latched": self.latched,
            "cause": self.cause,
            "cause_code": self.code,
            "since_s": None if self.since is None else now - self.since,
            "blocked": self.blocked(),
            "match": {"state": names.match_state(self.match), "time_left_s": self.time_left_s(now),
                      "match_s": self.match_s,
                      "clock_board": None if src is None else src[0]},
            "boards": {n: {"latch": names.latch(d["latch"]), "match": names.match_state(d["match"]),
                           "elapsed_s": d["elapsed_ms"] / 1000.0,
                           "cord": names.input_state(d["cord"]),
                           "estop_input": names.input_state(d["estop_in"]), "age_s": now - t}
                       for n, (t, d) in self.boards.items()},
        }  # fmt: skip

    # ---- the boards ----------------------------------------------------------------------------
    def on_status(self, board, d, now):
        """A board's safety_status (dict) arrived at now (s)."""
        self.boards[board] = (now, d)
        pressed = d["estop_in"] == schema.INPUT_ON
        if d["latch"] != schema.LATCH_NONE and (now >= self._release_until or pressed):
            self.trip(now, d["latch"], "%s board: %s" % (board, names.latch(d["latch"])))
        src = self._source()
        state = src[2]["match"] if src is not None else schema.MATCH_IDLE
        if state != self.match:
            self.match = state
            if state == schema.MATCH_ENDED:
                self.match_end_t = now
                self.trip(now, schema.LATCH_MATCH_END, "the match ended")
            ev = {"event": "match", "state": names.match_state(state), "t": now,
                  "time_left_s": self.time_left_s(now)}  # fmt: skip
            self.events.append(ev)
            print("supervisor: match %s" % ev["state"], flush=True)

    def forget(self, board):
        """The board's link went down: its last report no longer stands."""
        self.boards.pop(board, None)

    def tick(self, sup, now):
        """Hold the boards latched, repeat a fresh release, relay the match's start."""
        for p in sup.ports():
            if not p.up:
                self.forget(p.name)
        ports = [p for p in sup.ports() if sup.usable(p) is None]
        if self.latched:
            code = self.code if self.code in (schema.LATCH_PI, schema.LATCH_MATCH_END) else \
                schema.LATCH_OTHER_BOARD  # fmt: skip
            for p in ports:
                p.link.send(schema.ESTOP, (code,))
        elif now < self._release_until:
            for p in ports:
                st = self.boards.get(p.name)
                if st is not None and st[1]["latch"] != schema.LATCH_NONE and \
                        st[1]["estop_in"] != schema.INPUT_ON:  # fmt: skip
                    p.link.send(schema.ESTOP_RELEASE, (st[1]["latch"],))
        src = self._source()
        if (
            src is not None
            and src[2]["match"] == schema.MATCH_RUNNING
            and now - src[1] < STATUS_STALE_S
        ):
            _name, t, d = src
            elapsed = int(d["elapsed_ms"] + (now - t) * 1000.0)
            for p in ports:
                st = self.boards.get(p.name)
                if st is not None and st[1]["match"] in (schema.MATCH_IDLE, schema.MATCH_ARMED):
                    p.link.send(schema.MATCH, (schema.MATCH_START, d["duration_ms"], elapsed))

    # ---- operator's requests --------------------------------------------------------------------
    def release(self, sup, now):
        """The release op: ends the latch while the robot stands; ApiError saying why not."""
        pressed = [n for n, (_t, d) in self.boards.items() if d["estop_in"] == schema.INPUT_ON]
        if pressed:
            raise ApiError("release refused: the e-stop button of the %s board is pressed: "
                           "release the button first" % " and ".join(sorted(pressed)))  # fmt: skip
        why = sup.moving()
        if why:
            raise ApiError("release refused: the robot is not standing (%s)" % why)
        was = self.cause
        self.code, self.cause, self.since = schema.LATCH_NONE, None, None
        self._release_until = now + RELEASE_S
        sent = []
        for p in sup.ports():
            if sup.usable(p) is None:
                p.link.send(schema.ESTOP_RELEASE, (schema.LATCH_PI,))
                sent.append(p.name)
        reply = {"ok": True, "released": was, "sent_to": sent}
        notes = []
        if was is None:
            notes.append("nothing was latched")
        missing = [p.name for p in sup.ports() if p.name not in sent]
        if missing:
            notes.append("%s not reachable: it keeps its latch until released again once its "
                         "link is back" % " and ".join(missing))  # fmt: skip
        if self.match == schema.MATCH_ENDED:
            notes.append("the match is over: nothing moves until a new match is armed")
        if notes:
            reply["note"] = "; ".join(notes)
        if was is not None:
            self.events.append({"event": "estop", "state": "released", "cause": was, "t": now})
            print("supervisor: e-stop released (was: %s)" % was, flush=True)
        return reply

    def match_op(self, sup, req, now):
        """The match op: action arm | disarm | status."""
        action = req.get("action", "status")
        if action == "status":
            return {"ok": True, **self.status(now)["match"], "latched": self.latched}
        if action not in ("arm", "disarm"):
            raise ApiError("action must be one of arm, disarm, status")
        corded = [n for n, (_t, d) in self.boards.items() if d["cord"] != schema.INPUT_NONE]
        if not corded:
            raise ApiError("no start cord is wired: set cord_pin in a board's settings "
                           "(docs/bring-up.md); without it there is no match")  # fmt: skip
        if self.match == schema.MATCH_RUNNING:
            raise ApiError("the match is running: it cannot be %s" % (
                "re-armed" if action == "arm" else "disarmed"))  # fmt: skip
        if action == "disarm" and self.match != schema.MATCH_ARMED:
            raise ApiError("nothing to disarm: the match is %s" % names.match_state(self.match))
        down = [p.name for p in sup.ports() if sup.usable(p) is not None]
        if down:
            raise ApiError("%s link down: a match needs both boards" % " and ".join(down))
        cmd = schema.MATCH_ARM if action == "arm" else schema.MATCH_DISARM
        ms = int(round(self.match_s * 1000))
        for p in sup.ports():
            p.link.send(schema.MATCH, (cmd, ms, 0))
        reply = {"ok": True, "action": action, "match_s": self.match_s, "cord_on": corded}
        if action == "arm" and self.latched:
            reply["note"] = "e-stop still latched (%s): release it before the start" % self.cause
        return reply
