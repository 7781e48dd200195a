"""A RobotBase wrapper that adds what the model cannot: command latency and the image sensor.

Dynamics shifts (friction, mass, motor gain) and the camera pose are applied to the compiled
model (sim/scene.py). Latency and image effects act on the stream between the navigator and
the base, so they wrap the base in the way dm_control's wrappers wrap an environment.
"""

from __future__ import annotations

from collections import deque
from dataclasses import replace

import numpy as np

from sim.base import SimBase
from stepnav.robot_base import Observation


class PerturbedBase:
    """Commands reach ``base`` ``latency`` seconds late; frames pass through ``image_filter``.

    The filter runs once per camera frame (frames are held between camera ticks), with its own
    generator so that the noise is a function of the seed alone.
    """

    def __init__(self, base: SimBase, latency: float = 0.0, image_filter=None, seed: int = 0):
        if not np.isfinite(latency) or latency < 0:
            raise ValueError(f"latency must be a non-negative number of seconds, got {latency!r}")
        self.base, self.latency, self.image_filter = base, float(latency), image_filter
        self._rng = np.random.default_rng(seed)
        self._queue: deque[tuple[float, float, float]] = deque()
        self._frame: tuple[float, np.ndarray] | None = None

    def __getattr__(self, name):  # world, time, pose(), contacts, ... of the wrapped base
        return getattr(self.base, name)

    def reset(self, pose=None) -> Observation:
        self._queue.clear()
        self._frame = None
        self.base.reset(pose)
        return self.observe()

    def command(self, v: float, omega: float) -> None:
        if self.latency == 0.0:
            self.base.command(v, omega)
        else:
            self._queue.append((self.base.time + self.latency, float(v), float(omega)))

    def stop(self) -> None:
        self._queue.clear()  # a stop is not delayed: it is the failsafe
        self.base.stop()

    def advance(self, seconds: float) -> None:
        end = self.base.time + seconds
        while self._queue and self._queue[0][0] < end - 1e-9:
            due, v, omega = self._queue.popleft()
            self.base.advance(max(due - self.base.time, 0.0))
            self.base.command(v, omega)
        self.base.advance(max(end - self.base.time, 0.0))

    def observe(self) -> Observation:
        obs = self.base.observe()
        if self.image_filter is None:
            return obs
        if self._frame is None or self._frame[0] != obs.image_stamp:
            self._frame = (obs.image_stamp, self.image_filter(obs.image, self._rng))
        return replace(obs, image=self._frame[1])
