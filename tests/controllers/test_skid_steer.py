import numpy as np
import pytest

from controllers.skid_steer import JACKAL, SkidSteer


def test_round_trip_inside_limits():
    for v, omega in [(0.5, 0.3), (-0.2, 1.0), (1.0, -0.5), (0.0, 0.0)]:
        assert JACKAL.twist(*JACKAL.wheel_speeds(v, omega)) == pytest.approx((v, omega), abs=1e-12)


def test_turning_in_place_uses_the_effective_track():
    left, right = JACKAL.wheel_speeds(0.0, 1.0)
    half = 0.5 * 0.37559 * 2.70
    assert right == pytest.approx(half / 0.098)
    assert left == pytest.approx(-half / 0.098)


def test_saturation_keeps_curvature():
    v, omega = JACKAL.saturate(1.8, 2.0)  # needs a wheel faster than 2 m/s
    assert omega / v == pytest.approx(2.0 / 1.8)
    left, right = JACKAL.wheel_speeds(v, omega)
    assert max(abs(left), abs(right)) == pytest.approx(JACKAL.max_wheel_speed)


def test_body_limits_clip_first():
    assert JACKAL.saturate(5.0, 0.0) == pytest.approx((2.0, 0.0))
    v, omega = JACKAL.saturate(0.0, 9.0)
    assert v == pytest.approx(0.0) and 0 < omega <= 4.0


@pytest.mark.parametrize("field", ["wheel_radius", "track", "track_multiplier", "max_wheel_speed",
                                   "max_speed", "max_yaw_rate"])
def test_rejects_bad_geometry(field):
    kwargs = dict(wheel_radius=0.1, track=0.4, track_multiplier=1.0, max_wheel_speed=10.0,
                  max_speed=1.0, max_yaw_rate=1.0)
    kwargs[field] = -1.0
    with pytest.raises(ValueError, match=field):
        SkidSteer(**kwargs)


def test_rejects_nan_commands():
    with pytest.raises(ValueError, match="omega"):
        JACKAL.wheel_speeds(0.1, np.nan)
