"""Velocity, acceleration and jerk limits of the commanded body twist, and what they imply."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

# The Jackal's velocity bounds (Clearpath's datasheet): the one place they are written.
JACKAL_MAX_SPEED = 2.0  # m/s
JACKAL_MAX_YAW_RATE = 4.0  # rad/s


@dataclass(frozen=True)
class MotionLimits:
    """Bounds on the commanded (v, omega) stream.

    Velocity bounds are the Jackal's (2.0 m/s, 4.0 rad/s, Clearpath's datasheet and
    jackal_control/config/control.yaml). The acceleration bounds there (20 m/s^2, 25 rad/s^2)
    only keep the motor drivers sane; they let the command jump by 0.4 m/s in one 50 Hz period,
    which is what shakes a gearbox and makes a skid-steer base slip. The defaults here are chosen
    for smooth tracking instead:

    - ``max_accel`` 1.0 m/s^2: 0 -> 1 m/s in about 1.3 s, a tenth of g, far from wheel slip on
      any floor (friction coefficients of 0.5 and more) and about 0.4 N m per wheel on a 17 kg
      base with 0.098 m wheels.
    - ``max_decel`` 1.5 m/s^2: braking may be firmer than speeding up; from 1 m/s the base stops
      in about 0.5 m.
    - ``max_jerk`` 4.0 m/s^3: full acceleration is reached in 0.25 s, so a plan change never
      feels like a kick, yet the command lags a step change by well under a control cycle's
      worth of cross-track drift at 1 m/s.
    - ``max_yaw_accel`` 3.0 rad/s^2: nav2's velocity smoother default (3.2) rounded down.
    - ``max_yaw_jerk`` 20.0 rad/s^3: reaches full yaw acceleration in 0.15 s; the lateral
      feedback loop (natural frequency about 2.4 rad/s at 1 m/s) must not be slowed by the
      smoothing of its own output.

    ``max_accel`` bounds dv/dt from above and ``max_decel`` from below (dv/dt >= -max_decel),
    whatever the sign of v: the base drives forwards nearly always, where these are speeding up
    and braking.
    """

    max_speed: float = JACKAL_MAX_SPEED  # m/s
    max_yaw_rate: float = JACKAL_MAX_YAW_RATE  # rad/s
    max_accel: float = 1.0  # m/s^2
    max_decel: float = 1.5  # m/s^2
    max_jerk: float = 4.0  # m/s^3
    max_yaw_accel: float = 3.0  # rad/s^2
    max_yaw_jerk: float = 20.0  # rad/s^3

    def __post_init__(self) -> None:
        for name in ("max_speed", "max_yaw_rate", "max_accel", "max_decel", "max_jerk",
                     "max_yaw_accel", "max_yaw_jerk"):
            positive(name, getattr(self, name))

    def scaled(self, factor: float) -> "MotionLimits":
        """The same velocity bounds with acceleration and jerk bounds scaled by ``factor``."""
        factor = positive("factor", factor)
        return MotionLimits(self.max_speed, self.max_yaw_rate, self.max_accel * factor,
                            self.max_decel * factor, self.max_jerk * factor,
                            self.max_yaw_accel * factor, self.max_yaw_jerk * factor)

    def braking_distance(self, speed: float) -> float:
        """Distance to stop from ``speed`` at zero acceleration under max_decel and max_jerk."""
        return braking_distance(speed, self.max_decel, self.max_jerk)


def braking_distance(speed: float, decel: float, jerk: float) -> float:
    """Distance covered by the time-optimal jerk-limited stop from ``speed`` (m/s) at rest acceleration.

    The deceleration profile is a symmetric trapezoid (or triangle when the peak deceleration
    is never reached), so the speed falls point-symmetrically about the middle of the stop and
    the distance is speed * duration / 2.
    """
    speed = abs(finite("speed", speed))
    decel, jerk = positive("decel", decel), positive("jerk", jerk)
    if speed >= decel * decel / jerk:
        duration = speed / decel + decel / jerk
    else:
        duration = 2.0 * np.sqrt(speed / jerk)
    return 0.5 * speed * duration


def finite(name: str, value: float) -> float:
    try:
        value = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a finite number, got {value!r}") from None
    if not math.isfinite(value):
        raise ValueError(f"{name} must be a finite number, got {value!r}")
    return value


def clamp(value: float, lo: float, hi: float) -> float:
    """``np.clip`` of one number (NaN stays NaN), without numpy's call overhead: the 50 Hz
    loop clips a dozen scalars a tick."""
    return min(max(value, lo), hi)


def close(a: float, b: float, tol: float = 1e-9) -> bool:
    """``np.isclose(a, b, rtol=tol, atol=tol)`` for two numbers, ``a`` finite."""
    return math.isfinite(b) and abs(a - b) <= tol + tol * abs(b)


def positive(name: str, value: float) -> float:
    value = finite(name, value)
    if value <= 0:
        raise ValueError(f"{name} must be positive, got {value!r}")
    return value


JACKAL_LIMITS = MotionLimits()
