"""Body twist (v, omega) <-> wheel speeds for a four-wheel skid-steer base."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from controllers.limits import JACKAL_MAX_SPEED, JACKAL_MAX_YAW_RATE, clamp, finite


@dataclass(frozen=True)
class SkidSteer:
    """Geometry and limits of a skid-steer base.

    ``track_multiplier`` scales the geometric track to the effective one: a skid-steer base turns
    slower than its wheel speeds imply because the wheels slide sideways. Its value is measured,
    not derived (robots/jackal/README.md gives the MuJoCo calibration).
    """

    wheel_radius: float  # m
    track: float  # m, between left and right wheel centres
    track_multiplier: float
    max_wheel_speed: float  # rad/s
    max_speed: float  # m/s
    max_yaw_rate: float  # rad/s

    def __post_init__(self) -> None:
        for name in ("wheel_radius", "track", "track_multiplier", "max_wheel_speed", "max_speed",
                     "max_yaw_rate"):
            value = getattr(self, name)
            if not np.isfinite(value) or value <= 0:
                raise ValueError(f"{name} must be a positive finite number, got {value!r}")

    @property
    def effective_track(self) -> float:
        return self.track * self.track_multiplier

    def wheel_speeds(self, v: float, omega: float) -> tuple[float, float]:
        """(v, omega) -> (left, right) wheel speeds in rad/s, saturated.

        Saturation first clips v and omega to the body limits, then scales both wheels by one
        factor, so the commanded curvature omega / v survives a wheel-speed limit.
        """
        v, omega = finite("v", v), finite("omega", omega)
        v = float(clamp(v, -self.max_speed, self.max_speed))
        omega = float(clamp(omega, -self.max_yaw_rate, self.max_yaw_rate))
        half = 0.5 * self.effective_track * omega
        left, right = (v - half) / self.wheel_radius, (v + half) / self.wheel_radius
        peak = max(abs(left), abs(right))
        if peak > self.max_wheel_speed:
            scale = self.max_wheel_speed / peak
            left, right = left * scale, right * scale
        return left, right

    def saturate(self, v: float, omega: float) -> tuple[float, float]:
        """The twist the base will actually drive for the command (v, omega)."""
        return self.twist(*self.wheel_speeds(v, omega))

    def twist(self, left: float, right: float) -> tuple[float, float]:
        """(left, right) wheel speeds in rad/s -> (v, omega), the inverse of ``wheel_speeds``."""
        left, right = finite("left", left), finite("right", right)
        r = self.wheel_radius
        return 0.5 * r * (left + right), r * (right - left) / self.effective_track


# Clearpath Jackal (jackal_description). Wheel-speed limit: what 2.0 m/s needs at r = 0.098 m.
# track_multiplier: measured in MuJoCo by `python -m sim.calibrate` (robots/jackal/README.md).
JACKAL = SkidSteer(
    wheel_radius=0.098,
    track=0.37559,
    track_multiplier=2.70,
    max_wheel_speed=JACKAL_MAX_SPEED / 0.098,
    max_speed=JACKAL_MAX_SPEED,
    max_yaw_rate=JACKAL_MAX_YAW_RATE,
)
