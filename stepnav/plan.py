"""What a policy takes and what it returns: ``PolicyObservation`` in, ``Plan`` out.

Every method (StepNav, its ablations, the baselines) speaks this one format, so the navigator,
the tracker and the benchmarks never care which method made a plan. A plan is ``K`` waypoints
in the robot frame at planning time, metres, at a fixed arc-length spacing; timing is the
tracker's job.
"""

from __future__ import annotations

from dataclasses import dataclass, field as _default
from typing import Protocol, Sequence, runtime_checkable

import numpy as np

# The farthest goal (m from the robot) that training samples: a policy's plans towards a goal
# beyond it are extrapolations, so a far goal is reached through subgoals within it.
GOAL_RANGE_M = 8.0


@dataclass(frozen=True)
class PlanSpec:
    """The plan format shared by every method."""

    waypoints: int = 8  # K
    spacing: float = 0.25  # m of arc length between consecutive waypoints (horizon K*spacing)

    def __post_init__(self):
        if not isinstance(self.waypoints, (int, np.integer)) or self.waypoints < 1:
            raise ValueError(f"PlanSpec.waypoints must be a positive integer, got {self.waypoints!r}")
        if not (np.isfinite(self.spacing) and self.spacing > 0):
            raise ValueError(f"PlanSpec.spacing must be a positive number of metres, got {self.spacing!r}")

    @property
    def horizon(self) -> float:
        return self.waypoints * self.spacing


@dataclass
class Plan:
    """One plan. Arrays are numpy, float32, robot frame at planning time, metres.

    ``waypoints`` (K, 2): the refined plan. ``priors`` (M, K, 2): the prior candidates and
    ``weights`` (M,) their mixture weights (sum 1; methods without a prior give M = 0).
    ``chosen`` indexes the prior that was refined (-1 when there is none). ``field`` (H, W) is
    the success field on the FieldGrid (empty (0, 0) for methods without one). ``timings`` maps
    a stage name to milliseconds.
    """

    waypoints: np.ndarray
    priors: np.ndarray = _default(default_factory=lambda: np.zeros((0, 0, 2), np.float32))
    weights: np.ndarray = _default(default_factory=lambda: np.zeros((0,), np.float32))
    chosen: int = -1
    field: np.ndarray = _default(default_factory=lambda: np.zeros((0, 0), np.float32))
    timings: dict = _default(default_factory=dict)

    @property
    def chosen_prior(self) -> np.ndarray | None:
        return None if self.chosen < 0 else self.priors[self.chosen]


@dataclass(frozen=True)
class PolicyObservation:
    """What a policy sees at one planning instant.

    ``context``: (T, H, W, 3) uint8 RGB, oldest first, newest last (the current view).
    ``goal_image``: (H, W, 3) uint8 RGB, or None. ``goal_position``: (2,) metres in the robot
    frame, or None. At least one goal must be given. ``speed``: current forward speed, m/s.
    ``depth``: optional (H, W) float metres along the optical axis from a depth camera aligned
    with the newest frame (NaN or inf where there is no return); only depth-based methods
    read it. ``field``: optional (rows, cols) success field in [0, 1] on the policy's FieldGrid
    at the current pose, from a privileged source (the simulator's map); only methods that plan
    on the map field read it.
    """

    context: np.ndarray
    goal_image: np.ndarray | None = None
    goal_position: np.ndarray | None = None
    speed: float = 0.0
    depth: np.ndarray | None = None
    field: np.ndarray | None = None

    def __post_init__(self):
        ctx = self.context
        if not isinstance(ctx, np.ndarray):
            raise ValueError(f"context must be a numpy array (T, H, W, 3) uint8, got {type(ctx).__name__}")
        if ctx.ndim != 4 or ctx.shape[-1] != 3 or min(ctx.shape) < 1:
            raise ValueError(f"context must have shape (T, H, W, 3), got {ctx.shape}")
        if ctx.dtype != np.uint8:
            raise ValueError(f"context must be uint8 RGB in [0, 255], got dtype {ctx.dtype}")
        if self.goal_image is None and self.goal_position is None:
            raise ValueError("goal_image and goal_position are both None: give at least one goal")
        if self.goal_image is not None:
            g = self.goal_image
            if not isinstance(g, np.ndarray) or g.ndim != 3 or g.shape[-1] != 3:
                raise ValueError(f"goal_image must be a (H, W, 3) numpy array, got "
                                 f"{getattr(g, 'shape', type(g).__name__)}")
            if g.dtype != np.uint8:
                raise ValueError(f"goal_image must be uint8 RGB in [0, 255], got dtype {g.dtype}")
        if self.goal_position is not None:
            try:
                gp = np.asarray(self.goal_position, dtype=np.float64)
            except (TypeError, ValueError):
                raise ValueError(f"goal_position must be two numbers (x, y) in metres, got "
                                 f"{self.goal_position!r}") from None
            if gp.shape != (2,):
                raise ValueError(f"goal_position must have shape (2,), got {gp.shape}")
            if not np.isfinite(gp).all():
                raise ValueError(f"goal_position must be finite, got {gp.tolist()}")
            if np.abs(gp).max() > 1e4:
                raise ValueError(f"goal_position must be within 10 km, got {gp.tolist()} m "
                                 "(a unit mistake?)")
        if self.depth is not None:
            d = self.depth
            if not isinstance(d, np.ndarray) or d.ndim != 2 or min(d.shape) < 2:
                raise ValueError(f"depth must be an (H, W) numpy array in metres, got "
                                 f"{getattr(d, 'shape', type(d).__name__)}")
            if not np.issubdtype(d.dtype, np.floating):
                raise ValueError(f"depth must be float metres, got dtype {d.dtype}")
        if self.field is not None:
            f = self.field
            if not isinstance(f, np.ndarray) or f.ndim != 2 or min(f.shape) < 2:
                raise ValueError(f"field must be a (rows, cols) numpy array, got "
                                 f"{getattr(f, 'shape', type(f).__name__)}")
            if not np.issubdtype(f.dtype, np.floating) or not np.isfinite(f).all() \
                    or f.min() < 0 or f.max() > 1:
                raise ValueError("field must hold finite floats in [0, 1]")
        try:
            speed = float(self.speed)
        except (TypeError, ValueError):
            raise ValueError(f"speed must be a number in m/s, got {self.speed!r}") from None
        if not np.isfinite(speed) or abs(speed) > 20:
            raise ValueError(f"speed must be a finite speed within 20 m/s, got {self.speed!r}")


@runtime_checkable
class Policy(Protocol):
    """Anything that plans: StepNav, an ablation or a baseline."""

    def plan(self, observation: PolicyObservation) -> Plan:
        """One plan for one observation."""

    def plan_batch(self, observations: Sequence[PolicyObservation]) -> list[Plan]:
        """Plans for several observations at once (the same results as one by one)."""
