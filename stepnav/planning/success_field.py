"""The success field's training label: the cells through which a drive to this goal succeeds.

The paper's field y is the probability that a demonstration reaching the goal passes through a
cell. From one demonstration and the map we label, on the FieldGrid at the robot's pose:

* every cell the demonstration itself crossed on its way to the goal (``demo``, the expert's
  path; it succeeded through those) or, with ``demo_free_only``, those of them the frame's
  free space holds: a walker's disc at the frame's time is then never a success cell, though
  the drive went through it after the walker had moved on (agents yield to a robot in their
  way, so at plan time the one ahead stays there), and
* every cell of the reachable free space (inflated by the robot's radius, the moving agents
  left out: ``free``) that lies on a drive to the goal at most ``slack`` longer than the
  shortest, plus ``margin`` metres: ``d_robot(c) + d_goal(c) <= (1 + slack) D + margin``, with
  the geodesic distances through free space and D the shortest robot-to-goal distance. Where
  two routes are about as short (round either side of a pillar) both are success cells; a
  corridor that leads away from the goal is not, however free.

A goal off the grid is drawn in along the ray from the robot onto the border, as the priors
draw it; the drive's target is then the reachable cell nearest that point (the goal itself when
it is reachable). Everything else, free cells unreachable from the robot included, is 0.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from stepnav.planning.field_grid import FieldGrid
from stepnav.planning.prior import GridGraph, shortest_tree


# what a field learns: the reachable free space (the shipped models), or this success field
FIELD_TARGETS = ("free", "success")


@dataclass(frozen=True)
class SuccessFieldConfig:
    slack: float = 0.1  # a drive up to 10% longer than the shortest still succeeds
    margin: float = 0.4  # m added to that bound, so that short drives keep a usable width
    # the demonstration's cells only where the frame's free space holds them (False: all of
    # them, the label every model of the recipe so far has learned)
    demo_free_only: bool = False

    def __post_init__(self):
        if not isinstance(self.demo_free_only, bool):
            raise ValueError(f"SuccessFieldConfig.demo_free_only must be True or False, got "
                             f"{self.demo_free_only!r}")
        if not (self.slack >= 0 and self.margin >= 0):
            raise ValueError(f"SuccessFieldConfig.slack and margin must be >= 0, got "
                             f"{self.slack!r}, {self.margin!r}")


class SuccessField:
    """Success-field labels on one FieldGrid; the graph is built once."""

    def __init__(self, grid: FieldGrid = FieldGrid(), cfg: SuccessFieldConfig = SuccessFieldConfig()):
        self.grid, self.cfg = grid, cfg
        self.graph = GridGraph(grid)
        self.centres = grid.centres().reshape(-1, 2)
        self.source = int(grid.flat_index(grid.robot_cell()))

    def distances(self, free: np.ndarray, cell: int) -> np.ndarray:
        """(rows*cols,) geodesic metres from ``cell`` through the free cells (8-connected; inf
        where unreachable or not free)."""
        f = free.ravel()
        # one unit of cost a metre on free cells; edges touching any other cell are dropped
        cost = np.where(f, 1.0, np.inf)
        # the prior's search (compiled where built): no path takes an infinite edge
        d = shortest_tree(self.graph, self.graph.slot_weights(cost), cell)[0]
        d[~f] = np.inf
        return d

    def label(self, free: np.ndarray, goal, demo: np.ndarray | None = None) -> np.ndarray:
        """(rows, cols) uint8 success label for ``free`` (rows, cols), truthy on free cells,
        ``goal`` (2,) m in the robot frame and ``demo`` (n, 2) m, the demonstration's path
        towards the goal in the robot frame (or None)."""
        grid = self.grid
        free = np.asarray(free, dtype=bool)
        if free.shape != grid.shape:
            raise ValueError(f"free must have shape {grid.shape}, got {free.shape}")
        out = np.zeros(grid.shape, np.uint8)
        if demo is not None and len(demo):
            grid.splat(np.vstack([np.zeros((1, 2)), np.asarray(demo, np.float64)]), out=out)
        free = free.copy()
        free.ravel()[self.source] = True  # the robot stands on its own cell
        if self.cfg.demo_free_only:
            out &= free
        d_robot = self.distances(free, self.source)
        reach = np.isfinite(d_robot)
        target_pt = grid.project_to_border(np.asarray(goal, dtype=np.float64).reshape(2))
        gap = np.linalg.norm(self.centres - target_pt, axis=1)
        target = int(np.argmin(np.where(reach, gap, np.inf)))
        d_goal = self.distances(free & reach.reshape(grid.shape), target)
        bound = (1 + self.cfg.slack) * d_robot[target] + self.cfg.margin
        out.ravel()[reach & (d_robot + d_goal <= bound + 1e-9)] = 1
        return out
