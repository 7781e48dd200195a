"""The one seam between the navigator and a robot, simulated (sim/) or real (hil/)."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Protocol, runtime_checkable

import numpy as np


@dataclass(frozen=True)
class Observation:
    """What a base reports at one instant. SI units, world frame ENU, body frame FLU.

    ``image`` is the newest camera frame (H x W x 3 uint8 RGB) and ``image_stamp`` the time it
    was taken, which lags ``stamp`` by up to one camera period.
    """

    stamp: float  # s, robot clock
    pose: np.ndarray  # (x, y, yaw) in the world frame
    velocity: np.ndarray  # (v, omega): forward speed m/s, yaw rate rad/s, body frame
    image: np.ndarray | None = None
    image_stamp: float = float("nan")
    collided: bool = False
    extras: dict = field(default_factory=dict)  # depth, segmentation, ... when a base offers them


@runtime_checkable
class RobotBase(Protocol):
    """A mobile base the navigator can drive."""

    def reset(self, pose: tuple[float, float, float] | None = None) -> Observation:
        """Start an episode (sim) or a session (hardware); returns the first observation."""

    def observe(self) -> Observation:
        """The newest state and camera frame."""

    def command(self, v: float, omega: float) -> None:
        """Set the body twist to hold until the next command (m/s, rad/s)."""

    def advance(self, seconds: float) -> None:
        """Let ``seconds`` of robot time pass: physics steps in sim, a wait on hardware."""

    def stop(self) -> None:
        """Command zero twist at once."""
