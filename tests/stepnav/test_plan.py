"""Plan format, observation validation and the arc-length geometry."""

import numpy as np
import pytest

from stepnav.planning.geometry import remainder, resample_arclength, sample_arclength, to_robot_frame
from stepnav.plan import Plan, PlanSpec, PolicyObservation


def _ctx(t=4):
    return np.zeros((t, 32, 32, 3), np.uint8)


def test_observation_accepts_either_goal_and_names_bad_fields():
    PolicyObservation(_ctx(), goal_position=np.array([2.0, 0.5]))
    PolicyObservation(_ctx(), goal_image=np.zeros((32, 32, 3), np.uint8), speed=0.3)
    cases = [
        (dict(context=np.zeros((4, 32, 32), np.uint8), goal_position=[1, 0]), "context"),
        (dict(context=_ctx().astype(np.float32), goal_position=[1, 0]), "context"),
        (dict(context=_ctx()), "goal"),
        (dict(context=_ctx(), goal_position=[np.nan, 0]), "goal_position"),
        (dict(context=_ctx(), goal_position=[1, 2, 3]), "goal_position"),
        (dict(context=_ctx(), goal_image=np.zeros((32, 32, 3), np.float64)), "goal_image"),
        (dict(context=_ctx(), goal_position=[1, 0], speed=float("inf")), "speed"),
        (dict(context=_ctx(), goal_position=[1, 0], field=np.zeros(64, np.float32)), "field"),
        (dict(context=_ctx(), goal_position=[1, 0], field=np.ones((8, 8), np.uint8)), "field"),
        (dict(context=_ctx(), goal_position=[1, 0], field=np.full((8, 8), 1.5)), "field"),
        (dict(context=_ctx(), goal_position=[1, 0], field=np.full((8, 8), np.nan)), "field"),
    ]
    for kwargs, name in cases:
        with pytest.raises(ValueError, match=name):
            PolicyObservation(**kwargs)


def test_plan_spec_and_chosen_prior():
    assert PlanSpec().horizon == 2.0
    with pytest.raises(ValueError, match="spacing"):
        PlanSpec(spacing=0)
    priors = np.arange(2 * 8 * 2, dtype=np.float32).reshape(2, 8, 2)
    p = Plan(waypoints=priors[1], priors=priors, weights=np.array([0.3, 0.7]), chosen=1)
    assert (p.chosen_prior == priors[1]).all()
    assert Plan(np.zeros((8, 2))).chosen_prior is None


def test_robot_frame_and_arclength_resampling():
    # robot at (1, 1) facing north: a point 2 m north is 2 m ahead, one 1 m east is 1 m right
    q = to_robot_frame([1, 1, np.pi / 2], [[1, 3], [2, 1]])
    assert np.allclose(q, [[2, 0], [0, -1]])
    path = np.array([[1.0, 0.0], [1.0, 1.0]])  # an L: 1 m ahead then 1 m left
    w = resample_arclength(path, 4, 0.5, start=[0, 0])
    assert np.allclose(w, [[0.5, 0], [1, 0], [1, 0.5], [1, 1]])
    # shorter than the horizon: the end repeats
    assert np.allclose(resample_arclength(path, 6, 0.5, start=[0, 0])[-2:], [[1, 1], [1, 1]])
    assert np.allclose(resample_arclength([[0, 0]], 3, 0.5), 0)


def test_arclength_sampling_and_the_rest_of_a_polyline():
    path = np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 1.0]])
    got = sample_arclength(path, [0.0, 0.3, 1.5, 9.0])
    assert np.allclose(got, [[0, 0], [0.3, 0], [1, 0.5], [1, 1]])  # beyond the end: the end
    with pytest.raises(ValueError, match="points"):
        sample_arclength(np.zeros((0, 2)), [0.5])
    # The rest starts at the nearest point on a segment, not at the nearest vertex.
    assert np.allclose(remainder(path, [0.6, -0.2]), [[0.6, 0], [1, 0], [1, 1]])
    assert np.allclose(remainder(path, [1.3, 0.7]), [[1, 0.7], [1, 1]])
    assert np.allclose(remainder(path, [5.0, 5.0]), [[1, 1]])
