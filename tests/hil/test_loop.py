"""Closed loop through the RobotBase protocol: a go-to-goal law in this process, the bridge, and
the simulated vehicle in its own process, over a clean link and over one losing 20% each way."""

import math
import time

import numpy as np

from hil.bridge import BridgeConfig, MavlinkBase
from hil.camera import CameraConfig
from hil.frames import wrap
from hil.link import MODE_GUIDED
from stepnav.robot_base import RobotBase

GOAL = np.array([2.5, -0.3])  # clear of the default scene's obstacles at (3, 0.8) and (4, -1.5)


def go_to_goal(base: RobotBase, goal: np.ndarray, timeout: float = 20.0, tolerance: float = 0.15):
    """Turn towards the goal and slow down near it; returns (final distance, observations)."""
    seen = []
    t_end = time.monotonic() + timeout
    obs = base.reset()
    while time.monotonic() < t_end:
        obs = base.observe()
        seen.append(obs)
        offset = goal - obs.pose[:2]
        dist = float(np.hypot(*offset))
        if dist < tolerance:
            break
        err = wrap(math.atan2(offset[1], offset[0]) - obs.pose[2])
        base.command(min(0.6, 0.8 * dist) * max(0.0, math.cos(err)), float(np.clip(2.0 * err, -1.5, 1.5)))
        base.advance(0.05)
    base.stop()
    base.advance(0.5)
    obs = base.observe()
    return float(np.hypot(*(goal - obs.pose[:2]))), seen


def test_the_loop_drives_the_jackal_to_the_goal(vehicle):
    veh = vehicle()  # the default scene
    with MavlinkBase(BridgeConfig(veh.connect), CameraConfig(veh.camera)) as base:
        assert isinstance(base, RobotBase)
        base.set_mode(MODE_GUIDED)
        base.arm()
        dist, seen = go_to_goal(base, GOAL)
        base.disarm()
    assert dist < 0.2
    stamps = sorted({o.image_stamp for o in seen})
    assert len(stamps) >= 4 * 0.5 * (seen[-1].stamp - seen[0].stamp)  # frames kept coming (4 Hz)
    first, last = seen[0].image.astype(int), seen[-1].image.astype(int)
    assert np.abs(first - last).mean() > 2  # and showed the robot moving
    assert max(o.stamp - o.image_stamp for o in seen) < 0.5
    s = veh.finish()
    assert s["gcs_failsafes"] == 0 and s["frames_published"] > 10


def test_the_loop_reaches_the_goal_with_20_percent_loss_each_way(vehicle, proxy):
    # At 20% loss a 1.5 s failsafe on 1 Hz heartbeats trips whenever a single heartbeat is lost,
    # so this link needs a longer GCS timeout: 4 s tolerates three losses in a row.
    veh = vehicle("--gcs-timeout", "4")
    relay = proxy(veh.port, loss=0.2, seed=7)
    with MavlinkBase(BridgeConfig(f"udpout:127.0.0.1:{relay.port}")) as base:
        base.set_mode(MODE_GUIDED)
        base.arm()
        dist, _ = go_to_goal(base, GOAL, timeout=30.0)
        base.disarm()
    assert dist < 0.2
    for way in ("up", "down"):
        frac = relay.dropped[way] / (relay.dropped[way] + relay.passed[way])
        assert 0.17 < frac < 0.23
    s = veh.finish()
    assert s["gcs_failsafes"] == 0
    print(f"\n20% loss: final distance {dist:.3f} m, dropped {relay.dropped}")
