"""The privileged expert: it plans on the ground-truth map and knows where the agents are.

Global plan: the scene's shortest path in the inflated map (``layout.path``) is resampled at
0.1 m and relaxed by gradient descent on

    sum_i |p[i+1] - 2 p[i] + p[i-1]|^2  +  w sum_i max(0, d_safe - d(p[i]))^2,

d the distance to the nearest obstacle cell. The result keeps its topology (it starts from the
shortest path) but moves off the corners that a shortest path grazes, and bends smoothly, which
a tracker follows better. Points are only accepted where the map is traversable.

Local plans: every planning step the expert takes K stations at the plan's arc-length spacing
along the global path ahead of the robot's progress, and the waypoints are offsets d(s) from
the path along its normal, in the robot frame, so that the same Navigator and tracker execute
them as they execute a learned policy.

Moving agents, predicted at their current velocity, ask for offsets that take the plan round
them (on the side with room, at most ``max_push``); the plan turns towards those offsets with a
slope of at most ``plan_slope`` and a curvature of at most ``plan_curvature``, and the next plan
keeps the first ``commit`` metres of this one. Plans must be consistent from one to the next:
a push recomputed from scratch at each plan appears and vanishes between two of them, and hands
the tracker a step of up to ~0.7 m and ~1 rad at speed (a slope-limited push without the
curvature limit still kinks by ~0.3 rad within one waypoint spacing, a curvature of 2-3 /m).
The tracker's heading loop then saturates on its yaw-acceleration limit and, at 1 m/s, settles
into a weave of +-1 rad and +-0.6 m that does not decay and ends on a wall or a kerb end.
Where the robot is more than ``reanchor`` off the last plan (after a hold), the plan starts
from the robot's own offset and heading instead.

Where no side is free, the plan goes as far as the way keeps the agents' berth and stops there,
which follows a walker down a corridor; where even that is too short, the robot holds, and
steps aside first when an agent is near (see ``_aside``). After ``patience`` plans held in a
row it keeps only ``close_margin`` from the agents for a while, measured from its footprint
instead of its disc (see ``_margin`` and ``_gaps``). A step aside ends at rest, and from rest
the robot turns in place only with no agent in the disc its corners sweep. Near the goal every
offset fades out, so that the plan ends on the goal.
"""

from __future__ import annotations

import math
from bisect import bisect_right
from dataclasses import dataclass

import numpy as np
from scipy import ndimage

from controllers.limits import JACKAL_LIMITS
from controllers.tracker import TrackerConfig
from scenarios.layout import SceneLayout
from scenarios.occupancy import FOOTPRINT_HALF_LENGTH, FOOTPRINT_HALF_WIDTH, ROBOT_RADIUS, TURN_MARGIN
from stepnav.plan import Plan, PlanSpec, PolicyObservation
from stepnav.planning.geometry import resample_arclength, to_robot_frame


# from rest the tracker turns in place first when a plan is this far off the heading
_ALIGN_ANGLE = TrackerConfig().align_angle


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
    plan_slope: float = 0.35  # largest lateral slope (~19 degrees) of a plan's offset from the path
    plan_curvature: float = 1.0  # 1/m, largest curvature of the offset where a plan bends aside
    commit: float = 0.5  # m of the last plan that the next one keeps (the tracker's next 0.5 s)
    reanchor: float = 0.2  # m off the last plan beyond which a plan starts from the robot instead
    moving_speed: float = 0.1  # m/s: below it a push round an agent may start at once
    end_taper: float = 1.0  # m before the goal over which any offset fades out
    max_curvature: float = 2.0  # 1/m: sharper offset plans are refused (unless the path is)
    max_push: float = 1.25  # m: the furthest a plan is pushed aside to pass an agent
    aside_reach: float = 2.0  # m from an agent's body within which a held robot steps aside
    aside_max: float = 0.6  # m, the furthest it steps off the path to do so
    aside_bend: float = 3.5  # rad the path may turn within 1 m behind and 1.5 m ahead of it
    min_follow: int = 2  # waypoints short of an agent's berth worth driving to; fewer: hold
    patience: int = 8  # plans held in a row (2 s at 4 Hz) before the robot passes closer
    close_margin: float = 0.1  # m kept between the footprint and an agent's body when closer
    close_plans: int = 16  # plans (4 s) for which it does so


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


def _interp(x: float, xp: list[float], fp: list[float]) -> float:
    """``np.interp(x, xp, fp)`` for one finite ``x``, in its arithmetic (the slope of the
    bracketing interval times the distance from its left end, plus its left value)."""
    j = bisect_right(xp, x) - 1
    if j < 0:
        return fp[0]
    if j >= len(xp) - 1:
        return fp[-1]
    if xp[j] == x:
        return fp[j]
    return (fp[j + 1] - fp[j]) / (xp[j + 1] - xp[j]) * (x - xp[j]) + fp[j]


def _sample(layer: np.ndarray, grid, xy: np.ndarray) -> np.ndarray:
    """Bilinear sample of a cell-centred layer at world points."""
    fx = (xy[:, 0] - grid.origin[0]) / grid.resolution - 0.5
    fy = (xy[:, 1] - grid.origin[1]) / grid.resolution - 0.5
    return ndimage.map_coordinates(layer, [fy, fx], order=1, mode="nearest")


class ExpertPolicy:
    """A Policy with privileged access: ``pose`` and ``clock`` read the simulator."""

    exact_plans = True  # planned on the map: the navigator runs them as they come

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
        tangent = np.gradient(self.path, axis=0)
        self.heading = np.unwrap(np.arctan2(tangent[:, 1], tangent[:, 0]))
        self.progress = 0.0
        self.yields = 0
        self.held = 0  # plans held in a row
        self.close = 0  # plans left that keep only ``close_margin`` from the agents
        self.profile: tuple[np.ndarray, np.ndarray] | None = None  # the last plan's (s, offset)
        self.aside: np.ndarray | None = None  # where the robot waits while it holds
        self.stepping = False  # on its way there, or braking on it

    def _locate(self, xy: np.ndarray) -> float:
        """Arc length of the closest path point within the search window ahead."""
        lo = np.searchsorted(self.cum, self.progress - 0.5)
        hi = np.searchsorted(self.cum, self.progress + self.config.search_window) + 1
        window = self.path[lo:hi]
        i = int(np.argmin(np.linalg.norm(window - xy, axis=1)))
        return float(max(self.cum[lo + i], self.progress))

    def plan(self, observation: PolicyObservation) -> Plan:
        pose = np.asarray(self.pose(), float)
        here = pose[:2]
        self.progress = self._locate(here)
        if self.stepping and abs(observation.speed) >= self.config.moving_speed:
            # A step aside is finished before the robot plans on: one that turned onto the
            # path at speed, heading across a corridor, braked too late and hit the far wall.
            return self._step_aside(pose, float(observation.speed))
        self.stepping = False
        # Stations at the plan's spacing along the path from the robot's progress, each with
        # the path's normal there; a plan is an offset along the normal at each station.
        s = np.minimum(self.progress + self.spec.spacing * np.arange(self.spec.waypoints + 1),
                       self.cum[-1])
        base, normal = self._frame(s)
        circles = self._circles()
        target = self._around_agents(base[1:], normal[1:], here, circles, pose[2])
        wanted = np.zeros(len(s) - 1) if target is None else target
        starts = self._starts(s, base, normal, pose, float(observation.speed))
        # The plan starts as the last one went on, or from the robot, and turns towards the
        # wanted offsets at the plan's slope; the first that keeps its clearances wins.
        tries = [self._profile_from(s, fixed, wanted) for fixed in starts]
        tries = [d for d in tries if self._roomy(base[1:] + d[1:, None] * normal[1:], base[1:],
                                                 here)
                 and self._smooth(base[1:] + d[1:, None] * normal[1:], base[1:], here)]
        plain = np.concatenate([starts[-1][0][:1], wanted])
        offset = None
        if target is not None:
            offset = next((d for d in tries
                           if self._passes(base[1:] + d[1:, None] * normal[1:], here, circles,
                                           pose[2])),
                          None)
            if offset is None and abs(observation.speed) < self.config.moving_speed and (
                    circles is None or self._free_to_turn(here, circles)):
                offset = plain  # from rest the tracker turns in place to face any plan
        if offset is None:
            # No way past: drive as far as the way keeps the agents' berth and stop there, which
            # follows a walker down a corridor instead of waiting for it to leave the corridor.
            d = tries[0] if tries else plain
            keep = self._short_of_agents(base[1:] + d[1:, None] * normal[1:], here, circles,
                                         pose[2])
            if keep >= self.config.min_follow:
                offset = d[:keep + 1]
        if offset is not None and circles is not None and abs(observation.speed) < \
                self.config.moving_speed and not self._free_to_turn(here, circles):
            # from rest the tracker first turns in place to face a plan this far off its
            # heading, and an agent reaches into the disc its corners sweep: wait instead
            first = base[1] + offset[1] * normal[1] - here
            turn = np.arctan2(first[1], first[0]) - pose[2]
            if abs(np.arctan2(np.sin(turn), np.cos(turn))) > _ALIGN_ANGLE:
                offset = None
        if offset is None:
            self.yields += 1
            self.held += 1
            if self.held >= self.config.patience:
                self.close = self.config.close_plans
            self.profile = None
            if self.aside is None and abs(observation.speed) < self.config.moving_speed:
                self.aside = self._aside(base[0], normal[0], here)
            if self.aside is not None:
                return self._step_aside(pose, float(observation.speed))
            return Plan(waypoints=np.zeros((1, 2), np.float32))  # stay: the tracker holds
        n = len(offset)
        self.profile, self.aside = (s[:n], offset), None
        self.held, self.close = 0, max(self.close - 1, 0)
        # The plan ends on the goal: an offset fades out over the path's last ``end_taper`` m.
        fade = np.clip((self.cum[-1] - s[1:n]) / self.config.end_taper, 0.0, 1.0)
        waypoints = base[1:n] + (fade * offset[1:])[:, None] * normal[1:n]
        return Plan(waypoints=to_robot_frame(pose, waypoints).astype(np.float32))

    def _step_aside(self, pose: np.ndarray, speed: float) -> Plan:
        """Make room for an agent to pass, then wait there: told to stay once within its
        braking distance of the spot, the robot stops on it instead of running on towards a
        wall."""
        self.stepping = True  # until the robot is at rest
        if np.linalg.norm(self.aside - pose[:2]) > 0.1 + JACKAL_LIMITS.braking_distance(speed):
            return Plan(waypoints=to_robot_frame(pose, self.aside[None]).astype(np.float32))
        return Plan(waypoints=np.zeros((1, 2), np.float32))  # stay: the tracker holds

    def plan_batch(self, observations):
        return [self.plan(o) for o in observations]

    def _path_from(self, s: float) -> np.ndarray:
        """The global path from arc length ``s`` to its end."""
        here = np.array([np.interp(s, self.cum, self.path[:, 0]),
                         np.interp(s, self.cum, self.path[:, 1])])
        return np.vstack([here, self.path[np.searchsorted(self.cum, s, side="right"):]])

    def _frame(self, s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Points of the global path at arc lengths ``s`` and its left normals there."""
        xy = np.c_[np.interp(s, self.cum, self.path[:, 0]), np.interp(s, self.cum, self.path[:, 1])]
        h = np.interp(s, self.cum, self.heading)
        return xy, np.c_[-np.sin(h), np.cos(h)]

    def _starts(self, s, base, normal, pose, speed) -> list[tuple[np.ndarray, float]]:
        """Where a new plan may start, as (offsets of its first stations, slope after them):
        the last plan over its first ``commit`` metres, while the robot keeps within
        ``reanchor`` of it, then the robot itself (its offset, and its heading while moving)."""
        cfg = self.config
        own = float(np.dot(pose[:2] - base[0], normal[0]))
        off = pose[2] - np.interp(s[0], self.cum, self.heading)
        slope = float(np.clip(np.tan(np.arctan2(np.sin(off), np.cos(off))), -cfg.plan_slope,
                              cfg.plan_slope)) if abs(speed) >= cfg.moving_speed else 0.0
        if abs(np.arctan2(np.sin(off), np.cos(off))) > np.pi / 2:
            slope = 0.0
        robot = (np.array([own]), slope)
        if self.profile is None:
            return [robot]
        ps, pd = self.profile
        inside = (s >= ps[0] - 1e-9) & (s <= ps[-1] + 1e-9) & (s - s[0] <= cfg.commit + 1e-9)
        n = int(np.argmin(inside)) if not inside.all() else len(s)
        if n == 0 or abs(np.interp(s[0], ps, pd) - own) > cfg.reanchor:
            return [robot]
        fixed = np.interp(s[:n], ps, pd)
        ds = np.diff(ps)
        k = int(np.clip(np.searchsorted(ps, s[n - 1], side="right") - 1, 0, len(ds) - 1))
        slope = float((pd[k + 1] - pd[k]) / ds[k]) if len(ds) and ds[k] > 1e-9 else 0.0
        return [(fixed, slope), robot]

    def _profile_from(self, s, start: tuple[np.ndarray, float], target: np.ndarray) -> np.ndarray:
        """Offsets at every station: the start's first, then towards ``target`` (one per station
        after the robot's) with a slope of at most ``plan_slope`` and a curvature of at most
        ``plan_curvature``, so that the plan bends smoothly wherever it starts to move aside."""
        cfg = self.config
        fixed, slope = start
        d = np.empty(len(s))
        d[:len(fixed)] = fixed
        if len(fixed) == len(s):
            return d
        # Scalar arithmetic on Python floats: the numbers np.interp, np.sign and np.clip give
        # on scalars, without their per-call overhead in a loop of a few hundred steps a plan
        stations, want = s.tolist(), np.concatenate([target[:1], target]).tolist()
        value, h, slope = float(fixed[-1]), 0.02, float(slope)
        x, i = stations[len(fixed) - 1], len(fixed)
        top, bend = cfg.plan_slope, cfg.plan_curvature
        while i < len(stations):
            if stations[i] - x <= 1e-9:
                d[i] = value
                i += 1
                continue
            step = min(h, stations[i] - x)
            gap = _interp(x + step, stations, want) - value
            aim = ((gap > 0) - (gap < 0)) * min(top, math.sqrt(2 * bend * abs(gap)))
            slope += min(max(aim - slope, -bend * step), bend * step)
            value += slope * step
            x += step
        return d

    def _roomy(self, pts, base, here) -> bool:
        """The way from the robot through ``pts`` keeps the clearance that the path keeps, up
        to ``robot_radius + static_margin``: an offset plan may not squeeze nearer to a wall."""
        cfg, grid = self.config, self.layout.grid
        fine = resample_arclength(pts, max(int(np.ceil(20 * _length(np.vstack([here, pts])))), 2),
                                  0.05, start=here)
        if not grid.is_traversable(fine).all():
            return False
        need = np.minimum(_sample(self.clearance, grid, base), cfg.robot_radius + cfg.static_margin)
        return bool((_sample(self.clearance, grid, pts) >= need - 1e-6).all())

    def _smooth(self, pts, base, here) -> bool:
        """The way from the robot through ``pts`` bends no more sharply than ``max_curvature``
        or than the path itself does: an offset towards the inside of a bend tightens it (at an
        offset of 1/curvature it folds), and the tracker's reference stalls on such a turn."""
        def curvature(line):
            step = np.diff(line, axis=0)
            length = np.linalg.norm(step, axis=1)
            keep = length > 1e-6
            step, length = step[keep], length[keep]
            if len(step) < 2:
                return np.zeros(0)
            turn = np.abs(np.diff(np.unwrap(np.arctan2(step[:, 1], step[:, 0]))))
            return turn / (0.5 * (length[1:] + length[:-1]))

        own = curvature(np.vstack([here, pts]))
        path = curvature(base)
        limit = max(self.config.max_curvature, 1.5 * float(path.max()) if len(path) else 0.0)
        return bool((own <= limit).all())

    def _circles(self):
        if self.agents is None:
            return None
        circles = np.vstack([self.agents(dt) for dt in self.config.agent_horizon])
        return circles if len(circles) else None

    def _margin(self) -> float:
        """The room kept from an agent's body: ``agent_margin``, or ``close_margin`` for a
        while after the robot has held for ``patience`` plans. A walker that stands waiting for
        the robot in its way, or whose beat takes it back and forth across the robot's way,
        would hold a robot that keeps the full margin for ever, as it does a goal within the
        margin of its beat; people pass a waiting walker closer."""
        return self.config.close_margin if self.close else self.config.agent_margin

    def _keep(self, circles) -> np.ndarray:
        """Centre distances at which a robot beside each agent keeps its margin: its disc's
        radius, or while closer (``_margin``) the footprint's half width, which faces an agent
        that it passes."""
        body = self.config.robot_radius if not self.close else FOOTPRINT_HALF_WIDTH + TURN_MARGIN
        return circles[:, 2] + body + self._margin()

    def _gaps(self, line: np.ndarray, circles, yaw: float) -> np.ndarray:
        """(P, M): the room between the robot's body at each point of ``line`` and each agent,
        beyond the margin. Its body is the disc that covers it at every heading; while closer,
        the footprint (grown by ``TURN_MARGIN``) heading along the line, at ``yaw`` on its
        first point: the disc keeps 0.16 m more beside it than the base needs, which in a 1.5 m
        corridor is the difference between passing a walker and waiting for ever."""
        rel = circles[None, :, :2] - line[:, None]
        if not self.close:
            return np.linalg.norm(rel, axis=2) - self._keep(circles)[None]
        step = np.diff(line, axis=0)
        heading = np.arctan2(step[:, 1], step[:, 0])
        heading = np.concatenate([[yaw], heading]) if len(line) > 1 else np.array([yaw])
        c, s = np.cos(heading)[:, None], np.sin(heading)[:, None]
        ahead = np.abs(rel[..., 0] * c + rel[..., 1] * s) - (FOOTPRINT_HALF_LENGTH + TURN_MARGIN)
        side = np.abs(-rel[..., 0] * s + rel[..., 1] * c) - (FOOTPRINT_HALF_WIDTH + TURN_MARGIN)
        outside = np.hypot(np.clip(ahead, 0.0, None), np.clip(side, 0.0, None))
        return outside + np.minimum(np.maximum(ahead, side), 0.0) - circles[None, :, 2] \
            - self._margin()

    def _passes(self, pts, here, circles, yaw: float) -> bool:
        """No waypoint comes deeper into an agent's berth than the robot already is, and the
        whole way keeps clear of the agents (see ``_clear_of``)."""
        if circles is None:
            return True
        gaps = self._gaps(np.vstack([here, pts]), circles, yaw)
        own, gap = gaps[0], gaps[1:]
        return bool((gap >= np.minimum(own, 0.0)[None] - 1e-6).all()) and self._clear_of(
            pts, here, circles, yaw)

    def _free_to_turn(self, here: np.ndarray, circles) -> bool:
        """No agent reaches into the disc that the base sweeps turning in place: a walker may
        pass a base at rest closer than that (sim.scene), and turning then hits it."""
        gap = np.linalg.norm(circles[:, :2] - here, axis=1) - circles[:, 2]
        return bool((gap >= self.config.robot_radius).all())

    def _around_agents(self, waypoints: np.ndarray, normal: np.ndarray, here: np.ndarray,
                       circles, yaw: float) -> np.ndarray | None:
        """Offsets along ``normal`` that take ``waypoints`` past the agents on the side where
        there is room (zeros where no agent is in the way), or None when neither side is free."""
        none = np.zeros(len(waypoints))
        if circles is None:
            return none
        cfg = self.config
        keep = self._keep(circles)
        rel = waypoints[:, None] - circles[None, :, :2]  # (K, M, 2)
        along_normal = np.einsum("kmd,kd->km", rel, normal)
        across = np.linalg.norm(rel - along_normal[..., None] * normal[:, None], axis=2)
        clear = np.sqrt(np.clip(keep[None] ** 2 - across**2, 0.0, None))
        conflict = across < keep[None]
        if not (conflict & (np.abs(along_normal) < clear)).any():
            return none
        best = None
        ease = cfg.plan_slope * self.spec.spacing
        for side in (1.0, -1.0):
            # The shift that puts each waypoint just outside every circle on this side.
            need = np.where(conflict, clear - side * along_normal, 0.0).max(axis=1)
            need = np.clip(need, 0.0, None) + 0.05 * (need > 0)
            # Ease in and out: a waypoint is shifted at least as much as its neighbours less
            # the plan's slope over a spacing, so the plan bends instead of stepping.
            for i in range(1, len(need)):
                need[i] = max(need[i], need[i - 1] - ease)
            for i in range(len(need) - 2, -1, -1):
                need[i] = max(need[i], need[i + 1] - ease)
            if need.max() > cfg.max_push:
                continue  # that is no longer passing an agent but going elsewhere
            pts = waypoints + side * need[:, None] * normal
            # A shifted waypoint keeps a margin from walls and kerbs too: squeezing between an
            # agent and a kerb leaves the tracker no room for error. And free space joins it to
            # the path: a push may not jump a kerb or a wall.
            roomy = (need == 0) | (_sample(self.clearance, self.layout.grid, pts)
                                   >= cfg.robot_radius + cfg.static_margin)
            across = waypoints[:, None] + np.linspace(0.0, 1.0, 11)[None, :, None] * (
                pts - waypoints)[:, None]
            if roomy.all() and self.layout.grid.is_traversable(across.reshape(-1, 2)).all() and (
                    best is None or need.max() < best[0]):
                best = (need.max(), side * need, pts)
        if best is None or not self._clear_of(best[2], here, circles, yaw):
            return None
        return best[1]

    def _aside(self, base: np.ndarray, normal: np.ndarray, here: np.ndarray) -> np.ndarray | None:
        """Where a robot at rest waits for an agent that stands in its way: across the path from
        it, as far as free space allows (``aside_max`` at most), so that a walker coming the
        other way finds room to pass instead of waiting for the robot in turn. None when the
        robot is as far aside as it gets, or no standing agent is within ``aside_reach``.

        Agents yield to a robot in their way and the robot to agents in its way; in a corridor
        too narrow to pass, they would wait for each other for ever (a walker cornered at the
        end of its beat cannot turn back). A robot stepping aside breaks that tie."""
        cfg, grid = self.config, self.layout.grid
        now = self.agents(0.0) if self.agents is not None else np.zeros((0, 3))
        if len(now) == 0:
            return None
        gap = np.linalg.norm(now[:, :2] - here, axis=1) - now[:, 2]
        k = int(np.argmin(gap))
        # Only for an agent that stands waiting: one on the move clears the way by itself.
        later = self.agents(cfg.agent_horizon[-1])
        if gap[k] > cfg.aside_reach or np.linalg.norm(later[k, :2] - now[k, :2]) > 1e-3:
            return None
        # Not on a hairpin, where an offset folds the way back; on a corner it is what lets a
        # walker cornered at the end of its beat by (the plan then starts from the robot).
        bend = np.interp(self.progress + np.linspace(-1.0, 1.5, 26), self.cum, self.heading)
        if np.ptp(bend) > cfg.aside_bend:
            return None
        toward = float(np.dot(now[k, :2] - base, normal))
        sides = (-np.sign(toward),) if abs(toward) > 0.05 else (1.0, -1.0)
        best = None
        for side in sides:
            reach = 0.0
            for a in np.arange(0.05, cfg.aside_max + 1e-9, 0.05):
                p = base + side * a * normal
                if not grid.is_traversable(p[None]).all() or _sample(
                        self.clearance, grid, p[None])[0] < cfg.robot_radius + cfg.static_margin:
                    break
                reach = a
            if best is None or reach > best[0]:
                best = (reach, base + side * reach * normal)
        point = best[1]
        line = here + np.linspace(0.0, 1.0, 11)[:, None] * (point - here)
        # towards no agent near it (one across a wall in another corridor does not count)
        near = gap <= cfg.aside_reach
        closer = np.linalg.norm(now[near, :2] - point, axis=1) < np.linalg.norm(
            now[near, :2] - here, axis=1) - 1e-6
        if np.linalg.norm(point - here) < 0.1 or not grid.is_traversable(line).all() \
                or closer.any():
            return None
        return point

    def _short_of_agents(self, pts: np.ndarray, here: np.ndarray, circles, yaw: float) -> int:
        """How many waypoints of ``pts`` come before the way first enters an agent's berth
        deeper than the robot already is."""
        if circles is None:
            return len(pts)
        line = resample_arclength(pts, max(int(np.ceil(20 * _length(np.vstack([here, pts])))), 2),
                                  0.05, start=here)
        gaps = self._gaps(np.vstack([here, line]), circles, yaw)
        own, gap = gaps[0], gaps[1:]
        bad = np.flatnonzero(~(gap >= np.minimum(own, 0.0)[None] - 1e-6).all(axis=1))
        if not len(bad):
            return len(pts)
        reach = _length(np.vstack([here, line[:bad[0]]])) if bad[0] else 0.0
        along = np.cumsum(np.linalg.norm(np.diff(np.vstack([here, pts]), axis=0), axis=1))
        return int((along <= reach + 1e-9).sum())

    def _clear_of(self, pts, here, circles, yaw: float) -> bool:
        """The whole way from the robot through ``pts`` (sampled every 5 cm) keeps clear of the
        agents, the robot's own first stretch by the margin less: it may be closer already."""
        line = resample_arclength(pts, max(int(np.ceil(20 * (np.linalg.norm(pts[0] - here)
                                                              + self.spec.horizon))), 2),
                                  0.05, start=here)
        return bool((self._gaps(np.vstack([here, line]), circles, yaw) >= -self._margin()).all())


def _length(line: np.ndarray) -> float:
    return float(np.linalg.norm(np.diff(line, axis=0), axis=1).sum())
