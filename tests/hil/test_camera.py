"""The camera side channel: MJPEG over HTTP on loopback, read by cv2.VideoCapture."""

import threading
import time

import numpy as np
import pytest

from hil.camera import CameraConfig, FrameSource, MjpegServer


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
