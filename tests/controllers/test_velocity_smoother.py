import numpy as np
import pytest

from controllers.limits import JACKAL_LIMITS
from controllers.path import Path
from controllers.reference import ArcLengthReference
from controllers.smoothing import VelocitySmoother

DT = 0.02
L = JACKAL_LIMITS


def stream(smoother, targets, rates=None):
    out = []
    for i, (v, w) in enumerate(targets):
        a = (0.0, 0.0) if rates is None else rates[i]
        out.append(smoother.step(v, w, DT, *a))
    return np.array(out)


def check_limits(cmd):
    accel = np.diff(cmd, axis=0) / DT
    jerk = np.diff(accel, axis=0) / DT
    assert np.abs(cmd[:, 0]).max() <= L.max_speed + 1e-9
    assert np.abs(cmd[:, 1]).max() <= L.max_yaw_rate + 1e-9
    assert accel[:, 0].max() <= L.max_accel + 1e-6 and accel[:, 0].min() >= -L.max_decel - 1e-6
    assert np.abs(accel[:, 1]).max() <= L.max_yaw_accel + 1e-6
    assert np.abs(jerk[:, 0]).max() <= L.max_jerk + 1e-6
    assert np.abs(jerk[:, 1]).max() <= L.max_yaw_jerk + 1e-6


def test_steps_are_jerk_limited_and_reach_the_target():
    s = VelocitySmoother(L)
    cmd = stream(s, [(1.0, 1.0)] * 100 + [(-0.5, -3.0)] * 150)
    check_limits(np.vstack([[0.0, 0.0], cmd]))
    assert cmd[99] == pytest.approx((1.0, 1.0), abs=1e-9)
    assert cmd[-1] == pytest.approx((-0.5, -3.0), abs=1e-9)
    # 0 -> 1 m/s at 1 m/s^2 with 4 m/s^3: 1.25 s
    first = int(np.argmax(cmd[:, 0] >= 1.0 - 1e-9))
    assert first * DT == pytest.approx(1.0 / 1.0 + 1.0 / 4.0, abs=2 * DT)


def test_targets_beyond_limits_are_clipped():
    s = VelocitySmoother(L)
    cmd = stream(s, [(5.0, -9.0)] * 300)
    assert cmd[-1] == pytest.approx((L.max_speed, -L.max_yaw_rate))


def test_random_targets_never_break_limits():
    rng = np.random.default_rng(0)
    s = VelocitySmoother(L)
    targets = np.repeat(rng.uniform([-1, -4], [2, 4], size=(60, 2)), 5, axis=0)
    rates = rng.uniform(-1, 1, size=(len(targets), 2))
    cmd = stream(s, targets, rates)
    check_limits(np.vstack([[0.0, 0.0], cmd]))


def test_braking_reference_is_followed_without_lag():
    # The target is a reference braking to rest: given its rate, the command follows it within
    # a few mm/s; without, it lags by up to a^2 / (2 j) = 0.18 m/s and stops late.
    ref = ArcLengthReference(Path.through(np.array([[0.0, 0.0], [2.0, 0.0]])), L.scaled(0.8), v=1.0)
    points = [ref.step(DT) for _ in range(150)]
    targets = [(p.v, 0.0) for p in points]
    lead = VelocitySmoother(L)
    lead.reset(1.0, 0.0)
    lag = VelocitySmoother(L)
    lag.reset(1.0, 0.0)
    with_rate = stream(lead, targets, [(p.a, 0.0) for p in points])
    without = stream(lag, targets)
    v = np.array(targets)[:, 0]
    assert np.abs(with_rate[:, 0] - v).max() < 0.02
    assert (without[:, 0] - v).max() > 0.1
    assert with_rate[:, 0].min() > -0.01  # no undershoot below rest
    check_limits(np.vstack([[1.0, 0.0], with_rate]))


def test_stopping_distance_and_validation():
    s = VelocitySmoother(L)
    s.reset(1.0, 2.0)
    assert s.stopping_distance() == pytest.approx(L.braking_distance(1.0), rel=1e-6)
    with pytest.raises(ValueError, match="dt"):
        s.step(0.0, 0.0, -1.0)
    with pytest.raises(ValueError, match="v"):
        s.step(np.nan, 0.0, DT)
