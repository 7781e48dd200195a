"""Planar geometry shared by the data loader, the prior and the policy: frames and arc length."""

from __future__ import annotations

import numpy as np

from controllers.frames import to_robot_frame  # noqa: F401 (the one frame change)


def resample_arclength(points, count: int, spacing: float, start=None) -> np.ndarray:
    """``count`` points at arc lengths ``spacing, 2*spacing, ...`` along a polyline.

    ``points`` (N, 2) is the polyline; ``start`` (2,) is prepended when given (the robot, for a
    future path that does not include it). Beyond the polyline's end the last point repeats, so
    a path shorter than the horizon stops where it ends (a robot reaching its goal).
    """
    p = np.asarray(points, dtype=np.float64).reshape(-1, 2)
    if start is not None:
        p = np.concatenate([np.asarray(start, dtype=np.float64).reshape(1, 2), p], axis=0)
    return sample_arclength(p, spacing * np.arange(1, count + 1))


def sample_arclength(points, lengths) -> np.ndarray:
    """Points at arc lengths ``lengths`` (M,) from the start of a polyline ``points`` (N, 2);
    beyond its end the last point repeats."""
    p = np.asarray(points, dtype=np.float64).reshape(-1, 2)
    if len(p) == 0:
        raise ValueError("points must hold at least one point")
    targets = np.asarray(lengths, dtype=np.float64)
    seg = np.linalg.norm(np.diff(p, axis=0), axis=1)
    s = np.concatenate([[0.0], np.cumsum(seg)])
    if s[-1] <= 0:
        return np.repeat(p[:1], len(targets), axis=0)
    # np.interp needs strictly increasing abscissae: drop repeated points first
    keep = np.concatenate([[True], seg > 1e-12])
    s, p = s[keep], p[keep]
    t = np.clip(targets, 0.0, s[-1])
    return np.stack([np.interp(t, s, p[:, 0]), np.interp(t, s, p[:, 1])], axis=-1)


def remainder(points, point) -> np.ndarray:
    """The polyline ``points`` (N, 2) from its point nearest to ``point`` (2,) on: that point
    (on a segment, not only a vertex) first, then the vertices after it."""
    p = np.asarray(points, dtype=np.float64).reshape(-1, 2)
    q = np.asarray(point, dtype=np.float64).reshape(2)
    if len(p) < 2:
        return p.copy()
    a, d = p[:-1], np.diff(p, axis=0)
    t = np.clip(((q - a) * d).sum(axis=1) / np.maximum((d * d).sum(axis=1), 1e-18), 0.0, 1.0)
    near = a + t[:, None] * d
    k = int(np.argmin(np.linalg.norm(near - q, axis=1)))
    return np.vstack([near[k], p[k + 1:]])


def polyline_length(points) -> np.ndarray:
    """Length of polylines (..., N, 2) -> (...)."""
    p = np.asarray(points, dtype=np.float64)
    return np.linalg.norm(np.diff(p, axis=-2), axis=-1).sum(axis=-1)
