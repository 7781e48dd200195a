"""Structured prior: Yen's paths against brute force, a T-junction, weights and resampling."""

import numpy as np
import pytest

from stepnav.planning.field_grid import FieldGrid
from stepnav.plan import PlanSpec
from stepnav.planning.prior import GridGraph, PriorConfig, PriorExtractor, k_shortest_paths


def _all_simple_paths(graph, source, target):
    out, stack = [], [(source, [source])]
    while stack:
        v, path = stack.pop()
        if v == target:
            out.append(path)
            continue
        for u in graph.nbr[v]:
            if u >= 0 and u not in path:
                stack.append((int(u), path + [int(u)]))
    return out


def _path_cost(graph, cost, path):
    w = graph.slot_weights(cost)
    return sum(w[a][list(graph.nbr[a]).index(b)] for a, b in zip(path, path[1:]))


@pytest.mark.parametrize("shape,seed", [((3, 3), 0), ((3, 4), 1), ((4, 3), 2), ((3, 4), 3)])
def test_yen_matches_brute_force(shape, seed):
    grid = FieldGrid(x_min=0, x_max=shape[0], y_min=0, y_max=shape[1], rows=shape[0], cols=shape[1])
    graph = GridGraph(grid)
    rng = np.random.default_rng(seed)
    cost = graph.node_cost(rng.random(grid.shape), PriorConfig())
    source, target = 0, graph.n - 1 - seed % 2
    brute = sorted(_path_cost(graph, cost, p) for p in _all_simple_paths(graph, source, target))
    k = 12
    paths, costs = k_shortest_paths(graph, cost, source, target, k)
    assert len(paths) == k
    assert np.allclose(costs, brute[:k], atol=1e-9)  # the first is the true shortest, and so on
    assert all(b >= a - 1e-12 for a, b in zip(costs, costs[1:]))
    assert len({tuple(p) for p in paths}) == k  # distinct
    for p, c in zip(paths, costs):
        assert len(set(p)) == len(p) and p[0] == source and p[-1] == target  # loopless
        assert all(u in graph.nbr[v] for v, u in zip(p, p[1:]))
        assert np.isclose(_path_cost(graph, cost, p), c)


def test_yen_matches_brute_force_with_an_obstacle_forcing_lower_bound_resolution():
    # a wall with one gap makes many spur trees run back through the root path
    grid = FieldGrid(x_min=0, x_max=4, y_min=0, y_max=4, rows=4, cols=4)
    graph = GridGraph(grid)
    field = np.ones((4, 4))
    field[2, :3] = 0.0
    cost = graph.node_cost(field, PriorConfig())
    brute = sorted(_path_cost(graph, cost, p) for p in _all_simple_paths(graph, 0, 12))
    paths, costs = k_shortest_paths(graph, cost, 0, 12, 30)
    assert np.allclose(costs, brute[:30], atol=1e-9)


def _t_junction(grid):
    # a corridor straight ahead and, at x = 1 m, a branch to the right
    c = grid.centres()
    f = np.full(grid.shape, 0.02)
    f[(np.abs(c[..., 1]) < 0.6) & (c[..., 0] > -0.5)] = 0.98
    f[(np.abs(c[..., 0] - 1.2) < 0.6) & (c[..., 1] < 0.0)] = 0.98
    return f


def test_t_junction_yields_candidates_down_both_branches():
    grid, plan = FieldGrid(), PlanSpec()
    ex = PriorExtractor(grid, plan)
    field = _t_junction(grid)
    res = ex.extract(field, goal=np.array([6.0, 0.0]))
    assert res.priors.shape == (5, 8, 2) and np.isclose(res.weights.sum(), 1)
    ends = res.priors[:, -1]
    # every candidate starts at the robot with the plan's spacing
    steps = np.linalg.norm(np.diff(np.concatenate([np.zeros((5, 1, 2)), res.priors], 1), axis=1), axis=2)
    assert np.all(steps <= plan.spacing + 1e-6)
    straight = (ends[:, 0] > 1.5) & (np.abs(ends[:, 1]) < 0.6)
    right = ends[:, 1] < -0.6
    assert straight.any() and right.any()
    # the goal is straight ahead: the straight candidate carries the most weight
    assert straight[np.argmax(res.weights)]
    # every selected candidate stays in the corridors
    for p in res.paths:
        assert grid.sample(field, p).min() > 0.5
    # goal on the right branch, beyond the grid: projected to the border, right branch wins
    res = ex.extract(field, goal=np.array([1.2, -20.0]))
    assert res.priors[np.argmax(res.weights), -1, 1] < -0.6


def test_goal_image_only_and_empty_field_still_give_priors():
    ex = PriorExtractor()
    res = ex.extract(np.zeros((64, 64)))
    assert res.priors.shape == (5, 8, 2) and np.isfinite(res.priors).all()
    res = ex.extract(_t_junction(FieldGrid()), goal=None)
    assert res.priors.shape == (5, 8, 2)
    with pytest.raises(ValueError, match="field"):
        ex.extract(np.zeros((32, 32)))


def _reference_yen(graph, cost, source, target, k):
    """Textbook Yen's with a full Dijkstra per spur node."""
    import scipy.sparse as sp
    from scipy.sparse.csgraph import dijkstra

    w = graph.slot_weights(cost)

    def shortest(removed_nodes, removed_edges, s):
        rows, cols, data = [], [], []
        for v in range(graph.n):
            if v in removed_nodes:
                continue
            for slot, u in enumerate(graph.nbr[v]):
                if u >= 0 and u not in removed_nodes and (v, u) not in removed_edges:
                    rows.append(v); cols.append(int(u)); data.append(w[v, slot])
        m = sp.csr_matrix((data, (rows, cols)), shape=(graph.n, graph.n))
        d, pred = dijkstra(m, indices=s, return_predecessors=True)
        if not np.isfinite(d[target]):
            return None, np.inf
        path = [target]
        while path[-1] != s:
            path.append(int(pred[path[-1]]))
        return path[::-1], d[target]

    first, c = shortest(set(), set(), source)
    paths, costs, cands = [first], [c], []
    while len(paths) < k:
        last = paths[-1]
        for i in range(len(last) - 1):
            root = last[: i + 1]
            edges = {(p[i], p[i + 1]) for p in paths if p[: i + 1] == root}
            spur, sc = shortest(set(root[:-1]), edges, root[-1])
            if spur is not None:
                full = root[:-1] + spur
                if full not in paths and all(full != q for _, q in cands):
                    cands.append((_path_cost(graph, cost, full), full))
        if not cands:
            break
        cands.sort(key=lambda t: t[0])
        c, p = cands.pop(0)
        paths.append(p)
        costs.append(c)
    return paths, costs


def test_yen_matches_textbook_yen_on_a_larger_grid_with_obstacles():
    grid = FieldGrid(x_min=0, x_max=7, y_min=0, y_max=7, rows=7, cols=7)
    graph = GridGraph(grid)
    rng = np.random.default_rng(5)
    field = rng.random(grid.shape)
    field[3, 1:6] = 0.0  # a wall the paths must go round
    cost = graph.node_cost(field, PriorConfig())
    ref_paths, ref_costs = _reference_yen(graph, cost, 3, 45, 10)
    paths, costs = k_shortest_paths(graph, cost, 3, 45, 10)
    assert np.allclose(costs, ref_costs, atol=1e-9)


def _four_way(grid):
    # corridors ahead and to both sides, crossing at x = 1.2 m
    c = grid.centres()
    f = np.full(grid.shape, 0.02)
    f[(np.abs(c[..., 1]) < 0.6) & (c[..., 0] > -0.5)] = 0.98
    f[np.abs(c[..., 0] - 1.2) < 0.6] = 0.98
    return f


HORIZON = PriorConfig(selection="horizon")


@pytest.mark.parametrize("junction, branches", [(_t_junction, 2), (_four_way, 3)])
def test_horizon_modes_keep_every_branch_of_a_junction_with_weight(junction, branches):
    """With the goal straight ahead, the whole-path selection leaves one mode of weight >= 0.15
    (the straight one, 0.98 at the T); on the horizon every branch is a mode of weight >= 0.15,
    their ends >= 1 m apart, the straight one the heaviest."""
    grid = FieldGrid()
    field = junction(grid)
    old = PriorExtractor(grid).extract(field, goal=np.array([6.0, 0.0]))
    assert (old.weights >= 0.15).sum() == 1
    res = PriorExtractor(grid, config=HORIZON).extract(field, goal=np.array([6.0, 0.0]))
    heavy = res.weights >= 0.15
    assert heavy.sum() >= branches
    ends = res.priors[heavy, -1]
    apart = np.linalg.norm(ends[:, None] - ends[None], axis=2)
    assert apart[np.triu_indices(len(ends), 1)].min() >= 1.0
    assert res.priors[np.argmax(res.weights), -1, 0] > 1.5  # the goal's branch leads
    assert np.isclose(res.weights.sum(), 1.0) and res.priors.shape == (5, 8, 2)
    for p in res.priors[heavy]:
        assert grid.sample(field, p).min() > 0.5


def test_horizon_modes_never_head_back_from_a_goal_ahead():
    """An open field with the goal ahead: no prior ends behind the robot, though peaks there
    are candidates; without a goal they may."""
    grid = FieldGrid()
    field = np.full(grid.shape, 0.98)
    ex = PriorExtractor(grid, config=HORIZON)
    res = ex.extract(field, goal=np.array([5.0, 1.0]))
    assert (res.priors[res.weights > 0, -1, 0] >= 0.0).all()
    assert res.n_candidates > int((res.weights > 0).sum())


def test_bad_selection_settings_are_refused():
    with pytest.raises(ValueError, match="selection"):
        PriorConfig(selection="best")
    with pytest.raises(ValueError, match="mode_separation"):
        PriorConfig(selection="horizon", mode_separation=-1.0)


def test_label_distance_is_signed_in_metres_with_the_edge_between_cells():
    from stepnav.planning.prior import label_distance

    grid = FieldGrid()
    free = np.zeros(grid.shape, bool)
    free[:, :32] = True  # free where y < 0, a wall beyond
    d = label_distance(free, grid)
    c = grid.centres()
    expect = -c[..., 1]  # the edge is the line y = 0
    assert np.allclose(d, expect, atol=1e-5)
    assert (label_distance(np.ones(grid.shape, bool), grid) > 5).all()
    assert (label_distance(np.zeros(grid.shape, bool), grid) < -5).all()
