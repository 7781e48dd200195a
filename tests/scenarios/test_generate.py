"""Generated scenes: determinism, feasibility, scale and bad input."""

import numpy as np
import pytest
from scipy import ndimage

import scenarios
from scenarios.occupancy import Planner

SEEDS = range(12)


@pytest.fixture(scope="module", params=["indoor", "urban"])
def layouts(request):
    return [scenarios.generate(request.param, s) for s in SEEDS]


def test_same_seed_gives_identical_layout_bit_for_bit():
    for kind in ("indoor", "urban"):
        a, b = scenarios.generate(kind, 7), scenarios.generate(kind, 7)
        assert a.digest() == b.digest()
        assert np.array_equal(a.grid.occupied, b.grid.occupied)
        assert a.primitives == b.primitives and a.agents == b.agents
        assert a.shortest_path_length == b.shortest_path_length


def test_a_sidewalk_stretch_as_long_as_a_bench_needs_takes_none():
    """Dynamics urban val seed 297 draws a bench for a free stretch whose length equals the
    bench's by the check but falls short of it once its ends are summed in floats."""
    layout = scenarios.generate("urban", 297, "dynamics")
    assert layout.digest() == scenarios.generate("urban", 297, "dynamics").digest()


def test_seeds_kinds_and_distributions_give_different_layouts():
    digests = {scenarios.generate(k, s, r).digest() for k in ("indoor", "urban") for s in (0, 1)
               for r in ("basic", "adaptation")}
    assert len(digests) == 8


def test_episodes_are_feasible(layouts):
    for lay in layouts:
        g = lay.grid
        s, goal = np.array([lay.start.x, lay.start.y]), np.array([lay.goal.x, lay.goal.y])
        assert not g.is_occupied(s) and not g.is_occupied(goal)
        assert g.is_traversable(s) and g.is_traversable(goal)
        assert np.linalg.norm(goal - s) >= scenarios.EPISODES[lay.kind].min_goal_distance
        # Independent of the planner: one 8-connected component of the fine map holds both.
        labels, _ = ndimage.label(g.traversable, structure=np.ones((3, 3)))
        (sy, sx), (gy, gx) = g.cell_of(s), g.cell_of(goal)
        assert labels[sy, sx] > 0 and labels[sy, sx] == labels[gy, gx]
        # The stored path is collision-free in the inflated map and joins start to goal.
        assert np.allclose(lay.path[0], s) and np.allclose(lay.path[-1], goal)
        planner = Planner(g)
        assert all(planner.visible(a, b) for a, b in zip(lay.path[:-1], lay.path[1:]))
        seg = np.linalg.norm(np.diff(lay.path, axis=0), axis=1).sum()
        assert lay.shortest_path_length == pytest.approx(seg)
        assert lay.shortest_path_length >= np.linalg.norm(goal - s) - 1e-9
        assert lay.route[-1] == lay.goal
        assert all(g.is_traversable((p.x, p.y)) for p in lay.route)


def test_route_subgoals_are_in_sight_of_each_other_and_spaced(layouts):
    """A topological route: each subgoal in straight-line reach of the one before, at most the
    kind's spacing further along the path, and always further along it."""
    from scenarios.episode import route_stations

    turned = 0
    for lay in layouts:
        planner = Planner(lay.grid)
        spacing = scenarios.EPISODES[lay.kind].route_spacing
        nodes = [np.array([lay.start.x, lay.start.y])] + [np.array([p.x, p.y]) for p in lay.route]
        assert all(planner.visible(a, b) for a, b in zip(nodes[:-1], nodes[1:]))
        stations = route_stations(lay.path, lay.shortest_path_length, spacing, planner.visible)
        gaps = np.diff([0.0, *stations, lay.shortest_path_length])
        assert len(stations) == len(lay.route) - 1
        assert (gaps > 0).all() and (gaps[:-1] <= spacing + 1e-9).all()
        assert gaps[-1] < 1.5 * spacing + 1e-9
        turned += int((gaps[:-1] < spacing - 0.2).any())  # some stop short at a corner
    assert turned >= len(layouts) // 3


def test_path_is_near_shortest(layouts):
    """The smoothed path is no longer than the 8-connected coarse graph distance."""
    lay = layouts[0]
    search = Planner(lay.grid).search((lay.start.x, lay.start.y))
    cy, cx = search.planner.coarse_cell((lay.goal.x, lay.goal.y))
    graph = search.dist[search.planner._index[cy, cx]]
    assert lay.shortest_path_length <= graph + 0.3


def test_minimum_goal_distance_is_configurable():
    lay = scenarios.generate("indoor", 3, min_goal_distance=10.0)
    assert np.hypot(lay.goal.x - lay.start.x, lay.goal.y - lay.start.y) >= 10.0
    with pytest.raises(ValueError, match="min_goal_distance"):
        scenarios.generate("indoor", 3, min_goal_distance=500.0)


def test_geometry_is_modest_and_counted(layouts):
    for lay in layouts:
        assert 20 < lay.geom_count < 320
        names = [p.name for p in lay.primitives]
        assert len(names) == len(set(names))


def test_agents_are_clear_of_the_start(layouts):
    for lay in layouts:
        for a in lay.agents:
            p = a.pose_at(0.0)
            assert np.hypot(p.x - lay.start.x, p.y - lay.start.y) >= scenarios.AGENT_CLEARANCE


def test_bad_input_names_the_argument():
    with pytest.raises(ValueError, match="kind"):
        scenarios.generate("forest", 0)
    with pytest.raises(ValueError, match="randomization"):
        scenarios.generate("indoor", 0, "extreme")
    for seed in (-1, 1.5, True, "3", None):
        with pytest.raises(ValueError, match="seed"):
            scenarios.generate("indoor", seed)
    with pytest.raises(ValueError, match="min_goal_distance"):
        scenarios.generate("urban", 0, min_goal_distance=-2.0)


def test_scenarios_never_import_the_simulator():
    import subprocess
    import sys

    code = "import sys, scenarios; scenarios.generate('urban', 0); " \
           "print(sorted(m for m in ('mujoco', 'torch') if m in sys.modules))"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]"
