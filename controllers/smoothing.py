"""Jerk-limited smoothing of the commanded twist with ruckig's velocity interface.

This is nav2's velocity smoother in open loop, with a jerk bound added: the state that is
smoothed is the previous command, not the measured velocity, because the guarantee wanted is
on the command stream itself (what the motor drivers see), and a measured acceleration at 50 Hz
is mostly noise.
"""

from __future__ import annotations

import numpy as np
import ruckig

from controllers.limits import MotionLimits, clamp, finite


class VelocitySmoother:
    """(v, omega) targets in, a stream within the velocity, acceleration and jerk limits out.

    Each DoF goes time-optimally to its own target (no synchronisation): a turn correction must
    not wait for the speed to settle. Targets are clipped to the velocity limits first.
    """

    def __init__(self, limits: MotionLimits):
        self.limits = limits
        self._otg = ruckig.Ruckig(2)
        self._traj = ruckig.Trajectory(2)
        inp = ruckig.InputParameter(2)
        inp.control_interface = ruckig.ControlInterface.Velocity
        inp.synchronization = ruckig.Synchronization.No
        inp.max_velocity = [limits.max_speed, limits.max_yaw_rate]
        inp.max_acceleration = [limits.max_accel, limits.max_yaw_accel]
        inp.min_acceleration = [-limits.max_decel, -limits.max_yaw_accel]
        inp.max_jerk = [limits.max_jerk, limits.max_yaw_jerk]
        inp.target_acceleration = [0.0, 0.0]
        self._inp = inp
        self.calculations = 0
        self.reset()

    def reset(self, v: float = 0.0, omega: float = 0.0, accel: float = 0.0,
              yaw_accel: float = 0.0) -> None:
        self.velocity = np.array([finite("v", v), finite("omega", omega)])
        self.acceleration = np.array([finite("accel", accel), finite("yaw_accel", yaw_accel)])

    def step(self, v: float, omega: float, dt: float, accel: float = 0.0,
             yaw_accel: float = 0.0) -> tuple[float, float]:
        """Move the command ``dt`` seconds towards the target (v, omega) and return it.

        ``accel`` and ``yaw_accel`` are how fast the target itself is changing. Without them a
        ramping target is followed with a lag of a^2 / (2 j) (0.18 m/s at 1.2 m/s^2 and
        4 m/s^3), because every recalculation plans to arrive with zero acceleration.
        """
        dt = finite("dt", dt)
        if dt < 0:
            raise ValueError(f"dt must be non-negative, got {dt!r}")
        lim = self.limits
        target = np.array([clamp(finite("v", v), -lim.max_speed, lim.max_speed),
                           clamp(finite("omega", omega), -lim.max_yaw_rate, lim.max_yaw_rate)])
        # Inside the bounds, and none that points out of a velocity bound the target sits on.
        rate = np.array([clamp(finite("accel", accel), -0.9 * lim.max_decel, 0.9 * lim.max_accel),
                         clamp(finite("yaw_accel", yaw_accel), -0.9 * lim.max_yaw_accel,
                               0.9 * lim.max_yaw_accel)])
        bound = np.array([lim.max_speed, lim.max_yaw_rate])
        rate[np.abs(target) >= bound * 0.99] = 0.0
        if dt == 0:
            return float(self.velocity[0]), float(self.velocity[1])
        inp = self._inp
        inp.current_velocity = self.velocity.tolist()
        inp.current_acceleration = self.acceleration.tolist()
        inp.target_acceleration = rate.tolist()
        # Ruckig plans to a fixed state, but this target moves on at ``rate``. Aim where it will
        # be once the acceleration has slewed to ``rate`` at full jerk: without that lead a
        # target a few mm/s above the command but with a lower acceleration makes ruckig speed
        # up first and brake later, a lag that lets the robot overrun the reference.
        jerk = np.array([lim.max_jerk, lim.max_yaw_jerk])
        lead = np.abs(rate - self.acceleration) / jerk
        inp.target_velocity = np.minimum(np.maximum(target + rate * lead, -bound), bound).tolist()
        try:
            self._otg.calculate(inp, self._traj)
        except ruckig.RuckigError:
            inp.target_velocity = target.tolist()
            inp.target_acceleration = [0.0, 0.0]
            self._otg.calculate(inp, self._traj)
        self.calculations += 1
        # Past its own duration a DoF moves on at its target acceleration, as the target does.
        _, vel, acc = self._traj.at_time(dt)
        self.velocity = np.array(vel, dtype=float)
        self.acceleration = np.array(acc, dtype=float)
        return float(self.velocity[0]), float(self.velocity[1])

    def stopping_distance(self) -> float:
        """How far the command travels from now to rest under the limits (one ruckig calculation)."""
        inp = ruckig.InputParameter(2)
        inp.control_interface = ruckig.ControlInterface.Velocity
        inp.synchronization = ruckig.Synchronization.No
        for name in ("max_velocity", "max_acceleration", "min_acceleration", "max_jerk"):
            setattr(inp, name, getattr(self._inp, name))
        inp.current_velocity = self.velocity.tolist()
        inp.current_acceleration = self.acceleration.tolist()
        inp.target_velocity = [0.0, 0.0]
        inp.target_acceleration = [0.0, 0.0]
        traj = ruckig.Trajectory(2)
        self._otg.calculate(inp, traj)
        (distance, _), _, _ = traj.at_time(traj.duration)
        return abs(float(distance))
