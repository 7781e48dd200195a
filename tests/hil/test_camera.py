"""The camera side channel: MJPEG over HTTP on loopback, read by cv2.VideoCapture."""

import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from hil.camera import CameraConfig, FrameSource, MjpegServer

ROOT = Path(__file__).resolve().parents[2]


@pytest.mark.wallclock
def test_frames_arrive_stamped_resized_and_in_order():
    server = MjpegServer()
    stop = threading.Event()

    def publish():
        i = 0
        while not stop.is_set():
            img = np.zeros((120, 160, 3), np.uint8)
            img[..., 0] = 40 + 20 * (i % 10)  # red level counts frames
            server.publish(img, time.time())
            i += 1
            time.sleep(0.05)

    th = threading.Thread(target=publish, daemon=True)
    th.start()
    source = FrameSource(CameraConfig(server.url, width=96, height=64))
    try:
        source.wait_first(5)
        stamps, reds = [], []
        t_end = time.monotonic() + 1.0
        while time.monotonic() < t_end:
            frame, stamp = source.latest()
            if not stamps or stamp != stamps[-1]:
                stamps.append(stamp)
                reds.append(int(frame[..., 0].mean()))
                assert frame.shape == (64, 96, 3) and frame.dtype == np.uint8
                assert frame[..., 2].mean() < 10  # RGB order kept through BGR JPEG
            time.sleep(0.005)
        assert len(stamps) >= 12 and np.all(np.diff(stamps) > 0)
        assert len(set(reds)) >= 5
        assert 12 <= source.rate() <= 30
        assert time.monotonic() - source.latest()[1] < 0.2
    finally:
        stop.set()
        th.join()
        source.close()
        server.close()


def test_bad_sources_and_configs_are_refused():
    with pytest.raises(ValueError, match="could not be opened"):
        FrameSource(CameraConfig("/nonexistent/video.mp4"))
    with pytest.raises(ValueError, match="width"):
        CameraConfig("0", width=3)
    with pytest.raises(ValueError, match="latency"):
        CameraConfig("0", latency=-1.0)
    with pytest.raises(ValueError, match="quality"):
        MjpegServer(quality=0)


@pytest.mark.wallclock
def test_depth_rides_beside_the_frames_aligned_metric_and_fresh(vehicle):
    """sim-vehicle --depth serves the camera's depth at /depth (16-bit PNG in mm, the same
    render as the colour frame); the bridge reads it into the observation's extras, where the
    navigator hands it to the depth methods. It matches a local render of the same world and
    pose, settled on its wheels as long: to the half millimetre of rounding, 2 mm at most."""
    from hil.bridge import BridgeConfig, MavlinkBase
    from hil.camera import CameraConfig as LinkCamera
    from sim import world as worlds
    from sim.base import SimBase, SimConfig
    from sim.camera import CameraConfig

    veh = vehicle("--world", "flat", "--depth", "--pose", "0", "0", "0.3")
    assert veh.depth.endswith("/depth")
    with MavlinkBase(BridgeConfig(veh.connect), LinkCamera(veh.camera, depth=veh.depth)) as base:
        obs = base.reset()
        depth = obs.extras["depth"]
        assert depth.shape == (96, 96) and depth.dtype == np.float32
        assert abs(obs.extras["depth_stamp"] - obs.image_stamp) < 0.3
        cam = CameraConfig(depth=True)
        sim = SimBase(worlds.compose(worlds.flat_arena(30), camera=cam), SimConfig(camera=cam))
        try:
            sim.reset((0.0, 0.0, 0.3))
            for _ in range(150):  # 3 s at rest: settled on its wheels, as the vehicle's robot is
                sim.stop()
                sim.step()
            truth = sim.observe().extras["depth"]
        finally:
            sim.close()
        near = truth < 60.0
        assert near.mean() > 0.5
        err = np.abs(depth[near] - truth[near])
        print(f"\ndepth over the side channel against a local render: median {np.median(err) * 1e3:.2f} mm, "
              f"max {err.max() * 1e3:.1f} mm")
        assert np.median(err) < 0.0011 and err.max() < 0.002
        assert "depth stale" not in base.observe().extras["failsafe"]


@pytest.mark.wallclock
def test_depth_parts_round_to_millimetres_and_the_reader_keeps_the_newest():
    from hil.camera import DepthSource

    server = MjpegServer()
    try:
        reader = DepthSource(server.depth_url, width=4, height=2)
        depth = np.array([[0.5004, 1.2346, np.inf, np.nan], [70.0, 0.0, 3.0, 3.0]], np.float32)
        t_end = time.monotonic() + 2.0
        while reader.latest()[0] is None and time.monotonic() < t_end:
            server.publish_depth(depth, time.time())
            server.publish(np.zeros((2, 4, 3), np.uint8), time.time())  # colour: another channel
            time.sleep(0.05)
        got, stamp = reader.latest()
        assert got is not None and abs(time.monotonic() - stamp) < 1.0
        expected = np.array([[0.500, 1.235, 65.535, 0.0], [65.535, 0.0, 3.0, 3.0]], np.float32)
        assert np.allclose(got, expected, atol=1e-6)
        # at another size, nearest neighbour: no depth invented between near and far
        big = np.zeros((8, 8), np.float32)
        big[:, 4:] = 5.0
        server.publish_depth(big, time.time())
        time.sleep(0.3)
        got, _ = reader.latest()
        assert set(np.unique(got).tolist()) <= {0.0, 5.0}
        reader.close()
    finally:
        server.close()
    with pytest.raises(ValueError, match="depth must be an http:// URL of a depth stream"):
        DepthSource("rtsp://127.0.0.1/x")


@pytest.mark.wallclock
def test_the_lossless_stream_delivers_each_frame_as_published_and_costs_nothing_unread():
    from hil.camera import LosslessFrameSource, open_camera

    server = MjpegServer(quality=50)
    rng = np.random.default_rng(0)
    frames = [rng.integers(0, 256, (96, 96, 3), dtype=np.uint8) for _ in range(3)]
    try:
        server.publish(frames[0], time.time())
        assert server._parts["lossless"][1] == 0  # no reader: no PNG encoded
        source = open_camera(CameraConfig(server.lossless_url))
        assert isinstance(source, LosslessFrameSource)
        assert isinstance(open_camera(CameraConfig(server.url)), FrameSource)
        deadline = time.monotonic() + 5
        while server._readers["lossless"] == 0 and time.monotonic() < deadline:
            time.sleep(0.01)
        for frame in frames:  # noise, which JPEG at 50 would blur beyond recognition
            server.publish(frame, time.time())
            deadline = time.monotonic() + 5
            while not np.array_equal(source.latest()[0], frame) and time.monotonic() < deadline:
                time.sleep(0.01)
            got = source.latest()[0]
            assert got.dtype == np.uint8 and np.array_equal(got, frame)
        assert np.isfinite(source.latest()[1])
        source.close()  # the server notices on its next send
        deadline = time.monotonic() + 5
        while server._readers["lossless"] and time.monotonic() < deadline:
            server.publish(frames[0], time.time())
            time.sleep(0.05)
        assert server._readers["lossless"] == 0
    finally:
        server.close()


class _Publisher:
    """Publishes frames to ``server`` every ``period`` s on a thread until closed; ``pause``
    silences it while the server (and its connection) stays up, as a stalled camera does."""

    def __init__(self, server: MjpegServer, period: float = 0.05):
        self.server, self.period = server, period
        self.pause, self._stop = threading.Event(), threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _run(self):
        while not self._stop.is_set():
            if not self.pause.is_set():
                self.server.publish(np.zeros((64, 64, 3), np.uint8), time.time())
            time.sleep(self.period)

    def close(self):
        self._stop.set()
        self._thread.join()


@pytest.mark.wallclock
def test_a_silent_stream_is_reopened_and_close_returns_within_the_read_timeout():
    """FFmpeg's capture is dead after a timed-out read: the reader reopens the stream and the
    frames resume. Closed while the stream is silent, the reader thread ends within twice the
    read timeout (without one, FFmpeg's read blocks 30 s and the thread outlives close()). A
    source that is gone is tried once a read timeout, not in a tight loop (183 tries in 2 s)."""
    server = MjpegServer()
    publisher = _Publisher(server)
    source = FrameSource(CameraConfig(server.url, read_timeout=0.5))
    try:
        source.wait_first(5)
        publisher.pause.set()
        time.sleep(1.5)  # three read timeouts of silence
        assert source.reopens >= 1
        before = source.count
        publisher.pause.clear()
        deadline = time.monotonic() + 5
        while source.count < before + 5 and time.monotonic() < deadline:
            time.sleep(0.02)
        assert source.count >= before + 5, "frames did not resume after the stall"
        assert time.monotonic() - source.latest()[1] < 0.3
        publisher.pause.set()
        time.sleep(0.2)
        t0 = time.monotonic()
        source.close()
        assert time.monotonic() - t0 < 2 * 0.5 + 1.0 and not source.reading
        # a source that is gone refuses every reopen at once: one try a read timeout
        publisher.pause.clear()
        source = FrameSource(CameraConfig(server.url, read_timeout=0.5))
        source.wait_first(5)
        publisher.close()
        server.close()
        tries = source.reopens
        time.sleep(2.0)
        assert 1 <= source.reopens - tries <= 2.0 / 0.5 + 2
    finally:
        publisher.close()
        source.close()
        server.close()
    with pytest.raises(ValueError, match="read_timeout must be in"):
        CameraConfig(server.url, read_timeout=0.0)


@pytest.mark.wallclock
def test_a_process_that_exits_with_its_camera_open_exits_cleanly():
    """A reader thread that returns into OpenCV while the interpreter finalises calls
    std::terminate (rc 134, "terminate called without an active exception"); open readers (the
    OpenCV capture and the PNG part streams alike) are closed at exit first. Before that, 4 of
    5 such processes aborted. The frames come from this process, at 200 Hz, so the child's
    readers are busy when it exits."""
    script = (
        "import sys\n"
        "from hil.camera import CameraConfig, FrameSource, LosslessFrameSource\n"
        "FrameSource(CameraConfig(sys.argv[1])).wait_first(5)\n"
        "LosslessFrameSource(CameraConfig(sys.argv[2])).wait_first(5)\n"
        "heap = [list(range(1000)) for _ in range(3000)]  # a collection that takes a while at exit\n"
    )
    server = MjpegServer()
    publisher = _Publisher(server, period=0.005)
    try:
        for _ in range(3):
            run = subprocess.run([sys.executable, "-c", script, server.url, server.lossless_url],
                                 capture_output=True, text=True, timeout=60, cwd=ROOT)
            assert run.returncode == 0, (run.returncode, run.stderr[-400:])
    finally:
        publisher.close()
        server.close()
