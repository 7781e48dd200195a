import numpy as np
import pytest

from controllers.limits import JACKAL_LIMITS, MotionLimits, braking_distance
from controllers.smoothing import VelocitySmoother


@pytest.mark.parametrize("field", ["max_speed", "max_yaw_rate", "max_accel", "max_decel",
                                   "max_jerk", "max_yaw_accel", "max_yaw_jerk"])
@pytest.mark.parametrize("value", [0.0, -1.0, np.nan, np.inf])
def test_rejects_non_positive_or_non_finite(field, value):
    with pytest.raises(ValueError, match=field):
        MotionLimits(**{field: value})


def test_defaults_follow_the_jackal():
    assert JACKAL_LIMITS.max_speed == 2.0 and JACKAL_LIMITS.max_yaw_rate == 4.0
    assert JACKAL_LIMITS.max_decel >= JACKAL_LIMITS.max_accel


def test_scaled_keeps_velocity_bounds():
    half = JACKAL_LIMITS.scaled(0.5)
    assert half.max_speed == JACKAL_LIMITS.max_speed
    assert half.max_jerk == pytest.approx(0.5 * JACKAL_LIMITS.max_jerk)
    assert half.max_decel == pytest.approx(0.5 * JACKAL_LIMITS.max_decel)


def test_braking_distance_closed_form():
    # Trapezoid: 1 m/s at 1.5 m/s^2 and 4 m/s^3: 1/3 + 1.5/8.
    assert braking_distance(1.0, 1.5, 4.0) == pytest.approx(1 / 3 + 1.5 / 8)
    # Triangle (peak deceleration never reached): v sqrt(v / j).
    assert braking_distance(0.1, 1.5, 4.0) == pytest.approx(0.1 * np.sqrt(0.1 / 4.0))
    assert braking_distance(0.0, 1.5, 4.0) == 0.0
    assert braking_distance(-1.0, 1.5, 4.0) == braking_distance(1.0, 1.5, 4.0)


@pytest.mark.parametrize("speed", [0.05, 0.3, 0.5625, 1.0, 2.0])
def test_braking_distance_matches_ruckig_and_integration(speed):
    smoother = VelocitySmoother(JACKAL_LIMITS)
    smoother.reset(speed, 0.0)
    expected = JACKAL_LIMITS.braking_distance(speed)
    assert smoother.stopping_distance() == pytest.approx(expected, rel=1e-6)
    dt, travelled = 0.001, 0.0
    for _ in range(10000):
        v0 = smoother.velocity[0]
        v1, _ = smoother.step(0.0, 0.0, dt)
        travelled += 0.5 * (v0 + v1) * dt
        if v1 == 0.0 and smoother.acceleration[0] == 0.0:
            break
    assert travelled == pytest.approx(expected, rel=1e-3, abs=1e-6)
