"""The privileged expert, closed loop, on val seeds where it once failed: each reaches its goal
without touching anything. Val seeds only: the test seeds measure, they never tune."""

import pytest

from sim.pipelines.evaluate import Job, run_job

CASES = {
    # a pingpong walker's beat keeps the goal inside its berth: the robot waited for ever
    ("basic", "urban", 249): "timeout",
    # a walker waits for the robot on a sidewalk, 0.56 m to its side, and the robot for it
    ("basic", "urban", 250): "timeout",
    # after stepping aside the robot faced away from the plan, whose reference then started on
    # the next bend 1.5 m ahead: the heading feedback cut the corner into the kerb
    ("basic", "urban", 564): "collision",
    # after a sharp corner the heading loop wound up on the yaw-acceleration limit, a weave of
    # +-0.5 rad at 1 m/s that ended on a kerb
    ("adaptation", "urban", 485): "collision",
    # a slow robot facing away from a narrow passage must turn hard onto it: a yaw-rate
    # correction bounded at 1 rad/s whatever the speed ran it into the wall
    ("basic", "indoor", 76): "collision",
    # a pingpong walker's beat on a narrow leg of the route, under every shift at once
    ("stress", "indoor", 108): "timeout",
    # walkers at the end of their beat wait at a corridor corner, the robot for them: it now
    # steps aside on a bend too; stepping across the corridor at 0.7 m/s it then turned onto the
    # path before it stopped and hit the far wall: a step aside now ends at rest
    ("crowd", "indoor", 76): "timeout",
    # five walkers pace a 1.4 m corridor; a walker waited for a base at the wall that its body
    # clears by 5 cm at the base's heading, and the base for the walker
    ("crowd", "indoor", 89): "timeout",
    # a walker passed a base at rest closer than the base sweeps turning in place, and the
    # base turned: it now waits until nothing reaches into that disc
    ("crowd", "urban", 84): "collision",
}


@pytest.mark.parametrize("task,kind,seed", sorted(CASES))
def test_the_expert_finishes_episodes_it_once_failed(task, kind, seed):
    record = run_job(Job("expert", 5, task, kind, seed, 0))
    assert (record["outcome"], record["contacts"]) == ("success", []), (
        f"{task} {kind} val seed {seed}: {record['outcome']} after {record['plans']} plans "
        f"(it was a {CASES[task, kind, seed]})")
