"""Camera frames beside MAVLink: an MJPEG-over-HTTP server (the simulated camera) and an OpenCV
capture with arrival time stamps (the bridge's side, for any source VideoCapture can open)."""

from __future__ import annotations

import atexit
import json
import logging
import socket
import threading
import time
import weakref
from dataclasses import dataclass

import cv2
import numpy as np

log = logging.getLogger(__name__)
BOUNDARY = b"stepnavframe"
# the server's streams, each at its own path (any other path is the colour camera)
CHANNELS = ("color", "lossless", "depth", "agents")
# the URL schemes of network streams, which FFmpeg reads with timeouts (FrameSource)
NETWORK_SCHEMES = ("http", "https", "rtsp", "rtsps", "rtmp", "tcp", "udp", "srt")


class MjpegServer:
    """Serves the newest frame to every client as multipart/x-mixed-replace parts.

    ``/stream.mjpg`` (any path but ``/depth`` and ``/agents``) is the colour camera as JPEG
    parts: what IP cameras deliver, and OpenCV's FFmpeg backend opens it by URL. ``/depth`` is
    the depth image aligned to it (the same camera, size and instant) as 16-bit PNG parts in
    millimetres, what RGB-D drivers publish; ``DepthSource`` reads it. ``/lossless`` is the
    colour camera as PNG parts, the frames exactly as rendered, for a rehearsal that must see
    what the simulation in process sees (``LosslessFrameSource`` reads it). ``/agents`` is the
    simulator's privileged one, its moving agents as JSON parts, for the expert of ``hil
    eval``. Each part carries an ``X-Timestamp`` header, the capture time (``time.time()``).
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
        self._parts: dict[str, tuple[bytes | None, int]] = {c: (None, 0) for c in CHANNELS}
        self._readers = {c: 0 for c in CHANNELS}
        self._closed = False
        threading.Thread(target=self._accept, name="mjpeg-accept", daemon=True).start()

    @property
    def url(self) -> str:
        return f"http://{self.host}:{self.port}/stream.mjpg"

    @property
    def lossless_url(self) -> str:
        return f"http://{self.host}:{self.port}/lossless"

    @property
    def depth_url(self) -> str:
        return f"http://{self.host}:{self.port}/depth"

    @property
    def agents_url(self) -> str:
        return f"http://{self.host}:{self.port}/agents"

    def publish(self, rgb: np.ndarray, stamp: float) -> None:
        ok, jpeg = cv2.imencode(".jpg", cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR),
                                [cv2.IMWRITE_JPEG_QUALITY, self.quality])
        if not ok:
            log.warning("JPEG encoding failed; frame dropped")
            return
        self._put("color", b"image/jpeg", jpeg.tobytes(), stamp)
        if self._readers["lossless"]:  # PNG costs more than JPEG: only for a reader of it
            ok, png = cv2.imencode(".png", cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR))
            if ok:
                self._put("lossless", b"image/png", png.tobytes(), stamp)

    def publish_depth(self, depth: np.ndarray, stamp: float) -> None:
        """``depth`` in metres (H x W); sent in whole millimetres, 1 mm to 65.535 m."""
        mm = np.clip(np.nan_to_num(np.asarray(depth, float) * 1000.0, nan=0.0, posinf=DEPTH_MAX_MM),
                     0, DEPTH_MAX_MM)
        ok, png = cv2.imencode(".png", np.round(mm).astype(np.uint16))
        if not ok:
            log.warning("PNG encoding failed; depth frame dropped")
            return
        self._put("depth", b"image/png", png.tobytes(), stamp)

    def publish_agents(self, moving_circles: np.ndarray, stamp: float) -> None:
        """The simulator's moving agents, for a privileged planner in rehearsal (never a real
        robot's): (M, 7) ``sim.scene.AgentDriver.moving_circles`` in the odometry frame, as one
        JSON part."""
        data = json.dumps(np.round(np.asarray(moving_circles, float), 5).tolist()).encode()
        self._put("agents", b"application/json", data, stamp)

    def _put(self, channel: str, kind: bytes, data: bytes, stamp: float) -> None:
        head = (b"--" + BOUNDARY + b"\r\nContent-Type: " + kind + b"\r\n"
                + f"Content-Length: {len(data)}\r\nX-Timestamp: {stamp:.6f}\r\n\r\n".encode())
        with self._cond:
            self._parts[channel] = (head + data + b"\r\n", self._parts[channel][1] + 1)
            self._cond.notify_all()

    def _accept(self) -> None:
        while not self._closed:
            try:
                conn, _ = self._sock.accept()
            except OSError:
                return
            threading.Thread(target=self._serve, args=(conn,), name="mjpeg-client", daemon=True).start()

    def _serve(self, conn: socket.socket) -> None:
        reading, channel = False, "color"
        try:
            conn.settimeout(5.0)
            request = b""
            while b"\r\n\r\n" not in request and len(request) < 8192:
                chunk = conn.recv(1024)
                if not chunk:
                    return
                request += chunk
            path = request.split(b" ", 2)[1] if request.count(b" ") >= 2 else b"/"
            name = path.split(b"?")[0].strip(b"/").decode("latin-1")
            channel = name if name in CHANNELS else "color"
            with self._cond:
                self._readers[channel] += 1
            reading = True
            conn.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
            conn.sendall(b"HTTP/1.0 200 OK\r\nCache-Control: no-cache\r\nConnection: close\r\n"
                         b"Content-Type: multipart/x-mixed-replace; boundary=" + BOUNDARY + b"\r\n\r\n")
            seen = 0
            while not self._closed:
                with self._cond:
                    self._cond.wait_for(lambda: self._parts[channel][1] != seen or self._closed,
                                        timeout=1.0)
                    if self._closed:
                        return
                    part, seq = self._parts[channel]
                    if seq == seen or part is None:
                        continue
                    seen = seq
                conn.sendall(part)
        except OSError:
            pass  # the client went away
        finally:
            if reading:
                with self._cond:
                    self._readers[channel] -= 1
            conn.close()

    def close(self) -> None:
        self._closed = True
        with self._cond:
            self._cond.notify_all()
        self._sock.close()


DEPTH_MAX_MM = 65535  # 16-bit millimetres: 65.5 m, beyond any range the policy reads


# The readers still open: each reads, and decodes with OpenCV, on a daemon thread, and a daemon
# thread that returns into OpenCV's C++ wrapper while the interpreter finalises aborts the
# process ("terminate called without an active exception"). ``_close_all`` closes them first.
_OPEN_SOURCES: weakref.WeakSet = weakref.WeakSet()


@atexit.register
def _close_all() -> None:
    """Close the readers left open: atexit runs before finalisation stops daemon threads."""
    for source in list(_OPEN_SOURCES):
        source.close()


class PartStream:
    """Reads a multipart stream (``MjpegServer``'s ``/depth`` or ``/agents``) on its own thread;
    ``latest()`` gives the newest part that ``decode`` accepts, stamped with its arrival minus
    ``latency``, as ``FrameSource`` stamps colour frames. ``what`` names the stream in errors."""

    what = "stream"

    def __init__(self, url: str, latency: float = 0.0, open_timeout: float = 10.0):
        import urllib.parse

        parts = urllib.parse.urlsplit(url)
        if parts.scheme != "http" or not parts.hostname:
            raise ValueError(f"{self.what} must be an http:// URL of a {self.what} stream, got {url!r}")
        self.url, self.latency, self.open_timeout = url, latency, open_timeout
        try:
            self._sock = socket.create_connection((parts.hostname, parts.port or 80), timeout=open_timeout)
        except OSError as exc:
            raise ValueError(f"{self.what} stream {url!r} could not be opened: "
                             f"{exc.strerror or exc}") from None
        path = (parts.path or "/") + (f"?{parts.query}" if parts.query else "")
        self._sock.sendall(f"GET {path} HTTP/1.0\r\nHost: {parts.hostname}\r\n\r\n".encode())
        self._lock = threading.Lock()
        self._value = None
        self._stamp = float("nan")
        self.count = 0
        self._running = True
        self._thread = threading.Thread(target=self._read, name=self.what, daemon=True)
        _OPEN_SOURCES.add(self)
        self._thread.start()

    def decode(self, data: bytes, headers: dict[bytes, bytes]):
        """The value of one part, or None to drop it."""
        raise NotImplementedError

    def _read(self) -> None:
        stream = self._sock.makefile("rb")
        try:
            while self._running:
                line = stream.readline()
                if not line:
                    return  # the server went away: the last part's age tells the rest
                if not line.startswith(b"--" + BOUNDARY):
                    continue
                headers = {}
                while True:
                    header = stream.readline().strip()
                    if not header:
                        break
                    name, _, value = header.partition(b":")
                    headers[name.strip().lower()] = value.strip()
                if b"content-length" not in headers:
                    continue
                data = stream.read(int(headers[b"content-length"]))
                now = time.monotonic()
                value = self.decode(data, headers)
                if value is None:
                    continue
                with self._lock:
                    self._value, self._stamp = value, now - self.latency
                    self.count += 1
        except (OSError, ValueError):
            return
        finally:
            stream.close()

    def latest(self) -> tuple:
        with self._lock:
            return self._value, self._stamp

    def wait_first(self, timeout: float | None = None) -> None:
        deadline = time.monotonic() + (self.open_timeout if timeout is None else timeout)
        while self.latest()[0] is None:
            if time.monotonic() > deadline:
                raise TimeoutError(f"no {self.what} frame from {self.url!r} within {self.open_timeout} s")
            time.sleep(0.01)

    def close(self) -> None:
        self._running = False
        _OPEN_SOURCES.discard(self)
        try:
            self._sock.shutdown(socket.SHUT_RDWR)
        except OSError:
            pass
        self._sock.close()
        self._thread.join(timeout=2.0)


class DepthSource(PartStream):
    """The depth stream: ``latest()`` gives the newest as float32 metres at ``width`` x
    ``height`` (nearest-neighbour, so no depth is invented between a near and a far pixel)."""

    what = "depth"

    def __init__(self, url: str, width: int = 96, height: int = 96, latency: float = 0.0,
                 open_timeout: float = 10.0):
        self.size = (width, height)
        super().__init__(url, latency, open_timeout)

    def decode(self, data: bytes, headers: dict[bytes, bytes]) -> np.ndarray | None:
        mm = cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_UNCHANGED)
        if mm is None or mm.dtype != np.uint16 or mm.ndim != 2:
            return None  # not a 16-bit depth image: dropped, never mistaken for one
        w, h = self.size
        if w and h and mm.shape != (h, w):
            mm = cv2.resize(mm, (w, h), interpolation=cv2.INTER_NEAREST)
        return mm.astype(np.float32) / 1000.0


class LosslessFrameSource(PartStream):
    """``MjpegServer``'s ``/lossless`` stream read as ``FrameSource`` reads a camera: the newest
    frame as H x W x 3 uint8 RGB at the configured size, stamped with its arrival minus the
    configured latency."""

    what = "lossless camera"

    def __init__(self, config: "CameraConfig"):
        self.config = config
        self._arrivals: list[float] = []
        super().__init__(config.source, config.latency, config.open_timeout)

    def decode(self, data: bytes, headers: dict[bytes, bytes]) -> np.ndarray | None:
        bgr = cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_COLOR)
        if bgr is None:
            return None
        self._arrivals = [*self._arrivals[-63:], time.monotonic()]
        return _to_input(cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB), self.config)

    def rate(self) -> float:
        return _rate(list(self._arrivals))


def open_camera(config: "CameraConfig"):
    """The frame source for ``config``: a simulated vehicle's ``/lossless`` URL is read as PNG
    parts (``LosslessFrameSource``), anything else by OpenCV (``FrameSource``)."""
    import urllib.parse

    if config.source.startswith("http") \
            and urllib.parse.urlsplit(config.source).path.rstrip("/").endswith("/lossless"):
        return LosslessFrameSource(config)
    return FrameSource(config)


def _to_input(rgb: np.ndarray, c: "CameraConfig") -> np.ndarray:
    """A camera frame at the policy's input size (``CameraConfig.width`` x ``height``)."""
    if c.width and c.height and rgb.shape[:2] != (c.height, c.width):
        rgb = cv2.resize(rgb, (c.width, c.height), interpolation=cv2.INTER_AREA)
    return rgb


def _rate(arrivals: list[float]) -> float:
    """Frames per second over ``arrivals`` (nan with fewer than two)."""
    a = arrivals
    return (len(a) - 1) / (a[-1] - a[0]) if len(a) > 1 and a[-1] > a[0] else float("nan")


@dataclass(frozen=True)
class CameraConfig:
    """How the bridge reads its camera.

    ``source`` is anything ``cv2.VideoCapture`` opens: a device index ("0"), a file, an HTTP/RTSP
    URL or a GStreamer pipeline. ``width``/``height`` are the policy's input size (frames are
    resized to it; 0 keeps the camera's size). ``latency`` is the camera's own capture-to-delivery
    delay, known from its data sheet or measured, subtracted from arrival times. ``depth`` is
    the URL of the depth stream aligned to it (``MjpegServer.depth_url``, or an RGB-D driver's
    equivalent), for the methods that read depth; None without one. ``read_timeout`` bounds one
    read of a network stream: a stream silent that long is reopened (FFmpeg's capture is dead
    after a timed-out read), and ``close()`` returns within twice it.
    """

    source: str
    width: int = 96
    height: int = 96
    latency: float = 0.0  # s
    open_timeout: float = 10.0  # s
    depth: str | None = None
    read_timeout: float = 1.0  # s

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
        if not (np.isfinite(self.read_timeout) and 0.05 <= self.read_timeout <= 60):
            raise ValueError(f"read_timeout must be in [0.05, 60] seconds, got {self.read_timeout!r}")

    @property
    def networked(self) -> bool:
        """Whether ``source`` is a network stream (FFmpeg's, read with timeouts)."""
        scheme, sep, _ = self.source.partition("://")
        return bool(sep) and scheme.lower() in NETWORK_SCHEMES


class FrameSource:
    """Reads frames on its own thread so the newest one is always at hand, never a stale buffer.

    Stamps are ``time.monotonic()`` at arrival minus the configured camera latency; frames come
    out as H x W x 3 uint8 RGB at the configured size. A network stream is read with FFmpeg's
    timeouts and reopened when it falls silent (the last frame stays, its age tells the rest).
    Sources still open when the interpreter exits are closed first (``_close_all``).
    """

    def __init__(self, config: CameraConfig):
        self.config = config
        self._cap = self._open(config.open_timeout)
        if not self._cap.isOpened():
            raise ValueError(f"camera source {config.source!r} could not be opened by OpenCV")
        self._lock = threading.Lock()
        self._frame: np.ndarray | None = None
        self._stamp = float("nan")
        self.count = 0
        self.reopens = 0
        self._arrivals: list[float] = []
        self._running = True
        self._thread = threading.Thread(target=self._read, name="camera", daemon=True)
        _OPEN_SOURCES.add(self)
        self._thread.start()

    def _open(self, timeout: float) -> cv2.VideoCapture:
        c = self.config
        if c.networked:
            return cv2.VideoCapture(c.source, cv2.CAP_FFMPEG,
                                    [cv2.CAP_PROP_OPEN_TIMEOUT_MSEC, int(timeout * 1000),
                                     cv2.CAP_PROP_READ_TIMEOUT_MSEC, int(c.read_timeout * 1000)])
        return cv2.VideoCapture(int(c.source) if c.source.isdigit() else c.source)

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
                if c.networked and self._running:  # silent past read_timeout: reopen
                    self._cap.release()
                    self._cap = self._open(c.read_timeout)
                    self.reopens += 1
                    # a source that is gone refuses at once: try again a read timeout later
                    wait = time.monotonic() + c.read_timeout
                    while not self._cap.isOpened() and self._running and time.monotonic() < wait:
                        time.sleep(0.05)
                time.sleep(0.01)  # a dropped stream: keep the last frame, its age tells the rest
                continue
            rgb = _to_input(cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB), c)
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
            return _rate(list(self._arrivals))

    @property
    def reading(self) -> bool:
        """Whether the reader thread still runs (possibly inside OpenCV)."""
        return self._thread.is_alive()

    def close(self) -> None:
        """Stop reading. A network read or reopen ends within ``read_timeout``, so the thread is
        joined; a device or file read blocked on a silent source finishes (and releases) on
        its own."""
        self._running = False
        _OPEN_SOURCES.discard(self)
        c = self.config
        self._thread.join(timeout=2 * c.read_timeout + 1.0 if c.networked else 2.0)
