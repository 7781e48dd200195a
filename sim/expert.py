"""The privileged expert: it plans on the ground-truth map and knows where the agents are.

Global plan: the scene's shortest path in the inflated map (``layout.path``) is resampled at
0.1 m and relaxed by gradient descent on

    sum_i |p[i+1] - 2 p[i] + p[i-1]|^2  +  w sum_i max(0, d_safe - d(p[i]))^2,

d the distance to the nearest obstacle cell. The result keeps its topology (it starts from the
shortest path) but moves off the corners that a shortest path grazes, and bends smoothly, which
a tracker follows better. Points are only accepted where the map is traversable.

Local plans: every planning step the expert takes K waypoints at the plan's arc-length spacing
along the global path ahead of the robot's progress, in the robot frame, so the same Navigator
and tracker execute it as they execute a learned policy. Moving agents, predicted at their
current velocity, push the local plan sideways around them; where the push would leave free
space, the expert plans to stay in place until the way clears.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import ndimage

from scenarios.layout import SceneLayout
from scenarios.occupancy import ROBOT_RADIUS
from stepnav.geometry import resample_arclength, to_robot_frame
from stepnav.plan import Plan, PlanSpec, PolicyObservation


@dataclass(frozen=True)
class ExpertConfig:
    spacing: float = 0.1  # m between points of the relaxed global path
    safe_distance: float = 0.75  # m of clearance the relaxation aims for
    clearance_weight: float = 40.0
    iterations: int = 800
    step: float = 0.1
    search_window: float = 2.0  # m ahead of the last progress where the robot is looked for
    robot_radius: float = ROBOT_RADIUS  # m, the inflation of the scene's traversability map
    static_margin: float = 0.1  # m beyond the inflation kept by a plan shifted round an agent
    agent_margin: float = 0.3  # m kept between the robot's disc and an agent's body
    agent_horizon: tuple[float, ...] = (0.0, 0.5, 1.0)  # s ahead at which agents are predicted


def clearance_map(layout: SceneLayout) -> np.ndarray:
    """Distance (m) from each cell centre to the nearest occupied cell."""
    grid = layout.grid
    return ndimage.distance_transform_edt(~grid.occupied) * grid.resolution


def relax_path(layout: SceneLayout, cfg: ExpertConfig = ExpertConfig()) -> np.ndarray:
    grid = layout.grid
    path = np.vstack([layout.start.as_tuple()[:2], layout.path[1:]])
    length = float(np.linalg.norm(np.diff(path, axis=0), axis=1).sum())
    n = max(int(np.ceil(length / cfg.spacing)), 2)
    pts = np.vstack([path[:1], resample_arclength(path, n, length / n)])
    dist = clearance_map(layout)
    gy, gx = np.gradient(dist, grid.resolution)
    ok = grid.traversable
    for _ in range(cfg.iterations):
        inner = pts[1:-1]
        lap = pts[:-2] - 2 * inner + pts[2:]
        d, ddx, ddy = (_sample(layer, grid, inner) for layer in (dist, gx, gy))
        push = np.clip(cfg.safe_distance - d, 0.0, None)
        grad_clear = -2 * cfg.clearance_weight * push[:, None] * np.c_[ddx, ddy]
        # Smoothness pulls each point toward its neighbours' midpoint.
        step = cfg.step * (lap - cfg.spacing**2 * grad_clear)
        candidate = inner + np.clip(step, -0.02, 0.02)
        iy, ix = grid.cell_of(candidate)
        inside = grid.inside(iy, ix)
        keep = np.zeros(len(candidate), bool)
        keep[inside] = ok[iy[inside], ix[inside]]
        pts[1:-1][keep] = candidate[keep]
    return pts


def _sample(layer: np.ndarray, grid, xy: np.ndarray) -> np.ndarray:
    """Bilinear sample of a cell-centred layer at world points."""
    fx = (xy[:, 0] - grid.origin[0]) / grid.resolution - 0.5
    fy = (xy[:, 1] - grid.origin[1]) / grid.resolution - 0.5
    return ndimage.map_coordinates(layer, [fy, fx], order=1, mode="nearest")


class ExpertPolicy:
    """A Policy with privileged access: ``pose`` and ``clock`` read the simulator."""

    def __init__(self, layout: SceneLayout, pose, agents=None, plan_spec: PlanSpec = PlanSpec(),
                 config: ExpertConfig = ExpertConfig()):
        """``pose()`` is the robot's (x, y, yaw); ``agents(dt)`` the (M, 3) circles (x, y, r)
        covering the moving agents ``dt`` s from now (sim.scene.AgentDriver.circles), or None."""
        self.layout, self.pose, self.agents = layout, pose, agents
        self.spec, self.config = plan_spec, config
        self.path = relax_path(layout, config)
        self.clearance = clearance_map(layout)
        seg = np.linalg.norm(np.diff(self.path, axis=0), axis=1)
        self.cum = np.concatenate([[0.0], np.cumsum(seg)])
        self.progress = 0.0
        self.yields = 0

    def _locate(self, xy: np.ndarray) -> float:
        """Arc length of the closest path point within the search window ahead."""
        lo = np.searchsorted(self.cum, self.progress - 0.5)
        hi = np.searchsorted(self.cum, self.progress + self.config.search_window) + 1
        window = self.path[lo:hi]
        i = int(np.argmin(np.linalg.norm(window - xy, axis=1)))
        return float(max(self.cum[lo + i], self.progress))

    def plan(self, observation: PolicyObservation) -> Plan:
        pose = np.asarray(self.pose(), float)
        self.progress = self._locate(pose[:2])
        ahead = self._path_from(self.progress)
        # Waypoints on the path itself, not from the robot: a plan anchored at the robot would
        # hide the tracking error from the tracker's feedback at every replan.
        waypoints = resample_arclength(ahead, self.spec.waypoints, self.spec.spacing)
        waypoints = self._around_agents(waypoints, pose[:2])
        if waypoints is None:
            self.yields += 1
            return Plan(waypoints=np.zeros((1, 2), np.float32))  # stay: the tracker holds
        return Plan(waypoints=to_robot_frame(pose, waypoints).astype(np.float32))

    def plan_batch(self, observations):
        return [self.plan(o) for o in observations]

    def _path_from(self, s: float) -> np.ndarray:
        """The global path from arc length ``s`` to its end."""
        here = np.array([np.interp(s, self.cum, self.path[:, 0]),
                         np.interp(s, self.cum, self.path[:, 1])])
        return np.vstack([here, self.path[np.searchsorted(self.cum, s, side="right"):]])

    def _around_agents(self, waypoints: np.ndarray, here: np.ndarray) -> np.ndarray | None:
        """Waypoints shifted sideways to pass the agents on the side where there is room, or
        None when neither side is free."""
        if self.agents is None:
            return waypoints
        cfg = self.config
        circles = np.vstack([self.agents(dt) for dt in cfg.agent_horizon])
        if len(circles) == 0:
            return waypoints
        keep = circles[:, 2] + cfg.robot_radius + cfg.agent_margin
        tangent = np.gradient(np.vstack([here, waypoints]), axis=0)[1:]
        normal = np.c_[-tangent[:, 1], tangent[:, 0]]
        normal /= np.maximum(np.linalg.norm(normal, axis=1, keepdims=True), 1e-9)
        rel = waypoints[:, None] - circles[None, :, :2]  # (K, M, 2)
        along_normal = np.einsum("kmd,kd->km", rel, normal)
        across = np.linalg.norm(rel - along_normal[..., None] * normal[:, None], axis=2)
        clear = np.sqrt(np.clip(keep[None] ** 2 - across**2, 0.0, None))
        conflict = across < keep[None]
        if not (conflict & (np.abs(along_normal) < clear)).any():
            return waypoints
        best = None
        for side in (1.0, -1.0):
            # The shift that puts each waypoint just outside every circle on this side.
            need = np.where(conflict, clear - side * along_normal, 0.0).max(axis=1)
            need = np.clip(need, 0.0, None) + 0.05 * (need > 0)
            # Ease in and out: a waypoint is shifted at least as much as its neighbours less
            # one spacing's worth, so the plan bends instead of stepping.
            for i in range(1, len(need)):
                need[i] = max(need[i], need[i - 1] - 0.5 * self.spec.spacing)
            for i in range(len(need) - 2, -1, -1):
                need[i] = max(need[i], need[i + 1] - 0.5 * self.spec.spacing)
            pts = waypoints + side * need[:, None] * normal
            # A shifted waypoint keeps a margin from walls and kerbs too: squeezing between an
            # agent and a kerb leaves the tracker no room for error.
            roomy = (need == 0) | (_sample(self.clearance, self.layout.grid, pts)
                                   >= cfg.robot_radius + cfg.static_margin)
            if roomy.all() and self.layout.grid.is_traversable(pts).all() and (
                    best is None or need.max() < best[0]):
                best = (need.max(), pts)
        if best is None or not self._clear_of(best[1], here, circles, keep):
            return None
        return best[1]

    def _clear_of(self, pts, here, circles, keep) -> bool:
        """The whole way from the robot through ``pts`` (sampled every 5 cm) keeps clear of the
        agents, the robot's own first stretch by the margin less: it may be closer already."""
        line = resample_arclength(pts, max(int(np.ceil(20 * (np.linalg.norm(pts[0] - here)
                                                              + self.spec.horizon))), 2),
                                  0.05, start=here)
        line = np.vstack([here, line])
        gap = np.linalg.norm(line[:, None] - circles[None, :, :2], axis=2) - keep[None]
        return bool((gap >= -self.config.agent_margin).all())
