"""Time-parameterising a path with ruckig: a jerk-limited profile along its arc length.

Why along arc length and not state to state through the waypoints: a plan is 8 waypoints at
fixed spacing, replaced four times a second. One degree of freedom (s) with a speed limit that
follows curvature gives a profile that ends at rest at the last waypoint, never reverses, and
carries (s, v, a) straight across a replan by projecting onto the new path. Chained 2-D
state-to-state segments would need a velocity vector at every waypoint that the plan does not
give, and would have to be re-chained from the robot on every replan anyway.

The profile is recomputed every control period from its own state (the online, Reflexxes-style
use of ruckig), so a curvature limit ahead lowers the speed limit as soon as it comes within
braking distance, and a new plan takes effect at once without a jump in speed or acceleration.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import ruckig

from controllers.limits import MotionLimits, braking_distance, finite, positive
from controllers.path import Path

# Below this the profile would take forever to finish; a path with curvature this high is a
# turn in place for a skid-steer base and the tracking law handles it.
MIN_SPEED_LIMIT = 0.05  # m/s


@dataclass(frozen=True)
class ReferencePoint:
    """Where the robot should be now and how it should be moving (world frame)."""

    x: float
    y: float
    heading: float
    s: float  # arc length along the path
    v: float  # m/s
    a: float  # m/s^2
    curvature: float  # 1/m
    curvature_rate: float  # d(curvature)/ds, 1/m^2
    finished: bool  # at rest at the end of the profile

    @property
    def omega(self) -> float:
        return self.v * self.curvature

    @property
    def omega_rate(self) -> float:
        """d(omega)/dt = a kappa + v^2 dkappa/ds."""
        return self.a * self.curvature + self.v * self.v * self.curvature_rate


@dataclass(frozen=True)
class SpeedPolicy:
    """How fast the reference may go along a path.

    ``cruise_speed`` 1.0 m/s is the Jackal's usual indoor navigation speed (half its top
    speed). The curvature limits keep the lateral acceleration v^2 kappa below
    ``max_lateral_accel`` and the feedforward yaw rate v kappa below ``yaw_rate_fraction`` of the
    yaw-rate limit, leaving the rest for feedback.

    Where the curvature changes, the feedforward yaw acceleration v^2 dkappa/ds is held below
    ``yaw_accel_fraction`` of the yaw-acceleration limit. An S-bend that flips from one 0.7 m
    radius to the other within half a metre asks for 5 to 8 rad/s^2 at 1 m/s, two to three
    times what the command smoother lets through: the robot's yaw rate then lags the path's by
    a quarter of a second, the heading error that builds up makes the feedback ask for yet more
    yaw acceleration, and the loop, clipped at the limit on every step, settles into a heading
    oscillation of +-0.8 rad that carries the robot 0.4 m off the path and never decays. With
    only 30 % of the limit spent on the feedforward, the feedback keeps enough to stay out of
    that saturation; on bends of the usual 1.5 m radius and more the limit is above the cruise
    speed and costs nothing.
    """

    cruise_speed: float = 1.0  # m/s
    max_lateral_accel: float = 1.0  # m/s^2
    yaw_rate_fraction: float = 0.5
    yaw_accel_fraction: float = 0.3

    def __post_init__(self) -> None:
        positive("cruise_speed", self.cruise_speed)
        positive("max_lateral_accel", self.max_lateral_accel)
        for name in ("yaw_rate_fraction", "yaw_accel_fraction"):
            value = getattr(self, name)
            if not 0 < finite(name, value) <= 1:
                raise ValueError(f"{name} must be in (0, 1], got {value!r}")

    def speed_limit(self, curvature: np.ndarray, max_yaw_rate: float,
                    curvature_rate: np.ndarray | None = None,
                    max_yaw_accel: float | None = None) -> np.ndarray:
        """The speed limit at each sample; the yaw-acceleration term needs both of the last two."""
        k = np.maximum(np.abs(np.asarray(curvature, dtype=float)), 1e-9)
        limit = np.minimum(np.sqrt(self.max_lateral_accel / k),
                           self.yaw_rate_fraction * max_yaw_rate / k)
        if curvature_rate is not None and max_yaw_accel is not None:
            dk = np.maximum(np.abs(np.asarray(curvature_rate, dtype=float)), 1e-9)
            limit = np.minimum(limit, np.sqrt(self.yaw_accel_fraction * max_yaw_accel / dk))
        return np.clip(limit, MIN_SPEED_LIMIT, self.cruise_speed)


class ArcLengthReference:
    """A jerk-limited motion along ``path`` from (s, v, a) to rest at its end."""

    def __init__(self, path: Path, limits: MotionLimits, policy: SpeedPolicy = SpeedPolicy(),
                 s: float = 0.0, v: float = 0.0, a: float = 0.0):
        self.path, self.limits, self.policy = path, limits, policy
        self.s, self.v, self.a = finite("s", s), finite("v", v), finite("a", a)
        self.finished = False
        self.speed_limits = policy.speed_limit(path.curvature, limits.max_yaw_rate,
                                               path.curvature_rate, limits.max_yaw_accel)
        self.calculations = 0
        self._otg = ruckig.Ruckig(1)
        self._traj = ruckig.Trajectory(1)
        self._inp = self._input(ruckig.ControlInterface.Position)
        self._inp.target_position = [path.length]
        self._inp.min_velocity = [0.0]  # the reference never backs up along its path
        self._brake = self._input(ruckig.ControlInterface.Velocity)
        self._braking = False

    def _input(self, interface: ruckig.ControlInterface) -> ruckig.InputParameter:
        inp = ruckig.InputParameter(1)
        inp.control_interface = interface
        inp.max_acceleration = [self.limits.max_accel]
        inp.min_acceleration = [-self.limits.max_decel]
        inp.max_jerk = [self.limits.max_jerk]
        inp.max_velocity = [self.policy.cruise_speed]
        inp.target_velocity = [0.0]
        inp.target_acceleration = [0.0]
        return inp

    def window_limit(self) -> float:
        """The lowest speed limit between here and where a stop from now would end."""
        reach = braking_distance(self.v + max(self.a, 0.0) ** 2 / (2 * self.limits.max_jerk),
                                 self.limits.max_decel, self.limits.max_jerk)
        lo, hi = np.searchsorted(self.path.s, [self.s, self.s + reach + 0.05])
        window = self.speed_limits[max(lo - 1, 0):max(hi, lo) + 1]
        return float(window.min()) if len(window) else self.policy.cruise_speed

    def point(self) -> ReferencePoint:
        x, y, heading, kappa = self.path.at(self.s)
        return ReferencePoint(x, y, heading, self.s, self.v, self.a, kappa,
                              self.path.curvature_rate_at(self.s), self.finished)

    def step(self, dt: float) -> ReferencePoint:
        """Advance the profile by ``dt`` seconds (one ruckig calculation) and return the new point."""
        dt = finite("dt", dt)
        if dt < 0:
            raise ValueError(f"dt must be non-negative, got {dt!r}")
        if self.finished or dt == 0:
            return self.point()
        inp = self._brake if self._braking else self._inp
        inp.current_position = [self.s]
        inp.current_velocity = [self.v]
        inp.current_acceleration = [self.a]
        if not self._braking:
            inp.max_velocity = [self.window_limit()]
        try:
            self._otg.calculate(inp, self._traj)
        except ruckig.RuckigError:
            # Too close to the end to stop on it (a replan moved the end back): brake along the
            # path's straight continuation; the tracking law brings the robot back.
            self._braking = True
            inp = self._brake
            inp.current_position = [self.s]
            inp.current_velocity = [self.v]
            inp.current_acceleration = [self.a]
            self._otg.calculate(inp, self._traj)
        self.calculations += 1
        duration = self._traj.duration
        (s,), (v,), (a,) = self._traj.at_time(min(dt, duration))
        self.s, self.v, self.a = s, v, a
        if dt >= duration:
            self.v, self.a, self.finished = 0.0, 0.0, True
        return self.point()

    def rebased(self, path: Path) -> "ArcLengthReference":
        """The same motion state carried onto ``path``, at the projection of the current point."""
        here = self.point()
        s, _ = path.project((here.x, here.y), heading=here.heading)
        return ArcLengthReference(path, self.limits, self.policy, s=s, v=self.v, a=self.a)

