"""bench.plan_error: the expert against itself errs by nothing; a method's error is measured
on every plan of the expert's drive; bad arguments are refused by name."""

import json

import numpy as np
import pytest

from bench import plan_error
from stepnav import methods


def test_plan_error_is_the_largest_gap_over_the_shared_waypoints():
    ref = np.array([[0.25, 0.0], [0.5, 0.0], [0.75, 0.0], [1.0, 0.0]])
    plan = ref + np.array([[0.0, 0.1], [0.0, -0.3], [0.0, 0.0], [0.0, 2.0]])
    assert plan_error.plan_error(plan, ref, 3) == pytest.approx(0.3)
    assert plan_error.plan_error(plan, ref, 8) == pytest.approx(2.0)
    assert plan_error.plan_error(plan, ref[:1], 8) == pytest.approx(0.1)  # a plan ending early
    with pytest.raises(ValueError, match="at least one waypoint"):
        plan_error.plan_error(plan, ref[:0], 4)


def test_the_expert_against_itself_errs_by_nothing(capsys):
    assert plan_error.main(["--method", "expert", "--kinds", "indoor", "--splits", "train",
                            "--episodes", "1", "--max-plans", "40"]) == 0
    out = capsys.readouterr().out.strip().splitlines()
    assert out[2].startswith("| split | kind |") and out[4].startswith("| train | indoor | 1 | 40 |")
    row = json.loads(out[-1])["rows"][0]
    assert row["plans"] == 40
    assert row["median_m"] == row["p90_m"] == row["over_tolerance"] == 0.0


def test_an_untrained_policy_is_measured_on_every_plan():
    policy = methods.untrained_policy("stepnav", device="cpu")
    outcome, errors = plan_error.drive("indoor", 1, policy, 4, max_plans=30)
    assert outcome == "timeout" and len(errors) == 30  # the expert drives, and is cut short
    assert np.isfinite(errors).all() and np.median(errors) > 0.05
    summary = plan_error.summarise(errors, 0.15)
    assert summary["plans"] == 30 and summary["median_m"] <= summary["p90_m"]


def test_a_map_field_policy_plans_on_the_map_field_of_the_expert_drive():
    policy = methods.untrained_policy("stepnav-mapfield", device="cpu")
    fields = []
    plan = policy.plan

    def recording(observation, steps=None):
        fields.append(observation.field)
        return plan(observation, steps)

    policy.plan = recording
    outcome, errors = plan_error.drive("indoor", 1, policy, 4, max_plans=10)
    assert outcome == "timeout" and len(errors) == 10 and np.isfinite(errors).all()
    assert all(f is not None and f.shape == policy.cfg.grid.shape for f in fields)
    assert fields[0][tuple(policy.cfg.grid.robot_cell())] > 0.5  # the robot stands in free space


@pytest.mark.parametrize("argv, name", [
    (["--splits", "test"], "--splits"),
    (["--kinds", "indoor,moon"], "--kinds"),
    (["--episodes", "0"], "--episodes"),
    (["--reach", "-1"], "--reach"),
])
def test_bad_arguments_are_refused_by_name(argv, name, capsys):
    with pytest.raises(SystemExit) as exc:
        plan_error.main(argv)
    assert exc.value.code == 2 and name in capsys.readouterr().err
