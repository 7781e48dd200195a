"""The privileged success field: what the learned field is trained to be, read off the map.

The map field is the success field's training label (``sim.pipelines.collect.field_labels``, channel 0)
at the robot's pose: the inflated free space, less the moving agents' discs grown by the robot's
radius, connected to the robot's cell, and smoothed as the loader smooths the label before it
draws training priors from it (``stepnav.planning.prior.label_field``).

The ``stepnav-mapfield`` ablation plans on it instead of on the learned field: StepNav's
structured prior and Reg-CFM with a perfect field, an upper bound on what a better field would
give. ``stepnav-mapfield-static`` plans on the static map only, as the shipped model's labels
(version 1) held it, so that the two apart tell the static scene's share from the agents'.
Both read the map, so they exist in simulation only.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
from scipy import ndimage

from controllers.frames import to_world
from scenarios.layout import SceneLayout
from scenarios.occupancy import ROBOT_RADIUS
from stepnav.planning.field_grid import FieldGrid
from stepnav.planning.prior import label_field
from stepnav.robot_base import Observation

_EIGHT = np.ones((3, 3), bool)


def connected_free(layout: SceneLayout, pose, grid: FieldGrid = FieldGrid(),
                   circles: np.ndarray | None = None) -> np.ndarray:
    """(rows, cols) bool: the traversable cells connected (8-neighbour) to the robot's cell at
    ``pose``, without the discs ``circles`` (M, 3) world x, y, radius grown by ROBOT_RADIUS.

    When the robot's own cell is not free (its centre is within the turning margin of a wall,
    or an agent has come that close), the component of the nearest free cell stands in for it:
    an empty field there would leave the planner nothing to steer back out by, at the moment
    it most needs it. All False only when no cell is free."""
    world = to_world(grid.centres(), pose)
    free = layout.grid.is_traversable(world.reshape(-1, 2)).reshape(grid.shape)
    if circles is not None and len(circles):
        c = np.asarray(circles, float).reshape(-1, 3)
        gap = np.hypot(world[..., 0, None] - c[:, 0], world[..., 1, None] - c[:, 1])
        free &= (gap >= c[:, 2] + ROBOT_RADIUS).all(axis=-1)
    comp, _ = ndimage.label(free, structure=_EIGHT)
    cell = tuple(grid.robot_cell())
    if not comp[cell] and free.any():
        _, nearest = ndimage.distance_transform_edt(~free, return_indices=True)
        cell = tuple(nearest[:, cell[0], cell[1]])
    robot = comp[cell]
    return comp == robot if robot > 0 else np.zeros(grid.shape, bool)


class MapFieldBase:
    """A base whose observations carry ``extras["field"]``: the map field at the pose of each
    new camera frame, as a sensor aligned with that frame would give it. ``agents`` None: the
    static map only."""

    def __init__(self, base, layout: SceneLayout, agents=None, grid: FieldGrid = FieldGrid()):
        self.base, self.layout, self.agents, self.grid = base, layout, agents, grid
        self._frame: tuple[float, np.ndarray] | None = None

    def __getattr__(self, name):  # command, advance, stop, reset, time, ... of the wrapped base
        return getattr(self.base, name)

    def observe(self) -> Observation:
        obs = self.base.observe()
        if self._frame is None or self._frame[0] != obs.image_stamp:
            circles = None if self.agents is None else self.agents.circles()
            free = connected_free(self.layout, obs.pose, self.grid, circles)
            self._frame = (obs.image_stamp, label_field(free))
        return replace(obs, extras={**obs.extras, "field": self._frame[1]})


def base_for(episode, policy):
    """What ``policy`` drives in ``episode`` (sim.episode.EpisodeWorld): its base, with the map
    field added for a policy that plans on it."""
    if not getattr(policy, "needs_map_field", False):
        return episode.base
    agents = episode.agents if policy.map_agents else None
    return MapFieldBase(episode.base, episode.layout, agents, policy.cfg.grid)
