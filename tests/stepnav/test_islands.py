"""The blocked islands of a field label, and the field loss that weighs them."""

import numpy as np
import pytest
import torch

from stepnav.nets.field import field_loss
from stepnav.nets.model import StepNavConfig
from stepnav.planning.field_grid import FieldGrid
from stepnav.planning.islands import blocked_islands

GRID = FieldGrid()


def _disc(centre_m, radius_m):
    xy = GRID.centres()
    return np.hypot(xy[..., 0] - centre_m[0], xy[..., 1] - centre_m[1]) < radius_m


def _room():
    """A free square room 6 x 6 m with walls one cell thick, the robot inside; the label is
    the walls' margin short of the walls, as a version-2 label has it."""
    xy = GRID.centres()
    occ = ((np.abs(xy[..., 0] - 3.0) > 3.0) | (np.abs(xy[..., 1]) > 3.0)) & \
        (np.abs(xy[..., 0] - 3.0) < 3.2) & (np.abs(xy[..., 1]) < 3.2)
    free = (np.abs(xy[..., 0] - 3.0) < 2.55) & (np.abs(xy[..., 1]) < 2.55)
    return free, occ


def test_an_agents_disc_in_open_space_is_an_island_and_the_walls_margin_is_not():
    free, occ = _room()
    walker = _disc((2.5, 0.5), 0.6)
    got = blocked_islands(free & ~walker, occ, GRID)
    assert got.sum() == walker.sum() and (got == walker).all()
    # nothing taken out: no island, though the margin along the walls is blocked and clear-ish
    assert not blocked_islands(free, occ, GRID).any()
    # a disc against the wall's margin merges with it: not an island
    assert not blocked_islands(free & ~_disc((5.3, 0.0), 0.6), occ, GRID).any()


def test_a_blocked_region_cut_by_the_grids_edge_or_too_large_is_not_an_island():
    free = np.ones(GRID.shape, bool)
    occ = np.zeros(GRID.shape, bool)
    lawn = GRID.centres()[..., 1] > 2.5  # untraversable, nothing occupied, runs off the grid
    assert not blocked_islands(free & ~lawn, occ, GRID).any()
    pond = _disc((3.0, 0.0), 2.5)  # 19.6 m^2, more than a car
    assert not blocked_islands(free & ~pond, occ, GRID).any()
    car = _disc((3.0, 0.0), 1.9)  # 11.3 m^2
    assert blocked_islands(free & ~car, occ, GRID).sum() == car.sum()


def test_the_labels_margin_is_the_robots_radius_the_labels_are_inflated_by():
    from scenarios.occupancy import ROBOT_RADIUS
    from stepnav.planning.islands import LABEL_MARGIN_M

    assert LABEL_MARGIN_M == ROBOT_RADIUS


def test_islands_refuse_labels_off_the_grid():
    with pytest.raises(ValueError, match=r"free and occupancy must have the grid's shape \(64, 64\)"):
        blocked_islands(np.ones((32, 32)), np.zeros((64, 64)), GRID)


def test_the_island_weight_scales_the_loss_of_island_cells_alone():
    label = torch.ones(1, 64, 64)
    islands = torch.zeros(1, 64, 64)
    islands[0, 30:34, 30:34] = 1
    label[islands > 0] = 0
    wrong = torch.full((1, 64, 64), 4.0)  # F = 0.98 everywhere: the islands missed
    right = wrong.clone()
    right[islands > 0] = -4.0
    base = field_loss(wrong, label, 0.0, 0.0) - field_loss(right, label, 0.0, 0.0)
    weighted = field_loss(wrong, label, 0.0, 0.0, 1 + 9 * islands) \
        - field_loss(right, label, 0.0, 0.0, 1 + 9 * islands)
    assert float(weighted) == pytest.approx(10 * float(base), rel=1e-5)
    with pytest.raises(ValueError, match="field_island_weight must be a number >= 1, got 0.5"):
        StepNavConfig(field_island_weight=0.5)
