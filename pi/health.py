"""What the supervisor tells the operator: a warning the moment an input degrades, a one-line
summary every health_s, and the same conditions in status replies (host).

Conditions (a name -> the text of the warning):
    imu_silent      no IMU sample for imu_lost_s (the robot is held, poses are imu_stale)
    imu_rate_low    fewer than imu_warn_hz IMU samples in the last second
    camera_silent   no accepted pose of our marker for camera_warn_s (nothing arrives)
    camera_late     poses arrive but too late for the fusion horizon (the numbers and the fix)
    <port>_down     the serial port of a board is closed (missing, unplugged, held by another process)
    <port>_silent   the port is open but the board has sent no valid frame for board_silent_s
    <port>_restarted  the board rebooted less than RESTART_SHOW_S ago
    <port>_foreign  a board speaks another protocol version (its data is refused)
    estop           the e-stop is latched (its cause follows); nothing moves until a release
    match_over      the match has ended: nothing moves until a new match is armed
    log_off         the event log could not be written (disk full, I/O error): not logging
"""

from pi import names

CHECK_S = 0.05  # s between two checks of the conditions
RESTART_SHOW_S = 10.0  # s a board restart stays a warning


class Health:
    """tick(sup, now) once per loop turn; .active: {condition: text} of what is wrong now."""

    def __init__(self, settings, now, out=print):
        self.s = settings
        self.out = out
        self.t0 = now
        self.active = {}
        self.imu_hz = None  # over the last whole second; None before the first
        self.camera_hz = None
        self._next_rate = now + 1.0
        self._next_summary = now + settings.health_s
        self._last = None  # counters at the last summary
        self._rate_base = None  # (t, imu count, own poses) one second ago
        self._next_check = now

    def _conditions(self, sup, now):
        s = self.s
        c = {}
        imu_age = sup.imu_age(now)
        if imu_age is None and now - self.t0 > s.imu_lost_s or (imu_age or 0.0) > s.imu_lost_s:
            c["imu_silent"] = "no IMU sample from the lift/IMU board for %s" % _age(
                imu_age, now - self.t0)  # fmt: skip
        elif self.imu_hz is not None and self.imu_hz < s.imu_warn_hz:
            c["imu_rate_low"] = "IMU rate %.0f Hz, below %.0f Hz" % (self.imu_hz, s.imu_warn_hz)
        cam_age = sup.camera_age(now)
        if (cam_age is None and now - self.t0 > s.camera_warn_s) or (
            cam_age or 0.0
        ) > s.camera_warn_s:
            c["camera_silent"] = "no camera pose of marker %d for %s" % (
                s.marker_id, _age(cam_age, now - self.t0))  # fmt: skip
        else:
            late = sup.camera_late(now) if hasattr(sup, "camera_late") else None
            if late:
                c["camera_late"] = late
        guard = getattr(sup, "guard", None)
        if guard is not None and guard.latched:
            c["estop"] = "e-stop latched: %s" % guard.cause
        elif guard is not None and guard.blocked():
            c["match_over"] = "the match is over: nothing moves until a new match is armed"
        for port in sup.ports():
            silent = port.silent(now)
            if not port.up:
                c[port.name + "_down"] = "%s link down (%s%s)" % (
                    port.name, port.path, ": " + port.held_by if port.held_by else "")  # fmt: skip
            elif silent is not None:
                c[port.name + "_silent"] = "%s board silent for %.1f s (port %s open)" % (
                    port.name, silent, port.path)  # fmt: skip
            elif port.link.peer_fault():
                c[port.name + "_foreign"] = "%s board refused: %s" % (
                    port.name, port.link.mismatch_text())  # fmt: skip
        latest = {name: (t, why) for t, name, why in getattr(sup, "restart_log", ())}
        for name, (t, why) in latest.items():
            if now - t < RESTART_SHOW_S:
                c[name + "_restarted"] = "%s board restarted %.1f s ago (%s)" % (name, now - t, why)
        off = getattr(sup.log, "failed", None) if getattr(sup, "log", None) is not None else None
        if off:
            c["log_off"] = "NOT LOGGING: %s" % off
        return c

    def tick(self, sup, now):
        """Check the conditions (every CHECK_S), warn on each change, print the summary when due."""
        if now < self._next_check:
            return
        self._next_check = now + CHECK_S
        if now >= self._next_rate:
            base = self._rate_base
            cur = (now, sup.counters["imu"], sup.counters["poses"])
            if base is not None and cur[0] > base[0]:
                self.imu_hz = (cur[1] - base[1]) / (cur[0] - base[0])
                self.camera_hz = (cur[2] - base[2]) / (cur[0] - base[0])
            self._rate_base = cur
            self._next_rate = now + 1.0
        c = self._conditions(sup, now)
        for name, text in c.items():
            if name not in self.active:
                self.out("supervisor: WARNING %s" % text, flush=True)
        for name in self.active:
            if name not in c:
                self.out("supervisor: recovered: %s" % name.replace("_", " "), flush=True)
        self.active = c
        if now >= self._next_summary:
            self._next_summary = now + self.s.health_s
            self.out(self.summary(sup, now), flush=True)

    def summary(self, sup, now):
        """One line: rates, camera age, rejections, faults, links, what is wrong."""
        rej = sum(sup.validator.rejected.values())
        cur = (now, sup.counters["imu"], sup.counters["poses"], rej, sup.counters["faults"])
        last = self._last or (self.t0, 0, 0, 0, 0)
        self._last = cur
        dt = max(cur[0] - last[0], 1e-9)
        cam_age = sup.camera_age(now)
        links = " ".join(
            "%s %s" % (p.name, "up" if p.up and not p.link.peer_fault() else "DOWN" if not p.up
                       else "FOREIGN") for p in sup.ports()
        )  # fmt: skip
        return (
            "supervisor: health imu %.0f Hz, camera %.1f Hz (age %s), rejected %d (+%d), "
            "faults %d (+%d), api errors %d, clients %d, links %s, %s"
            % ((cur[1] - last[1]) / dt, (cur[2] - last[2]) / dt,
               "none" if cam_age is None else "%.2f s" % cam_age, rej, rej - last[3], cur[4],
               cur[4] - last[4], sup.counters["api_errors"], len(sup.clients), links,
               "ok" if not self.active else "degraded: " + ", ".join(sorted(self.active)))
        ) + self._delay_text(sup) + self._safety_text(sup, now)  # fmt: skip

    @staticmethod
    def _safety_text(sup, now):
        g = getattr(sup, "guard", None)
        if g is None:
            return ""
        out = ", e-stop %s" % ("LATCHED (%s)" % g.cause if g.latched else "clear")
        left = g.time_left_s(now)
        if left is not None:
            out += ", match %s %.1f s left" % (names.match_state(g.match), left)
        return out

    @staticmethod
    def _delay_text(sup):
        d = sup.delay_status() if hasattr(sup, "delay_status") else {}
        if not d:
            return ""
        return ", camera delay %.0f ms +- %.0f (%s%s)" % (
            d["cam_delay_s"] * 1e3, d["cam_delay_sigma_s"] * 1e3,
            d.get("cam_delay_state", "learnt" if d["cam_delay_learning"] else "fixed"),
            "; config: [filter] " + d["cam_delay_config"] if d["cam_delay_learning"] else "")  # fmt: skip


def _age(age, since_start):
    return "%.1f s" % age if age is not None else "%.1f s (none since start)" % since_start
