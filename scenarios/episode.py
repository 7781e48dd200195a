"""Start, goal and route of an episode, chosen so that the episode is feasible by construction."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import ndimage

from scenarios.layout import Pose, frozen_array
from scenarios.occupancy import OccupancyGrid, Planner

# Start and goal keep this far from any obstacle (the traversable map alone keeps the robot's
# circumscribed radius, 0.31 m): a skid-steer base turning in place on its first or last
# metre sweeps a few centimetres beyond that circle.
END_CLEARANCE = 0.5  # m


@dataclass(frozen=True, eq=False)
class Episode:
    start: Pose
    goal: Pose
    route: tuple[Pose, ...]
    path: np.ndarray
    length: float


def choose(grid: OccupancyGrid, rng: np.random.Generator, min_distance: float,
           max_distance: float, route_spacing: float, regions: np.ndarray | None = None,
           attempts: int = 40) -> Episode:
    """A start in the largest traversable component and a goal reachable from it whose
    straight-line distance lies in [min_distance, max_distance] (max is relaxed if nothing
    qualifies). With ``regions`` (an int map over the fine grid, -1 = none), start and goal
    lie in different non-negative regions: different city blocks.
    """
    planner = Planner(grid)
    labels = planner.labels
    sizes = np.bincount(labels.ravel())
    sizes[0] = 0
    if sizes.max(initial=0) == 0:
        raise ValueError("the scene has no traversable space")
    main = labels == int(np.argmax(sizes))
    clearance = ndimage.distance_transform_edt(~grid.occupied) * grid.resolution
    h, w = main.shape  # coarse cell (cy, cx): starts sit on fine cell (2cy, 2cx), goals on +1
    roomy = (np.minimum(clearance[0:2 * h:2, 0:2 * w:2], clearance[1:2 * h:2, 1:2 * w:2])
             >= END_CLEARANCE)
    cy, cx = np.nonzero(main & roomy)
    fine_region = None
    if regions is not None:
        fine_region = regions[2 * cy, 2 * cx]
        keep = fine_region >= 0
        cy, cx, fine_region = cy[keep], cx[keep], fine_region[keep]
    for _ in range(attempts):
        k = int(rng.integers(len(cy)))
        start_xy = grid.center_of(2 * cy[k], 2 * cx[k])
        search = planner.search(start_xy)
        cells, _ = search.reachable_cells()
        goal_xy = grid.center_of(2 * cells[:, 0] + 1, 2 * cells[:, 1] + 1)
        far = np.linalg.norm(goal_xy - start_xy, axis=1)
        ok = (far >= min_distance) & roomy[cells[:, 0], cells[:, 1]]
        if regions is not None:
            reg = regions[2 * cells[:, 0] + 1, 2 * cells[:, 1] + 1]
            ok &= (reg >= 0) & (reg != fine_region[k])
        if not ok.any():
            continue
        near = ok & (far <= max_distance)
        pool = np.flatnonzero(near if near.any() else ok)
        goal_xy = goal_xy[int(pool[rng.integers(len(pool))])]
        length, path = search.path_to(goal_xy)
        return _episode(rng, path, length, route_spacing, planner.visible)
    raise ValueError(f"min_goal_distance {min_distance} m cannot be met in this scene")


SIGHT_STEP = 0.1  # m: arc-length resolution of where a subgoal goes out of sight


class _ArcLength:
    """A polyline by arc length: the point and heading at s, and its vertices' arc lengths."""

    def __init__(self, path: np.ndarray):
        self.path, self.seg = path, np.diff(path, axis=0)
        self.heading = np.arctan2(self.seg[:, 1], self.seg[:, 0])
        self.cum = np.concatenate([[0.0], np.cumsum(np.linalg.norm(self.seg, axis=1))])

    def at(self, s: float) -> tuple[np.ndarray, float]:
        cum = self.cum
        i = min(int(np.searchsorted(cum, s, side="right")) - 1, len(self.seg) - 1)
        u = (s - cum[i]) / max(cum[i + 1] - cum[i], 1e-12)
        return self.path[i] + u * self.seg[i], float(self.heading[i])


def route_stations(path: np.ndarray, length: float, spacing: float, visible) -> list[float]:
    """Arc lengths of the intermediate subgoals along ``path``.

    Like the nodes of a topological map, each subgoal is in sight of the one before (the start
    for the first): one goes at most ``spacing`` further along the path, and sooner, at the
    last point still in sight, where the path turns out of view round a corner or through a
    door. Subgoals placed by arc length alone could lie behind a wall of the previous one,
    which asks a local policy for a route it cannot see. ``path`` is taut (its segments are
    traversable), so the next vertex is always in sight and every subgoal is progress.
    """
    line = _ArcLength(path)
    at, cum = (lambda s: line.at(s)[0]), line.cum
    stations, anchor = [], 0.0
    while True:
        if length - anchor < 1.5 * spacing and visible(at(anchor), path[-1]):
            return stations
        reach = min(anchor + spacing, length)
        # points along the stretch, and the path's corners in it, short of the goal itself
        ahead = np.concatenate([np.arange(anchor + SIGHT_STEP, reach + 1e-9, SIGHT_STEP),
                                cum[(cum > anchor + 1e-9) & (cum <= reach)]])
        ahead = np.unique(ahead[ahead < length - SIGHT_STEP])
        seen = anchor
        for s in ahead:  # the first point out of sight ends the stretch
            if not visible(at(anchor), at(s)):
                break
            seen = float(s)
        if seen <= anchor:  # a sight line grazing a cell corner: go on to the next corner
            seen = float(cum[np.searchsorted(cum, anchor + 1e-9)])
            if seen >= length - 1e-9:
                return stations
        stations.append(seen)
        anchor = seen


def _episode(rng, path: np.ndarray, length: float, spacing: float, visible) -> Episode:
    line = _ArcLength(path)
    route = []
    for s in route_stations(path, length, spacing, visible):
        (x, y), heading = line.at(s)
        route.append(Pose(float(x), float(y), heading))
    goal = Pose(float(path[-1, 0]), float(path[-1, 1]), float(line.heading[-1]))
    route.append(goal)
    # Facing roughly along the first leg: the policy should not start by searching for its route.
    yaw = float(np.angle(np.exp(1j * (line.heading[0] + rng.uniform(-np.pi / 6, np.pi / 6)))))
    start = Pose(float(path[0, 0]), float(path[0, 1]), yaw)
    return Episode(start, goal, tuple(route), frozen_array(path), float(length))
