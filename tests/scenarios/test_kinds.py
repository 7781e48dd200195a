"""Kind-specific structure: office floors and city blocks at the stated scales."""

import numpy as np
import pytest

import scenarios
from scenarios.layout import AgentTracks


def _cat(lay, category):
    return [p for p in lay.primitives if p.category == category]


@pytest.mark.parametrize("seed", range(15))
def test_indoor_floor_scale_doors_and_corridors(seed):
    lay = scenarios.generate("indoor", seed)
    x0, y0, x1, y1 = lay.bounds
    assert 10.0 <= x1 - x0 - 1.0 <= 40.0 and 10.0 <= y1 - y0 - 1.0 <= 40.0
    walls = _cat(lay, "wall")
    assert len(walls) >= 8 and all(p.collides for p in walls)
    thick = {round(2 * min(p.size[0], p.size[1]), 3) for p in walls}
    assert thick <= {0.1, 0.2}
    # Walls are merged: the longest one spans most of the floor.
    assert max(2 * max(p.size[0], p.size[1]) for p in walls) >= 0.5 * min(x1 - x0, y1 - y0)
    ceiling = _cat(lay, "ceiling")
    assert len(ceiling) == 1 and not ceiling[0].collides
    g = lay.grid
    assert g.resolution == 0.05


def test_indoor_doors_pass_the_robot():
    """Every door (0.9-1.0 m) leaves a traversable channel through its wall."""
    from scenarios.indoor import _FloorPlan
    from scenarios.occupancy import rasterize
    from scenarios.shapes import walls

    for seed in range(5):
        plan = _FloorPlan(np.random.default_rng(seed), 24.0, 30.0, 1.6, 0.9, 0.2)
        assert len(plan.doors) >= len(plan.rooms)
        assert all(0.9 - 1e-9 <= hi - lo <= 1.0 + 1e-9 for _, _, lo, hi in plan.doors)
        grid = rasterize(walls(plan.segments(), plan.doors, 0.2, 2.8, "w"), (-0.5, -0.5, 24.5, 30.5))
        for axis, c, lo, hi in plan.doors:
            mid = (lo + hi) / 2
            xy = np.array([[mid, c + d] if axis == "x" else [c + d, mid] for d in (-0.15, 0, 0.15)])
            assert grid.is_traversable(xy).all(), (axis, c, lo, hi)


@pytest.mark.parametrize("seed", range(15))
def test_urban_kerbs_crossings_and_intersection(seed):
    lay = scenarios.generate("urban", seed)
    kerbs = _cat(lay, "kerb")
    assert kerbs and all(p.collides and 0.12 <= 2 * p.size[2] <= 0.15 for p in kerbs)
    assert all(not p.collides for p in _cat(lay, "sidewalk") + _cat(lay, "crossing"))
    assert _cat(lay, "building") and lay.crossings
    # The episode crosses a street at a junction: the path passes through a crossing.
    pts = np.vstack([np.linspace(a, b, 50) for a, b in zip(lay.path[:-1], lay.path[1:])])
    inside = np.zeros(len(pts), bool)
    for x0, y0, x1, y1 in lay.crossings:
        inside |= (pts[:, 0] >= x0) & (pts[:, 0] <= x1) & (pts[:, 1] >= y0) & (pts[:, 1] <= y1)
    assert inside.any()
    # The robot keeps to sidewalks and crossings.
    from scenarios.occupancy import rect_mask
    g = lay.grid
    walk = rect_mask(lay.walkable, g.origin, g.resolution, g.shape)
    assert not (g.traversable & ~walk).any()
    kinds = {a.kind for a in lay.agents}
    assert "pedestrian" in kinds


def test_urban_has_four_way_and_t_junctions_across_seeds():
    from scenarios.urban import Street, _crossings

    arms = []
    for seed in range(30):
        lay = scenarios.generate("urban", seed)
        arms.append(len(lay.crossings))
    # 4 crossings per 4-way junction, 3 per T: counts not divisible by 4 need a T somewhere.
    assert any(n % 4 for n in arms) and any(n >= 4 for n in arms)
    four = _crossings([Street("y", 10.0, 0.0, 20.0), Street("x", 10.0, 0.0, 20.0)], 3.0, 3.0)
    tee = _crossings([Street("y", 10.0, 0.0, 20.0), Street("x", 10.0, 0.0, 10.0)], 3.0, 3.0)
    assert len(four) == 4 and len(tee) == 3


def test_urban_agents_follow_sidewalks_and_lanes():
    lay = scenarios.generate("urban", 4)
    g = lay.grid
    from scenarios.occupancy import rect_mask
    walk = rect_mask(lay.walkable, g.origin, g.resolution, g.shape)
    tracks = AgentTracks(lay.agents)
    for t in np.linspace(0, 30, 16):
        poses = tracks.poses(t)
        for a, (x, y, _) in zip(lay.agents, poses):
            inside_map = g.inside(*g.cell_of((x, y)))
            if a.kind == "pedestrian":
                assert g.lookup(walk, (x, y)) and not g.is_occupied((x, y))
            elif inside_map:
                assert not g.lookup(walk, (x, y)) or any(
                    c[0] <= x <= c[2] and c[1] <= y <= c[3] for c in lay.crossings)


def test_agent_tracks_modes():
    from scenarios.layout import Agent
    part = ()
    ping = Agent("a", "pedestrian", ((0.0, 0.0), (10.0, 0.0)), 1.0, "pingpong", 0.0, part)
    loop = Agent("b", "pedestrian", ((0.0, 0.0), (4.0, 0.0), (4.0, 3.0)), 1.0, "loop", 0.0, part)
    wrap = Agent("c", "car", ((0.0, 0.0), (0.0, 10.0)), 2.0, "wrap", 1.0, part)
    p = ping.pose_at(13.0)
    assert (p.x, p.y) == pytest.approx((7.0, 0.0)) and abs(p.yaw) == pytest.approx(np.pi)
    p = loop.pose_at(9.5)  # 4 + 3 + 2.5 along the closing leg (length 5) from (4, 3)
    assert (p.x, p.y) == pytest.approx((4 - 0.5 * 4, 3 - 0.5 * 3))
    p = wrap.pose_at(6.0)  # 1 + 12 = 13 -> 3 after one lap
    assert (p.x, p.y) == pytest.approx((0.0, 3.0)) and p.yaw == pytest.approx(np.pi / 2)
    both = AgentTracks((ping, loop, wrap)).poses(2.25)
    for a, row in zip((ping, loop, wrap), both):
        q = a.pose_at(2.25)
        assert row == pytest.approx([q.x, q.y, q.yaw])
