"""Seeing it: annotated frames, in a window or as an MJPEG stream a browser can open (host).

Headless (opencv-python-headless has no windows): `--preview-port 8090`, then open
http://127.0.0.1:8090/ ; /shot.jpg gives one frame.
"""

import http.server
import textwrap
import threading

import cv2
import numpy as np

from vision_server import geometry as G


def annotate(img, res, field, calib, fps=0.0, latency_ms=0.0):
    """A BGR copy of img with markers, the reprojected table outline and robot poses drawn."""
    out = img.copy() if img.ndim == 3 else cv2.cvtColor(img, cv2.COLOR_GRAY2BGR)
    cam = res.camera
    if cam is not None:
        tx, ty = field.size_mm
        edge = np.array(
            [
                [x, y, 0.0]
                for x, y in [(tx * s, 0) for s in np.linspace(0, 1, 30)]
                + [(tx, ty * s) for s in np.linspace(0, 1, 20)]
                + [(tx * (1 - s), ty) for s in np.linspace(0, 1, 30)]
                + [(0, ty * (1 - s)) for s in np.linspace(0, 1, 20)]
            ]
        )
        pix = calib.project(edge, cam.rvec, cam.tvec)
        cv2.polylines(out, [pix.astype(np.int32)], True, (0, 200, 255), 2)
        for m in field.markers.values():
            c = calib.project(G.marker_corners(m.x, m.y, m.size, m.yaw), cam.rvec, cam.tvec)
            cv2.polylines(out, [c.astype(np.int32)], True, (0, 255, 0), 2)
        for p in res.robots:
            r = field.robot(p.id)
            c = calib.project(np.array([[p.x, p.y, r.height]]), cam.rvec, cam.tvec)[0]
            tip = calib.project(
                np.array([[p.x + 120 * np.cos(p.theta), p.y + 120 * np.sin(p.theta), r.height]]),
                cam.rvec,
                cam.tvec,
            )[0]
            color = (255, 80, 0) if p.ours else (0, 0, 255)
            cv2.circle(out, tuple(int(v) for v in c), 8, color, 2)
            cv2.arrowedLine(out, tuple(int(v) for v in c), tuple(int(v) for v in tip), color, 2)
            cv2.putText(
                out,
                "%d: %.0f, %.0f mm  %.0f deg" % (p.id, p.x, p.y, np.degrees(p.theta)),
                (int(c[0]) + 12, int(c[1]) - 12),
                cv2.FONT_HERSHEY_SIMPLEX,
                0.6,
                color,
                2,
            )
    status = "%.1f fps  %.1f ms  camera %s" % (
        fps,
        latency_ms,
        "reproj %.2f px (%d markers), sigma %s mm%s"
        % (
            cam.reproj_px,
            cam.n_markers,
            "/".join("%.0f" % v for v in cam.sigma_mm),
            "  WEAK: " + cam.weak_reasons[0] if cam.weak else "",
        )
        if cam
        else "NOT LOCATED",
    )
    cv2.putText(out, status, (12, 28), cv2.FONT_HERSHEY_SIMPLEX, 0.8, (0, 0, 0), 4)
    cv2.putText(out, status, (12, 28), cv2.FONT_HERSHEY_SIMPLEX, 0.8, (255, 255, 255), 2)
    problem = getattr(res, "refused", None)
    if problem:  # the refusal's cause, in red, wrapped to the frame's width
        lines = textwrap.wrap(problem, max(20, out.shape[1] // 13))  # characters a line at 0.7
        for k, line in enumerate(lines[:6]):
            y = 60 + 26 * k
            cv2.putText(out, line, (12, y), cv2.FONT_HERSHEY_SIMPLEX, 0.7, (0, 0, 0), 4)
            cv2.putText(out, line, (12, y), cv2.FONT_HERSHEY_SIMPLEX, 0.7, (0, 0, 255), 2)
    return out


class MjpegServer:
    """Serves the latest annotated frame as MJPEG on http://HOST:PORT/ (and /shot.jpg)."""

    def __init__(self, port, host="127.0.0.1", quality=75):
        self._jpeg = None
        self._cond = threading.Condition()
        self.quality = quality
        server = self

        class Handler(http.server.BaseHTTPRequestHandler):
            def log_message(self, *a):
                pass

            def do_GET(self):
                if self.path.startswith("/shot.jpg"):
                    data = server.latest(2.0)
                    if data is None:
                        self.send_error(503, "no frame yet")
                        return
                    self.send_response(200)
                    self.send_header("Content-Type", "image/jpeg")
                    self.send_header("Content-Length", str(len(data)))
                    self.end_headers()
                    self.wfile.write(data)
                    return
                self.send_response(200)
                self.send_header("Content-Type", "multipart/x-mixed-replace; boundary=frame")
                self.end_headers()
                try:
                    while True:
                        data = server.latest(2.0, newer=True)
                        if data is None:
                            continue
                        self.wfile.write(
                            b"--frame\r\nContent-Type: image/jpeg\r\nContent-Length: %d\r\n\r\n"
                            % len(data)
                            + data
                            + b"\r\n"
                        )
                except (BrokenPipeError, ConnectionResetError):
                    return

        self.httpd = http.server.ThreadingHTTPServer((host, port), Handler)
        self.httpd.daemon_threads = True
        self.port = self.httpd.server_address[1]
        self._thread = threading.Thread(target=self.httpd.serve_forever, daemon=True)
        self._thread.start()

    def publish(self, bgr):
        ok, buf = cv2.imencode(".jpg", bgr, [cv2.IMWRITE_JPEG_QUALITY, self.quality])
        if ok:
            with self._cond:
                self._jpeg = buf.tobytes()
                self._cond.notify_all()

    def latest(self, timeout, newer=False):
        with self._cond:
            if newer or self._jpeg is None:
                self._cond.wait(timeout)
            return self._jpeg

    def close(self):
        self.httpd.shutdown()
        self.httpd.server_close()
