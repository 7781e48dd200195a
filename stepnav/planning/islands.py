"""The blocked islands of a field label: what the moving agents (and sub-cell obstacles) take
out of open space.

A version-2 label (``sim.pipelines.collect``) is the static traversable space less the agents'
discs grown by the robot's radius; the sidecar keeps the static occupancy beside it. An island
is a blocked component of the label that lies clear of every occupied cell by more than the
robot's radius and a cell, that free label cells mostly surround, and that the grid's edge does
not cut: an agent's disc, or the margin of an obstacle too thin to cover a cell centre of the
occupancy. A disc touching a wall's margin merges with it and is not an island; a room behind
a wall is not one either (its border is the wall's margin, not free cells), nor an untraversable
lawn that runs off the grid.

Why: islands are a few dozen of the 4,096 cells of a label, so a field trained with every cell
weighed alike learns the walls and leaves the walkers out (a walker straight ahead, 0.5 to 2 m
away, read 0.88 to 0.99 on the round-1 model's field on val seeds); ``field_island_weight``
weighs these cells more.
"""

from __future__ import annotations

import numpy as np
from scipy import ndimage

from stepnav.planning.field_grid import FieldGrid

_EIGHT = np.ones((3, 3), bool)
# The labels' inflation: the robot's radius and turning margin (scenarios.occupancy.ROBOT_RADIUS,
# which this room may not import; tests/stepnav/test_islands.py holds the two equal)
LABEL_MARGIN_M = 0.37
RING_FREE_SHARE = 0.5  # of an island's one-cell border that must be free label
MAX_ISLAND_M2 = 16.0  # a car's discs grown by the robot's radius cover about 12 m^2


def blocked_islands(free: np.ndarray, occupancy: np.ndarray,
                    grid: FieldGrid = FieldGrid()) -> np.ndarray:
    """(H, W) bool: the island cells of label ``free`` (1 free), given the static ``occupancy``
    (1 occupied) on the same grid."""
    free = np.asarray(free) > 0
    occ = np.asarray(occupancy) > 0
    if free.shape != grid.shape or occ.shape != grid.shape:
        raise ValueError(f"free and occupancy must have the grid's shape {grid.shape}, got "
                         f"{free.shape} and {occ.shape}")
    clear = np.ones(grid.shape, bool) if not occ.any() else \
        ndimage.distance_transform_edt(~occ, sampling=(grid.dx, grid.dy)) > LABEL_MARGIN_M + grid.dx
    candidate = ~free & clear
    comp, n = ndimage.label(candidate, structure=_EIGHT)
    if n == 0:
        return np.zeros(grid.shape, bool)
    index = np.arange(1, n + 1)
    size = np.bincount(comp.ravel(), minlength=n + 1)[1:]
    ring = ndimage.binary_dilation(candidate, _EIGHT) & ~candidate
    # each border cell counts for the component it touches (the largest label among several)
    owner = (ndimage.maximum_filter(comp, footprint=_EIGHT) * ring).ravel()
    border = np.bincount(owner, minlength=n + 1)[1:]
    border_free = np.bincount(owner, weights=(free & ring).ravel(), minlength=n + 1)[1:]
    edge = np.concatenate([comp[0], comp[-1], comp[:, 0], comp[:, -1]])
    keep = (size * grid.dx * grid.dy <= MAX_ISLAND_M2) & (border_free >= RING_FREE_SHARE * border) \
        & ~np.isin(index, edge)
    return np.isin(comp, index[keep])
