"""A dm_env.Environment over SimBase, for users of dm-control's ecosystem.

One environment step is one control period (20 ms at 50 Hz). The action is the body twist
(v, omega); the observation holds the newest camera frame, the pose and the body velocity.
The reward is the progress toward the goal in metres; an episode ends at the goal (within
``goal_radius``), on a collision, or at the time limit (a truncation, discount 1).
"""

from __future__ import annotations

import dm_env
import numpy as np
from dm_env import specs

from sim.base import SimBase


class JackalEnv(dm_env.Environment):
    def __init__(self, base: SimBase | None = None, goal: tuple[float, float] = (5.0, 0.0),
                 goal_radius: float = 0.2, time_limit: float = 60.0,
                 start: tuple[float, float, float] = (0.0, 0.0, 0.0)):
        goal = np.asarray(goal, dtype=float)
        if goal.shape != (2,) or not np.all(np.isfinite(goal)):
            raise ValueError(f"goal must be two finite numbers (x, y), got {goal!r}")
        if not goal_radius > 0 or not time_limit > 0:
            raise ValueError("goal_radius and time_limit must be positive, got "
                             f"{goal_radius!r} and {time_limit!r}")
        self.base = base if base is not None else SimBase()
        self.goal, self.goal_radius, self.time_limit, self.start = goal, goal_radius, time_limit, start
        drive = self.base.config.drive
        self._action_spec = specs.BoundedArray(
            (2,), np.float64, minimum=[-drive.max_speed, -drive.max_yaw_rate],
            maximum=[drive.max_speed, drive.max_yaw_rate], name="twist")
        cam = self.base.config.camera
        self._observation_spec = {
            "image": specs.Array((cam.height, cam.width, 3), np.uint8, name="image"),
            "pose": specs.Array((3,), np.float64, name="pose"),
            "velocity": specs.Array((2,), np.float64, name="velocity"),
        }
        self._distance = None

    def _observation(self) -> dict[str, np.ndarray]:
        obs = self.base.observe()
        return {"image": obs.image, "pose": obs.pose, "velocity": obs.velocity}, obs

    def reset(self) -> dm_env.TimeStep:
        self.base.reset(self.start)
        observation, obs = self._observation()
        self._distance = float(np.linalg.norm(self.goal - obs.pose[:2]))
        return dm_env.restart(observation)

    def step(self, action) -> dm_env.TimeStep:
        if self._distance is None:
            return self.reset()
        action = np.asarray(action, dtype=float)
        self._action_spec.validate(action)  # raises ValueError naming the spec
        self.base.command(action[0], action[1])
        self.base.step()
        observation, obs = self._observation()
        distance = float(np.linalg.norm(self.goal - obs.pose[:2]))
        reward, self._distance = self._distance - distance, distance
        if obs.collided or distance < self.goal_radius:
            self._distance = None
            return dm_env.termination(reward, observation)
        if obs.stamp >= self.time_limit - 1e-9:
            self._distance = None
            return dm_env.truncation(reward, observation)
        return dm_env.transition(reward, observation)

    def action_spec(self):
        return self._action_spec

    def observation_spec(self):
        return self._observation_spec

    def close(self) -> None:
        self.base.close()
