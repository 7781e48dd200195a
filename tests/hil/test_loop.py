"""The full loop over UDP loopback: the Navigator and MavlinkBase in this process, the simulated
vehicle serving a procedural indoor scene in its own process, over a clean link and over one
that loses 20% of the datagrams each way.

Two policies drive it. The rehearsals over the clean and the lossy link use the privileged
expert planning on the scene's ground-truth map (built here from the same ``scenarios.generate``
layout the vehicle serves), as a field team rehearses with a known map: its plans are exact, so
arrival within 0.2 m, the loop's 50 Hz and the plan rate are asserted tightly, and a failure
points at the link, not at a policy. The expert reads the robot's pose from the bridge's own
odometry (``base.observe().pose``), never from the simulator. It is not told where the scene's
walkers are, since a map holds no people; the walkers wait for a robot in their way.

The shipped StepNav checkpoint (``checkpoints/stepnav-sim.pt``) then drives the same subgoal
from the camera frames the vehicle streams over MJPEG, as ``stepnav hil run`` does: the learned
policy end to end over the HIL interfaces.

Every test here is ``wallclock`` (see tests/hil/conftest.py for the slack each one allows).
"""

import time
from pathlib import Path

import numpy as np
import pytest

import scenarios
from hil.bridge import BridgeConfig, MavlinkBase
from hil.camera import CameraConfig
from hil.link import MODE_GUIDED
from sim.privileged.expert import ExpertPolicy
from stepnav import methods
from stepnav.navigator import Navigator, NavigatorConfig, Waypoint
from stepnav.robot_base import RobotBase

# Slack of the expert's rehearsals: the loop's tick rate within 3 Hz of 50 (6%), at least 90% of
# the 4 Hz plans, and the subgoal reached within max_plans (20-25 s for a 6-7 s drive); the
# shipped StepNav's run asserts arrival only (its docstring). See tests/hil/conftest.py.
pytestmark = pytest.mark.wallclock
CHECKPOINTS = Path(__file__).resolve().parents[2] / "checkpoints"

# In plain sim the expert reaches this scene's first route subgoal (5.0 m from the start, on the
# way to a goal 17 m away) in 6-7 s of robot time at 0 to 150 ms of command latency.
SCENE, SEED = "indoor", 9


def subgoal(layout) -> np.ndarray:
    goal = np.array(layout.route[0].as_tuple()[:2])
    assert 3.0 <= np.linalg.norm(goal - layout.start.as_tuple()[:2]) <= 6.0
    return goal


def rehearse(base: MavlinkBase, layout, goal: np.ndarray, seconds: float, policy=None,
             **config):
    """Arm, run the Navigator with ``policy`` (default: the expert) to ``goal``, stop and
    disarm; returns the trace. ``config``: NavigatorConfig fields (default: as ``hil run``)."""
    if policy is None:
        policy = ExpertPolicy(layout, pose=lambda: base.observe().pose)
    base.reset()
    base.set_mode(MODE_GUIDED)
    base.arm()
    config = {"latency": "measured", "planning": "thread", **config}
    navigator = Navigator(base, policy, NavigatorConfig(max_plans=int(4 * seconds), **config))
    t0 = time.monotonic()
    try:
        trace = navigator.run([Waypoint(goal)])
    finally:
        base.stop()
    wall = time.monotonic() - t0
    base.advance(0.5)
    base.disarm()
    return trace, wall


def check_arrival(trace, wall: float, summary: dict, goal: np.ndarray) -> float:
    assert trace.outcome == "success", (trace.outcome, trace.poses[-1], goal)
    truth = float(np.hypot(*(np.array(summary["pose"][:2]) - goal)))  # the simulator's, after the stop
    assert truth < 0.2
    assert not summary["collided"], summary["contacts"]
    assert summary["gcs_failsafes"] == 0 and summary["setpoint_timeouts"] <= 1  # the one after the disarm
    # advance() keeps the 50 Hz schedule whatever each tick costs.
    assert abs(len(trace.stamps) / wall - 50.0) < 3.0
    assert len(trace.plans) >= 0.9 * 4 * wall
    return truth


def test_the_navigator_drives_the_jackal_to_a_subgoal_of_an_indoor_scene(vehicle):
    layout = scenarios.generate(SCENE, SEED)
    goal = subgoal(layout)
    veh = vehicle("--scene", SCENE, "--seed", str(SEED), "--param", "FS_GCS_ENABLE=1", "--param", "FS_GCS_TIMEOUT=2")
    with MavlinkBase(BridgeConfig(veh.connect), CameraConfig(veh.camera)) as base:
        assert isinstance(base, RobotBase)
        start = base.reset().pose
        assert np.allclose(start, layout.start.as_tuple(), atol=1e-3)  # odometry in the scene's frame
        trace, wall = rehearse(base, layout, goal, seconds=20)
        events = [e for _, e in base.events() if "stale" in e and "command stale" not in e]
    summary = veh.finish()
    truth = check_arrival(trace, wall, summary, goal)
    assert not events  # odometry and camera stayed fresh the whole way
    path = float(np.linalg.norm(np.diff(trace.positions, axis=0), axis=1).sum())
    print(f"\nclean link: {SCENE} seed {SEED}, subgoal {np.linalg.norm(goal - start[:2]):.2f} m away, "
          f"reached in {wall:.1f} s over {path:.2f} m, final error {truth:.3f} m, "
          f"{len(trace.plans)} plans, frames published {summary['frames_published']}")


class Slow:
    """``policy`` taking ``seconds`` longer over each plan, as a heavier network or a busier
    computer would."""

    def __init__(self, policy, seconds: float):
        self.policy, self.seconds = policy, seconds

    def plan(self, observation):
        time.sleep(self.seconds)
        return self.policy.plan(observation)


@pytest.mark.parametrize("planning", ["thread", "inline"])
def test_a_slow_policy_plans_beside_the_loop_which_keeps_its_50_hz(vehicle, planning):
    """With 120 ms more per plan, 16 plans at 4 a second: planning in a thread, the loop keeps
    commanding at 50 Hz and every plan takes effect (when ready, since it is later than its
    50 ms); planning inline (the simulation's way, where the scene waits) the loop loses half
    a second of ticks every second, which a base on the wall clock drives through blind."""
    layout = scenarios.generate(SCENE, SEED)
    goal = subgoal(layout)
    veh = vehicle("--scene", SCENE, "--seed", str(SEED))
    with MavlinkBase(BridgeConfig(veh.connect), CameraConfig(veh.camera)) as base:
        slow = Slow(ExpertPolicy(layout, pose=lambda: base.observe().pose), 0.12)
        trace, wall = rehearse(base, layout, goal, seconds=4, policy=slow, latency="fixed",
                               fixed_latency=0.05, planning=planning)  # 16 plans
    summary = veh.finish()
    assert not summary["collided"] and trace.outcome in ("success", "timeout")
    rate = len(trace.stamps) / wall
    if planning == "inline":
        assert rate < 40.0
        return
    assert abs(rate - 50.0) < 3.0
    gaps = np.diff(trace.stamps)
    assert np.percentile(gaps, 99) < 0.06  # no tick waits the 120 ms of a plan
    assert np.median(trace.compute_ms) > 120.0
    # every plan made took effect but the one in flight at the end
    assert len(trace.compute_ms) - 1 <= len(trace.plans) + len(trace.rejected)


def test_the_navigator_reaches_the_subgoal_with_20_percent_loss_each_way(vehicle, proxy):
    # At 20% loss a 2 s failsafe on 1 Hz heartbeats trips whenever two heartbeats in a row are
    # lost, so this link needs a longer GCS timeout: 4 s tolerates three losses in a row.
    layout = scenarios.generate(SCENE, SEED)
    goal = subgoal(layout)
    veh = vehicle("--scene", SCENE, "--seed", str(SEED), "--param", "FS_GCS_ENABLE=1",
                  "--param", "FS_GCS_TIMEOUT=4")
    relay = proxy(veh.port, loss=0.2, seed=7)
    with MavlinkBase(BridgeConfig(f"udpout:127.0.0.1:{relay.port}"), CameraConfig(veh.camera)) as base:
        trace, wall = rehearse(base, layout, goal, seconds=25)
    summary = veh.finish()
    truth = check_arrival(trace, wall, summary, goal)
    for way in ("up", "down"):
        frac = relay.dropped[way] / (relay.dropped[way] + relay.passed[way])
        assert 0.17 < frac < 0.23
    print(f"\n20% loss: reached in {wall:.1f} s, final error {truth:.3f} m, dropped {relay.dropped}, "
          f"passed {relay.passed}")


def test_the_shipped_stepnav_drives_the_jackal_to_the_subgoal_from_its_camera(vehicle):
    """The shipped checkpoint on CPU, from the vehicle's MJPEG frames and a position goal (no
    goal image: the field has none), as ``stepnav hil run`` drives it. Measured here (AMD EPYC,
    2 cores), 12 of 12 runs of the checkpoint before the recipe's: the subgoal 5.0 m away
    reached in 8-10 s over 4.95-5.16 m of path, 0.18-0.20 m from it, in 25-41 plans; the
    recipe's, on idle cores: 8.6 s over 4.97 m, 0.19 m from it, 35 plans. A plan takes 25-30 ms (median) on idle cores, 100-130
    ms on cores shared with a training run and 635 ms beside a pip install; it runs inside the
    loop, so the loop ticked at 49-50 Hz idle, 18-26 Hz and 3.8 Hz loaded. The slowest run still
    arrived, in 30 s over 6.9 m (1.38 x the straight line): this test asserts arrival, within
    1.5 x the straight line, not the rate."""
    layout = scenarios.generate(SCENE, SEED)
    goal = subgoal(layout)
    policy = methods.load_policy("stepnav", checkpoints=CHECKPOINTS, device="cpu", seed=0)
    veh = vehicle("--scene", SCENE, "--seed", str(SEED), "--param", "FS_GCS_ENABLE=1", "--param", "FS_GCS_TIMEOUT=2")
    with MavlinkBase(BridgeConfig(veh.connect), CameraConfig(veh.camera)) as base:
        start = base.reset().pose
        trace, wall = rehearse(base, layout, goal, seconds=20, policy=policy)
    summary = veh.finish()
    assert trace.outcome == "success", (trace.outcome, trace.poses[-1], goal)
    truth = float(np.hypot(*(np.array(summary["pose"][:2]) - goal)))
    path = float(np.linalg.norm(np.diff(trace.positions, axis=0), axis=1).sum())
    print(f"\nshipped stepnav: reached in {wall:.1f} s over {path:.2f} m, final error {truth:.3f} m, "
          f"{len(trace.plans)} plans of {np.median(trace.compute_ms):.0f} ms median, "
          f"{len(trace.stamps) / wall:.1f} ticks/s")
    assert truth < 0.3  # the 0.2 m goal radius, plus the stop from driving speed
    assert not summary["collided"], summary["contacts"]
    assert summary["gcs_failsafes"] == 0 and summary["frames_published"] > 0
    assert path < 1.5 * np.linalg.norm(goal - start[:2])  # it went there, not around the room
    # 8 waypoints, fewer once the plan is cut at the goal
    assert all(1 <= len(p.waypoints) <= 8 and p.waypoints.shape[1] == 2
               and np.isfinite(p.waypoints).all() for _, _, p in trace.plans)
    # the first plan, 5 m from the subgoal, is whole (how many later ones are depends on how
    # fast the loaded loop got near the goal, where plans are cut)
    assert len(trace.plans[0][2].waypoints) == 8
