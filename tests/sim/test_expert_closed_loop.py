"""The privileged expert's plans from one to the next, and the expert in closed loop (Navigator,
tracker, MuJoCo) on seeds that once failed:

- indoor 210: a walker met head-on in a corridor; a push round it that appeared and vanished
  between two plans sent the tracker into a weave that did not decay, into a wall.
- urban 87: the same weave after waiting for a car at a crossing, onto a kerb end.
- indoor 211: a walker cornered at the end of its beat and the robot waiting for each other in
  a corridor too narrow to pass (a timeout), until the robot stepped aside.
"""

import numpy as np
import pytest

import scenarios
from sim.pipelines.evaluate import Job, run_job
from sim.privileged.expert import ExpertConfig, ExpertPolicy
from stepnav.plan import PolicyObservation

MOVING = PolicyObservation(np.zeros((4, 8, 8, 3), np.uint8), goal_position=np.array([1.0, 0.0]),
                           speed=1.0)


def _offsets_after(expert, robot_offset):
    """Plan once from ``robot_offset`` off the path, the last plan 0.3 m off it all along."""
    s0 = float(expert.cum[20])
    stations = s0 + expert.spec.spacing * np.arange(expert.spec.waypoints + 1)
    base, normal = expert._frame(stations)
    expert.pose = lambda: np.array([*(base[0] + robot_offset * normal[0]),
                                    np.interp(s0, expert.cum, expert.heading)])
    expert.progress, expert.profile = s0, (stations, np.full(len(stations), 0.3))
    plan = expert.plan(MOVING)
    assert plan.waypoints.shape == (expert.spec.waypoints, 2)
    return expert.profile[1]


def test_a_plan_keeps_the_last_one_near_the_robot_and_bends_back_within_limits():
    cfg = ExpertConfig()
    expert = ExpertPolicy(scenarios.generate("indoor", 8), pose=None)
    # The push is gone (no agents): the first commit metres stay as they were, then the plan
    # comes back to the path no steeper than plan_slope.
    offsets = _offsets_after(expert, 0.3)
    kept = int(round(cfg.commit / expert.spec.spacing)) + 1
    np.testing.assert_allclose(offsets[:kept], 0.3)
    assert abs(offsets[-1]) < 0.02
    assert np.abs(np.diff(offsets)).max() <= cfg.plan_slope * expert.spec.spacing + 1e-9
    # Off the last plan by more than reanchor, the plan starts from the robot instead.
    far = 0.3 + cfg.reanchor + 0.1
    offsets = _offsets_after(expert, far)
    assert offsets[0] == pytest.approx(far)
    assert np.all(np.diff(offsets) <= 1e-9)
    assert np.abs(np.diff(offsets)).max() <= cfg.plan_slope * expert.spec.spacing + 1e-9


@pytest.mark.parametrize("kind, seed", [("indoor", 210), ("urban", 87), ("indoor", 211)])
def test_expert_reaches_the_goal_without_contact(kind, seed):
    record = run_job(Job("expert", 5, "basic", kind, seed, 0))
    assert record["outcome"] == "success", record
    assert record["contacts"] == [] and record["collision"] == 0.0
