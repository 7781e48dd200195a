"""Ground truth from the primitives: occupancy at 0.05 m, the inflated traversability map, ray
distances and shortest paths.

Cell semantics: cell (iy, ix) covers [x0 + ix r, x0 + (ix + 1) r) x [y0 + iy r, ...). It is
*occupied* when its centre lies inside an obstacle's footprint, and *traversable* when a disc of
``robot_radius`` around its centre touches no obstacle (and the centre is walkable). Generators
snap axis-aligned faces to multiples of the resolution, so for those faces the grid boundary and
the true surface coincide and grid ray distances match the world's exactly.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import ndimage
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import dijkstra

from scenarios.layout import Primitive, frozen_array

RESOLUTION = 0.05
# Circumscribed radius of the Jackal's collision footprint in robots/jackal/jackal.xml: the wheel
# hulls reach x = 0.131 + 0.098 and y = 0.1878 + 0.02, so sqrt(0.229^2 + 0.2078^2) = 0.309 m.
# A disc that covers the robot at every heading, because the robot turns in place. The map is
# inflated by that plus TURN_MARGIN: a skid-steer base does not turn about its origin (in MuJoCo
# the origin circles by about 6 cm when it turns in place), so its corners sweep wider.
FOOTPRINT_HALF_LENGTH, FOOTPRINT_HALF_WIDTH = 0.229, 0.208  # the hull's rectangle, m
FOOTPRINT_RADIUS = 0.31
TURN_MARGIN = 0.06
ROBOT_RADIUS = FOOTPRINT_RADIUS + TURN_MARGIN
# Geoms whose bottom is below this height can touch the robot (top plate 0.26 m above the floor);
# table tops and tree canopies above it do not block the floor under them.
BAND_TOP = 0.35


@dataclass(frozen=True, eq=False)
class OccupancyGrid:
    origin: tuple[float, float]  # world (x, y) of the lower-left corner of cell [0, 0]
    resolution: float
    occupied: np.ndarray  # (ny, nx) bool, indexed [iy, ix]
    traversable: np.ndarray  # (ny, nx) bool
    robot_radius: float

    @property
    def shape(self) -> tuple[int, int]:
        return self.occupied.shape

    def cell_of(self, xy) -> tuple[np.ndarray, np.ndarray]:
        """(iy, ix) of the cells containing the points ``xy`` (..., 2); may lie outside."""
        xy = np.asarray(xy, float)
        ix = np.floor((xy[..., 0] - self.origin[0]) / self.resolution).astype(int)
        iy = np.floor((xy[..., 1] - self.origin[1]) / self.resolution).astype(int)
        return iy, ix

    def center_of(self, iy, ix) -> np.ndarray:
        return np.stack([self.origin[0] + (np.asarray(ix) + 0.5) * self.resolution,
                         self.origin[1] + (np.asarray(iy) + 0.5) * self.resolution], axis=-1)

    def inside(self, iy, ix) -> np.ndarray:
        ny, nx = self.shape
        return (iy >= 0) & (iy < ny) & (ix >= 0) & (ix < nx)

    def lookup(self, layer: np.ndarray, xy, outside: bool = False) -> np.ndarray:
        iy, ix = self.cell_of(xy)
        ok = self.inside(iy, ix)
        out = np.full(np.shape(iy), outside, bool)
        out[ok] = layer[iy[ok], ix[ok]]
        return out

    def is_occupied(self, xy) -> np.ndarray:
        return self.lookup(self.occupied, xy)

    def is_traversable(self, xy) -> np.ndarray:
        return self.lookup(self.traversable, xy)

    def ray_distances(self, origins, angles, max_range: float = 10.0) -> np.ndarray:
        """Distance along each ray to the first occupied cell; inf when none within max_range.

        Rays are marched at an eighth of a cell and the hit is moved to the exact boundary of the
        first occupied cell, as a cell-walking (DDA) traversal would find it.
        """
        o = np.atleast_2d(np.asarray(origins, float))
        a = np.atleast_1d(np.asarray(angles, float))
        d = np.column_stack([np.cos(a), np.sin(a)])
        step = self.resolution / 8
        t = np.arange(0.0, max_range + step, step)
        pts = o[:, None, :] + t[None, :, None] * d[:, None, :]
        iy, ix = self.cell_of(pts)
        ok = self.inside(iy, ix)
        hit = np.zeros(ok.shape, bool)
        hit[ok] = self.occupied[iy[ok], ix[ok]]
        first = np.argmax(hit, axis=1)
        found = hit[np.arange(len(o)), first]
        out = np.full(len(o), np.inf)
        for r in np.flatnonzero(found):
            k = first[r]
            if k == 0:
                out[r] = 0.0
                continue
            (py, px), (qy, qx) = (iy[r, k - 1], ix[r, k - 1]), (iy[r, k], ix[r, k])
            cand = []
            if qx != px:
                bx = self.origin[0] + self.resolution * max(px, qx)
                cand.append((bx - o[r, 0]) / d[r, 0])
            if qy != py:
                by = self.origin[1] + self.resolution * max(py, qy)
                cand.append((by - o[r, 1]) / d[r, 1])
            out[r] = max(cand) if cand else t[k]
        return out


def _window(grid_origin, res, shape, lo, hi):
    """Index ranges of cells whose centres may lie in the world box [lo, hi]."""
    ny, nx = shape
    ix0 = max(int(np.floor((lo[0] - grid_origin[0]) / res)), 0)
    ix1 = min(int(np.ceil((hi[0] - grid_origin[0]) / res)) + 1, nx)
    iy0 = max(int(np.floor((lo[1] - grid_origin[1]) / res)), 0)
    iy1 = min(int(np.ceil((hi[1] - grid_origin[1]) / res)) + 1, ny)
    return iy0, iy1, ix0, ix1


def footprint_blocks(p: Primitive) -> bool:
    return p.collides and p.z_range[0] < BAND_TOP


def rasterize(primitives, bounds, resolution: float = RESOLUTION,
              robot_radius: float = ROBOT_RADIUS, walkable=None) -> OccupancyGrid:
    """Occupancy and inflated traversability of the map ``bounds`` (x0, y0, x1, y1).

    The inflation is the exact Minkowski sum of each footprint with the robot's disc, evaluated
    per primitive over its own window, which is faster than a distance transform of the map and
    has no discretisation of its own. ``walkable``: rectangles the robot may use (default all).
    """
    x0, y0, x1, y1 = bounds
    nx, ny = int(round((x1 - x0) / resolution)), int(round((y1 - y0) / resolution))
    origin = (float(x0), float(y0))
    occupied = np.zeros((ny, nx), bool)
    blocked = np.zeros((ny, nx), bool)
    for p in primitives:
        if not footprint_blocks(p):
            continue
        cx, cy = p.pos[0], p.pos[1]
        if p.shape == "box":
            c, s = np.cos(p.yaw), np.sin(p.yaw)
            ex = abs(c) * p.size[0] + abs(s) * p.size[1]
            ey = abs(s) * p.size[0] + abs(c) * p.size[1]
        else:
            ex = ey = p.size[0]
        m = robot_radius + resolution
        iy0, iy1, ix0, ix1 = _window(origin, resolution, (ny, nx), (cx - ex - m, cy - ey - m),
                                     (cx + ex + m, cy + ey + m))
        if iy0 >= iy1 or ix0 >= ix1:
            continue
        gx = origin[0] + (np.arange(ix0, ix1) + 0.5) * resolution - cx
        gy = origin[1] + (np.arange(iy0, iy1) + 0.5) * resolution - cy
        px, py = np.meshgrid(gx, gy)
        if p.shape == "box":
            qx, qy = c * px + s * py, -s * px + c * py
            ox, oy = np.abs(qx) - p.size[0], np.abs(qy) - p.size[1]
            inside = (ox <= 0) & (oy <= 0)
            dist2 = np.maximum(ox, 0) ** 2 + np.maximum(oy, 0) ** 2
        else:
            rr = np.hypot(px, py)
            inside = rr <= p.size[0]
            dist2 = np.maximum(rr - p.size[0], 0) ** 2
        occupied[iy0:iy1, ix0:ix1] |= inside
        blocked[iy0:iy1, ix0:ix1] |= dist2 <= robot_radius ** 2
    allowed = np.ones((ny, nx), bool) if walkable is None else rect_mask(walkable, origin,
                                                                           resolution, (ny, nx))
    return OccupancyGrid(origin, float(resolution), frozen_array(occupied),
                         frozen_array(~blocked & allowed), float(robot_radius))


def rect_mask(rects, origin, resolution, shape, values=None) -> np.ndarray:
    """Cells whose centres lie in any of the rectangles; with ``values``, an int label map
    (-1 outside) holding the value of the last rectangle that covers each cell."""
    out = np.zeros(shape, bool) if values is None else np.full(shape, -1, np.int32)
    for i, (ax, ay, bx, by) in enumerate(rects):
        iy0, iy1, ix0, ix1 = _window(origin, resolution, shape, (ax, ay), (bx, by))
        if iy0 >= iy1 or ix0 >= ix1:
            continue
        gx = origin[0] + (np.arange(ix0, ix1) + 0.5) * resolution
        gy = origin[1] + (np.arange(iy0, iy1) + 0.5) * resolution
        sel = ((gy >= ay) & (gy <= by))[:, None] & ((gx >= ax) & (gx <= bx))[None, :]
        view = out[iy0:iy1, ix0:ix1]
        if values is None:
            view |= sel
        else:
            view[sel] = values[i]
    return out


class Planner:
    """Shortest paths in the traversability map.

    Dijkstra runs on a 2x coarser grid whose cells are traversable only when all four fine cells
    are, so every coarse path is a fine path; the result is then shortened by line-of-sight
    checks on the fine grid, which removes the 8-connected grid's metrication (up to 8 %).
    """

    def __init__(self, grid: OccupancyGrid):
        self.grid = grid
        t = grid.traversable
        ny, nx = (t.shape[0] // 2) * 2, (t.shape[1] // 2) * 2
        t = t[:ny, :nx]
        self.coarse = t[0::2, 0::2] & t[1::2, 0::2] & t[0::2, 1::2] & t[1::2, 1::2]
        self.labels, _ = ndimage.label(self.coarse)  # 4-connected = 8 without corner cutting
        cy, cx = np.nonzero(self.coarse)
        self._index = np.full(self.coarse.shape, -1, np.int64)
        self._index[cy, cx] = np.arange(len(cy))
        self._cells = np.column_stack([cy, cx])
        step = 2 * grid.resolution
        rows, cols, weights = [], [], []
        c = self.coarse
        h, w = c.shape
        for dy, dx, length in ((0, 1, 1.0), (1, 0, 1.0), (1, 1, np.sqrt(2)), (1, -1, np.sqrt(2))):
            ys, ye = 0, h - dy
            xs, xe = max(0, -dx), w - max(0, dx)
            a = c[ys:ye, xs:xe]
            b = c[ys + dy:ye + dy, xs + dx:xe + dx]
            ok = a & b
            if dy and dx:  # no corner cutting: both orthogonal neighbours free
                ok &= c[ys + dy:ye + dy, xs:xe] & c[ys:ye, xs + dx:xe + dx]
            py, px = np.nonzero(ok)
            rows.append(self._index[py + ys, px + xs])
            cols.append(self._index[py + ys + dy, px + xs + dx])
            weights.append(np.full(len(py), length * step))
        n = len(cy)
        self.graph = coo_matrix((np.concatenate(weights), (np.concatenate(rows),
                                                          np.concatenate(cols))),
                                shape=(n, n)).tocsr()

    def coarse_cell(self, xy) -> tuple[int, int]:
        iy, ix = self.grid.cell_of(xy)
        return int(iy) // 2, int(ix) // 2

    def coarse_center(self, cy, cx) -> np.ndarray:
        g = self.grid
        return np.stack([g.origin[0] + (2 * np.asarray(cx) + 1) * g.resolution,
                         g.origin[1] + (2 * np.asarray(cy) + 1) * g.resolution], axis=-1)

    def plannable(self, xy) -> bool:
        cy, cx = self.coarse_cell(xy)
        h, w = self.coarse.shape
        return bool(0 <= cy < h and 0 <= cx < w and self.coarse[cy, cx]
                    and self.grid.is_traversable(xy))

    def search(self, start_xy) -> "Search":
        if not self.plannable(start_xy):
            raise ValueError(f"start {tuple(np.round(start_xy, 3))} is not in traversable space")
        cy, cx = self.coarse_cell(start_xy)
        dist, pred = dijkstra(self.graph, directed=False, indices=int(self._index[cy, cx]),
                              return_predecessors=True)
        return Search(self, np.asarray(start_xy, float), dist, pred)

    def visible(self, a, b) -> bool:
        """Every cell that segment a-b passes through is traversable.

        The cells are found exactly, from the parameters where the segment crosses cell
        boundaries (one probe between consecutive crossings), so a piece of a visible segment
        is visible too, which the shortening relies on.
        """
        a, b = np.asarray(a, float), np.asarray(b, float)
        g = self.grid
        d = b - a
        ts = [np.array([0.0, 1.0])]
        for axis in (0, 1):
            if abs(d[axis]) > 1e-12:
                lo, hi = sorted(((a[axis], b[axis])))
                k0 = np.ceil((lo - g.origin[axis]) / g.resolution)
                k1 = np.floor((hi - g.origin[axis]) / g.resolution)
                lines = g.origin[axis] + np.arange(k0, k1 + 1) * g.resolution
                ts.append((lines - a[axis]) / d[axis])
        t = np.unique(np.clip(np.concatenate(ts), 0.0, 1.0))
        probes = np.concatenate([[0.0, 1.0], 0.5 * (t[:-1] + t[1:])])
        return bool(g.is_traversable(a + probes[:, None] * d).all())

    def shorten(self, pts: np.ndarray, passes: int = 1) -> np.ndarray:
        """Pull the polyline taut: keep the farthest visible vertex, then resample the result
        and repeat, so that corners can move off the grid path's vertices."""
        poly = self._greedy(pts)
        for _ in range(passes):
            poly = self._greedy(_resample(poly, 2 * self.grid.resolution))
        return poly

    def _greedy(self, pts: np.ndarray) -> np.ndarray:
        out = [pts[0]]
        anchor, i = 0, 1
        while i < len(pts) - 1:
            if self.visible(pts[anchor], pts[i + 1]):
                i += 1
                continue
            out.append(pts[i])
            anchor, i = i, i + 1
        out.append(pts[-1])
        return np.array(out)


def _resample(poly: np.ndarray, step: float) -> np.ndarray:
    out = [poly[:1]]
    for a, b in zip(poly[:-1], poly[1:]):
        n = max(int(np.ceil(np.linalg.norm(b - a) / step)), 1)
        out.append(a + np.linspace(0.0, 1.0, n + 1)[1:, None] * (b - a))
    return np.vstack(out)


@dataclass
class Search:
    planner: Planner
    start: np.ndarray
    dist: np.ndarray  # coarse-graph distance (m) to every coarse traversable cell
    pred: np.ndarray

    def reachable_cells(self) -> tuple[np.ndarray, np.ndarray]:
        """Coarse (cy, cx) of the cells reachable from the start and their graph distances."""
        ok = np.isfinite(self.dist)
        return self.planner._cells[ok], self.dist[ok]

    def path_to(self, goal_xy) -> tuple[float, np.ndarray]:
        """(length, polyline) of the shortened path to ``goal_xy``; ValueError if unreachable."""
        p = self.planner
        if not p.plannable(goal_xy):
            raise ValueError(f"goal {tuple(np.round(goal_xy, 3))} is not in traversable space")
        cy, cx = p.coarse_cell(goal_xy)
        node = int(p._index[cy, cx])
        if not np.isfinite(self.dist[node]):
            raise ValueError(f"goal {tuple(np.round(goal_xy, 3))} is not reachable from the start")
        chain = []
        while node >= 0:
            chain.append(node)
            node = int(self.pred[node])
        cells = p._cells[np.array(chain[::-1])]
        mids = p.coarse_center(cells[:, 0], cells[:, 1])
        pts = np.vstack([self.start, mids[1:-1] if len(mids) > 2 else np.zeros((0, 2)),
                         np.asarray(goal_xy, float)])
        poly = p.shorten(pts)
        return float(np.linalg.norm(np.diff(poly, axis=0), axis=1).sum()), poly
