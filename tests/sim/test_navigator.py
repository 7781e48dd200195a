"""The Navigator drives SimBase in closed loop: arrival, collision, routes, latency, bad plans."""

import numpy as np
import pytest

from sim.base import SimBase, SimConfig
from sim.world import compose, flat_arena
from stepnav.navigator import Navigator, NavigatorConfig, Waypoint, _end_at_goal, blend
from stepnav.plan import Plan
from stepnav.planning.geometry import resample_arclength


class StraightLine:
    """Plans K waypoints on the straight line to the goal: a geometric reference policy, exact
    where nothing is in the way (so the navigator runs its plans as they come)."""

    exact_plans = True

    def __init__(self, spacing=0.25, k=8, corrupt_every=0):
        self.spacing, self.k, self.calls, self.corrupt_every = spacing, k, 0, corrupt_every
        self.contexts = []

    def plan(self, obs):
        self.calls += 1
        self.contexts.append(obs.context.shape)
        goal = np.asarray(obs.goal_position, float)
        waypoints = resample_arclength([goal], self.k, self.spacing, start=[0.0, 0.0])
        if self.corrupt_every and self.calls % self.corrupt_every == 0:
            waypoints[3] = np.nan
        return Plan(waypoints=waypoints.astype(np.float32))

    def plan_batch(self, observations):
        return [self.plan(o) for o in observations]


class Swinging(StraightLine):
    """The straight line turned 0.3 rad to the left and the right in turn: a policy whose
    consecutive guesses scatter about the right one."""

    exact_plans = False

    def plan(self, obs):
        plan = super().plan(obs)
        angle = 0.3 if self.calls % 2 else -0.3
        c, s = np.cos(angle), np.sin(angle)
        plan.waypoints = (plan.waypoints @ np.array([[c, s], [-s, c]])).astype(np.float32)
        return plan


@pytest.fixture(scope="module")
def flat():
    base = SimBase(compose(flat_arena(30)), SimConfig())
    yield base
    base.close()


def test_reaches_a_goal_and_stops(flat):
    flat.reset((0.0, 0.0, 0.0))
    policy = StraightLine()
    trace = Navigator(flat, policy).run([Waypoint(np.array([4.0, 1.5]))])
    assert trace.outcome == "success"
    assert np.linalg.norm(trace.positions[-1] - [4.0, 1.5]) < 0.2
    # Planning at 4 Hz over an episode of T seconds: about 4 T plans.
    duration = trace.stamps[-1] - trace.stamps[0]
    assert len(trace.compute_ms) == pytest.approx(4 * duration, abs=2)
    assert policy.contexts[0] == (4, 96, 96, 3)
    assert not trace.rejected


def test_route_through_subgoals(flat):
    flat.reset((0.0, 0.0, 0.0))
    route = [Waypoint(np.array([2.0, 0.0])), Waypoint(np.array([2.0, 2.0])),
             Waypoint(np.array([0.0, 2.0]))]
    trace = Navigator(flat, StraightLine()).run(route)
    assert trace.outcome == "success" and trace.subgoals_passed == 2
    # It went round the corner, not straight across the diagonal.
    assert trace.positions[:, 0].max() > 1.5


def test_collision_ends_the_episode():
    base = SimBase()  # scene.xml: post_a stands at (3, 0.8)
    base.reset((1.0, 0.8, 0.0))
    trace = Navigator(base, StraightLine()).run([Waypoint(np.array([5.0, 0.8]))])
    assert trace.outcome == "collision"
    assert trace.positions[-1][0] < 2.9
    base.close()


def test_timeout_after_the_plan_budget(flat):
    flat.reset((0.0, 0.0, 0.0))
    cfg = NavigatorConfig(max_plans=8)
    trace = Navigator(flat, StraightLine(), cfg).run([Waypoint(np.array([20.0, 0.0]))])
    assert trace.outcome == "timeout" and len(trace.compute_ms) == 8


def test_a_plan_takes_effect_only_after_its_latency(flat):
    flat.reset((0.0, 0.0, 0.0))
    cfg = NavigatorConfig(fixed_latency=0.5, max_plans=3)
    trace = Navigator(flat, StraightLine(), cfg).run([Waypoint(np.array([5.0, 0.0]))])
    first_applied = trace.plans[0][0]
    assert first_applied == pytest.approx(0.5, abs=0.021)
    moving = [t for t, (v, _) in zip(trace.stamps, trace.commands) if abs(v) > 1e-6]
    assert moving[0] >= first_applied - 1e-9  # nothing moved before the plan arrived


def test_measured_latency_uses_the_clock(flat):
    flat.reset((0.0, 0.0, 0.0))
    ticks = iter(np.arange(0, 1000, 0.15))  # every clock read advances 0.15 s
    cfg = NavigatorConfig(latency="measured", max_plans=2)
    trace = Navigator(flat, StraightLine(), cfg, clock=lambda: next(ticks)).run(
        [Waypoint(np.array([5.0, 0.0]))])
    assert trace.compute_ms[0] == pytest.approx(150.0)
    assert trace.plans[0][0] == pytest.approx(0.15, abs=0.021)


def test_invalid_plans_are_rejected_and_the_last_good_one_kept(flat):
    flat.reset((0.0, 0.0, 0.0))
    trace = Navigator(flat, StraightLine(corrupt_every=2)).run([Waypoint(np.array([3.0, 0.0]))])
    assert trace.outcome == "success"
    assert trace.rejected and all("not finite" in reason for _, reason in trace.rejected)


class FailingAfter(StraightLine):
    """Straight-line plans, then nothing but NaN from plan ``good + 1`` on: a policy that
    breaks while the robot is moving."""

    def __init__(self, good: int):
        super().__init__()
        self.good = good

    def plan(self, obs):
        plan = super().plan(obs)
        if self.calls > self.good:
            plan.waypoints[:] = np.nan
        return plan


def test_a_policy_that_breaks_while_moving_keeps_its_last_plan_for_a_second_then_brakes(flat):
    flat.reset((0.0, 0.0, 0.0))
    cfg = NavigatorConfig(max_plans=40)
    trace = Navigator(flat, FailingAfter(good=8), cfg).run([Waypoint(np.array([12.0, 0.0]))])
    assert trace.outcome == "timeout" and len(trace.plans) == 8
    assert len(trace.rejected) == 32 and all("not finite" in why for _, why in trace.rejected)
    t = np.array(trace.stamps)
    speed = np.r_[0.0, np.linalg.norm(np.diff(trace.positions, axis=0), axis=1) / np.diff(t)]
    last, held = trace.plans[-1][0], cfg.tracker.plan_timeout
    assert speed[(t > last) & (t < last + held - 0.05)].min() > 0.3  # still driving its plan
    stop = (t > last + held + 1.5)
    assert stop.any() and speed[stop].max() < 0.02  # braked, and stays still
    # it never drove beyond where the last good plan ended (2 m ahead of where it was made)
    made_at = trace.plans[-1][1][:2]
    assert np.linalg.norm(trace.positions[-1] - made_at) < 2.0


def test_blend_averages_station_by_station_in_the_world_frame():
    pose = np.array([1.0, 2.0, 0.7])
    line = np.c_[np.linspace(0.25, 2.0, 8), np.zeros(8)]  # robot frame
    executed = np.vstack([pose[:2], _world(line, pose)])
    assert np.allclose(blend(executed, line, pose, 0.5), line)  # the same plan again
    # A plan 0.3 m to the left: its first step is 0.39 m long, so each of its waypoints meets
    # the point of the last plan 0.14 m further on than its own x.
    shifted = line + [0.0, 0.3]
    along = np.hypot(0.25, 0.3) + np.arange(8) * 0.25
    for weight in (0.5, 0.25):
        expected = weight * shifted + (1 - weight) * np.c_[np.minimum(along, 2.0), np.zeros(8)]
        assert np.allclose(blend(executed, shifted, pose, weight), expected, atol=1e-9)
    # Driven 0.5 m along the last plan: its rest is taken from the robot, and where it ends
    # before the new plan does, its last point stands in.
    ahead = pose + [0.5 * np.cos(0.7), 0.5 * np.sin(0.7), 0.0]
    mixed = blend(executed, line, ahead, 0.5)
    assert np.allclose(mixed[:6], line[:6], atol=1e-9)
    assert np.allclose(mixed[6:, 0], 0.5 * line[6:, 0] + 0.5 * 1.5) and np.allclose(mixed[:, 1], 0)


def _world(points, pose):
    c, s = np.cos(pose[2]), np.sin(pose[2])
    return points @ np.array([[c, s], [-s, c]]) + pose[:2]


def test_blending_damps_a_swinging_policy_in_closed_loop(flat):
    def drive(weight):
        flat.reset((0.0, 0.0, 0.0))
        trace = Navigator(flat, Swinging(), NavigatorConfig(plan_weight=weight)).run(
            [Waypoint(np.array([6.0, 0.0]))])
        x, lateral = trace.positions[:, 0], np.abs(trace.positions[:, 1])
        turned = np.abs(np.diff(np.unwrap([pose[2] for pose in trace.poses]))).sum()
        # past the start, and short of where plans end on the goal itself (never blended)
        return trace.outcome, lateral[(x > 1.0) & (x < 3.5)].max(), turned

    outcome_raw, raw, turned_raw = drive(1.0)
    outcome_blended, blended, turned_blended = drive(0.3)
    assert outcome_raw == outcome_blended == "success"
    # the robot swings with the plans (rad turned; the tracker's restart at rest, when a plan
    # swings more than 1 rad off the heading, and its bounded yaw-rate correction already cut
    # some of it: 0.30 m and 3.9 rad)
    assert raw > 0.25 and turned_raw > 3.0
    # and far less, averaged (0.09 m and 1.4 rad)
    assert blended < 0.4 * raw and turned_blended < 0.5 * turned_raw


def test_plans_end_on_a_goal_within_reach():
    waypoints = np.c_[np.linspace(0.25, 2.0, 8), np.zeros(8)]
    cut, final = _end_at_goal(waypoints, np.array([1.1, 0.1]), final=True)
    assert final and np.allclose(cut[-1], [1.1, 0.1]) and len(cut) <= 5
    same, final = _end_at_goal(waypoints, np.array([5.0, 0.0]), final=True)
    assert not final and same is waypoints
    _, final = _end_at_goal(waypoints, np.array([1.0, 0.0]), final=False)
    assert not final
    # A goal behind a wall, 1.2 m away, while the plan goes round: the plan is kept.
    detour = np.array([[0.25, 0], [0.5, 0], [0.75, 0.2], [0.8, 0.5], [0.75, 0.8], [0.5, 1.0],
                       [0.3, 1.2], [0.1, 1.3]])
    kept, final = _end_at_goal(detour, np.array([0.0, -1.2]), final=True)
    assert not final and kept is detour


def test_bad_configuration():
    with pytest.raises(ValueError, match="latency"):
        NavigatorConfig(latency="guess")
    with pytest.raises(ValueError, match="plan_hz"):
        NavigatorConfig(plan_hz=-1)
    for weight in (0.0, 1.5, float("nan"), True, "0.3"):
        with pytest.raises(ValueError, match="plan_weight must be a number in"):
            NavigatorConfig(plan_weight=weight)
    with pytest.raises(ValueError, match="route"):
        Navigator(None, StraightLine()).run([])


def test_the_navigator_owns_the_plan_weight_default(flat):
    from stepnav.navigator import LEARNED_PLAN_WEIGHT, plan_weight

    # learned plans weigh the default unless told otherwise; exact ones always run as they come
    assert Navigator(flat, Swinging()).plan_weight == LEARNED_PLAN_WEIGHT == plan_weight() == 0.3
    assert Navigator(flat, Swinging(), NavigatorConfig(plan_weight=0.5)).plan_weight == 0.5
    assert Navigator(flat, StraightLine()).plan_weight == 1.0
    assert Navigator(flat, StraightLine(), NavigatorConfig(plan_weight=0.5)).plan_weight == 1.0
    assert plan_weight(0.5, exact=True) == 1.0 and plan_weight(1) == 1.0
