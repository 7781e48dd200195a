"""The 50 Hz tracker: plan in, smooth (v, omega) out.

One control period: advance the arc-length reference (ruckig, position interface), compare the
robot with it (Kanayama), saturate to what the wheels can do keeping curvature, and smooth the
result (ruckig, velocity interface) so that the command stream never exceeds the velocity,
acceleration and jerk limits. A plan older than ``plan_timeout`` stops the robot through the same
smoother, that is within the deceleration and jerk limits; a final plan ends with a point law
that puts the robot on the goal.
"""

from __future__ import annotations

import dataclasses
import enum
from dataclasses import dataclass, field

import numpy as np

from controllers.latency import CommandHistory
from controllers.limits import JACKAL_LIMITS, MotionLimits, clamp, close, finite, positive
from controllers.path import Path
from controllers.plan import distinct, to_world, validate_plan, validate_pose, validate_twist
from controllers.reference import ArcLengthReference, ReferencePoint, SpeedPolicy
from controllers.skid_steer import JACKAL, SkidSteer
from controllers.smoothing import VelocitySmoother
from controllers.tracking import GoalApproach, TrackingError, TrackingGains, kanayama, tracking_error


@dataclass(frozen=True)
class TrackerConfig:
    """Everything the tracker needs; defaults follow the Jackal.

    ``reference_headroom`` is the share of the acceleration and jerk limits the reference may
    use: the rest is for the feedback, so that the smoother clips corrections only in a
    transient. ``goal_tolerance`` 0.03 m is where the final approach stops: success in the
    benchmark is 0.2 m, the sim tests ask for 0.05 m, and the 2 cm left cover the stopping
    ramp and wheel slip. ``max_plan_range`` 10 m is beyond any planner's field (the BEV grid
    reaches 7 m) yet catches plans in the wrong units or frame. A plan that starts more
    than ``align_angle`` (26 degrees) off the robot's heading while the reference is at rest
    is met by turning in place first, as a skid-steer base does best; driving off along
    the robot's heading would sweep it sideways off the path. A new plan whose path, where the
    robot is, points more than ``realign_angle`` (57 degrees) off its heading, as after a late,
    slipping base ran past a corner, is met the same way: the reference restarts at rest where
    the robot is, so the base brakes and turns towards the path instead of swinging its rear
    round at speed into what it passed.

    Under a ``command_latency`` beyond ``latency_budget`` the reference's curvature limits (its
    lateral acceleration and feedforward yaw rate) shrink by ``latency_budget / latency``: the
    feedforward then turns the base by at most 0.1 rad within one latency, as it does within
    50 ms at full limits. What the latency predictor gets wrong (a slipping tyre, a weaker
    motor) grows with the heading change inside one latency; at 0.09-0.12 s and full limits a
    base on tyres at friction 0.3 overshot a sharp corner by 0.3 rad and, one latency late on
    each correction, wove into a wall or a kerb (val dynamics 304 and 250).
    """

    limits: MotionLimits = JACKAL_LIMITS
    speed: SpeedPolicy = field(default_factory=SpeedPolicy)
    gains: TrackingGains = field(default_factory=TrackingGains)
    drive: SkidSteer = JACKAL
    control_hz: float = 50.0
    plan_timeout: float = 1.0  # s
    reference_headroom: float = 0.8
    goal_tolerance: float = 0.02  # m
    approach_radius: float = 0.06  # m: inside it the final approach stops steering
    max_plan_range: float = 10.0  # m
    max_waypoints: int = 64
    path_resolution: float = 0.02  # m
    align_angle: float = 0.45  # rad: from rest, turn in place first above this heading error
    aligned_angle: float = 0.1  # rad: and drive off once below this
    command_latency: float = 0.0  # s from a command to the wheels; the loop closes on the pose
    # predicted that far ahead (controllers/latency.py)
    realign_angle: float = 1.0  # rad: a moving reference this far off the heading restarts at rest
    latency_budget: float = 0.05  # s of command latency that the full curvature limits allow

    def __post_init__(self) -> None:
        for name in ("control_hz", "plan_timeout", "goal_tolerance", "approach_radius",
                     "max_plan_range",
                     "path_resolution", "align_angle", "aligned_angle", "realign_angle",
                     "latency_budget"):
            positive(name, getattr(self, name))
        if not finite("command_latency", self.command_latency) >= 0:
            raise ValueError(f"command_latency must be a non-negative number of seconds, got "
                             f"{self.command_latency!r}")
        if not self.aligned_angle < self.align_angle <= np.pi:
            raise ValueError(f"align_angle must be in (aligned_angle, pi], got {self.align_angle!r}"
                             f" with aligned_angle {self.aligned_angle!r}")
        if not 0 < finite("reference_headroom", self.reference_headroom) <= 1:
            raise ValueError(f"reference_headroom must be in (0, 1], got {self.reference_headroom!r}")
        if not isinstance(self.max_waypoints, (int, np.integer)) or self.max_waypoints < 1:
            raise ValueError(f"max_waypoints must be a positive integer, got {self.max_waypoints!r}")
        if self.limits.max_speed > self.drive.max_speed:
            raise ValueError(f"limits.max_speed {self.limits.max_speed} exceeds the drive's "
                             f"{self.drive.max_speed} m/s")
        if self.limits.max_yaw_rate > self.drive.max_yaw_rate:
            raise ValueError(f"limits.max_yaw_rate {self.limits.max_yaw_rate} exceeds the drive's "
                             f"{self.drive.max_yaw_rate} rad/s")
        if self.speed.cruise_speed > self.limits.max_speed:
            raise ValueError(f"speed.cruise_speed {self.speed.cruise_speed} exceeds "
                             f"limits.max_speed {self.limits.max_speed} m/s")

    @property
    def control_period(self) -> float:
        return 1.0 / self.control_hz

    def reference_speed(self) -> SpeedPolicy:
        """``speed`` with its curvature limits scaled to the command latency (class docstring)."""
        if self.command_latency <= self.latency_budget:
            return self.speed
        k = self.latency_budget / self.command_latency
        return dataclasses.replace(self.speed, max_lateral_accel=k * self.speed.max_lateral_accel,
                                   yaw_rate_fraction=k * self.speed.yaw_rate_fraction)




# Turning in place to face a path is only worth it with this much path left ahead; on less, a
# skid-steer base scrubs more sideways while turning than the path is long.
ALIGN_MIN_LENGTH = 0.2  # m
# Slower than this (m/s) the robot counts as at rest.
STILL_SPEED = 0.05
# A robot turning in place gets a fresh reference where it stands once the resting one, carried
# from plan to plan, lies this far (m) along the new path from it (Tracker._drifted).
REST_DRIFT = 0.15


class Mode(enum.Enum):
    IDLE = "idle"  # no plan yet
    TRACKING = "tracking"  # following the reference along the plan
    APPROACH = "approach"  # the reference is at the goal; the point law closes the last cm
    ARRIVED = "arrived"  # at the goal, commanding rest
    HOLD = "hold"  # the plan is "stay here": commanding rest
    STALE = "stale"  # no fresh plan: braking to rest


class Tracker:
    """Turns plans (robot frame at planning time) into a smooth 50 Hz (v, omega) stream."""

    def __init__(self, config: TrackerConfig = TrackerConfig()):
        self.config = config
        self._reference_limits = config.limits.scaled(config.reference_headroom)
        self._reference_speed = config.reference_speed()
        self.smoother = VelocitySmoother(config.limits)
        self.in_flight = CommandHistory(config.command_latency)
        self.reset()

    def reset(self) -> None:
        self.mode = Mode.IDLE
        self.reference: ArcLengthReference | None = None
        self.reference_point: ReferencePoint | None = None
        self.error: TrackingError | None = None
        self.goal: np.ndarray | None = None
        self.plan_stamp = -np.inf
        self.stamp: float | None = None
        self.pose: np.ndarray | None = None
        self._approach: GoalApproach | None = None
        self.aligning = False
        self.smoother.reset()
        self.in_flight.reset()

    @property
    def ruckig_calculations(self) -> int:
        return self.smoother.calculations + (self.reference.calculations if self.reference else 0)

    def set_plan(self, plan, pose_at_plan_time, stamp: float, is_goal_final: bool = False) -> None:
        """Accept a plan, or raise ValueError with the reason and keep the previous one.

        ``plan`` is K x 2 waypoints in the robot frame of ``pose_at_plan_time`` (world x, y,
        yaw); ``is_goal_final`` says that the last waypoint is the goal itself.
        """
        cfg = self.config
        points = validate_plan(plan, cfg.max_plan_range, cfg.max_waypoints)
        origin = validate_pose("pose_at_plan_time", pose_at_plan_time)
        stamp = finite("stamp", stamp)
        if not isinstance(is_goal_final, (bool, np.bool_)):
            raise ValueError(f"is_goal_final must be a bool, got {is_goal_final!r}")
        world = distinct(to_world(points, origin))
        if len(world) == 1 and np.linalg.norm(world[0] - origin[:2]) > 1e-3:
            world = np.vstack([origin[:2], world])  # a lone waypoint: go there from the origin
        self.plan_stamp = stamp
        here = self.pose if self.pose is not None else origin
        if len(world) == 1:
            self.mode, self.reference, self.goal = Mode.HOLD, None, None
            return
        # The path begins level with the robot, not one waypoint spacing ahead of it.
        lead_in = float(np.linalg.norm(world[0] - origin[:2]))
        path = Path.through(world, cfg.path_resolution, lead_in=lead_in)
        goal = path.end.copy() if is_goal_final else None
        if goal is not None:
            gap = np.linalg.norm(goal - here[:2])
            if self.mode is Mode.ARRIVED and self.goal is not None and gap < cfg.approach_radius:
                # Already there: the final approach ends at most this far off, and re-arming on
                # a replan that moves the goal by millimetres would make the robot twitch.
                self.goal = goal
                return
            if self.mode is Mode.APPROACH and self.goal is not None \
                    and np.linalg.norm(goal - self.goal) < 0.1:
                self.goal = goal  # keep the point law (and its driving direction) running
                return
        if goal is not None and np.linalg.norm(goal - here[:2]) < cfg.approach_radius:
            # Too close for a profile to mean anything: the point law finishes the job.
            self.mode, self.reference, self.goal = Mode.APPROACH, None, goal
            self._approach = GoalApproach(cfg.gains, cfg.goal_tolerance, cfg.approach_radius)
            return
        rebased = None
        if self.reference is not None and self.mode in (Mode.TRACKING, Mode.APPROACH):
            rebased = self.reference.rebased(path)
            if self.aligning and self._drifted(rebased, here):
                rebased = None
        if rebased is not None:
            self.reference = rebased
        else:
            v, _ = self.smoother.velocity
            a, _ = self.smoother.acceleration
            # The heading keeps a moving robot off the other branch of a path that crosses
            # itself; a robot at rest turns in place, so the nearest point is where it starts
            # (filtered by heading, a robot that faces away from the path, as after stepping
            # aside, would start the reference on the next bend, metres ahead).
            s, _ = path.project(here[:2], heading=here[2] if abs(v) > STILL_SPEED else None)
            self.reference = ArcLengthReference(path, self._reference_limits, self._reference_speed,
                                                s=s, v=v, a=a)
        self.goal = goal
        self.mode = Mode.TRACKING
        self._approach = None

    def update(self, pose, velocity, stamp: float) -> tuple[float, float]:
        """The command (v, omega) to hold until the next update, for the robot at ``pose`` now.

        ``velocity`` (measured v, omega) seeds the command stream on the first update, so a
        tracker started on a moving robot does not command a jump. With a ``command_latency``
        the command is computed for the pose the commands in flight lead to, where it will act.
        """
        cfg = self.config
        pose = validate_pose("pose", pose)
        measured = validate_twist("velocity", velocity)
        stamp = finite("stamp", stamp)
        if self.stamp is None:
            self.smoother.reset(*measured)
            dt = cfg.control_period
        else:
            dt = stamp - self.stamp
            if dt < 0:
                raise ValueError(f"stamp {stamp} is earlier than the previous update's {self.stamp}")
        pose = self.in_flight.predict(pose, stamp)
        self.stamp, self.pose = stamp, pose
        if self.mode in (Mode.TRACKING, Mode.APPROACH, Mode.HOLD) \
                and stamp - self.plan_stamp > cfg.plan_timeout:
            self.mode, self.reference, self._approach = Mode.STALE, None, None
        v, omega, rates = 0.0, 0.0, (0.0, 0.0)
        ref, turn_in_place = None, False
        if self.mode is Mode.TRACKING and self._align(pose):
            turn_in_place = True
        elif self.mode is Mode.TRACKING:
            ref = self.reference.step(dt)
            self.reference_point = ref
            self.error = tracking_error(pose, ref.x, ref.y, ref.heading)
            if abs(self.error.heading) > cfg.realign_angle and abs(ref.v) > STILL_SPEED \
                    and self._restart_at_rest(pose):
                ref, turn_in_place = None, True
        if turn_in_place:
            cap = cfg.gains.approach_yaw_rate
            omega = float(clamp(cfg.gains.k_alpha * self.error.heading, -cap, cap))
        elif ref is not None:
            if self.goal is not None and ref.finished:
                ahead = np.dot(self.goal - pose[:2], [np.cos(pose[2]), np.sin(pose[2])])
                self._approach = GoalApproach(cfg.gains, cfg.goal_tolerance,
                                              cfg.approach_radius, forward=ahead >= 0)
                self.mode = Mode.APPROACH
            else:
                v, omega = kanayama(self.error, ref.v, ref.omega, cfg.gains)
                rates = (ref.a, ref.omega_rate)
        if self.mode is Mode.APPROACH:
            v, omega = self._approach(pose, self.goal)
            if self._approach.arrived:
                self.mode, self._approach, v, omega = Mode.ARRIVED, None, 0.0, 0.0
        feasible = self._feasible(v, omega)
        if not (close(feasible[0], v) and close(feasible[1], omega)):
            rates = (0.0, 0.0)
        command = self.smoother.step(*feasible, dt, *rates)
        self.in_flight.record(stamp, *command)
        return command

    @staticmethod
    def _drifted(rebased: ArcLengthReference, here: np.ndarray) -> bool:
        """Whether a resting reference carried onto a new plan lies more than ``REST_DRIFT``
        along it from where the robot, turning in place, stands on it.

        Re-projected from plan to plan with its own heading, the resting point walks away from
        the robot: 0.4 m in seven replans on crowd urban 274, after which the reference led the
        robot along a line 0.45 m off its path and the point law drove across a kerb end."""
        s, _ = rebased.path.project(here[:2])
        return abs(rebased.point().s - s) > REST_DRIFT

    def _restart_at_rest(self, pose: np.ndarray) -> bool:
        """Whether the reference restarted at rest where the robot is on the path, and the
        robot now turns in place towards it (not on a path too short to be worth it)."""
        path = self.reference.path
        s, _ = path.project(pose[:2])
        if path.length - s < ALIGN_MIN_LENGTH:
            return False
        self.reference = ArcLengthReference(path, self._reference_limits, self._reference_speed,
                                            s=s)
        return self._align(pose)

    def _align(self, pose: np.ndarray) -> bool:
        """Whether to turn in place towards the path instead of stepping the reference."""
        cfg = self.config
        ref = self.reference.point()
        if not self.aligning and (abs(ref.v) > STILL_SPEED or ref.finished
                                  or self.reference.path.length - ref.s < ALIGN_MIN_LENGTH):
            return False
        self.reference_point = ref
        self.error = tracking_error(pose, ref.x, ref.y, ref.heading)
        limit = cfg.aligned_angle if self.aligning else cfg.align_angle
        self.aligning = abs(self.error.heading) > limit
        return self.aligning

    def _feasible(self, v: float, omega: float) -> tuple[float, float]:
        """Within the body limits, then within the wheel limits with the curvature kept."""
        lim = self.config.limits
        v = float(clamp(v, -lim.max_speed, lim.max_speed))
        omega = float(clamp(omega, -lim.max_yaw_rate, lim.max_yaw_rate))
        return self.config.drive.saturate(v, omega)
