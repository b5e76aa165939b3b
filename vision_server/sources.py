"""Frame sources: IP Webcam MJPEG, RTSP, a local camera, a video file, a folder of images (host).

A reader thread keeps only the newest frame (cv2.VideoCapture buffers, and a buffered frame is a
late frame); each frame carries the time it arrived. A lost stream is reopened with back-off and
reported; the server keeps running meanwhile.
"""

import glob
import os
import threading
import time

import cv2
import numpy as np

IMAGE_EXT = (".png", ".jpg", ".jpeg", ".bmp")


class SourceError(RuntimeError):
    """A source that cannot be opened at all (a folder without images, a missing file)."""


class Frame:
    def __init__(self, image, t_arrival, index):
        self.image = image
        self.t = t_arrival  # time.monotonic() when the frame arrived (s)
        self.index = index


def describe(spec):
    """What kind of source a spec names: 'url', 'camera', 'folder' or 'file'."""
    if "://" in spec:
        return "url"
    if spec.isdigit():
        return "camera"
    if os.path.isdir(spec):
        return "folder"
    return "file"


class FolderSource:
    """Images of a folder in name order, as fast as they are asked for (or at fps)."""

    def __init__(self, folder, fps=None, loop=False):
        self.paths = sorted(
            p for p in glob.glob(os.path.join(folder, "*")) if p.lower().endswith(IMAGE_EXT)
        )
        if not self.paths:
            raise SourceError("no images in folder %s" % folder)
        self.fps, self.loop = fps, loop
        self.i = 0
        self.errors = 0
        self.status = "ok"

    @property
    def ended(self):
        """Every image read once and no --loop: the source has nothing more."""
        return not self.loop and self.i >= len(self.paths)

    def read(self, timeout=1.0):
        while True:
            if self.i >= len(self.paths):
                if not self.loop:
                    return None
                self.i = 0
            path = self.paths[self.i]
            self.i += 1
            img = cv2.imread(path)
            if img is None:
                self.errors += 1
                self.status = "cannot decode %s" % os.path.basename(path)
                continue  # a corrupt file is reported and skipped
            if self.fps:
                time.sleep(1.0 / self.fps)
            return Frame(img, time.monotonic(), self.i - 1)

    def close(self):
        pass


class StreamSource:
    """A cv2.VideoCapture source read by a thread that keeps only the newest frame."""

    def __init__(self, spec, backoff=(0.5, 8.0), is_file=False):
        self.spec = int(spec) if spec.isdigit() else spec
        self.is_file = is_file
        if is_file and not os.path.exists(spec):
            raise SourceError("video file %s not found" % spec)
        self.backoff = backoff
        self._lock = threading.Condition()
        self._frame = None
        self._index = 0
        self._stop = False
        self.reopens = 0
        self.status = "opening"
        self.ended = False
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _open(self):
        cap = cv2.VideoCapture(self.spec)
        if cap.isOpened():
            cap.set(cv2.CAP_PROP_BUFFERSIZE, 1)
            return cap
        cap.release()
        return None

    def _run(self):
        delay = self.backoff[0]
        while not self._stop:
            cap = self._open()
            if cap is None:
                self.status = "cannot open %s; retrying in %.1f s" % (self.spec, delay)
                time.sleep(delay)
                delay = min(delay * 2, self.backoff[1])
                self.reopens += 1
                continue
            self.status = "ok"
            delay = self.backoff[0]
            while not self._stop:
                ok, img = cap.read()
                if not ok or img is None:
                    break
                with self._lock:
                    self._frame = Frame(img, time.monotonic(), self._index)
                    self._index += 1
                    self._lock.notify_all()
                if self.is_file:
                    time.sleep(0.001)
            cap.release()
            if self.is_file:
                self.ended = True
                with self._lock:
                    self._lock.notify_all()
                return
            if not self._stop:
                self.status = "stream lost; reopening"
                self.reopens += 1

    def read(self, timeout=1.0):
        """The newest frame not yet returned, waiting up to timeout; None if none came."""
        with self._lock:
            end = time.monotonic() + timeout
            while (self._frame is None) and not self.ended:
                left = end - time.monotonic()
                if left <= 0:
                    return None
                self._lock.wait(left)
            f, self._frame = self._frame, None
            return f

    def close(self):
        self._stop = True
        self._thread.join(2)


class MjpegSource:
    """An MJPEG stream over HTTP (the IP Webcam app's /video) read without FFmpeg: a thread parses
    the multipart stream and keeps only the newest JPEG, which is decoded only when it is asked for.
    FFmpeg's demuxer behind cv2.VideoCapture buffers frames (about 100 ms measured in the
    simulator's realtime mode); this reader does not."""

    def __init__(self, url, backoff=(0.5, 8.0), timeout=5.0):
        self.url = url
        self.backoff = backoff
        self.timeout = timeout
        self._lock = threading.Condition()
        self._jpeg = None
        self._t = 0.0
        self._index = 0
        self._stop = False
        self.reopens = 0
        self.bad_frames = 0
        self.status = "opening"
        self.ended = False
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _run(self):
        import urllib.request

        delay = self.backoff[0]
        while not self._stop:
            try:
                resp = urllib.request.urlopen(self.url, timeout=self.timeout)
                ctype = resp.headers.get("Content-Type", "")
                if "multipart" not in ctype or "boundary=" not in ctype:
                    raise OSError("not an MJPEG stream (Content-Type %r)" % ctype)
                boundary = ctype.split("boundary=", 1)[1].split(";")[0].strip().strip('"')
                self.status = "ok"
                delay = self.backoff[0]
                self._parts(resp, boundary.encode())
                if not self._stop:
                    self.status = "stream ended; reopening"
            except Exception as e:  # noqa: BLE001 - any network failure: report, back off, retry
                if self._stop:
                    return
                self.status = "cannot read %s (%s); retrying in %.1f s" % (self.url, e, delay)
                time.sleep(delay)
                delay = min(delay * 2, self.backoff[1])
            self.reopens += 1

    def _parts(self, resp, boundary):
        marker = b"--" + boundary.lstrip(b"-")
        while not self._stop:
            line = resp.readline()
            if not line:
                return
            if not line.strip().startswith(marker):
                continue
            length = None
            while True:  # part headers
                h = resp.readline()
                if not h or h in (b"\r\n", b"\n"):
                    break
                k, _, v = h.decode("latin-1").partition(":")
                if k.strip().lower() == "content-length":
                    length = int(v.strip())
            if length is None:
                data = b""
                while not data.endswith(b"\xff\xd9"):  # no length: read to the JPEG's end marker
                    chunk = resp.read(1)
                    if not chunk:
                        return
                    data += chunk
            else:
                data = resp.read(length)
            with self._lock:
                self._jpeg, self._t = data, time.monotonic()
                self._index += 1
                self._lock.notify_all()

    def read(self, timeout=1.0):
        """The newest frame not yet returned (decoded now), waiting up to timeout; None if none came."""
        with self._lock:
            end = time.monotonic() + timeout
            while self._jpeg is None:
                left = end - time.monotonic()
                if left <= 0:
                    return None
                self._lock.wait(left)
            data, t, index, self._jpeg = self._jpeg, self._t, self._index, None
        img = cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_COLOR)
        if img is None:
            self.bad_frames += 1  # a corrupt JPEG: counted, skipped
            return None
        return Frame(img, t, index)

    def close(self):
        self._stop = True
        self._thread.join(2)


def open_source(spec, fps=None, loop=False):
    kind = describe(spec)
    if kind == "folder":
        return FolderSource(spec, fps, loop)
    if spec.startswith(("http://", "https://")):
        return MjpegSource(spec)
    return StreamSource(spec, is_file=(kind == "file"))
