"""What the context frames' cameras see of the field grid: the cells each ray reaches up to
the first occupied one (the field's loss weighs the unseen cells apart, and the offline figures
score the seen ones). The rays run in the compiled kernel of ``stepnav.planning.prior`` where it
is built, under the same switch; ``visible_cells_reference`` is the numpy form it repeats.
"""

from __future__ import annotations

import numpy as np

from stepnav.planning import prior
from stepnav.planning.field_grid import FieldGrid


def _rays(occupied, grid: FieldGrid, viewpoints, fov_deg: float):
    """The checked occupancy, the views (n, 3), the radii along a ray and the half field of
    view of ``visible_cells``."""
    occupied = np.asarray(occupied, dtype=bool)
    if occupied.shape != grid.shape:
        raise ValueError(f"occupied must have shape {grid.shape}, got {occupied.shape}")
    views = np.asarray(viewpoints, dtype=np.float64).reshape(-1, 3)
    step = 0.5 * min(grid.dx, grid.dy)
    reach = float(np.hypot(grid.x_max - grid.x_min, grid.y_max - grid.y_min))
    return occupied, views, np.arange(1, int(reach / step) + 1) * step, np.radians(fov_deg) / 2


def visible_cells(occupied: np.ndarray, grid: FieldGrid, viewpoints: np.ndarray,
                  fov_deg: float = 90.0, rays: int = 128) -> np.ndarray:
    """(rows, cols) bool: the cells of ``grid`` a camera sees from any of ``viewpoints`` (n, 3)
    x, y, yaw in the grid's frame, over a horizontal field of view ``fov_deg``, with
    ``occupied`` (rows, cols) blocking the view beyond the first occupied cell on each ray (that
    cell itself is seen). Rays are cast every half cell out to the grid's far corner.

    The rays run in the compiled kernel (``_gridpaths.visible``) wherever ``prior.compiled()``,
    with the same cells as ``visible_cells_reference`` (tested): a training sample's visibility
    took 2 to 4 ms of its 7 to 11 in numpy."""
    if not prior.compiled():
        return visible_cells_reference(occupied, grid, viewpoints, fov_deg, rays)
    occupied, views, r, half = _rays(occupied, grid, viewpoints, fov_deg)
    # the directions as the reference forms them, view by view, in numpy
    angles = [yaw + np.linspace(-half, half, rays) for yaw in views[:, 2]]
    cos = np.ascontiguousarray([np.cos(a) for a in angles], np.float64).reshape(len(views), rays)
    sin = np.ascontiguousarray([np.sin(a) for a in angles], np.float64).reshape(len(views), rays)
    seen = np.zeros(grid.rows * grid.cols, np.uint8)
    constants = (grid.x_min, grid.y_min, grid.dx, grid.dy, grid.rows, grid.cols)
    prior._gridpaths.visible(np.ascontiguousarray(occupied, np.uint8), constants,
                             np.ascontiguousarray(views[:, :2]), cos, sin, r, seen)
    return seen.reshape(grid.shape).astype(bool)


def visible_cells_reference(occupied: np.ndarray, grid: FieldGrid, viewpoints: np.ndarray,
                            fov_deg: float = 90.0, rays: int = 128) -> np.ndarray:
    """``visible_cells`` in numpy: the reference the kernel is tested against, and the fallback
    where it was not built."""
    occupied, views, r, half = _rays(occupied, grid, viewpoints, fov_deg)
    seen = np.zeros(grid.rows * grid.cols, bool)
    for x, y, yaw in views:
        angles = yaw + np.linspace(-half, half, rays)
        pts = np.stack([x + np.cos(angles)[:, None] * r, y + np.sin(angles)[:, None] * r], -1)
        cell = grid.to_cell(pts)
        inside = (cell[..., 0] >= 0) & (cell[..., 0] < grid.rows) & (cell[..., 1] >= 0) \
            & (cell[..., 1] < grid.cols)
        flat = np.where(inside, cell[..., 0] * grid.cols + cell[..., 1], 0)
        hit = occupied.ravel()[flat] & inside
        # a ray sees up to and including its first occupied cell, and stops at the grid's edge
        blocked = np.cumsum(hit, axis=1) - hit > 0
        keep = inside & ~blocked
        seen[flat[keep]] = True
    return seen.reshape(grid.shape)
