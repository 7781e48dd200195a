"""The dm_env wrapper over the same world."""

import numpy as np
import pytest
from dm_env import StepType

from sim.env import JackalEnv


@pytest.fixture(scope="module")
def env():
    e = JackalEnv(goal=(2.0, 0.0), time_limit=10.0)
    yield e
    e.close()


def test_specs(env):
    assert env.action_spec().shape == (2,)
    np.testing.assert_allclose(env.action_spec().maximum, [2.0, 4.0])
    ts = env.reset()
    assert ts.step_type == StepType.FIRST
    for key, spec in env.observation_spec().items():
        spec.validate(ts.observation[key])


def test_driving_to_the_goal_terminates_with_its_progress_as_return(env):
    ts, total, steps = env.reset(), 0.0, 0
    while not ts.last():
        ts = env.step([1.0, 0.0])
        total += ts.reward
        steps += 1
    assert ts.step_type == StepType.LAST and ts.discount == 0.0
    assert total == pytest.approx(2.0 - 0.2, abs=0.03)  # progress until inside the 0.2 m radius
    assert steps == pytest.approx(100, abs=10)  # ~1.9 s at 1 m/s, 50 steps/s


def test_time_limit_truncates():
    e = JackalEnv(goal=(9.0, 9.0), time_limit=0.5)
    ts = e.reset()
    while not ts.last():
        ts = e.step([0.0, 0.0])
    assert ts.discount == 1.0 and e.base.time == pytest.approx(0.5)
    e.close()


def test_out_of_range_actions_are_rejected(env):
    env.reset()
    with pytest.raises(ValueError):
        env.step([3.0, 0.0])


def test_bad_goal():
    with pytest.raises(ValueError, match="goal"):
        JackalEnv(goal=(float("nan"), 0.0))
