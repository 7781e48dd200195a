"""Checking a plan at the tracker's boundary and putting it in the world frame."""

from __future__ import annotations

import numpy as np

from controllers.frames import to_world
from controllers.limits import finite

# Waypoints closer than this are one waypoint: a spline cannot pass twice through a point.
DUPLICATE_TOLERANCE = 1e-3  # m


def validate_plan(plan, max_range: float, max_waypoints: int) -> np.ndarray:
    """``plan`` as a (K, 2) float array in the robot frame, or a ValueError saying what is wrong.

    Rejected: anything that is not K x 2 numbers, K = 0 or K > ``max_waypoints``, NaN or infinite
    coordinates, and a waypoint farther than ``max_range`` from the robot (no planner looks that
    far, so such a plan is a unit or frame mistake upstream).
    """
    try:
        points = np.array(plan, dtype=float)
    except (TypeError, ValueError):
        raise ValueError(f"plan must be a (K, 2) array of numbers, got {type(plan).__name__}") from None
    if points.ndim != 2 or points.shape[1] != 2:
        raise ValueError(f"plan must have shape (K, 2), got shape {points.shape}")
    if len(points) == 0:
        raise ValueError("plan is empty: expected at least one waypoint")
    if len(points) > max_waypoints:
        raise ValueError(f"plan has {len(points)} waypoints, expected at most {max_waypoints}")
    bad = ~np.isfinite(points).all(axis=1)
    if bad.any():
        raise ValueError(f"plan waypoint {int(np.flatnonzero(bad)[0])} is not finite: "
                         f"{points[bad][0].tolist()}")
    reach = np.linalg.norm(points, axis=1)
    far = reach > max_range
    if far.any():
        i = int(np.flatnonzero(far)[0])
        raise ValueError(f"plan waypoint {i} is {reach[i]:.2f} m from the robot, "
                         f"expected at most {max_range} m")
    return points


def validate_pose(name: str, pose) -> np.ndarray:
    """``pose`` as a finite (x, y, yaw) array, or a ValueError naming ``name``."""
    try:
        p = np.array(pose, dtype=float).reshape(-1)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be (x, y, yaw), got {pose!r}") from None
    if p.shape != (3,) or not np.isfinite(p).all():
        raise ValueError(f"{name} must be three finite numbers (x, y, yaw), got {pose!r}")
    return p


def validate_twist(name: str, twist) -> np.ndarray:
    try:
        t = np.array(twist, dtype=float).reshape(-1)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be (v, omega), got {twist!r}") from None
    if t.shape != (2,) or not np.isfinite(t).all():
        raise ValueError(f"{name} must be two finite numbers (v, omega), got {twist!r}")
    return t


def distinct(points: np.ndarray, tolerance: float = DUPLICATE_TOLERANCE) -> np.ndarray:
    """``points`` without waypoints that repeat the one before them."""
    keep = [0]
    for i in range(1, len(points)):
        if np.linalg.norm(points[i] - points[keep[-1]]) > tolerance:
            keep.append(i)
    return points[keep]


__all__ = ["DUPLICATE_TOLERANCE", "distinct", "finite", "to_world", "validate_plan",
           "validate_pose", "validate_twist"]
