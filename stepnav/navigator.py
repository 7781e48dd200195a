"""The Navigator: the one loop that drives any RobotBase with any Policy, in sim and on hardware.

Each control tick (50 Hz) it reads the base, ends the episode on arrival or collision, asks the
policy for a plan at the planning rate, hands plans to the tracker once their compute latency
has passed, and sends the tracker's command. A plan computed at robot time t from the view at
t takes effect at t + latency, where latency is a configured constant per method (``fixed``,
deterministic) or the wall time the policy took (``measured``). A slow method thus pays for its
slowness in closed loop, as it would on the robot. In simulation the loop waits for each plan
(``planning="inline"``: the scene waits too); a robot, or a simulator served over a link, runs
on the wall clock, so there the policy plans in a thread of its own (``"thread"``) and the loop
keeps commanding at its rate meanwhile; a plan then takes effect at t + latency or, if later,
when it is ready. With ``plan_weight`` below 1 each new plan is
averaged with the rest of the last one before the tracker gets it (``blend``).
"""

from __future__ import annotations

import time
from collections import deque
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field

import numpy as np

from controllers.frames import to_world
from controllers.plan import validate_plan
from controllers.tracker import Tracker, TrackerConfig
from stepnav.plan import Plan, Policy, PolicyObservation
from stepnav.planning.geometry import polyline_length, remainder, sample_arclength, to_robot_frame
from stepnav.robot_base import Observation, RobotBase

LATENCY_MODES = ("fixed", "measured")
PLANNING_MODES = ("inline", "thread")
SNAP_DISTANCE = 0.5  # m: a plan passing this close to the final goal is ended on it
# plan_weight for a learned policy's plans, chosen on val seeds (results/tuning): StepNav on
# basic indoor reached 9, 13, 15 and 14 of 30 goals at weights 1, 0.5, 0.3 and 0.2
LEARNED_PLAN_WEIGHT = 0.3


def plan_weight(weight: float | None = None, exact: bool = False) -> float:
    """The share of each new plan in the plan executed: the one home of its default and check.

    Exact plans (a privileged planner's, ``policy.exact_plans``) run as they come, 1, whatever
    is asked; learned ones weigh ``weight``, by default ``LEARNED_PLAN_WEIGHT``."""
    if exact:
        return 1.0
    if weight is None:
        return LEARNED_PLAN_WEIGHT
    if isinstance(weight, bool) or not isinstance(weight, (int, float, np.floating)) \
            or not (np.isfinite(weight) and 0 < weight <= 1):
        raise ValueError(f"plan_weight must be a number in (0, 1], got {weight!r}")
    return float(weight)


@dataclass(frozen=True)
class NavigatorConfig:
    """``subgoal_radius``: an intermediate subgoal counts as passed this close (the final goal
    needs ``goal_radius``, the paper's 0.2 m). ``max_plans``: the paper's 500 planning steps.
    ``plan_weight``: the share of each new plan in the plan executed, the rest being the last
    executed plan from where the robot is now (see ``blend``); 1 executes plans as they come.
    None leaves it to ``plan_weight(exact=policy.exact_plans)``: exact plans (the expert's) as
    they come, learned ones at ``LEARNED_PLAN_WEIGHT``."""

    plan_hz: float = 4.0
    context: int = 4  # frames given to the policy, oldest first, at the camera's rate
    latency: str = "fixed"
    fixed_latency: float = 0.05  # s, used when latency == "fixed"
    planning: str = "inline"  # or "thread": the policy plans beside the control loop
    goal_radius: float = 0.2
    subgoal_radius: float = 0.6
    max_plans: int = 500
    plan_weight: float | None = None
    tracker: TrackerConfig = field(default_factory=TrackerConfig)

    def __post_init__(self) -> None:
        for name in ("plan_hz", "goal_radius", "subgoal_radius"):
            value = getattr(self, name)
            if not np.isfinite(value) or value <= 0:
                raise ValueError(f"{name} must be positive, got {value!r}")
        if self.latency not in LATENCY_MODES:
            raise ValueError(f"latency must be one of {LATENCY_MODES}, got {self.latency!r}")
        if self.planning not in PLANNING_MODES:
            raise ValueError(f"planning must be one of {PLANNING_MODES}, got {self.planning!r}")
        if not np.isfinite(self.fixed_latency) or self.fixed_latency < 0:
            raise ValueError(f"fixed_latency must be >= 0 s, got {self.fixed_latency!r}")
        if self.plan_weight is not None:
            plan_weight(self.plan_weight)
        for name in ("context", "max_plans"):
            value = getattr(self, name)
            if not isinstance(value, (int, np.integer)) or value < 1:
                raise ValueError(f"{name} must be a positive integer, got {value!r}")


@dataclass(frozen=True)
class Waypoint:
    """A (sub)goal of a route: its world position and, when known, its goal image."""

    position: np.ndarray  # (2,) world metres
    image: np.ndarray | None = None


@dataclass
class Trace:
    """What one episode did, at the control rate."""

    stamps: list = field(default_factory=list)
    poses: list = field(default_factory=list)
    commands: list = field(default_factory=list)
    plans: list = field(default_factory=list)  # (stamp_applied, pose_at_plan, Plan)
    rejected: list = field(default_factory=list)  # (stamp, reason)
    compute_ms: list = field(default_factory=list)
    outcome: str = "running"  # success | collision | timeout
    subgoals_passed: int = 0

    @property
    def positions(self) -> np.ndarray:
        return np.array([p[:2] for p in self.poses]) if self.poses else np.zeros((0, 2))


class Navigator:
    def __init__(self, base: RobotBase, policy: Policy, config: NavigatorConfig = NavigatorConfig(),
                 clock=time.perf_counter):
        self.base, self.policy, self.config, self._clock = base, policy, config, clock
        self.plan_weight = plan_weight(config.plan_weight, bool(getattr(policy, "exact_plans", False)))
        self.tracker = Tracker(config.tracker)
        self.control_period = config.tracker.control_period
        self.plan_period = 1.0 / config.plan_hz
        if self.plan_period < self.control_period - 1e-9:
            raise ValueError(f"plan_hz {config.plan_hz} exceeds the control rate "
                             f"{config.tracker.control_hz} Hz")

    def run(self, route: list[Waypoint], on_tick=None) -> Trace:
        """Drive through ``route`` (subgoals in order, the last is the goal) until an outcome.

        ``on_tick(observation, trace)``, when given, is called every control tick (recording).
        """
        if not route:
            raise ValueError("route must hold at least one waypoint (the goal)")
        self.tracker.reset()
        self._executed = None  # the last plan, world frame, from the pose it was made at
        planner = ThreadPoolExecutor(1, thread_name_prefix="navigator-plan") \
            if self.config.planning == "thread" else None
        try:
            return self._loop(route, on_tick, planner)
        finally:
            if planner is not None:
                planner.shutdown(wait=True)  # at most the one plan in flight

    def _loop(self, route: list[Waypoint], on_tick, planner: ThreadPoolExecutor | None) -> Trace:
        cfg = self.config
        trace, frames = Trace(), deque(maxlen=cfg.context)
        pending: deque[tuple[float, np.ndarray, Plan, bool]] = deque()
        target, next_plan, planned, in_flight = 0, None, 0, None
        planned_view = None  # the stamp of the newest frame the last plan saw
        while True:
            obs = self.base.observe()
            now = obs.stamp
            if not frames or frames[-1][0] != obs.image_stamp:
                frames.append((obs.image_stamp, obs.image))
            trace.stamps.append(now)
            trace.poses.append(np.asarray(obs.pose, dtype=float).copy())
            # A subgoal counts as passed when the robot comes near it or near any later one:
            # going round an obstacle may skirt a subgoal by more than the radius.
            near = [i for i in range(target, len(route) - 1)
                    if np.linalg.norm(route[i].position - obs.pose[:2]) < cfg.subgoal_radius]
            if near:
                trace.subgoals_passed += near[-1] + 1 - target
                target = near[-1] + 1
            goal = route[target]
            final = target == len(route) - 1
            if obs.collided:
                trace.outcome = "collision"
            elif np.linalg.norm(route[-1].position - obs.pose[:2]) < cfg.goal_radius:
                trace.outcome = "success"
            if in_flight is not None and in_flight.done():
                pending.append(in_flight.result())  # its stamp may have passed: applied now
                in_flight = None
            while pending and pending[0][0] <= now + 1e-9:
                self._apply(pending.popleft(), trace)
            due = next_plan is None or now >= next_plan - 1e-9
            if due and planner is not None and frames and frames[-1][0] == planned_view \
                    and now < next_plan + self.plan_period:
                # On the wall clock a slot's frame arrives just after the slot: wait for it (at
                # most a period), as in simulation each plan sees the view of its instant.
                due = False
            if trace.outcome == "running" and in_flight is None and due:
                if planned >= cfg.max_plans:
                    trace.outcome = "timeout"
                else:
                    # A planner slower than the planning period skips slots instead of
                    # planning on every tick and starving the control loop.
                    next_plan = (now if next_plan is None else next_plan) + self.plan_period
                    if next_plan <= now:
                        next_plan = now + self.plan_period
                    planned += 1
                    planned_view = frames[-1][0] if frames else None
                    if planner is not None:
                        in_flight = planner.submit(self._plan, obs, list(frames), goal, final,
                                                   trace)
                    else:
                        pending.append(self._plan(obs, frames, goal, final, trace))
                        if pending[-1][0] <= now + 1e-9:  # zero latency: in force this tick
                            self._apply(pending.pop(), trace)
            if on_tick is not None:
                on_tick(obs, trace)
            if trace.outcome != "running":
                self.base.stop()
                return trace
            v, omega = self.tracker.update(obs.pose, obs.velocity, now)
            trace.commands.append((v, omega))
            self.base.command(v, omega)
            self.base.advance(self.control_period)

    def _plan(self, obs: Observation, frames, goal: Waypoint, final: bool, trace: Trace):
        context = np.stack([image for _, image in frames])
        if len(context) < self.config.context:  # the first ticks: repeat the oldest view
            pad = np.repeat(context[:1], self.config.context - len(context), axis=0)
            context = np.concatenate([pad, context])
        goal_robot = to_robot_frame(obs.pose, goal.position)
        # a depth image or a privileged field, for the methods that read them, when the base
        # provides them
        depth, field = (obs.extras.get(k) for k in ("depth", "field"))
        request = PolicyObservation(context=context, goal_image=goal.image,
                                    goal_position=goal_robot, speed=float(obs.velocity[0]),
                                    depth=depth if isinstance(depth, np.ndarray) else None,
                                    field=field if isinstance(field, np.ndarray) else None)
        start = self._clock()
        plan = self.policy.plan(request)
        compute = self._clock() - start
        trace.compute_ms.append(1e3 * compute)
        latency = compute if self.config.latency == "measured" else self.config.fixed_latency
        waypoints, reaches_goal = _end_at_goal(np.asarray(plan.waypoints, float), goal_robot,
                                               final)
        pose = np.asarray(obs.pose, float).copy()
        tracker = self.config.tracker
        try:
            validate_plan(waypoints, tracker.max_plan_range, tracker.max_waypoints)
            usable = True
        except ValueError:  # the tracker refuses it and says why; the next plan starts afresh
            usable = False
        if usable and not reaches_goal and self._executed is not None \
                and self.plan_weight < 1:
            waypoints = blend(self._executed, waypoints, pose, self.plan_weight)
        self._executed = to_world(np.vstack([[0.0, 0.0], waypoints]), pose) if usable else None
        plan.waypoints = waypoints
        return obs.stamp + latency, pose, plan, reaches_goal

    def _apply(self, item, trace: Trace) -> None:
        stamp, pose, plan, reaches_goal = item
        try:
            self.tracker.set_plan(plan.waypoints, pose, stamp, is_goal_final=reaches_goal)
        except ValueError as exc:  # the tracker keeps the last valid plan, or stops when stale
            trace.rejected.append((stamp, str(exc)))
            return
        trace.plans.append((stamp, pose, plan))


def blend(executed: np.ndarray, waypoints: np.ndarray, pose: np.ndarray,
          weight: float) -> np.ndarray:
    """``weight`` times the new plan plus the rest times the last executed plan, in the world
    frame, station by station along each from the robot (waypoint ``k`` of each at the same arc
    length), back in the robot frame.

    A learned plan is one noisy guess per view, and where a door leaves the base a hand's width
    on either side, a guess off by that much clips a jamb. Averaging each plan with the last
    executed one is an exponential average over the views, with a lag of (1 - weight) / weight
    plans. ``executed`` (N, 2) starts at the pose it was planned from; its rest is taken from
    the point nearest to the robot. Where it is shorter than the new plan its last point
    repeats, which shortens the plan by about the share ``1 - weight`` of the distance driven
    since.
    """
    here = pose[:2]
    spacing = np.linalg.norm(np.diff(np.vstack([[0.0, 0.0], waypoints]), axis=0), axis=1)
    lengths = np.cumsum(spacing)
    new = to_world(waypoints, pose)
    rest = np.vstack([here, remainder(executed, here)])
    old = sample_arclength(rest, lengths)
    return to_robot_frame(pose, weight * new + (1.0 - weight) * old)


def _end_at_goal(waypoints: np.ndarray, goal: np.ndarray, final: bool) -> tuple[np.ndarray, bool]:
    """When the final goal lies within the plan's reach, end the plan on the goal itself.

    The policy's last waypoints near a goal are a learned guess; the goal position is known.
    The plan is cut where it comes closest to the goal, and the goal appended, so the tracker's
    final approach converges on the true goal and stops.
    """
    if not final or not np.isfinite(waypoints).all() or waypoints.ndim != 2 or len(waypoints) == 0:
        return waypoints, False
    reach = polyline_length(np.vstack([[0.0, 0.0], waypoints]))
    if np.linalg.norm(goal) > reach:
        return waypoints, False
    gaps = np.linalg.norm(waypoints - goal, axis=1)
    closest = int(np.argmin(gaps))
    # Only a plan that itself arrives near the goal ends on it: a goal within reach as the
    # crow flies may lie behind a wall, with the plan going round.
    if gaps[closest] > SNAP_DISTANCE:
        return waypoints, False
    return np.vstack([waypoints[:closest], goal[None]]), True
