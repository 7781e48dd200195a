"""The structured multimodal prior: low-energy corridors of the success field as candidate plans.

Energy of a path: ``E(tau) = integral of c(F(tau)) |tau'| dt`` with the node cost

    c(F) = -log((F + delta) / (1 + delta)) + length_cost

The shift by ``log(1 + delta)`` makes ``c >= 0`` (the paper's ``-log(F + delta)`` is slightly
negative where F -> 1, which would break Dijkstra's exactness), and ``length_cost`` (per metre)
keeps paths short where the field saturates; without it every path through a plateau of F = 1
costs nothing and shortest paths wander.

On the 8-connected grid graph of the FieldGrid an edge costs the mean of ``c`` at its two ends
times its length in metres. Candidates are:

* the K shortest loopless paths from the robot's cell to the goal's cell (a goal outside the
  grid is projected onto its border along the ray from the robot), by Yen's algorithm. Each spur
  path is found exactly without a search in the common case: with the shortest-path tree towards
  the goal, the best spur through neighbour ``u`` costs at least ``w(spur, u) + d(u)``, and when
  the tree path from the best such ``u`` avoids the root path (checked for all spur nodes at once
  by binary lifting over the tree) that bound is attained. Otherwise the candidate enters the
  queue with its lower bound and is resolved by a Dijkstra search on the reduced graph only if
  it reaches the front of the queue. Both orders of evaluation give Yen's paths exactly.
* the shortest paths from the robot to salient peaks: per bearing sector, the farthest cell
  with ``F >= peak_threshold`` whose path energy per metre of straight-line distance is at most
  that of a path along the threshold. These open the modes that do not lead to the goal's cell
  (the other branch of a junction); the goal term of the score ranks them.

From all candidates a diverse subset of M is chosen by greedy max-min Hausdorff distance,
starting from the best-scoring one. Weights ``pi = softmax(S / temperature)`` with

    S = w_success * mean log(F + delta) - w_length * length - w_curvature * sum(turn^2)
        - w_goal * |end - goal|

(the goal term only when a goal position is known). Each candidate is resampled to the plan's
K waypoints at the plan's arc-length spacing, starting at the robot.

``selection="horizon"`` tells the modes apart on those resampled priors instead, the part of a
candidate a plan uses: whole candidates that part only beyond the 2 m horizon are one mode
there. It keeps modes ``mode_separation`` apart, softens the weights at ``mode_temperature``
so that each branch of a junction keeps weight, and drops priors that end behind the robot
when the goal is ahead. The shipped models were trained with ``selection="path"``.

The edge weights and the searches (Dijkstra's and Yen's) run in the compiled kernel
``_gridpaths`` (``_gridpaths.c``) wherever it was built, which ``compiled()`` tells
(``use_compiled = False`` turns it off). The kernel settles nodes in the order of scipy's
``dijkstra`` and follows ``k_shortest_paths_reference`` step by step, so both give the same
paths and the same costs to the last bit. The Python implementation stays as the reference the
kernel is tested against, and as the fallback where no compiler built it.
"""

from __future__ import annotations

import heapq
from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
from scipy.ndimage import uniform_filter
from scipy.sparse.csgraph import dijkstra
from scipy.spatial.distance import cdist

from stepnav.plan import PlanSpec
from stepnav.planning.field_grid import FieldGrid

try:
    from stepnav.planning import _gridpaths
except ImportError:  # not built (no compiler): the Python searches serve alone
    _gridpaths = None

_BLOCKED = 1e12  # weight of an edge removed from the graph; any distance above _REACH is "no path"
_REACH = 1e11
# queue entries: exact spur, lower bound, resolved path, and a batch of the first two
_SPUR, _BOUND, _PATH, _BATCH = 0, 1, 2, 3
SELECTIONS = ("path", "horizon")
# False runs the Python reference even where the kernel is built (the kernel's tests and
# benchmark compare the two)
use_compiled = True


def compiled() -> bool:
    """Whether the graph searches run in the compiled kernel rather than in Python and scipy."""
    return use_compiled and _gridpaths is not None


@dataclass(frozen=True)
class PriorConfig:
    delta: float = 0.01  # floor inside the log: cost at F = 0 is log(101) ~ 4.6 per metre
    length_cost: float = 0.05  # per metre, added to every node cost
    k_paths: int = 6  # K shortest loopless paths to the goal
    peak_sectors: int = 12  # bearing sectors searched for salient peaks (0 disables peaks)
    peak_threshold: float = 0.5
    peak_min_distance: float = 1.0  # m from the robot
    modes: int = 5  # M, candidates kept after the diversity selection
    temperature: float = 0.1
    w_success: float = 1.0
    w_length: float = 0.05  # per metre
    w_curvature: float = 0.05  # per rad^2
    w_goal: float = 0.3  # per metre between a candidate's end and the goal
    hausdorff_samples: int = 16  # points per candidate for the Hausdorff distance
    # "path": diversity by the Hausdorff distance of the whole candidates, weights at
    # ``temperature`` (the shipped models'); "horizon": diversity on the priors themselves (the
    # plan's horizon), modes at least ``mode_separation`` apart, weights at ``mode_temperature``,
    # no prior heading away from a goal ahead (see ``PriorExtractor._select_horizon``)
    selection: str = "path"
    mode_separation: float = 1.0  # m, the least Hausdorff distance between two horizon modes
    mode_temperature: float = 1.0

    def __post_init__(self):
        for name in ("delta", "length_cost", "temperature", "mode_temperature"):
            if not getattr(self, name) > 0:
                raise ValueError(f"PriorConfig.{name} must be positive, got {getattr(self, name)}")
        if self.selection not in SELECTIONS:
            raise ValueError(f"PriorConfig.selection must be one of {SELECTIONS}, got "
                             f"{self.selection!r}")
        if not self.mode_separation >= 0:
            raise ValueError(f"PriorConfig.mode_separation must be >= 0 m, got "
                             f"{self.mode_separation!r}")
        for name in ("k_paths", "modes"):
            if getattr(self, name) < 1:
                raise ValueError(f"PriorConfig.{name} must be >= 1, got {getattr(self, name)}")


@dataclass
class PriorResult:
    priors: np.ndarray  # (M, K, 2) float32 metres, robot frame
    weights: np.ndarray  # (M,) float32, sum 1; padding copies have weight 0
    paths: list  # the M selected candidates as full polylines (n_i, 2) metres
    costs: np.ndarray  # (M,) path energies
    n_candidates: int  # before the diversity selection


def label_field(free: np.ndarray) -> np.ndarray:
    """The field that priors are drawn from when the free space is known exactly (a training
    label, or the map itself): the 0/1 free space on the FieldGrid, box-filtered over 3 x 3
    cells, float32, so that the cost rises over a cell's width towards an edge instead of
    stepping there."""
    return uniform_filter(np.asarray(free, dtype=np.float32), size=3, mode="nearest")


def label_distance(free: np.ndarray, grid: FieldGrid) -> np.ndarray:
    """Signed distance (m, float32) from each cell centre of a FieldGrid to the edge of the free
    space ``free``: positive in free space, negative inside obstacles, the edge half a cell from
    the centres on either side of it. Capped at the grid's diagonal where one side is empty."""
    from scipy.ndimage import distance_transform_edt

    free = np.asarray(free, dtype=bool)
    cap = float(np.hypot(grid.rows * grid.dx, grid.cols * grid.dy))
    if free.all() or not free.any():
        return np.full(free.shape, cap if free.all() else -cap, np.float32)
    half = 0.5 * min(grid.dx, grid.dy)
    outside = distance_transform_edt(free, sampling=(grid.dx, grid.dy)) - half
    inside = distance_transform_edt(~free, sampling=(grid.dx, grid.dy)) - half
    return np.where(free, outside, -inside).astype(np.float32)


class GridGraph:
    """The 8-connected graph of a FieldGrid, its structure built once, its weights per field."""

    _OFFSETS = np.array([(-1, -1), (-1, 0), (-1, 1), (0, -1), (0, 1), (1, -1), (1, 0), (1, 1)])

    def __init__(self, grid: FieldGrid):
        self.grid = grid
        h, w = grid.shape
        self.n = h * w
        ii, jj = np.meshgrid(np.arange(h), np.arange(w), indexing="ij")
        ii, jj = ii.ravel(), jj.ravel()
        ni = ii[:, None] + self._OFFSETS[:, 0]
        nj = jj[:, None] + self._OFFSETS[:, 1]
        ok = (ni >= 0) & (ni < h) & (nj >= 0) & (nj < w)
        self.nbr = np.where(ok, ni * w + nj, -1)  # (n, 8)
        self.nbr_len = np.hypot(self._OFFSETS[:, 0] * grid.dx, self._OFFSETS[:, 1] * grid.dy)
        src = np.repeat(np.arange(self.n), 8)[ok.ravel()]
        dst = self.nbr.ravel()[ok.ravel()]
        slot = np.tile(np.arange(8), self.n)[ok.ravel()]
        # CSR in row-major order of (src, slot): the data array can be filled without sorting;
        # it is the (n, 8) slot weights with the off-grid slots left out (``edge_slots``)
        self.src, self.dst, self.edge_len = src, dst, self.nbr_len[slot]
        self.edge_slots = np.flatnonzero(ok.ravel())
        self.indptr = np.concatenate([[0], np.cumsum(ok.sum(axis=1))])
        self.levels = int(np.ceil(np.log2(self.n))) + 1
        self._pad = np.full((h + 2, w + 2), np.inf)  # node costs with an off-grid border
        self._kernel = None

    def kernel(self):
        """The compiled kernel's handle on this graph: its checked neighbour table and buffers."""
        if self._kernel is None:
            self._kernel = _gridpaths.grid(self.nbr)
        return self._kernel

    def __getstate__(self):  # the handle is a capsule, which does not pickle; rebuilt on use
        return {**self.__dict__, "_kernel": None}

    def node_cost(self, field: np.ndarray, cfg: PriorConfig) -> np.ndarray:
        # np.clip's numbers, without its Python overhead
        f = np.minimum(np.maximum(np.asarray(field, dtype=np.float64).ravel(), 0.0), 1.0)
        return -np.log((f + cfg.delta) / (1.0 + cfg.delta)) + cfg.length_cost

    def matrix(self, cost: np.ndarray, removed: np.ndarray | None = None,
               w_slot: np.ndarray | None = None) -> sp.csr_matrix:
        """The weighted adjacency; ``w_slot`` (from ``slot_weights(cost)``) saves recomputing
        the weights (the same numbers either way)."""
        if w_slot is None:
            w_slot = self.slot_weights(cost)
        data = w_slot.ravel()[self.edge_slots]
        if removed is not None:
            data = np.where(removed[self.src] | removed[self.dst], _BLOCKED, data)
        return sp.csr_matrix((data, self.dst, self.indptr), shape=(self.n, self.n))

    def slot_weights(self, cost: np.ndarray) -> np.ndarray:
        """(n, 8) edge weight from each node to each neighbour slot, inf where off the grid.
        Compiled where ``compiled()``: the same numbers without numpy's (n, 8) temporaries."""
        if compiled():
            out = np.empty((self.n, 8))
            _gridpaths.slot_weights(self.kernel(), np.ascontiguousarray(cost, dtype=np.float64),
                                    self.nbr_len, out)
            return out
        h, w = self.grid.shape
        pad = self._pad.copy()
        pad[1:-1, 1:-1] = cost.reshape(h, w)
        # the neighbour's cost through shifted views of the padded grid, not a gather
        cn = np.stack([pad[1 + di:1 + di + h, 1 + dj:1 + dj + w] for di, dj in self._OFFSETS],
                      axis=-1).reshape(self.n, 8)
        return 0.5 * (cost[:, None] + cn) * self.nbr_len[None, :]


def _trace(pred: np.ndarray, v: int, stop: int) -> list[int]:
    """Nodes from ``v`` following ``pred`` until ``stop`` (inclusive)."""
    out = [v]
    while v != stop:
        v = int(pred[v])
        out.append(v)
    return out


def shortest_tree(graph: GridGraph, w_slot: np.ndarray, root: int, limit: float = np.inf,
                  matrix: sp.csr_matrix | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Distances and predecessors (int32, -9999 at the root and where unreached) of Dijkstra's
    search from ``root`` over the edge weights ``w_slot``, distances beyond ``limit`` left
    infinite: scipy's ``dijkstra`` on ``graph.matrix`` (``matrix`` where the caller has it), or
    the compiled search, whose ties fall as scipy's do. The weights are symmetric, so a search
    from the target gives every node's distance to it."""
    if not compiled():
        m = graph.matrix(None, w_slot=w_slot) if matrix is None else matrix
        return dijkstra(m, indices=root, return_predecessors=True, limit=limit)
    dist = np.empty(graph.n)
    pred = np.empty(graph.n, dtype=np.int32)
    _gridpaths.dijkstra(graph.kernel(), np.ascontiguousarray(w_slot, dtype=np.float64), int(root),
                        float(limit), dist, pred)
    return dist, pred


def trace_paths(graph: GridGraph, pred: np.ndarray, ends, root: int):
    """The tree paths ``root`` -> end by ``pred`` for each of ``ends``, end to end:
    ``(nodes, sizes)``, an int64 array and the node count of each path."""
    ends = np.asarray(ends, dtype=np.int64)
    if not compiled():
        paths = [_trace(pred, int(c), root)[::-1] for c in ends]
        return _joined(paths), [len(p) for p in paths]
    nodes, sizes = _gridpaths.trace_paths(graph.kernel(), np.ascontiguousarray(pred, np.int32),
                                          ends, int(root))
    return np.frombuffer(nodes, dtype=np.int64), sizes


def _joined(paths: list) -> np.ndarray:
    return np.fromiter((v for p in paths for v in p), dtype=np.int64)


def k_shortest_paths(graph: GridGraph, cost: np.ndarray, source: int, target: int, k: int,
                     matrix: sp.csr_matrix | None = None, w_slot: np.ndarray | None = None,
                     tree: tuple[np.ndarray, np.ndarray] | None = None):
    """Yen's K shortest loopless paths from ``source`` to ``target`` (node indices).

    Returns ``(paths, costs)``: lists of node lists and their energies, in non-decreasing cost.
    ``matrix``, ``w_slot`` and ``tree`` (distances and predecessors of a Dijkstra search from
    the target) may be passed when the caller has them already. Compiled where ``compiled()``,
    else ``k_shortest_paths_reference``: the same paths and costs either way.
    """
    if not compiled():
        return k_shortest_paths_reference(graph, cost, source, target, k, matrix, w_slot, tree)
    nodes, sizes, costs = k_shortest_paths_joined(graph, cost, source, target, k, matrix, w_slot,
                                                  tree)
    flat, paths, at = nodes.tolist(), [], 0
    for size in sizes:
        paths.append(flat[at:at + size])
        at += size
    return paths, costs


def k_shortest_paths_joined(graph: GridGraph, cost: np.ndarray, source: int, target: int, k: int,
                            matrix: sp.csr_matrix | None = None, w_slot: np.ndarray | None = None,
                            tree: tuple[np.ndarray, np.ndarray] | None = None):
    """``k_shortest_paths`` with the paths end to end, as the candidates are used:
    ``(nodes, sizes, costs)``, an int64 array, each path's node count and its energy."""
    if not compiled():
        paths, costs = k_shortest_paths_reference(graph, cost, source, target, k, matrix, w_slot,
                                                  tree)
        return _joined(paths), [len(p) for p in paths], costs
    if w_slot is None:
        w_slot = graph.slot_weights(cost)
    w_slot = np.ascontiguousarray(w_slot, dtype=np.float64)
    if source == target:
        return np.array([source], dtype=np.int64), [1], [0.0]
    d_t, pred_t = shortest_tree(graph, w_slot, target) if tree is None else tree
    nodes, sizes, costs = _gridpaths.k_shortest_paths(
        graph.kernel(), w_slot, int(source), int(target), int(k),
        np.ascontiguousarray(d_t, dtype=np.float64), np.ascontiguousarray(pred_t, dtype=np.int32))
    return np.frombuffer(nodes, dtype=np.int64), sizes, costs


def k_shortest_paths_reference(graph: GridGraph, cost: np.ndarray, source: int, target: int,
                               k: int, matrix: sp.csr_matrix | None = None,
                               w_slot: np.ndarray | None = None,
                               tree: tuple[np.ndarray, np.ndarray] | None = None):
    """``k_shortest_paths`` in Python and scipy: the compiled kernel's reference and fallback."""
    if w_slot is None:
        w_slot = graph.slot_weights(cost)
    if source == target:
        return [[source]], [0.0]
    if tree is None:
        m = graph.matrix(cost, w_slot=w_slot) if matrix is None else matrix
        tree = dijkstra(m, indices=target, return_predecessors=True)
    d_t, pred_t = tree
    if not d_t[source] < _REACH:
        return [], []
    # binary lifting over the tree towards the target: jumps[l][v] is v's 2^l-th ancestor
    parent = np.where(pred_t >= 0, pred_t, np.arange(graph.n))
    jumps = [parent]
    for _ in range(graph.levels - 1):
        nxt = jumps[-1][jumps[-1]]
        if np.array_equal(nxt, jumps[-1]):  # every node already jumps to the root
            break
        jumps.append(nxt)

    first = _trace(pred_t, source, target)
    accepted, accepted_costs, seen = [first], [float(d_t[source])], {tuple(first)}
    heap: list = []
    ticket = [0]  # the queue's tie-breaker: the order in which entries were made
    big = np.iinfo(np.int64).max // 4  # position of nodes off the path

    def take(count: int = 1) -> int:
        ticket[0] += count
        return ticket[0] - count

    def spur_candidates(path: list[int], first_spur: int = 0):
        p = np.asarray(path)
        n = len(p)
        pos = np.full(graph.n, big, dtype=np.int64)
        pos[p] = np.arange(n)
        minpos = pos
        for jmp in jumps:
            minpos = np.minimum(minpos, minpos[jmp])
        spur = p[:-1]
        i = np.arange(n - 1)
        nb = graph.nbr[spur]  # (n-1, 8)
        allowed = (nb >= 0) & (pos[np.maximum(nb, 0)] > i[:, None])
        for other in accepted:
            o = np.asarray(other)
            common = min(len(o) - 1, n - 1)
            same = np.cumprod(o[:common] == p[:common]).astype(bool)  # prefix p_0..p_i shared
            rows = np.flatnonzero(same)
            allowed[rows] &= nb[rows] != o[rows + 1][:, None]
        root_cost = np.concatenate([[0.0], np.cumsum(w_slot[spur, _slot_of(graph, spur, p[1:])])])
        bound = np.where(allowed, root_cost[:-1, None] + w_slot[spur] + d_t[np.maximum(nb, 0)],
                         np.inf)
        best = np.argmin(bound, axis=1)
        b = bound[i, best]
        u = nb[i, best]
        # Lawler: spurs before the deviation repeat the parent's candidates, so skip them
        sel = np.flatnonzero(np.isfinite(b) & (b < _REACH) & (i >= first_spur))
        if len(sel) == 0:
            return
        # One queue entry for all of them, sorted by (cost, ticket): taken one at a time, each
        # comes off the queue exactly when an entry of its own would have (the same keys), for
        # a few array operations instead of a Python push per spur node.
        order = sel[np.argsort(b[sel], kind="stable")]
        tickets = take(len(sel)) + np.searchsorted(sel, order)
        batch = (path, order, tickets, b, u, nb, allowed, minpos)
        heapq.heappush(heap, (float(b[order[0]]), int(tickets[0]), _BATCH, (batch, 0)))

    spur_candidates(first)
    while len(accepted) < k and heap:
        c, _, kind, payload = heapq.heappop(heap)
        if kind == _BATCH:
            batch, j = payload
            path, order, tickets, b, u, nb, allowed, minpos = batch
            if j + 1 < len(order):
                heapq.heappush(heap, (float(b[order[j + 1]]), int(tickets[j + 1]), _BATCH,
                                      (batch, j + 1)))
            ii = int(order[j])
            if minpos[u[ii]] > ii:  # the tree path from u avoids the root: the bound is exact
                kind, payload = _SPUR, (path, ii, int(u[ii]))
            else:
                kind, payload = _BOUND, (path, ii, tuple(nb[ii][~allowed[ii]].tolist()))
        if kind == _BOUND:
            cand, c = _resolve(graph, cost, w_slot, *payload, target)
            if cand is not None:
                heapq.heappush(heap, (c, take(), _PATH, (cand, payload[1])))
            continue
        if kind == _SPUR:
            root, i, u = payload
            cand = list(root[: i + 1]) + _trace(pred_t, u, target)
            dev = i
        else:
            cand, dev = payload
        key = tuple(cand)
        if key in seen:
            continue
        seen.add(key)
        accepted.append(cand)
        accepted_costs.append(c)
        spur_candidates(cand, dev)
    return accepted, accepted_costs


def _slot_of(graph: GridGraph, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Neighbour slot of node ``b`` as seen from node ``a`` (arrays of adjacent nodes)."""
    w = graph.grid.cols
    di = b // w - a // w
    dj = b % w - a % w
    return (di + 1) * 3 + (dj + 1) - ((di + 1) * 3 + (dj + 1) > 4)


def _resolve(graph, cost, w_slot, root, i, blocked, target):
    """The exact best spur path from root[i] avoiding root[:i+1] and the blocked neighbours."""
    removed = np.zeros(graph.n, dtype=bool)
    r = np.asarray(root[: i + 1])
    removed[r] = True
    d, pred = dijkstra(graph.matrix(cost, removed, w_slot), indices=target,
                       return_predecessors=True)
    s = int(r[-1])
    nb = graph.nbr[s]
    ok = (nb >= 0) & ~removed[np.maximum(nb, 0)] & ~np.isin(nb, blocked)
    tot = np.where(ok, w_slot[s] + d[np.maximum(nb, 0)], np.inf)
    j = int(np.argmin(tot))
    if not tot[j] < _REACH:
        return None, np.inf
    root_cost = float(w_slot[r[:-1], _slot_of(graph, r[:-1], r[1:])].sum())
    return list(root[: i + 1]) + _trace(pred, int(nb[j]), target), root_cost + float(tot[j])


class PriorExtractor:
    """Candidates, diversity selection and weights for one FieldGrid and plan format."""

    def __init__(self, grid: FieldGrid = FieldGrid(), plan: PlanSpec = PlanSpec(),
                 config: PriorConfig = PriorConfig()):
        self.grid, self.plan, self.cfg = grid, plan, config
        self.graph = GridGraph(grid)
        self.centres = grid.centres().reshape(-1, 2)
        self.source = int(grid.flat_index(grid.robot_cell()))
        dist = np.linalg.norm(self.centres, axis=1)
        bearing = np.arctan2(self.centres[:, 1], self.centres[:, 0])
        s = max(config.peak_sectors, 1)
        sector = np.floor((bearing + np.pi) / (2 * np.pi) * s).astype(int) % s
        far = dist >= config.peak_min_distance
        self._sector_cells = [np.flatnonzero(far & (sector == q)) for q in range(s)]
        # each sector's cells farthest first (the lower index first among equals), end to end:
        # a sector's peak is then its first good cell in this order
        by_distance = [c[np.argsort(-dist[c], kind="stable")] for c in self._sector_cells]
        self._by_sector = np.concatenate(by_distance)
        sizes = np.array([len(c) for c in by_distance])
        self._sector_end = np.cumsum(sizes)
        self._sector_start = self._sector_end - sizes
        self._dist = dist
        self._peak_ratio = (-np.log((config.peak_threshold + config.delta) / (1 + config.delta))
                            + config.length_cost)
        far_cells = [c for c in self._sector_cells if len(c)]
        reach = max((dist[c].max() for c in far_cells), default=0.0)
        self._peak_limit = self._peak_ratio * reach * (1 + 1e-9) + 1e-9
        # arc lengths of the samples, per metre of a candidate's length and along the plan
        self._unit_samples = np.linspace(0.0, 1.0, config.hausdorff_samples)[None, :]
        self._waypoint_along = plan.spacing * np.arange(1, plan.waypoints + 1)[None, :]

    def goal_cell(self, goal) -> int:
        g = self.grid.project_to_border(np.asarray(goal, dtype=np.float64))
        return int(self.grid.flat_index(self.grid.to_cell(g)))

    def extract(self, field: np.ndarray, goal=None) -> PriorResult:
        """Prior candidates for one field (rows, cols) in [0, 1] and an optional goal (2,) m."""
        cfg = self.cfg
        field = np.asarray(field, dtype=np.float64)
        if field.shape != self.grid.shape:
            raise ValueError(f"field must have shape {self.grid.shape}, got {field.shape}")
        cost = self.graph.node_cost(field, cfg)
        w_slot = self.graph.slot_weights(cost)
        m = None if compiled() else self.graph.matrix(cost, w_slot=w_slot)  # scipy's input only

        peaks, d_s, pred_s = [], None, None
        if cfg.peak_sectors > 0:
            # A peak needs d_s <= ratio * distance, so the search from the robot can stop at
            # the largest such bound: the distances below it are exact, the rest unused.
            d_s, pred_s = shortest_tree(self.graph, w_slot, self.source, self._peak_limit, m)
            peaks = self._peaks(field.ravel(), d_s)
        goal_pt, target = self._target(goal, peaks)

        nodes, sizes, costs = k_shortest_paths_joined(self.graph, cost, self.source, target,
                                                      cfg.k_paths, m, w_slot)
        n_paths = len(sizes)
        ends = [c for c in peaks if c != target and d_s[c] < _REACH]
        if ends:
            peak_nodes, peak_sizes = trace_paths(self.graph, pred_s, ends, self.source)
            nodes, sizes = np.concatenate([nodes, peak_nodes]), sizes + peak_sizes
        costs = np.concatenate([np.asarray(costs, dtype=np.float64), d_s[ends] if ends else []])
        sizes = np.asarray(sizes)
        starts = np.cumsum(sizes) - sizes
        pts = self.centres[nodes]
        pts[starts] = 0.0  # every candidate starts at the robot
        if goal_pt is not None:  # and the goal's paths end at the goal itself
            last = (starts + sizes - 1)[:n_paths]
            pts[last[sizes[:n_paths] > 1]] = goal_pt
        candidates = _Candidates(pts, sizes, starts)
        if self.cfg.selection == "horizon":
            return self._select_horizon(candidates, costs, field, goal_pt)
        return self._select(candidates, costs, field, goal_pt)

    def _peaks(self, fflat: np.ndarray, d_s: np.ndarray) -> list[int]:
        """Per bearing sector (in order), the farthest good cell, if any (module docstring)."""
        good = (fflat >= self.cfg.peak_threshold) & (d_s <= self._peak_ratio * self._dist)
        hits = np.flatnonzero(good[self._by_sector])
        if len(hits) == 0:
            return []
        at = hits[np.minimum(np.searchsorted(hits, self._sector_start), len(hits) - 1)]
        found = (at >= self._sector_start) & (at < self._sector_end)
        return self._by_sector[at[found]].tolist()

    def _target(self, goal, peaks: list[int]):
        """The goal projected onto the grid (None without a goal) and the search's target cell."""
        if goal is not None:
            goal_pt = self.grid.project_to_border(np.asarray(goal, dtype=np.float64))
            return goal_pt, int(self.grid.flat_index(self.grid.to_cell(goal_pt)))
        if peaks:
            return None, max(peaks, key=lambda c: self._dist[c])
        # nothing looks good and no goal: head for the far border straight ahead
        ahead = self.grid.project_to_border(np.array([1e3, 0.0]))
        return None, int(self.grid.flat_index(self.grid.to_cell(ahead)))

    def _scores(self, candidates, field, goal_pt):
        """S of every candidate (module docstring), its dense resampling (n, q, 2), its length,
        and the plan's waypoints along it (n, K, 2), the last two from one interpolation."""
        cfg, q = self.cfg, self.cfg.hausdorff_samples
        length, sample = _batch_arclength(candidates)
        along = np.concatenate([length[:, None] * self._unit_samples,
                                np.minimum(self._waypoint_along, length[:, None])], axis=1)
        both = sample(along)
        dense, every = both[:, :q], both[:, q:]
        fvals = self.grid.sample(field, dense)
        seg = np.diff(dense, axis=1)
        ang = np.arctan2(seg[..., 1], seg[..., 0])
        turn = np.angle(np.exp(1j * np.diff(ang, axis=1)))
        score = (cfg.w_success * np.log(fvals + cfg.delta).mean(axis=1)
                 - cfg.w_length * length - cfg.w_curvature * (turn ** 2).sum(axis=1))
        if goal_pt is not None:
            end = dense[:, -1] - goal_pt
            score = score - cfg.w_goal * np.sqrt((end ** 2).sum(axis=1))
        return score, dense, length, every

    def _select(self, candidates, costs, field, goal_pt) -> PriorResult:
        cfg = self.cfg
        n = len(candidates)
        score, dense, _, every = self._scores(candidates, field, goal_pt)

        # the rows of the chosen ones only, as they are chosen: at most M of the n rows
        chosen = [int(np.argmax(score))]
        mind = hausdorff_row(dense, chosen[0])
        while len(chosen) < min(cfg.modes, n):
            nxt = int(np.argmax(mind))
            if mind[nxt] <= 0:  # only duplicates left
                break
            chosen.append(nxt)
            mind = np.minimum(mind, hausdorff_row(dense, nxt))
        s = score[chosen]
        w = np.exp((s - s.max()) / cfg.temperature)
        w = w / w.sum()
        return self._result(candidates, costs, n, chosen, every[chosen], w)

    def _select_horizon(self, candidates, costs, field, goal_pt) -> PriorResult:
        """Modes told apart where they are used: on the priors, cut to the plan's horizon.

        Whole candidates differ by metres beyond the horizon while their first 2 m coincide,
        and Yen's alternates to one goal cell differ by a cell: diversity on the whole paths
        then picks near-copies of one prior. Here the Hausdorff distance is taken between the
        priors (with the robot's origin), a mode must lie ``mode_separation`` from every mode
        kept before it, and the weights soften at ``mode_temperature`` so that a branch the goal
        does not favour still carries weight. A mode other than the best goes at least 3/4 of
        the best one's way within the horizon. With a goal ahead (x > 0), a prior that ends
        behind the robot is no mode, unless nothing else is left."""
        cfg, k, spacing = self.cfg, self.plan.waypoints, self.plan.spacing
        n = len(candidates)
        score, _, length, every = self._scores(candidates, field, goal_pt)
        usable = np.ones(n, bool)
        if goal_pt is not None and goal_pt[0] > 0:
            usable = every[:, -1, 0] >= 0.0
            if not usable.any():
                usable[:] = True
        order = np.argsort(-score)
        ranked = order[usable[order]].tolist()
        lengths = length.tolist()
        # another mode reaches most of the way the best one goes: a peak a metre off is a
        # wiggle of the same corridor, not a branch
        reach = 0.75 * min(k * spacing, lengths[ranked[0]])
        eligible = [ranked[0]] + [i for i in ranked[1:] if lengths[i] >= reach]
        # only the distances between these are read below
        with_origin = np.concatenate([np.zeros((len(eligible), 1, 2)), every[eligible]], axis=1)
        hausdorff = hausdorff_matrix(with_origin).tolist()  # Python floats: a few compares each
        separation = max(cfg.mode_separation, 1e-9)
        chosen = [0]  # positions in ``eligible``
        for i in range(1, len(eligible)):
            if len(chosen) == cfg.modes:
                break
            if min(hausdorff[i][j] for j in chosen) >= separation:
                chosen.append(i)
        chosen = [eligible[i] for i in chosen]
        s = score[chosen]
        w = np.exp((s - s.max()) / cfg.mode_temperature)
        return self._result(candidates, costs, n, chosen, every[chosen], w / w.sum())

    def _result(self, candidates, costs, n, chosen, priors, w) -> PriorResult:
        cfg = self.cfg
        pad = cfg.modes - len(chosen)
        if pad:  # a fixed M keeps batches rectangular; copies get no weight
            reps = np.arange(pad) % len(chosen)
            priors = np.concatenate([priors, priors[reps]])
            w = np.concatenate([w, np.zeros(pad)])
            chosen = chosen + [chosen[r] for r in reps]
        return PriorResult(priors.astype(np.float32), w.astype(np.float32),
                           [candidates.polyline(c) for c in chosen], costs[chosen], n)


class _Candidates:
    """Candidate polylines end to end: the points (N, 2) and each one's size and start."""

    def __init__(self, pts: np.ndarray, sizes: np.ndarray, starts: np.ndarray):
        self.pts, self.sizes, self.starts = pts, sizes, starts

    def __len__(self) -> int:
        return len(self.sizes)

    def polyline(self, i: int) -> np.ndarray:
        return self.pts[self.starts[i]:self.starts[i] + self.sizes[i]]


def hausdorff_matrix(points: np.ndarray) -> np.ndarray:
    """(n, n) symmetric Hausdorff distances between n point sets (n, q, 2), from one distance
    matrix over all their points: h[a, b] = max over b's points of the distance to a's nearest,
    symmetrised."""
    n, q = points.shape[:2]
    pd = cdist(points.reshape(n * q, 2), points.reshape(n * q, 2)).reshape(n, q, n, q)
    # the nearest over axis 1, not 3: numpy reduces a long contiguous inner axis many times
    # faster than thousands of rows of q, and pd is symmetric, so max(h, h.T) is the same
    h = pd.min(axis=1).max(axis=2)
    return np.maximum(h, h.T)


def hausdorff_row(points: np.ndarray, i: int) -> np.ndarray:
    """Row ``i`` of ``hausdorff_matrix(points)`` (n,), from the distances of set i's points to
    all the others' alone: the same distances, so the same numbers."""
    n, q = points.shape[:2]
    d = cdist(points[i], points.reshape(n * q, 2)).reshape(q, n, q)
    return np.maximum(d.min(axis=0).max(axis=1), d.min(axis=2).max(axis=0))


def _batch_arclength(candidates: _Candidates):
    """Lengths of many polylines and a sampler at per-polyline arc lengths, in one np.interp.

    The polylines are laid end to end on one abscissa, each shifted past the previous one's end,
    so that a single interpolation serves them all.
    """
    pts, sizes, starts = candidates.pts, candidates.sizes, candidates.starts
    step = pts[1:] - pts[:-1]
    seg = np.sqrt(step[:, 0] * step[:, 0] + step[:, 1] * step[:, 1])  # sum over axis 1, unrolled
    seg[starts[1:] - 1] = 0.0  # no segment between one polyline's end and the next one's start
    s = np.concatenate([[0.0], np.cumsum(seg)])
    local = s - np.repeat(s[starts], sizes)
    length = local[starts + sizes - 1]
    shift = np.arange(len(sizes)) * (length.max() + 1.0)
    x = local + np.repeat(shift, sizes)

    def sample(along: np.ndarray) -> np.ndarray:
        t = (np.minimum(np.maximum(along, 0.0), length[:, None]) + shift[:, None]).ravel()
        out = np.stack([np.interp(t, x, pts[:, 0]), np.interp(t, x, pts[:, 1])], axis=-1)
        return out.reshape(along.shape + (2,))

    return length, sample

