"""The one pair of planar frame changes between the world (ENU) and the robot (x forward, y left)."""

from __future__ import annotations

import numpy as np


def to_world(points, pose) -> np.ndarray:
    """Robot-frame points (..., 2) -> world frame, for the robot at ``pose`` (x, y, yaw)."""
    x, y, yaw = (float(v) for v in np.asarray(pose, dtype=np.float64).reshape(3))
    p = np.asarray(points, dtype=np.float64)
    c, s = np.cos(yaw), np.sin(yaw)
    return np.stack([c * p[..., 0] - s * p[..., 1] + x, s * p[..., 0] + c * p[..., 1] + y], axis=-1)


def to_robot_frame(pose, points) -> np.ndarray:
    """World points (..., 2) into the frame of ``pose`` = (x, y, yaw): the inverse of to_world."""
    x, y, yaw = (float(v) for v in np.asarray(pose, dtype=np.float64).reshape(3))
    d = np.asarray(points, dtype=np.float64) - np.array([x, y])
    c, s = np.cos(yaw), np.sin(yaw)
    return np.stack([c * d[..., 0] + s * d[..., 1], -s * d[..., 0] + c * d[..., 1]], axis=-1)
