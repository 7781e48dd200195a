"""The peaks prior (the paper's "peaks as prior" ablation): one unimodal plan that connects the
salient peaks of the success field.

Peaks are local maxima of F over a ``neighbourhood`` window with ``F >= threshold``, at least
``min_distance`` from the robot, one per connected plateau. With a goal position, the peaks that make progress toward the
goal (projected onto the grid's border when outside it) are visited in order of that progress
and the polyline ends at the goal; without one, the ``max_peaks`` strongest peaks are visited
nearest first. The polyline starts at the robot and is resampled to the plan format. Unlike
the structured prior it is a single hypothesis: no K shortest paths, no diversity.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from stepnav.plan import PlanSpec
from stepnav.planning.field_grid import FieldGrid
from stepnav.planning.geometry import resample_arclength


@dataclass(frozen=True)
class PeaksConfig:
    threshold: float = 0.5  # F a peak must reach
    neighbourhood: float = 1.0  # m, window of the local-maximum test
    min_distance: float = 0.5  # m from the robot
    max_peaks: int = 4  # visited at most

    def __post_init__(self):
        if not self.neighbourhood > 0 or self.max_peaks < 1:
            raise ValueError("PeaksConfig.neighbourhood must be positive and max_peaks >= 1, got "
                             f"{self.neighbourhood}, {self.max_peaks}")


def find_peaks(field: np.ndarray, grid: FieldGrid, cfg: PeaksConfig = PeaksConfig()) -> np.ndarray:
    """(P, 2) metres, the peaks of ``field`` (rows, cols), strongest first."""
    from scipy.ndimage import label, maximum_filter

    f = np.asarray(field, dtype=np.float64)
    if f.shape != grid.shape:
        raise ValueError(f"field must have shape {grid.shape}, got {f.shape}")
    size = max(3, int(round(cfg.neighbourhood / min(grid.dx, grid.dy))) | 1)
    is_peak = (maximum_filter(f, size=size, mode="nearest") <= f) & (f >= cfg.threshold)
    centres = grid.centres()
    is_peak &= np.linalg.norm(centres, axis=-1) >= cfg.min_distance
    # a plateau (F saturates at 1 along corridors) is one peak: per connected component the
    # highest cell, ties going to the one farthest from the robot
    labels, n = label(is_peak, structure=np.ones((3, 3)))
    if n == 0:
        return np.zeros((0, 2))
    flat, dist = labels.ravel(), np.linalg.norm(centres, axis=-1).ravel()
    idx = np.flatnonzero(flat)
    order = idx[np.lexsort((-dist[idx], -f.ravel()[idx], flat[idx]))]
    first = order[np.r_[True, flat[order][1:] != flat[order][:-1]]]
    first = first[np.argsort(-f.ravel()[first], kind="stable")]
    return centres.reshape(-1, 2)[first]


def peaks_prior(field: np.ndarray, goal, grid: FieldGrid, plan: PlanSpec,
                cfg: PeaksConfig = PeaksConfig()) -> np.ndarray:
    """(K, 2) float32 metres: the plan through the peaks (toward ``goal`` (2,) m, or None)."""
    peaks = find_peaks(field, grid, cfg)
    if goal is not None:
        g = grid.project_to_border(np.asarray(goal, dtype=np.float64).reshape(2))
        dist = float(np.linalg.norm(g))
        u = g / dist if dist > 1e-9 else np.array([1.0, 0.0])
        progress = peaks @ u
        keep = (progress > 0) & (progress < dist)
        chosen = peaks[keep][: cfg.max_peaks]
        chosen = chosen[np.argsort(chosen @ u, kind="stable")]
        pts = np.concatenate([chosen, g[None]])
    elif len(peaks):
        chosen = peaks[: cfg.max_peaks]
        pts = chosen[np.argsort(np.linalg.norm(chosen, axis=1), kind="stable")]
    else:  # nothing stands out and there is no goal: straight ahead
        pts = np.array([[plan.horizon, 0.0]])
    return resample_arclength(pts, plan.waypoints, plan.spacing, start=(0.0, 0.0)).astype(np.float32)
