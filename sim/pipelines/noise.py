"""Turn-rate noise on the commands of demonstration drives (``stepnav collect --replicas``)."""

from __future__ import annotations

import numpy as np

from stepnav.robot_base import Observation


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
