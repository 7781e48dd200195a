"""Visibility: the cells the context cameras see, compiled and in numpy."""

import numpy as np
import pytest

from stepnav.planning.field_grid import FieldGrid


def test_visible_cells_stop_at_the_first_wall_and_outside_the_view():
    from stepnav.planning.visibility import visible_cells

    grid = FieldGrid()
    c = grid.centres()
    wall = (np.abs(c[..., 0] - 2.0) < 0.08) & (np.abs(c[..., 1]) < 1.0)
    seen = visible_cells(wall, grid, [(0.0, 0.0, 0.0)], fov_deg=90.0)

    def at(x, y):
        i, j = grid.to_cell(np.array([x, y]))
        return bool(seen[i, j])

    assert at(1.0, 0.0) and at(1.94, 0.0)  # in front, and the near face of the wall
    assert not at(3.0, 0.0) and not at(4.0, 0.5)  # behind the wall
    assert at(3.0, 2.5)  # past the wall's end, still in view
    assert not at(-1.0, 0.0) and not at(0.5, 2.0)  # behind the camera, outside its 90 degrees
    # a second viewpoint, turned left, adds what it sees
    both = visible_cells(wall, grid, [(0.0, 0.0, 0.0), (0.0, 0.0, np.pi / 2)])
    i, j = grid.to_cell(np.array([0.5, 2.0]))
    assert both[i, j] and (both >= seen).all()
    with pytest.raises(ValueError, match="occupied"):
        visible_cells(np.zeros((3, 3), bool), grid, [(0.0, 0.0, 0.0)])


@pytest.mark.parametrize("compiled", [True, False])
def test_visible_cells_compiled_see_the_references_cells_exactly(compiled, monkeypatch):
    from stepnav.planning import prior, visibility

    if compiled and not prior.compiled():
        pytest.skip("the kernel is not built here")
    monkeypatch.setattr(prior, "use_compiled", compiled)
    grid, rng = FieldGrid(), np.random.default_rng(0)
    for _ in range(100):
        occupied = rng.random(grid.shape) < rng.uniform(0.0, 0.3)
        n = int(rng.integers(1, 6))
        # viewpoints inside and outside the grid, in every direction
        views = np.c_[rng.uniform(grid.x_min - 2, grid.x_max + 2, n),
                      rng.uniform(grid.y_min - 2, grid.y_max + 2, n), rng.uniform(-4, 4, n)]
        fov = rng.uniform(60, 120)
        seen = visibility.visible_cells(occupied, grid, views, fov)
        assert seen.dtype == bool and seen.shape == grid.shape
        assert np.array_equal(seen, visibility.visible_cells_reference(occupied, grid, views, fov))
    empty = visibility.visible_cells(np.zeros(grid.shape, bool), grid, np.zeros((0, 3)))
    assert not empty.any()
