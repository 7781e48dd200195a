import numpy as np
import pytest

from controllers.plan import distinct, to_world, validate_plan, validate_pose, validate_twist


def test_accepts_a_plan_and_returns_floats():
    plan = validate_plan([[0.25, 0.0], [0.5, 0.1]], max_range=10.0, max_waypoints=8)
    assert plan.dtype == np.float64 and plan.shape == (2, 2)


@pytest.mark.parametrize("plan, reason", [
    ([], "shape"),
    (np.zeros((0, 2)), "empty"),
    ([[0.1, 0.2, 0.3]], "shape"),
    ([0.1, 0.2], "shape"),
    ([[0.1, np.nan]], "waypoint 0 is not finite"),
    ([[0.1, 0.0], [np.inf, 0.0]], "waypoint 1 is not finite"),
    ([[0.1, 0.0], [11.0, 0.0]], "waypoint 1 is 11.00 m"),
    ("not a plan", "plan"),
    (np.zeros((9, 2)) + 0.1, "at most 8"),
])
def test_rejects_bad_plans_with_a_reason(plan, reason):
    with pytest.raises(ValueError, match=reason):
        validate_plan(plan, max_range=10.0, max_waypoints=8)


def test_pose_and_twist_validation():
    assert validate_pose("pose", (1, 2, 3)).tolist() == [1.0, 2.0, 3.0]
    with pytest.raises(ValueError, match="pose_at_plan_time"):
        validate_pose("pose_at_plan_time", (1, 2))
    with pytest.raises(ValueError, match="velocity"):
        validate_twist("velocity", (np.nan, 0.0))


def test_to_world_rotates_then_translates():
    world = to_world(np.array([[1.0, 0.0], [0.0, 1.0]]), np.array([2.0, 3.0, np.pi / 2]))
    assert world == pytest.approx(np.array([[2.0, 4.0], [1.0, 3.0]]))


def test_distinct_drops_repeats_only():
    pts = np.array([[0, 0], [0, 0.0005], [1, 0], [1, 0], [0, 0]], dtype=float)
    assert distinct(pts).tolist() == [[0, 0], [1, 0], [0, 0]]
