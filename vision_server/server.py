"""The vision server's loop: frames from a source in, signed robot poses out over UDP (laptop).

One Server per `python -m vision_server run`: each frame goes through the Locator, the poses it finds
are stamped (by the frame clock, or at arrival) and sent; a camera that cannot be this table stops the
run with the reason (exit 3), a calibration of another frame size with exit 2. A preview (MJPEG over
HTTP) and a report line every report_s seconds are optional.
"""

import sys
import time

import cv2

from vision_server import sanity
from vision_server.frameclock import FrameClock
from vision_server.lens import CalibrationError

EXIT_CALIBRATION = 2  # the calibration is not for this stream's frame size
EXIT_NOT_THIS_TABLE = 3  # never located, and what is seen cannot be this table


class Server:
    """source: a vision_server.sources source; loc: a Locator; sender: a PoseSender; preview: an
    MjpegServer or None; frame_clock: stamp poses with the fitted capture clock (else arrival)."""

    def __init__(self, source, loc, sender, field, calib, preview=None, frame_clock=True,
                 report_s=5.0, out=print):  # fmt: skip
        self.src, self.loc, self.sender = source, loc, sender
        self.field, self.calib, self.preview = field, calib, preview
        self.fclock = FrameClock() if frame_clock else None
        self.report_s, self.out = report_s, out
        self.frames = self.poses = self.bad_size = 0
        self.warned_weak = self.probed = False
        self.last_refused = self.last_status = None
        self.last_index = None  # the source's index of the newest frame stamped
        self.t_report = time.monotonic()

    def run(self, duration_s=None):
        """Serve until the source ends or duration_s (s) passes: the exit status (0 done)."""
        t_end = None if duration_s is None else time.monotonic() + duration_s
        try:
            while t_end is None or time.monotonic() < t_end:
                f = self.src.read(timeout=1.0)
                if f is None:
                    if getattr(self.src, "ended", False):
                        break
                    if self.src.status != self.last_status:
                        self.out("run: source: %s" % self.src.status, flush=True)
                        self.last_status = self.src.status
                    continue
                code = self.frame(f)
                if code:
                    return code
        finally:
            self.src.close()
            self.sender.close()
            if self.preview is not None:
                self.preview.close()
        return 0

    def frame(self, f):
        """One frame (sources.Frame): located, its poses sent; an exit status to stop, else None."""
        gray = cv2.cvtColor(f.image, cv2.COLOR_BGR2GRAY) if f.image.ndim == 3 else f.image
        loc = self.loc
        try:
            res = loc.process(gray, f.t)
        except CalibrationError as e:
            if loc.frames == 0:  # no frame of its size yet: the calibration is not for this stream
                print("run: error: %s" % e, file=sys.stderr, flush=True)
                return EXIT_CALIBRATION
            self.bad_size += 1
            if self.bad_size == 1 or self.bad_size % 100 == 0:
                self.out("run: frame skipped: %s" % e, flush=True)
            return None
        self.frames += 1
        problem = res.refused if loc.camera is None else None
        if loc.camera is None and problem is None and not self.probed and loc.counts["full"] >= 3:
            self.probed = True  # three full frames without a camera pose: the wrong dictionary?
            if len(res.table_markers) < 2:
                problem = res.refused = sanity.dictionary_problem(gray, self.field)
        if problem:  # never located, and what is seen cannot be this table: say why, stop
            self._publish(f, res)
            print("run: error: %s" % problem, file=sys.stderr, flush=True)
            return EXIT_NOT_THIS_TABLE
        if res.refused and res.refused != self.last_refused:
            self.out("run: %s (the last plausible pose is kept)" % res.refused, flush=True)
        self.last_refused = res.refused or self.last_refused
        if res.camera_updated and res.camera.weak and not self.warned_weak:
            self.out("run: camera pose WEAK (%s): poses are sent with the sigma it adds"
                     % "; ".join(res.camera.weak_reasons), flush=True)  # fmt: skip
        self.warned_weak = res.camera.weak if res.camera_updated else self.warned_weak
        # Frames that arrived since the last one stamped and were not (the source kept only the
        # newest while we were busy, or one of another size) count on the capture clock: known,
        # not a drop to find.
        skipped = 0 if self.last_index is None else max(0, f.index - self.last_index - 1)
        self.last_index = f.index
        t_stamp = self.fclock.arrive(f.t, skipped) if self.fclock is not None else f.t
        for p in res.robots:
            self.sender.send(p, t_stamp)
            self.poses += 1
        self._publish(f, res)
        self._report(res)
        return None

    def _publish(self, f, res):
        if self.preview is None:
            return
        from vision_server.preview import annotate

        fps = self.frames / max(time.monotonic() - self.t_report, 1e-3)
        img = annotate(f.image, res, self.field, self.calib, fps, res.ms)
        if self.fclock is not None:
            img = clock_text(img, self.fclock.text())
        self.preview.publish(img)

    def _report(self, res):
        now = time.monotonic()
        if now - self.t_report < self.report_s:
            return
        cam = res.camera
        if cam:
            camera = ("%.2f px reproj" % cam.reproj_px) + (
                ", WEAK: %s" % "; ".join(cam.weak_reasons) if cam.weak else "")  # fmt: skip
        else:
            camera = "NOT LOCATED (no table markers)"
        dt = now - self.t_report
        self.out("run: %.1f frames/s, %.1f poses/s, %.1f ms/frame, camera %s, source %s%s" % (
            self.frames / dt, self.poses / dt, res.ms, camera, self.src.status,
            "" if self.fclock is None else ", " + self.fclock.text()), flush=True)  # fmt: skip
        self.frames = self.poses = 0
        self.t_report = now


def clock_text(img, text):
    """The fitted frame clock's line at the preview's bottom left (img: BGR or grey, drawn in place)."""
    cv2.putText(img, text, (10, img.shape[0] - 12), cv2.FONT_HERSHEY_SIMPLEX, 0.6, (0, 255, 255), 2)
    return img
