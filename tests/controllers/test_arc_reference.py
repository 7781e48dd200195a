import numpy as np
import pytest

from controllers.limits import JACKAL_LIMITS
from controllers.path import Path
from controllers.reference import ArcLengthReference, SpeedPolicy

LIMITS = JACKAL_LIMITS.scaled(0.8)
DT = 0.02


def run(ref, steps=2000):
    states = []
    for _ in range(steps):
        p = ref.step(DT)
        states.append((p.s, p.v, p.a, p.curvature))
        if p.finished:
            break
    return np.array(states)


def straight(length):
    return Path.through(np.array([[0.0, 0.0], [length, 0.0]]))


def test_profile_ends_at_rest_on_the_end_within_limits():
    ref = ArcLengthReference(straight(5.0), LIMITS)
    states = run(ref)
    s, v, a = states[:, 0], states[:, 1], states[:, 2]
    assert ref.finished and s[-1] == pytest.approx(5.0, abs=1e-6) and v[-1] == 0.0
    assert v.max() == pytest.approx(1.0, abs=1e-6)  # cruise speed reached
    assert v.min() >= -1e-9 and np.all(np.diff(s) >= -1e-9)  # never backs up
    accel = np.diff(np.concatenate([[0.0], v])) / DT
    assert accel.max() <= LIMITS.max_accel + 1e-6
    assert accel.min() >= -LIMITS.max_decel - 1e-6
    jerk = np.diff(np.concatenate([[0.0], a])) / DT
    assert np.abs(jerk).max() <= LIMITS.max_jerk + 1e-6
    # time-optimal: ~5 m at 1 m/s plus the ramps, and no dawdling
    assert len(states) * DT == pytest.approx(5.0 + 0.5 * (1 / 0.8 + 1 / 1.2) + 0.3, abs=0.3)


def test_starts_from_the_given_motion_state():
    ref = ArcLengthReference(straight(5.0), LIMITS, s=0.2, v=0.7, a=0.3)
    p = ref.step(DT)
    assert p.v == pytest.approx(0.7 + 0.3 * DT, abs=LIMITS.max_jerk * DT * DT)
    assert abs(p.a - 0.3) <= LIMITS.max_jerk * DT + 1e-9
    assert p.s == pytest.approx(0.2 + 0.7 * DT, abs=1e-3)


def test_curvature_limits_the_speed_before_the_turn():
    # 3 m straight, then a quarter circle of radius 0.5 m: v <= sqrt(1.0 * 0.5) = 0.71 m/s.
    t = np.linspace(0, np.pi / 2, 6)[1:]
    pts = np.vstack([np.column_stack([np.linspace(0, 3, 7), np.zeros(7)]),
                     np.column_stack([3 + 0.5 * np.sin(t), 0.5 * (1 - np.cos(t))])])
    path = Path.through(pts, resolution=0.01)
    ref = ArcLengthReference(path, LIMITS)
    states = run(ref)
    limit = SpeedPolicy().speed_limit(np.interp(states[:, 0], path.s, path.curvature), LIMITS.max_yaw_rate)
    assert states[:, 1].max() > 0.95  # cruising on the straight
    assert np.all(states[:, 1] <= limit + 0.02)  # and slowed down in time for the turn


def test_short_path_from_speed_brakes_past_the_end():
    ref = ArcLengthReference(straight(0.1), LIMITS, v=1.0)
    states = run(ref)
    assert ref.finished and states[-1, 1] == 0.0
    travelled = states[-1, 0]
    assert travelled == pytest.approx(LIMITS.braking_distance(1.0), abs=0.01)


def test_rebase_keeps_speed_and_acceleration():
    ref = ArcLengthReference(straight(5.0), LIMITS)
    for _ in range(40):
        ref.step(DT)
    here = ref.point()
    shifted = Path.through(np.array([[0.0, 0.05], [6.0, 0.05]]))
    moved = ref.rebased(shifted)
    p = moved.point()
    assert (p.v, p.a) == (here.v, here.a)
    assert p.s == pytest.approx(here.s, abs=1e-9) and p.y == pytest.approx(0.05)


def test_speed_policy_validation():
    with pytest.raises(ValueError, match="cruise_speed"):
        SpeedPolicy(cruise_speed=0.0)
    with pytest.raises(ValueError, match="yaw_rate_fraction"):
        SpeedPolicy(yaw_rate_fraction=1.5)


def test_curvature_rate_limits_the_speed():
    policy = SpeedPolicy()
    # A straight stretch where the curvature starts to change at 6 /m^2: v^2 dkappa/ds is held
    # at yaw_accel_fraction of the yaw-acceleration limit.
    limit = policy.speed_limit(np.array([0.0]), LIMITS.max_yaw_rate, np.array([6.0]),
                               LIMITS.max_yaw_accel)
    expected = np.sqrt(policy.yaw_accel_fraction * LIMITS.max_yaw_accel / 6.0)
    assert limit[0] == pytest.approx(expected)
    # Without a curvature rate only the curvature counts.
    assert policy.speed_limit(np.array([0.0]), LIMITS.max_yaw_rate)[0] == policy.cruise_speed
    with pytest.raises(ValueError):
        SpeedPolicy(yaw_accel_fraction=0.0)
