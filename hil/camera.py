"""Camera frames beside MAVLink: an MJPEG-over-HTTP server (the simulated camera) and an OpenCV
capture with arrival time stamps (the bridge's side, for any source VideoCapture can open)."""

from __future__ import annotations

import logging
import socket
import threading
import time
from dataclasses import dataclass

import cv2
import numpy as np

log = logging.getLogger(__name__)
BOUNDARY = b"stepnavframe"


class MjpegServer:
    """Serves the newest frame to every client as multipart/x-mixed-replace JPEG parts.

    That is what IP cameras deliver, and OpenCV's FFmpeg backend opens it by URL. Each part
    carries an ``X-Timestamp`` header (the capture time) for clients that read raw parts.
    """

    def __init__(self, host: str = "127.0.0.1", port: int = 0, quality: int = 90):
        if not 1 <= int(quality) <= 100:
            raise ValueError(f"quality must be in [1, 100], got {quality!r}")
        self.quality = int(quality)
        self._sock = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        self._sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        self._sock.bind((host, int(port)))
        self._sock.listen(8)
        self.host, self.port = self._sock.getsockname()[:2]
        self._cond = threading.Condition()
        self._part: bytes | None = None
        self._seq = 0
        self._closed = False
        threading.Thread(target=self._accept, name="mjpeg-accept", daemon=True).start()

    @property
    def url(self) -> str:
        return f"http://{self.host}:{self.port}/stream.mjpg"

    def publish(self, rgb: np.ndarray, stamp: float) -> None:
        ok, jpeg = cv2.imencode(".jpg", cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR),
                                [cv2.IMWRITE_JPEG_QUALITY, self.quality])
        if not ok:
            log.warning("JPEG encoding failed; frame dropped")
            return
        data = jpeg.tobytes()
        head = (b"--" + BOUNDARY + b"\r\nContent-Type: image/jpeg\r\n"
                + f"Content-Length: {len(data)}\r\nX-Timestamp: {stamp:.6f}\r\n\r\n".encode())
        with self._cond:
            self._part = head + data + b"\r\n"
            self._seq += 1
            self._cond.notify_all()

    def _accept(self) -> None:
        while not self._closed:
            try:
                conn, _ = self._sock.accept()
            except OSError:
                return
            threading.Thread(target=self._serve, args=(conn,), name="mjpeg-client", daemon=True).start()

    def _serve(self, conn: socket.socket) -> None:
        try:
            conn.settimeout(5.0)
            request = b""
            while b"\r\n\r\n" not in request and len(request) < 8192:
                chunk = conn.recv(1024)
                if not chunk:
                    return
                request += chunk
            conn.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
            conn.sendall(b"HTTP/1.0 200 OK\r\nCache-Control: no-cache\r\nConnection: close\r\n"
                         b"Content-Type: multipart/x-mixed-replace; boundary=" + BOUNDARY + b"\r\n\r\n")
            seen = 0
            while not self._closed:
                with self._cond:
                    self._cond.wait_for(lambda: self._seq != seen or self._closed, timeout=1.0)
                    if self._closed:
                        return
                    if self._seq == seen:
                        continue
                    seen, part = self._seq, self._part
                conn.sendall(part)
        except OSError:
            pass  # the client went away
        finally:
            conn.close()

    def close(self) -> None:
        self._closed = True
        with self._cond:
            self._cond.notify_all()
        self._sock.close()


@dataclass(frozen=True)
class CameraConfig:
    """How the bridge reads its camera.

    ``source`` is anything ``cv2.VideoCapture`` opens: a device index ("0"), a file, an HTTP/RTSP
    URL or a GStreamer pipeline. ``width``/``height`` are the policy's input size (frames are
    resized to it; 0 keeps the camera's size). ``latency`` is the camera's own capture-to-delivery
    delay, known from its data sheet or measured, subtracted from arrival times.
    """

    source: str
    width: int = 96
    height: int = 96
    latency: float = 0.0  # s
    open_timeout: float = 10.0  # s

    def __post_init__(self) -> None:
        if not isinstance(self.source, str) or not self.source:
            raise ValueError(f"source must be a non-empty string, got {self.source!r}")
        for name in ("width", "height"):
            v = getattr(self, name)
            if not isinstance(v, int) or not (v == 0 or 8 <= v <= 4096):
                raise ValueError(f"{name} must be 0 or an integer in [8, 4096], got {v!r}")
        if not (np.isfinite(self.latency) and self.latency >= 0):
            raise ValueError(f"latency must be a non-negative number of seconds, got {self.latency!r}")
        if not (np.isfinite(self.open_timeout) and self.open_timeout > 0):
            raise ValueError(f"open_timeout must be positive, got {self.open_timeout!r}")


class FrameSource:
    """Reads frames on its own thread so the newest one is always at hand, never a stale buffer.

    Stamps are ``time.monotonic()`` at arrival minus the configured camera latency; frames come
    out as H x W x 3 uint8 RGB at the configured size.
    """

    def __init__(self, config: CameraConfig):
        self.config = config
        source: int | str = int(config.source) if config.source.isdigit() else config.source
        self._cap = cv2.VideoCapture(source)
        if not self._cap.isOpened():
            raise ValueError(f"camera source {config.source!r} could not be opened by OpenCV")
        self._lock = threading.Lock()
        self._frame: np.ndarray | None = None
        self._stamp = float("nan")
        self.count = 0
        self._arrivals: list[float] = []
        self._running = True
        self._thread = threading.Thread(target=self._read, name="camera", daemon=True)
        self._thread.start()

    def _read(self) -> None:
        try:
            self._read_frames()
        finally:
            self._cap.release()  # here, never from another thread while read() may be running

    def _read_frames(self) -> None:
        c = self.config
        while self._running:
            ok, bgr = self._cap.read()
            now = time.monotonic()
            if not ok:
                time.sleep(0.01)  # a dropped stream: keep the last frame, its age tells the rest
                continue
            rgb = cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB)
            if c.width and c.height and rgb.shape[:2] != (c.height, c.width):
                rgb = cv2.resize(rgb, (c.width, c.height), interpolation=cv2.INTER_AREA)
            with self._lock:
                self._frame, self._stamp = rgb, now - c.latency
                self.count += 1
                self._arrivals.append(now)
                del self._arrivals[:-64]

    def latest(self) -> tuple[np.ndarray | None, float]:
        """(frame, stamp) of the newest frame; (None, nan) before the first."""
        with self._lock:
            return self._frame, self._stamp

    def wait_first(self, timeout: float | None = None) -> None:
        deadline = time.monotonic() + (self.config.open_timeout if timeout is None else timeout)
        while self.latest()[0] is None:
            if time.monotonic() > deadline:
                raise TimeoutError(f"no frame from camera {self.config.source!r} "
                                   f"within {self.config.open_timeout} s")
            time.sleep(0.01)

    def rate(self) -> float:
        """Frames per second over the recent arrivals (nan with fewer than two)."""
        with self._lock:
            a = list(self._arrivals)
        return (len(a) - 1) / (a[-1] - a[0]) if len(a) > 1 and a[-1] > a[0] else float("nan")

    def close(self) -> None:
        """Stop reading; a read blocked on a silent source finishes (and releases) on its own."""
        self._running = False
        self._thread.join(timeout=2.0)
