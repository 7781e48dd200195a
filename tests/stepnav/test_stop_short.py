"""A plan cut short before an obstacle in its way, and left alone when its way is clear."""

import numpy as np
import pytest

from stepnav.planning.field_grid import FieldGrid
from stepnav.planning.stop_short import stop_short

GRID = FieldGrid()
STRAIGHT = np.c_[0.25 * np.arange(1, 9), np.zeros(8)]


def blocked_beyond(x):
    """Free (1) before x metres ahead, blocked (0) from there on."""
    return (GRID.centres()[..., 0] < x).astype(np.float32)


def test_a_clear_plan_comes_back_unchanged():
    out = stop_short(STRAIGHT, np.ones(GRID.shape, np.float32), GRID)
    assert out.dtype == np.float32 and np.array_equal(out, STRAIGHT.astype(np.float32))
    # an obstacle beside the plan is the relaxation's business, not a reason to stop
    beside = (np.abs(GRID.centres()[..., 1]) < 1.0).astype(np.float32)
    assert np.array_equal(stop_short(STRAIGHT, beside, GRID), STRAIGHT.astype(np.float32))


@pytest.mark.parametrize("wall_x", [0.8, 1.3, 1.9])
def test_a_plan_into_an_obstacle_ends_before_it_with_as_many_waypoints(wall_x):
    field = blocked_beyond(wall_x)
    out = stop_short(STRAIGHT, field, GRID, blocked=0.2, standoff=0.0)
    assert out.shape == STRAIGHT.shape
    end = out[-1]
    assert GRID.sample(field, end) >= 0.2  # the end itself is free, a check step on is not
    assert GRID.sample(field, end + [0.021, 0.0]) < 0.2
    assert wall_x - GRID.dx < end[0] < wall_x + GRID.dx
    kept = STRAIGHT[:, 0] < end[0]
    assert np.array_equal(out[kept], STRAIGHT[kept].astype(np.float32))  # the way there is kept
    assert (out[~kept] == end).all()  # the rest waits at the end
    assert (np.diff(out[:, 0]) >= 0).all()


def test_the_standoff_is_arc_length_back_along_the_plan():
    bend = np.array([[0.25, 0], [0.5, 0], [0.75, 0], [1.0, 0], [1.0, 0.25], [1.0, 0.5],
                     [1.0, 0.75], [1.0, 1.0]])
    field = (GRID.centres()[..., 1] < 0.85).astype(np.float32)  # blocked from y = 0.85 on
    touch = stop_short(bend, field, GRID, standoff=0.0)[-1]
    assert 0.75 < touch[1] < 0.95 and touch[0] == pytest.approx(1.0)
    out = stop_short(bend, field, GRID, standoff=0.5)
    # 0.5 m back round the corner: 1.0 + touch_y - 0.5 along the plan
    assert np.linalg.norm(out[-1] - [1.0, touch[1] - 0.5]) < 0.03
    assert np.array_equal(out[:4], bend[:4].astype(np.float32)) and (out[5:] == out[-1]).all()
    short = stop_short(bend, field, GRID, standoff=2.0)  # more than the way there: hold
    assert np.array_equal(short, np.zeros_like(short))


def test_an_obstacle_at_the_robot_holds_it_where_it_is():
    out = stop_short(STRAIGHT, np.zeros(GRID.shape, np.float32), GRID)
    assert np.array_equal(out, np.zeros_like(out))


def test_bad_arguments_are_refused_by_name():
    with pytest.raises(ValueError, match="waypoints must be a finite"):
        stop_short(np.full((8, 2), np.nan), np.ones(GRID.shape), GRID)
    with pytest.raises(ValueError, match=r"field must have shape \(64, 64\)"):
        stop_short(STRAIGHT, np.ones((4, 4)), GRID)
    with pytest.raises(ValueError, match="blocked must be in"):
        stop_short(STRAIGHT, np.ones(GRID.shape), GRID, blocked=1.5)
    with pytest.raises(ValueError, match="standoff must be"):
        stop_short(STRAIGHT, np.ones(GRID.shape), GRID, standoff=-1.0)
