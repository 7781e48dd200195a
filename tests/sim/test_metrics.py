"""The paper's metrics against closed-form cases."""

import numpy as np
import pytest

from sim.pipelines.metrics import (SPL, Collision, EpisodeRecord, MinimumSnap, Success, aggregate,
                         evaluate, snap_integral)


def _episode(positions, collided=False, reached=True, shortest=1.0, hz=50.0):
    return EpisodeRecord(np.asarray(positions), hz, np.zeros(2), shortest, collided, reached)


def test_success_and_collision():
    line = np.c_[np.linspace(0, 1, 51), np.zeros(51)]
    assert Success()(_episode(line)) == 1.0
    assert Success()(_episode(line, collided=True)) == 0.0  # a collision is a failure
    assert Success()(_episode(line, reached=False)) == 0.0
    assert Collision()(_episode(line, collided=True)) == 1.0


def test_spl_uses_the_longer_of_executed_and_shortest():
    detour = np.array([[0, 0], [1, 1], [2, 0]], float)  # executed length 2 sqrt 2
    assert SPL()(_episode(detour, shortest=2.0)) == pytest.approx(2.0 / (2 * np.sqrt(2)))
    short = np.array([[0, 0], [1, 0]], float)  # shorter than L: capped at 1
    assert SPL()(_episode(short, shortest=2.0)) == pytest.approx(1.0)
    assert SPL()(_episode(short, shortest=2.0, reached=False)) == 0.0


def test_snap_of_a_quintic_is_exact():
    hz, duration, a = 50.0, 4.0, 0.01
    t = np.arange(0, duration + 1e-9, 1 / hz)
    positions = np.c_[a * t**5, np.zeros_like(t)]
    # x'''' = 120 a t, so the integral of its square is 14400 a^2 T^3 / 3.
    expected = 14400 * a**2 * duration**3 / 3
    assert snap_integral(positions, hz) == pytest.approx(expected, rel=0.01)


def test_snap_of_a_sinusoid():
    hz, duration, amp, w = 50.0, 2 * np.pi, 0.3, 2.0  # one full period of sin(2t) at 50 Hz
    t = np.arange(0, duration, 1 / hz)
    positions = np.c_[t, amp * np.sin(w * t)]
    expected = amp**2 * w**8 * duration / 2  # (A w^4)^2 averaged over whole periods
    assert snap_integral(positions, hz) == pytest.approx(expected, rel=0.03)


def test_snap_is_zero_for_constant_velocity_and_nan_when_too_short():
    t = np.arange(0, 3, 0.02)
    assert snap_integral(np.c_[t, 0.5 * t], 50.0) == pytest.approx(0.0, abs=1e-9)
    assert np.isnan(MinimumSnap()(_episode(np.zeros((5, 2)))))


def test_evaluate_names_all_four_metrics():
    line = np.c_[np.linspace(0, 1, 51), np.zeros(51)]
    assert set(evaluate(_episode(line))) == {"success", "spl", "collision", "snap"}


def test_aggregate_over_seed_groups():
    values = np.array([1, 0, 1, 1, 0, 0, np.nan])
    groups = np.array([0, 0, 1, 1, 2, 2, 2])
    mean, std = aggregate(values, groups)
    assert mean == pytest.approx(0.5) and std == pytest.approx(0.5)
    with pytest.raises(ValueError, match="same shape"):
        aggregate(values, groups[:-1])


def test_bad_records():
    with pytest.raises(ValueError, match="positions"):
        _episode(np.full((3, 2), np.nan))
    with pytest.raises(ValueError, match="shortest_path_length"):
        _episode(np.zeros((3, 2)), shortest=0.0)
