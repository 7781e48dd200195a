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


class CommandNoise:
    """Adds a smooth random turn rate to every command: an Ornstein-Uhlenbeck process of
    stationary std ``sigma`` rad/s and correlation time ``tau`` s.

    For demonstrations that contain recoveries: the expert, tracking in closed loop, keeps
    correcting the drift, so the data shows the way back from states a learned policy reaches
    by its own errors (noise injection into the demonstrator, as in DART).
    """

    def __init__(self, base, sigma: float, tau: float = 0.7, seed: int = 0):
        if not np.isfinite(sigma) or sigma < 0:
            raise ValueError(f"sigma must be a non-negative turn rate in rad/s, got {sigma!r}")
        if not np.isfinite(tau) or tau <= 0:
            raise ValueError(f"tau must be a positive number of seconds, got {tau!r}")
        self.base, self.sigma, self.tau = base, float(sigma), float(tau)
        self._rng = np.random.default_rng(seed)
        self._offset, self._last = 0.0, None

    def __getattr__(self, name):
        return getattr(self.base, name)

    @property
    def offset(self) -> float:
        """The turn rate (rad/s) added to the last command at full speed."""
        return self._offset

    def reset(self, pose=None) -> Observation:
        self._offset, self._last = 0.0, None
        return self.base.reset(pose)

    def command(self, v: float, omega: float) -> None:
        now = self.base.time
        dt = 0.0 if self._last is None else max(now - self._last, 0.0)
        self._last = now
        decay = np.exp(-dt / self.tau)
        self._offset = (decay * self._offset
                        + self.sigma * np.sqrt(1.0 - decay ** 2) * self._rng.standard_normal())
        # no turning on the spot from noise alone: the drift scales with the forward speed
        scale = min(abs(float(v)) / 0.5, 1.0)
        self.base.command(v, float(omega) + scale * self._offset)
