"""Plan relaxation: smoothing that keeps what is already smooth, a push towards the corridor's
middle, and the policies applying it to every plan they return."""

import numpy as np
import pytest

from stepnav import methods
from stepnav.planning.field_grid import FieldGrid
from stepnav.planning.relax import RelaxConfig, relax_plan

from test_methods import observation, policy
from tiny_methods import GRID as TINY_GRID

GRID = FieldGrid()
STRAIGHT = np.c_[0.25 * np.arange(1, 9), np.zeros(8)]


def second_difference(w):
    full = np.vstack([[0.0, 0.0], w])
    return float((np.diff(full, 2, axis=0) ** 2).sum())


def wall_field(y_wall):
    """Free (1) to the left of y = y_wall, blocked (0) to its right."""
    return (GRID.centres()[..., 1] > y_wall).astype(np.float32)


def test_a_straight_evenly_spaced_plan_is_left_as_it_is():
    out = relax_plan(STRAIGHT)
    assert out.dtype == np.float32 and out.shape == (8, 2)
    assert np.allclose(out, STRAIGHT, atol=1e-6)
    # on a field that is free all round it nothing pushes it either
    assert np.allclose(relax_plan(STRAIGHT, field=np.ones(GRID.shape)), STRAIGHT, atol=1e-6)


def test_smoothing_evens_out_a_wobble_and_keeps_the_plan_s_end():
    wobble = STRAIGHT + np.c_[np.zeros(8), 0.05 * (-1.0) ** np.arange(8)]
    out = relax_plan(wobble)
    assert second_difference(out) < 0.1 * second_difference(wobble)
    assert np.array_equal(out[-1], wobble[-1].astype(np.float32))  # the last waypoint stays
    assert np.abs(out[:-1, 1]).max() < 0.05  # towards the line, not past it
    assert np.allclose(relax_plan(wobble, RelaxConfig(iterations=0)), wobble, atol=1e-6)


def test_a_plan_along_a_wall_is_pushed_away_from_it_and_only_where_the_field_is_low():
    field = wall_field(0.0)  # blocked at y < 0: the straight plan runs along the wall's edge
    out = relax_plan(STRAIGHT, field=field)
    moved = out[:, 1] - STRAIGHT[:, 1]
    assert (moved > 0.005).all()  # every waypoint away from the wall, to +y
    assert (GRID.sample(field, out) > GRID.sample(field, STRAIGHT)).all()
    assert moved.max() < 10 * 0.01 * 5  # iterations x push x the largest gradient of a blurred step
    assert np.abs(out[:, 0] - STRAIGHT[:, 0]).max() < 0.01  # across the wall, not along it
    # without a push only the smoothing applies, and a straight line stays put
    assert np.allclose(relax_plan(STRAIGHT, RelaxConfig(push=0.0), field), STRAIGHT, atol=1e-6)
    # far enough from the wall the field is above the threshold and nothing moves
    assert np.allclose(relax_plan(STRAIGHT, field=wall_field(-1.0)), STRAIGHT, atol=1e-6)


def test_bad_input_is_refused_by_name():
    with pytest.raises(ValueError, match="waypoints must have shape"):
        relax_plan(np.zeros((8, 3)))
    with pytest.raises(ValueError, match="waypoints must be finite"):
        relax_plan(np.full((8, 2), np.nan))
    with pytest.raises(ValueError, match=r"field must have shape \(64, 64\)"):
        relax_plan(STRAIGHT, field=np.ones((5, 5)))
    for bad in ({"iterations": -1}, {"iterations": 1.5}, {"smoothing": 0.7}, {"push": -1.0},
                {"threshold": 2.0}, {"field_sigma": float("nan")}):
        with pytest.raises(ValueError, match=f"RelaxConfig.{next(iter(bad))}"):
            RelaxConfig(**bad)
    with pytest.raises(ValueError, match="relax must be a RelaxConfig or None"):
        policy("stepnav", relax={"iterations": 3})
    with pytest.raises(ValueError, match="relax must be a RelaxConfig or None"):
        policy("flownav", relax=3)


@pytest.mark.parametrize("name", ["stepnav", "stepnav-regress", "flownav"])
def test_a_policy_returns_its_refined_plan_relaxed_on_its_own_field(name):
    ob = observation()
    raw = policy(name, seed=3, relax=None).plan(ob, steps=2)
    plan = policy(name, seed=3, relax=RelaxConfig()).plan(ob, steps=2)
    field = raw.field if raw.field.shape == TINY_GRID.shape else None
    assert (field is not None) == (name == "stepnav")  # the regressing model has no field
    assert np.array_equal(plan.waypoints,
                          relax_plan(raw.waypoints, RelaxConfig(), field, TINY_GRID))
    assert plan.timings["relax_ms"] >= 0 and plan.timings["total_ms"] >= plan.timings["relax_ms"]


def test_stepnav_relaxes_by_default_and_the_variants_switch_it():
    spec = methods.get("stepnav-unrelaxed")
    assert spec.base == "stepnav" and spec.runtime == {"relax": None} and not spec.trainable
    assert policy("stepnav-unrelaxed").relax is None and policy("stepnav").relax == RelaxConfig()
    for name in ("vint", "nomad", "navibridger", "flownav"):  # as published, unless -smoothed
        smoothed = methods.get(f"{name}-smoothed")
        assert smoothed.base == name and not smoothed.trainable
        assert policy(name).relax is None and policy(f"{name}-smoothed").relax == RelaxConfig()


def test_the_depth_variant_relaxes_on_the_learned_field_capped_by_what_depth_sees():
    from stepnav.planning.depth_field import obstacle_field
    from stepnav.planning.stop_short import stop_short

    spec = methods.get("stepnav-depthrelax")
    assert spec.base == "stepnav" and spec.runtime == {"relax_depth": True} and not spec.trainable
    pol = policy("stepnav-depthrelax", seed=3)
    assert pol.needs_depth and not policy("stepnav").needs_depth
    ob = observation()
    raw = policy("stepnav", seed=3, relax=None).plan(ob, steps=2)
    plan = pol.plan(ob, steps=2)
    seen = obstacle_field(ob.depth, TINY_GRID, pol.depth_config)
    assert 0 < (seen < 1).mean() < 1  # the depth image holds an obstacle on this grid
    # prior, refinement and the field it returns are StepNav's; only the relaxation differs
    assert np.array_equal(plan.priors, raw.priors) and plan.chosen == raw.chosen
    assert np.array_equal(plan.field, raw.field)
    expect = relax_plan(raw.waypoints, RelaxConfig(), np.minimum(raw.field, seen), TINY_GRID)
    assert np.array_equal(plan.waypoints, expect)
    assert not np.array_equal(plan.waypoints, policy("stepnav", seed=3).plan(ob, steps=2).waypoints)
    with pytest.raises(ValueError, match="relax_depth=True needs PolicyObservation.depth"):
        pol.plan(observation(depth=False))
    # -depthsafe cuts that plan short of what depth sees in its way
    spec = methods.get("stepnav-depthsafe")
    assert spec.runtime == {"relax_depth": True, "stop_depth": True} and not spec.trainable
    safe = policy("stepnav-depthsafe", seed=3).plan(ob, steps=2)
    assert np.array_equal(safe.waypoints, stop_short(expect, seen, TINY_GRID))
    with pytest.raises(ValueError, match="stop_depth=True needs PolicyObservation.depth"):
        policy("stepnav", stop_depth=True).plan(observation(depth=False))
    with pytest.raises(ValueError, match="stop_depth must be True or False"):
        policy("stepnav", stop_depth="yes")
    with pytest.raises(ValueError, match="relax_depth=True needs a relaxation"):
        policy("stepnav", relax=None, relax_depth=True)
    with pytest.raises(ValueError, match="relax_depth must be True or False"):
        policy("stepnav", relax_depth=1)


def test_a_depthsafe_baseline_gets_stepnavs_treatment_on_stepnavs_grid():
    from stepnav.planning.depth_field import obstacle_field
    from stepnav.planning.stop_short import stop_short

    ob = observation()
    for name in ("vint", "nomad", "navibridger", "flownav"):
        spec = methods.get(f"{name}-depthsafe")
        assert spec.base == name and not spec.trainable
        raw = policy(name, seed=3).plan(ob, steps=2)
        pol = policy(f"{name}-depthsafe", seed=3)
        assert pol.needs_depth and not policy(name).needs_depth
        seen = obstacle_field(ob.depth, GRID)
        assert (seen < 1).any()
        expect = stop_short(relax_plan(raw.waypoints, RelaxConfig(), seen, GRID), seen, GRID)
        assert np.array_equal(pol.plan(ob, steps=2).waypoints, expect)
    with pytest.raises(ValueError, match="stop_depth=True needs PolicyObservation.depth"):
        policy("flownav", stop_depth=True).plan(observation(depth=False))
