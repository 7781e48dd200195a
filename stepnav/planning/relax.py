"""Plan relaxation: a learned plan smoothed, and pushed up the success field where it runs low.

A refined plan is one sample of a learned flow: its waypoints wobble by a few centimetres from
view to view, and near a door jamb it runs as close to the edge of the field's free corridor
as its prior did. Each iteration does what the expert's relaxation of its global path does on
the map (``sim.privileged.expert.relax_path``), here on the plan and the policy's own field:

* first every waypoint where ``F < threshold`` moves ``push`` times the field's gradient,
  towards the middle of the corridor; the gradient is taken on F blurred by ``field_sigma``
  cells, so that it is defined across the grid's cells;
* then every waypoint but the last moves ``smoothing`` of the way to its neighbours' midpoint
  (the first one's neighbour is the robot, which stays put), which evens out the wobble.

Without a field (a model that regresses its plan, the ``-smoothed`` baselines) only the
smoothing applies. On the val seeds of basic indoor the shipped StepNav reached 44 of 90 goals
without the relaxation, 61 with the smoothing only and 69 with both (docs/plan-relaxation.md).

The blur and the gradient stay in scipy and numpy; the iterations run in the compiled kernel
``_gridpaths.relax`` wherever ``prior.compiled()`` (the same switch as the prior's searches),
which repeats every float64 operation of ``relax_iterations_reference`` in its order, so both
give the same plan to the last bit. The Python loop is the reference and the fallback.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.ndimage import gaussian_filter

from stepnav.planning.field_grid import FieldGrid
from stepnav.planning.prior import compiled

try:
    from stepnav.planning import _gridpaths
except ImportError:  # not built (no compiler): the Python loop serves alone
    _gridpaths = None


@dataclass(frozen=True)
class RelaxConfig:
    iterations: int = 10
    smoothing: float = 0.25  # share of the move to the neighbours' midpoint, per iteration
    push: float = 0.01  # m per iteration per unit of gradient (1/m): at most ~0.03 m a step
    threshold: float = 0.8  # F below which a waypoint is pushed
    field_sigma: float = 1.0  # cells, the blur of F before its gradient

    def __post_init__(self):
        if isinstance(self.iterations, bool) or not isinstance(self.iterations, (int, np.integer)) \
                or self.iterations < 0:
            raise ValueError(f"RelaxConfig.iterations must be an integer >= 0, got "
                             f"{self.iterations!r}")
        if not 0 <= self.smoothing <= 0.5:  # above 0.5 the midpoint step overshoots and grows
            raise ValueError(f"RelaxConfig.smoothing must be in [0, 0.5], got {self.smoothing!r}")
        for name in ("push", "field_sigma"):
            if not (np.isfinite(getattr(self, name)) and getattr(self, name) >= 0):
                raise ValueError(f"RelaxConfig.{name} must be a number >= 0, got "
                                 f"{getattr(self, name)!r}")
        if not 0 <= self.threshold <= 1:
            raise ValueError(f"RelaxConfig.threshold must be in [0, 1], got {self.threshold!r}")


def check_relax(config) -> RelaxConfig | None:
    """``config`` itself when it is a RelaxConfig or None (no relaxation); a policy's boundary
    check of its ``relax`` argument."""
    if config is not None and not isinstance(config, RelaxConfig):
        raise ValueError(f"relax must be a RelaxConfig or None, got {type(config).__name__}")
    return config


def relax_plan(waypoints: np.ndarray, config: RelaxConfig = RelaxConfig(),
               field: np.ndarray | None = None, grid: FieldGrid = FieldGrid()) -> np.ndarray:
    """The relaxed plan: ``waypoints`` (K, 2) metres in the robot frame, the robot at the
    origin; ``field`` (rows, cols) on ``grid``, or None to smooth only. Returns (K, 2) float32."""
    w = np.asarray(waypoints, dtype=np.float64)
    if w.ndim != 2 or w.shape[1] != 2 or len(w) == 0:
        raise ValueError(f"waypoints must have shape (K, 2), got {w.shape}")
    if not np.isfinite(w).all():
        raise ValueError("waypoints must be finite")
    layers = None
    if field is not None and config.push > 0:
        f = np.asarray(field, dtype=np.float64)
        if f.shape != grid.shape:
            raise ValueError(f"field must have shape {grid.shape} (the grid's), got {f.shape}")
        f = gaussian_filter(f, config.field_sigma) if config.field_sigma > 0 else f
        layers = (f, *np.gradient(f, grid.dx, grid.dy))  # F, dF/dx and dF/dy (1/m)
    full = np.vstack([[0.0, 0.0], w])
    relax = relax_iterations if compiled() else relax_iterations_reference
    return relax(full, config, layers, grid)[1:].astype(np.float32)


def relax_iterations(full: np.ndarray, config: RelaxConfig, layers: tuple | None,
                     grid: FieldGrid) -> np.ndarray:
    """``relax_iterations_reference`` in the compiled kernel: ``full`` relaxed in place."""
    f, fx, fy = (None, None, None) if layers is None else (np.ascontiguousarray(a) for a in layers)
    constants = (float(grid.x_min), float(grid.y_min), float(grid.dx), float(grid.dy),
                 int(grid.rows), int(grid.cols))
    _gridpaths.relax(full, int(config.iterations), float(config.smoothing), f, fx, fy, constants,
                     float(config.push), float(config.threshold))
    return full


def relax_iterations_reference(full: np.ndarray, config: RelaxConfig, layers: tuple | None,
                               grid: FieldGrid) -> np.ndarray:
    """``config.iterations`` of push and smoothing on ``full`` (K + 1, 2) float64, the robot
    first, in place; ``layers`` (F, dF/dx, dF/dy) on ``grid``, or None to smooth only."""
    if layers is not None:
        stack = np.stack(layers, axis=-1)  # one bilinear sample of the three an iteration
    for _ in range(config.iterations):
        if layers is not None:
            at = grid.sample(stack, full[1:])
            low = at[:, 0] < config.threshold
            full[1:] += config.push * low[:, None] * at[:, 1:]
        full[1:-1] += config.smoothing * (full[:-2] - 2.0 * full[1:-1] + full[2:])
    return full
