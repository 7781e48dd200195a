"""Episode metrics of the paper, one small class each (habitat-lab style).

Each metric reads a finished `EpisodeRecord` and returns one number; `aggregate` reports a
metric as mean +- std over disjoint seed groups.

Minimum snap estimator: the executed base position is sampled at the control rate (50 Hz, the
rate at which commands change). The 4th derivative comes from a Savitzky-Golay filter
(polynomial order 5, window 0.5 s), which fits a local quintic by least squares and
differentiates it. A quintic fit is exact on polynomials up to degree 5, and the window removes
the contact chatter of the simulated tyres, which a plain 4th finite difference would amplify
by (1/dt)^4. The snap is integrated over the episode by the trapezoid rule, in m^2/s^7.
Episodes shorter than the window report NaN and are left out of the mean.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.signal import savgol_filter

SUCCESS_RADIUS = 0.2  # m, the paper's success distance
SNAP_WINDOW_S = 0.5
SNAP_POLYORDER = 5


@dataclass(frozen=True)
class EpisodeRecord:
    """What an episode leaves behind. ``positions`` are (N, 2) metres at rate ``sample_hz``."""

    positions: np.ndarray
    sample_hz: float
    goal: np.ndarray  # (2,)
    shortest_path_length: float  # L_i, from the scene's ground truth
    collided: bool
    reached: bool  # the base centre came within SUCCESS_RADIUS of the goal before any collision

    def __post_init__(self) -> None:
        p = np.asarray(self.positions, dtype=float)
        if p.ndim != 2 or p.shape[1] != 2 or len(p) < 1 or not np.isfinite(p).all():
            raise ValueError(f"positions must be a finite (N, 2) array, got shape {p.shape}")
        if not np.isfinite(self.sample_hz) or self.sample_hz <= 0:
            raise ValueError(f"sample_hz must be positive, got {self.sample_hz!r}")
        if not np.isfinite(self.shortest_path_length) or self.shortest_path_length <= 0:
            raise ValueError("shortest_path_length must be positive, got "
                             f"{self.shortest_path_length!r}")
        object.__setattr__(self, "positions", p)

    @property
    def success(self) -> bool:
        return bool(self.reached and not self.collided)

    @property
    def path_length(self) -> float:
        return float(np.linalg.norm(np.diff(self.positions, axis=0), axis=1).sum())


class Metric:
    name: str

    def __call__(self, episode: EpisodeRecord) -> float:
        raise NotImplementedError


class Success(Metric):
    name = "success"

    def __call__(self, episode: EpisodeRecord) -> float:
        return float(episode.success)


class SPL(Metric):
    """Success weighted by path length: S_i L_i / max(P_i, L_i)."""

    name = "spl"

    def __call__(self, episode: EpisodeRecord) -> float:
        shortest = episode.shortest_path_length
        return float(episode.success) * shortest / max(episode.path_length, shortest)


class Collision(Metric):
    """1 when the episode ended in a collision (which ends it, so sliding cannot pay)."""

    name = "collision"

    def __call__(self, episode: EpisodeRecord) -> float:
        return float(episode.collided)


class MinimumSnap(Metric):
    """Integral of |d^4 x / dt^4|^2 over the executed path (see the module docstring)."""

    name = "snap"

    def __call__(self, episode: EpisodeRecord) -> float:
        return snap_integral(episode.positions, episode.sample_hz)


def snap_integral(positions: np.ndarray, sample_hz: float) -> float:
    dt = 1.0 / sample_hz
    window = int(round(SNAP_WINDOW_S * sample_hz)) | 1  # odd
    if len(positions) < window:
        return float("nan")
    snap = savgol_filter(positions, window, SNAP_POLYORDER, deriv=4, delta=dt, axis=0,
                         mode="interp")
    return float(np.trapezoid(np.sum(snap**2, axis=1), dx=dt))


METRICS: tuple[Metric, ...] = (Success(), SPL(), Collision(), MinimumSnap())


def evaluate(episode: EpisodeRecord) -> dict[str, float]:
    return {m.name: m(episode) for m in METRICS}


def aggregate(values: np.ndarray, groups: np.ndarray) -> tuple[float, float]:
    """Mean and std across seed groups of the per-group means (NaNs ignored)."""
    values, groups = np.asarray(values, dtype=float), np.asarray(groups)
    if values.shape != groups.shape:
        raise ValueError(f"values and groups must have the same shape, got {values.shape} "
                         f"and {groups.shape}")
    means = np.array([np.nanmean(values[groups == g]) if np.isfinite(values[groups == g]).any()
                      else np.nan for g in np.unique(groups)])
    means = means[np.isfinite(means)]
    if len(means) == 0:
        return float("nan"), float("nan")
    return float(means.mean()), float(means.std(ddof=1)) if len(means) > 1 else 0.0
