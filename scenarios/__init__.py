"""Procedural scene descriptions (numpy and scipy only; sim/ turns them into MuJoCo worlds).

``generate(kind, seed, randomization)`` is the entry point: a seeded, bit-for-bit reproducible
`SceneLayout` with its geometry, appearance, moving agents, episode and ground truth.
"""

from __future__ import annotations

import dataclasses
import numbers

import numpy as np

from scenarios import indoor, urban
from scenarios.episode import choose
from scenarios.layout import Agent, Pose, SceneLayout
from scenarios.occupancy import RESOLUTION, rasterize, rect_mask
from scenarios.randomize import STREAM, distribution, sample

KINDS = {"indoor": indoor, "urban": urban}


@dataclasses.dataclass(frozen=True)
class EpisodeSpec:
    """Per-kind episode defaults: straight-line start-goal distance bounds and route spacing."""

    min_goal_distance: float
    max_goal_distance: float
    route_spacing: float


EPISODES = {"indoor": EpisodeSpec(6.0, 25.0, 5.0), "urban": EpisodeSpec(15.0, 60.0, 8.0)}
AGENT_CLEARANCE = 2.5  # m between the start and any agent at t = 0


def check_kind(kind) -> str:
    if kind not in KINDS:
        raise ValueError(f"kind must be one of {sorted(KINDS)}, got {kind!r}")
    return kind


def check_seed(seed) -> int:
    if isinstance(seed, bool) or not isinstance(seed, numbers.Integral) or seed < 0:
        raise ValueError(f"seed must be a non-negative integer, got {seed!r}")
    return int(seed)


def generate(kind: str, seed: int, randomization: str = "basic", *,
             min_goal_distance: float | None = None) -> SceneLayout:
    """The scene ``seed`` of ``kind`` ("indoor" or "urban") under the named distribution (one
    of ``scenarios.randomize.DISTRIBUTIONS``). The episode's straight-line start-goal distance
    is at least ``min_goal_distance`` (default: 6 m indoor, 15 m urban)."""
    check_kind(kind)
    seed = check_seed(seed)
    distribution(randomization)
    spec = EPISODES[kind]
    if min_goal_distance is None:
        min_goal_distance = spec.min_goal_distance
    elif not (isinstance(min_goal_distance, numbers.Real) and np.isfinite(min_goal_distance)
              and min_goal_distance >= 0):
        raise ValueError(f"min_goal_distance must be a non-negative number of metres, "
                         f"got {min_goal_distance!r}")
    # Independent streams: changing how one part draws never shifts the others.
    streams = np.random.SeedSequence([seed, sorted(KINDS).index(kind),
                                      STREAM[randomization]]).spawn(3)
    params_rng, geometry_rng, episode_rng = (np.random.default_rng(s) for s in streams)
    params = sample(params_rng, randomization)
    draft = KINDS[kind].generate(geometry_rng, params, randomization)
    grid = rasterize(draft.primitives, draft.bounds, RESOLUTION, walkable=draft.walkable)
    regions = None
    if draft.regions:
        regions = rect_mask([r for r, _ in draft.regions], grid.origin, grid.resolution,
                            grid.shape, values=[label for _, label in draft.regions])
    episode = choose(grid, episode_rng, float(min_goal_distance),
                     max(spec.max_goal_distance, float(min_goal_distance)), spec.route_spacing,
                     regions)
    agents = tuple(_clear_of(a, episode.start) for a in draft.agents)
    return SceneLayout(kind=kind, seed=seed, randomization=randomization, bounds=draft.bounds,
                       primitives=tuple(draft.primitives), agents=agents,
                       materials=tuple(draft.materials), appearance=draft.appearance,
                       start=episode.start, goal=episode.goal, route=episode.route,
                       path=episode.path, shortest_path_length=episode.length, grid=grid,
                       params=params, walkable=tuple(draft.walkable or ()),
                       crossings=tuple(draft.crossings))


def _clear_of(agent: Agent, start: Pose) -> Agent:
    """Move the agent's phase along its path until it is clear of the start at t = 0."""
    for k in range(200):
        moved = dataclasses.replace(agent, phase=agent.phase + 0.5 * k)
        p = moved.pose_at(0.0)
        if np.hypot(p.x - start.x, p.y - start.y) >= AGENT_CLEARANCE:
            return moved
    return agent


__all__ = ["generate", "KINDS", "EPISODES", "SceneLayout", "check_kind", "check_seed"]
