"""The compiled graph searches (stepnav/planning/_gridpaths.c) against the Python reference:
scipy's Dijkstra, ``k_shortest_paths_reference`` and the priors ``PriorExtractor`` draws."""

import pickle

import numpy as np
import pytest
from scipy.sparse.csgraph import dijkstra

import stepnav.planning._gridpaths as gridpaths  # a broken build fails here: CI builds it
from stepnav.planning import prior
from stepnav.planning.field_grid import FieldGrid
from stepnav.planning.prior import (GridGraph, PriorConfig, PriorExtractor, hausdorff_matrix,
                                    k_shortest_paths, label_field, shortest_tree, trace_paths)

GRID = FieldGrid()
GRAPH = GridGraph(GRID)
SOURCE = int(GRID.flat_index(GRID.robot_cell()))
# the goal's cell at the far border, far left and behind the robot
TARGETS = (GRAPH.n - 1 - 20, 62 * 64 + 3, 2 * 64 + 50)
# With length_cost 1e-5 and a saturated patch (an edge between two cells of F = 1 then costs
# 1e-5 per metre) the edge weights spread beyond the kernel's bucket queue (their largest over
# their least above its MAX_SPREAD, 1024): its binary heap runs instead.
CONFIGS = {"buckets": PriorConfig(), "heap": PriorConfig(length_cost=1e-5)}


def _cost(graph, field, config):
    if config == "heap":
        field = field.copy()
        field[:2, :2] = 1.0
    cost = graph.node_cost(field, CONFIGS[config])
    w = graph.slot_weights(cost)
    finite = w[np.isfinite(w)]
    assert (finite.max() / finite.min() > 1024) == (config == "heap")
    return cost


def _random(seed):
    return np.random.default_rng(seed).random(GRID.shape)


def _blocks(seed):
    # obstacles with small random values: tie-free, unlike a label field
    rng = np.random.default_rng(seed)
    f = rng.random(GRID.shape)
    for _ in range(10):
        i, j = rng.integers(0, 58, 2)
        h, w = rng.integers(2, 9, 2)
        f[i:i + h, j:j + w] = 0.02 * rng.random((h, w))
    return f


def _wall_with_gap(seed):
    rng = np.random.default_rng(seed)
    f = 0.7 + 0.3 * rng.random(GRID.shape)
    f[30:33, :] = 0.01 * rng.random((3, 64))
    f[30:33, 44:47] = 0.9 + 0.1 * rng.random((3, 3))
    return f


def _label_blocks(seed):
    # 0/1 free space, box-filtered: many exactly equal costs, so ties between paths
    rng = np.random.default_rng(seed)
    free = np.ones(GRID.shape, bool)
    for _ in range(12):
        i, j = rng.integers(0, 60, 2)
        free[i:i + rng.integers(2, 10), j:j + rng.integers(2, 10)] = False
    return label_field(free)


TIE_FREE = {"random0": _random(0), "random1": _random(1), "random2": _random(2),
            "blocks3": _blocks(3), "blocks4": _blocks(4), "wall_gap5": _wall_with_gap(5)}
FIELDS = {**TIE_FREE, "label6": _label_blocks(6), "label7": _label_blocks(7)}


def _python(monkeypatch, fn, *args, **kwargs):
    """``fn`` with the kernel made unavailable, as where it was not built."""
    with monkeypatch.context() as m:
        m.setattr(prior, "use_compiled", False)
        assert not prior.compiled()
        return fn(*args, **kwargs)


def test_the_kernel_is_built_and_in_use():
    assert prior.compiled()
    grid = FieldGrid(x_min=0, x_max=2, y_min=0, y_max=2, rows=2, cols=2)  # 1 m cells
    graph = GridGraph(grid)
    w = graph.slot_weights(np.ones(4))  # cost 1 per metre
    dist, pred = np.empty(4), np.empty(4, np.int32)
    gridpaths.dijkstra(graph.kernel(), w, 0, np.inf, dist, pred)
    assert np.allclose(dist, [0.0, 1.0, 1.0, np.sqrt(2.0)], rtol=0, atol=1e-15)
    assert pred.tolist() == [-9999, 0, 0, 0]


@pytest.mark.parametrize("config", CONFIGS)
@pytest.mark.parametrize("name", FIELDS)
def test_dijkstra_matches_scipy_with_and_without_a_limit(name, config):
    w = GRAPH.slot_weights(_cost(GRAPH, FIELDS[name], config))
    m = GRAPH.matrix(None, w_slot=w)
    for root in (SOURCE,) + TARGETS:
        ref_d, ref_p = dijkstra(m, indices=root, return_predecessors=True)
        d, p = shortest_tree(GRAPH, w, root)
        np.testing.assert_allclose(d, ref_d, rtol=1e-12, atol=0)
        assert np.array_equal(p, ref_p)  # so every predecessor chain gives scipy's path
        limit = float(np.median(ref_d))
        ref_d, ref_p = dijkstra(m, indices=root, return_predecessors=True, limit=limit)
        d, p = shortest_tree(GRAPH, w, root, limit)
        below = ref_d <= limit
        assert 1000 < below.sum() < GRAPH.n - 1000
        np.testing.assert_allclose(d[below], ref_d[below], rtol=1e-12, atol=0)
        assert np.isinf(d[~below]).all() and np.array_equal(p, ref_p)


def test_compiled_slot_weights_and_tree_paths_are_the_python_ones(monkeypatch):
    cost = GRAPH.node_cost(FIELDS["label6"], PriorConfig())
    w = GRAPH.slot_weights(cost)
    ref = _python(monkeypatch, GRAPH.slot_weights, cost)
    assert np.array_equal(w, ref)  # inf off the grid in both
    assert np.isinf(w).sum() == 248 * 3 + 4 * 5  # 3 slots off each border cell, 5 at corners
    blocked = np.where(FIELDS["label7"].ravel() > 0.5, 1.0, np.inf)  # as the success field's
    assert np.array_equal(GRAPH.slot_weights(blocked), _python(monkeypatch, GRAPH.slot_weights, blocked))
    _, pred = shortest_tree(GRAPH, w, SOURCE)
    ends = [0, 63, 4095, 2000, SOURCE]
    nodes, sizes = trace_paths(GRAPH, pred, ends, SOURCE)
    ref_nodes, ref_sizes = _python(monkeypatch, trace_paths, GRAPH, pred, ends, SOURCE)
    assert sizes == ref_sizes and sizes[-1] == 1 and min(sizes[:-1]) > 10
    assert np.array_equal(nodes, ref_nodes)


def _same_paths(paths, costs, ref_paths, ref_costs):
    assert paths == ref_paths  # the same node lists in the same order
    np.testing.assert_allclose(costs, ref_costs, rtol=1e-9, atol=0)


@pytest.mark.parametrize("config", CONFIGS)
@pytest.mark.parametrize("name", FIELDS)
def test_yen_matches_the_python_reference(monkeypatch, name, config):
    cost = _cost(GRAPH, FIELDS[name], config)
    for target in TARGETS:
        paths, costs = k_shortest_paths(GRAPH, cost, SOURCE, target, 6)
        ref = _python(monkeypatch, k_shortest_paths, GRAPH, cost, SOURCE, target, 6)
        assert len(paths) == 6 and len({tuple(p) for p in paths}) == 6
        _same_paths(paths, costs, *ref)


@pytest.mark.parametrize("seed", range(4))
@pytest.mark.parametrize("config", CONFIGS)
def test_yen_matches_where_spurs_need_resolving(monkeypatch, seed, config):
    """Small grids and 40 paths: many spur trees run back through the root path, so the lazy
    resolution on the reduced graph runs (counted in the reference)."""
    grid = FieldGrid(x_min=0, x_max=8, y_min=0, y_max=8, rows=8, cols=8)
    graph = GridGraph(grid)
    field = np.random.default_rng(seed).random(grid.shape)
    field[4, :6] = 0.01 * field[4, :6]  # a wall with a gap
    cost = _cost(graph, field, config)
    resolved = []
    resolve = prior._resolve
    monkeypatch.setattr(prior, "_resolve", lambda *a: resolved.append(1) or resolve(*a))
    ref = _python(monkeypatch, k_shortest_paths, graph, cost, 0, 60, 40)
    paths, costs = k_shortest_paths(graph, cost, 0, 60, 40)
    assert len(resolved) >= 3 and len(paths) == 40
    _same_paths(paths, costs, *ref)


def test_yen_from_the_target_itself_and_to_an_unreachable_target(monkeypatch):
    cost = GRAPH.node_cost(TIE_FREE["random0"], PriorConfig())
    assert k_shortest_paths(GRAPH, cost, SOURCE, SOURCE, 6) == ([[SOURCE]], [0.0])
    assert _python(monkeypatch, k_shortest_paths, GRAPH, cost, SOURCE, SOURCE, 6) == ([[SOURCE]], [0.0])
    # every edge at one node cut: nothing reaches it, and the rest never passes it
    w = GRAPH.slot_weights(cost)
    cut = TARGETS[0]
    w[cut] = np.inf
    for slot, u in enumerate(GRAPH.nbr[cut]):
        if u >= 0:
            w[u, list(GRAPH.nbr[u]).index(cut)] = np.inf
    assert k_shortest_paths(GRAPH, cost, SOURCE, cut, 6, w_slot=w) == ([], [])
    assert _python(monkeypatch, k_shortest_paths, GRAPH, cost, SOURCE, cut, 6, w_slot=w) == ([], [])
    d, p = shortest_tree(GRAPH, w, SOURCE)
    assert np.isinf(d[cut]) and p[cut] == -9999 and np.isfinite(np.delete(d, cut)).all()
    paths, costs = k_shortest_paths(GRAPH, cost, SOURCE, cut - 1, 6, w_slot=w)
    assert all(cut not in path for path in paths)
    _same_paths(paths, costs, *_python(monkeypatch, k_shortest_paths, GRAPH, cost, SOURCE, cut - 1,
                                       6, w_slot=w))


def _t_junction():
    c = GRID.centres()
    f = np.full(GRID.shape, 0.02)
    f[(np.abs(c[..., 1]) < 0.6) & (c[..., 0] > -0.5)] = 0.98
    f[(np.abs(c[..., 0] - 1.2) < 0.6) & (c[..., 1] < 0.0)] = 0.98
    return f


EXTRACT_FIELDS = {**FIELDS, "t_junction": _t_junction(), "empty": np.zeros(GRID.shape),
                  "open": np.full(GRID.shape, 0.98)}
GOALS = (None, np.array([6.0, 0.5]), np.array([-3.0, 2.0]), np.array([20.0, -30.0]),
         np.array([0.05, 0.0]))


@pytest.mark.parametrize("selection", ["path", "horizon"])
def test_extract_gives_the_python_priors(monkeypatch, selection):
    ex = PriorExtractor(config=PriorConfig(selection=selection))
    for name, field in EXTRACT_FIELDS.items():
        for goal in GOALS:
            res = ex.extract(field, goal)
            ref = _python(monkeypatch, ex.extract, field, goal)
            assert np.array_equal(res.priors, ref.priors), (name, goal)
            assert np.array_equal(res.weights, ref.weights), (name, goal)
            assert len(res.paths) == len(ref.paths) == 5
            assert all(np.array_equal(a, b) for a, b in zip(res.paths, ref.paths)), (name, goal)
            assert np.array_equal(res.costs, ref.costs) and res.n_candidates == ref.n_candidates
            assert np.isclose(res.weights.sum(), 1.0) and res.n_candidates >= 1


def test_hausdorff_matrix_is_the_max_min_distance():
    rng = np.random.default_rng(0)
    pts = np.round(rng.normal(size=(7, 9, 2)) * 8) / 8  # grid-like: equal distances too
    h = hausdorff_matrix(pts)
    d = np.linalg.norm(pts[:, None, :, None] - pts[None, :, None, :], axis=-1)  # (a, b, i, j)
    directed = d.min(axis=3).max(axis=2)
    np.testing.assert_allclose(h, np.maximum(directed, directed.T), rtol=1e-15, atol=0)
    assert np.array_equal(h, h.T) and np.all(np.diag(h) == 0) and h.max() > 1.0


def test_a_graph_pickles_and_searches_alike_after():
    w = GRAPH.slot_weights(_cost(GRAPH, FIELDS["random1"], "buckets"))
    before = shortest_tree(GRAPH, w, SOURCE)
    copy = pickle.loads(pickle.dumps(GRAPH))
    after = shortest_tree(copy, w, SOURCE)
    assert np.array_equal(before[0], after[0]) and np.array_equal(before[1], after[1])
    assert np.isfinite(after[0]).all()


def test_bad_arguments_are_refused_by_name():
    kernel = GRAPH.kernel()
    dist, pred = np.empty(GRAPH.n), np.empty(GRAPH.n, np.int32)
    w = GRAPH.slot_weights(np.ones(GRAPH.n))
    with pytest.raises(ValueError, match="w_slot"):
        gridpaths.dijkstra(kernel, w[:10], 0, np.inf, dist, pred)
    with pytest.raises(ValueError, match="source"):
        gridpaths.dijkstra(kernel, w, GRAPH.n, np.inf, dist, pred)
    with pytest.raises(ValueError, match="pred"):
        gridpaths.dijkstra(kernel, w, 0, np.inf, dist, pred.astype(np.int64))
    with pytest.raises(ValueError, match="grid"):
        gridpaths.dijkstra(object(), w, 0, np.inf, dist, pred)
    with pytest.raises(ValueError, match="nbr"):
        gridpaths.grid(np.full((4, 8), 7, np.int64))
    tree = (np.zeros(GRAPH.n), np.full(GRAPH.n, GRAPH.n, np.int32))
    with pytest.raises(ValueError, match="pred_t"):
        k_shortest_paths(GRAPH, np.ones(GRAPH.n), 0, 5, 6, w_slot=w, tree=tree)
    gridpaths.dijkstra(kernel, w, 0, np.inf, dist, pred)  # and the handle still works
    assert dist[0] == 0.0 and np.isclose(dist[GRAPH.n - 1], 63 * np.hypot(0.125, 0.125))


def test_a_hausdorff_row_is_the_matrix_row_to_the_bit():
    from stepnav.planning.prior import hausdorff_matrix, hausdorff_row

    rng = np.random.default_rng(5)
    for n, q in ((1, 16), (7, 16), (18, 9)):
        points = rng.normal(size=(n, q, 2))
        points[n // 2] = points[0]  # a duplicate: a zero off the diagonal
        full = hausdorff_matrix(points)
        for i in range(n):
            assert np.array_equal(hausdorff_row(points, i), full[i])
