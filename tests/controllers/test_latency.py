"""The command-latency predictor: exact arcs, and only the commands in flight."""

import numpy as np
import pytest

from controllers.latency import CommandHistory, integrate_twist


def test_an_arc_is_integrated_exactly():
    # a quarter circle of radius 2: (v, omega) = (1, 0.5) for pi seconds
    end = integrate_twist(np.array([0.0, 0.0, 0.0]), 1.0, 0.5, np.pi)
    assert end == pytest.approx([2.0, 2.0, np.pi / 2], abs=1e-12)
    # in steps or at once, the same arc
    pose = np.zeros(3)
    for _ in range(100):
        pose = integrate_twist(pose, 1.0, 0.5, np.pi / 100)
    assert pose == pytest.approx(end, abs=1e-12)
    assert integrate_twist(np.array([1.0, 2.0, 0.3]), 2.0, 0.0, 0.5) == pytest.approx(
        [1.0 + np.cos(0.3), 2.0 + np.sin(0.3), 0.3])


def test_the_prediction_drives_the_commands_in_flight_for_the_latency():
    history = CommandHistory(0.1)
    dt = 0.02
    for k in range(20):  # 1 m/s straight for 0.4 s, then turning at 1 rad/s
        history.record(k * dt, 1.0, 0.0 if k < 15 else 1.0)
    now = 20 * dt
    predicted = history.predict(np.array([0.0, 0.0, 0.0]), now)
    # commands sent in (now - 0.1, now) act over (now, now + 0.1): 5 ticks, the last 5 turning
    expected = np.zeros(3)
    for _ in range(5):
        expected = integrate_twist(expected, 1.0, 1.0, dt)
    assert predicted == pytest.approx(expected, abs=1e-9)
    assert len(history._sent) <= 6  # nothing older than what still acts is kept


def test_no_latency_predicts_the_pose_itself_and_bad_latency_is_refused():
    history = CommandHistory(0.0)
    history.record(0.0, 1.0, 1.0)
    assert history.predict(np.array([1.0, 2.0, 3.0]), 0.02) == pytest.approx([1.0, 2.0, 3.0])
    for bad in (-0.1, float("nan")):
        with pytest.raises(ValueError, match="latency"):
            CommandHistory(bad)
