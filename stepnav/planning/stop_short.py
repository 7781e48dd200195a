"""A plan that ends before an obstacle in its way, so that the base stops short of it.

The relaxation (``stepnav.planning.relax``) moves a plan sideways, which clears an obstacle beside it but
not one straight ahead: a walker coming head-on pushes the plan back along itself. The tracker
brings the base to rest at the end of every plan (``controllers.reference``), so a plan cut a
standoff before it first enters ``field < blocked`` makes the base slow down and stop there,
and wait for the next plan; walkers, who stop for a robot in front of them, then stand or
turn back, and the next plans may go round. Applied to the obstacle field of the depth camera
(``stepnav.planning.depth_field.obstacle_field``), whose values are a distance from what it sees, this
is the stop zone of a collision monitor.
"""

from __future__ import annotations

import numpy as np

from stepnav.planning.field_grid import FieldGrid
from stepnav.planning.geometry import sample_arclength

STEP = 0.02  # m between the points at which the plan is checked


def stop_short(waypoints: np.ndarray, field: np.ndarray, grid: FieldGrid = FieldGrid(),
               blocked: float = 0.05, standoff: float = 0.5) -> np.ndarray:
    """``waypoints`` (K, 2), robot at the origin, cut ``standoff`` metres (of arc length) before
    the polyline from the robot first samples ``field < blocked``; the cut plan keeps K
    waypoints, its last one repeated. A plan that never enters it comes back unchanged.
    Returns (K, 2) float32.

    The standoff is for obstacles that come closer (a walker walks on until the robot is
    within its reach) and for the profile: the reference keeps its speed until it must brake,
    so a cut that moves nearer from plan to plan asks for more braking than the limits give."""
    w = np.asarray(waypoints, dtype=np.float64)
    if w.ndim != 2 or w.shape[1] != 2 or len(w) == 0 or not np.isfinite(w).all():
        raise ValueError(f"waypoints must be a finite (K, 2) array, got shape {w.shape}")
    f = np.asarray(field)
    if f.shape != grid.shape:
        raise ValueError(f"field must have shape {grid.shape} (the grid's), got {f.shape}")
    if not 0 <= blocked <= 1:
        raise ValueError(f"blocked must be in [0, 1], got {blocked!r}")
    if not (np.isfinite(standoff) and standoff >= 0):
        raise ValueError(f"standoff must be a number of metres >= 0, got {standoff!r}")
    full = np.vstack([[0.0, 0.0], w])
    # arc length of the robot and of each waypoint along the plan
    station = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(full, axis=0), axis=1))])
    # the check points: the robot, then each segment in equal steps of at most STEP
    steps = np.maximum(1, np.ceil(np.diff(station) / STEP)).astype(np.int64)
    arc = np.concatenate([[0.0], *(a + (b - a) * np.arange(1, k + 1) / k
                                   for a, b, k in zip(station[:-1], station[1:], steps))])
    hit = np.flatnonzero(grid.sample(f, sample_arclength(full, arc)) < blocked)
    if len(hit) == 0:
        return w.astype(np.float32)
    end = arc[max(int(np.searchsorted(arc, arc[hit[0]] - standoff)) - 1, 0)]
    keep = int(np.searchsorted(station[1:], end))  # the waypoints passed on the way to the end
    out = np.vstack([w[:keep], np.repeat(sample_arclength(full, [end]), len(w) - keep, axis=0)])
    return out.astype(np.float32)
