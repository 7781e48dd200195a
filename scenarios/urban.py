"""City blocks: streets, sidewalks with kerbs, crossings, buildings, street furniture, traffic.

Scale from CARLA's towns: 3.0-3.5 m lanes (two per street), 2.5-4 m sidewalks, 0.12-0.15 m
kerbs. Blocks are 24-40 m between street centre lines, shorter than CARLA's ~80 m so that an
episode that crosses a street stays within a few minutes of Jackal driving.

Kerbs are obstacles. At 0.12-0.15 m a kerb is higher than the Jackal's wheel radius (0.098 m),
so it cannot climb one: the kerb is a raised edge between sidewalk and road in the obstacle
class, cut where a crossing meets the sidewalk (a kerb ramp). Sidewalk and road share the floor
plane at z = 0, so the robot's spawn height is the same everywhere; the sidewalk surface, the
crossings and the lane markings are visual plates. The robot is meant to stay on sidewalks and
crossings: those rectangles are the walkable set, and the traversability map excludes the road.
Moving cars drive through the crossings: the static ground truth does not include them.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from scenarios import randomize
from scenarios.draft import Draft
from scenarios.layout import Agent, Primitive
from scenarios.randomize import DomainParams
from scenarios.shapes import box, cylinder, merge_intervals, snap, subtract

BLOCK = (24.0, 40.0)
EDGE = (8.0, 14.0)
KERB_WIDTH = 0.15
PLATE = 0.004  # height of the visual surface plates
MAX_FURNITURE = 70
MAX_PARKED = 10


@dataclass
class Street:
    axis: str  # "x": runs along x at y = centre; "y": along y at x = centre
    centre: float
    lo: float
    hi: float

    def rect(self, half):
        if self.axis == "x":
            return (self.lo, self.centre - half, self.hi, self.centre + half)
        return (self.centre - half, self.lo, self.centre + half, self.hi)


@dataclass
class Side:
    """A road-facing side of a block: the kerb line ``c`` on ``axis``, spanning [a, b]."""

    block: int
    axis: str  # "x": the side runs along x (kerb at y = c); "y": along y (kerb at x = c)
    c: float
    a: float
    b: float
    inward: float  # +1 or -1: the direction from the road into the block
    cuts: list

    def point(self, u, depth):
        """World (x, y) at ``u`` along the side and ``depth`` into the sidewalk."""
        if self.axis == "x":
            return (u, self.c + self.inward * depth)
        return (self.c + self.inward * depth, u)

    def rect(self, u0, u1, d0, d1):
        (x0, y0), (x1, y1) = self.point(u0, d0), self.point(u1, d1)
        return (min(x0, x1), min(y0, y1), max(x0, x1), max(y0, y1))


def generate(rng: np.random.Generator, params: DomainParams, randomization: str) -> Draft:
    g = params.geometry
    lane, ws = snap(g.lane_width), snap(g.sidewalk_width)
    kerb_h = round(g.kerb_height, 4)
    xs, W = _centres(rng, int(rng.integers(1, 3)), lane)
    ys, H = _centres(rng, int(rng.integers(1, 3)), lane)
    streets = [Street("y", x, 0.0, H) for x in xs] + [Street("x", y, 0.0, W) for y in ys]
    if rng.uniform() < 0.6:
        _truncate(rng, streets)
    roads = [s.rect(lane) for s in streets]
    blocks = _blocks(roads, W, H)
    crossings = _crossings(streets, lane, ws)
    sides = _sides(blocks, roads, crossings, W, H)
    mats, m = _materials(rng, params, randomization)
    prims: list[Primitive] = []
    walkable, regions = [], []
    for i, (bx0, by0, bx1, by1) in enumerate(blocks):
        prims.append(box(f"sidewalk{i}", bx0, bx1, by0, by1, 0.0, PLATE, m["sidewalk"],
                         collides=False, category="sidewalk"))
        mine = [s for s in sides if s.block == i]
        for s in mine:
            strip = s.rect(s.a, s.b, 0.0, ws)
            walkable.append(strip)
            regions.append((strip, i))
        prims += _buildings(rng, i, _interior(blocks[i], mine, ws), m)
    for s in sides:
        prims += _kerbs(s, kerb_h, m)
        prims += _fences(s, ws, W, H, m)
    for k, c in enumerate(crossings):
        walkable.append(c)
        prims.append(box(f"crossing{k}", *_xxyy(c), 0.0, PLATE, m["marking"], collides=False,
                         category="crossing"))
    for k, s in enumerate(streets):
        rect = s.rect(0.06)
        prims.append(box(f"centreline{k}", *_xxyy(rect), 0.0, PLATE / 2, m["marking"],
                         collides=False, category="marking"))
    prims += _furniture(rng, sides, ws, g.clutter_density, m)
    traffic = _lanes(rng, streets, lane, W, H)
    prims += _parked(rng, streets, traffic, lane, ws, xs, ys, m)
    agents = _cars(rng, traffic, g.cars, lane, W, H, m) + _pedestrians(rng, sides, ws, g.pedestrians, m)
    bounds = (0.0, 0.0, W, H)
    appearance = randomize.appearance(rng, randomization, "road", bounds, outdoor=True)
    return Draft(bounds, prims, mats, appearance, agents, walkable, regions, crossings)


def _xxyy(r):
    return r[0], r[2], r[1], r[3]


def _centres(rng, n, lane):
    edge0, edge1 = snap(rng.uniform(*EDGE)), snap(rng.uniform(*EDGE))
    out, x = [], snap(edge0 + lane)
    for i in range(n):
        out.append(x)
        if i < n - 1:
            x = snap(x + rng.uniform(*BLOCK))
    return out, snap(out[-1] + lane + edge1)


def _truncate(rng, streets):
    """Cut one street short at a crossing: a T-junction there."""
    choices = []
    for s in streets:
        cross = [o.centre for o in streets if o.axis != s.axis]
        for c in cross:
            choices.append((s, c))
    s, c = choices[int(rng.integers(len(choices)))]
    if rng.uniform() < 0.5:
        s.hi = c
    else:
        s.lo = c


def _inside(p, r):
    return r[0] <= p[0] <= r[2] and r[1] <= p[1] <= r[3]


def _blocks(roads, W, H):
    """Rectangles of the map not covered by road (cells between roadway edges, merged)."""
    cx = sorted({0.0, W} | {v for r in roads for v in (r[0], r[2]) if 0 < v < W})
    cy = sorted({0.0, H} | {v for r in roads for v in (r[1], r[3]) if 0 < v < H})
    nx, ny = len(cx) - 1, len(cy) - 1
    free = np.array([[not any(_inside(((cx[i] + cx[i + 1]) / 2, (cy[j] + cy[j + 1]) / 2), r)
                              for r in roads) for i in range(nx)] for j in range(ny)])
    label = -np.ones((ny, nx), int)
    out = []
    for j in range(ny):
        for i in range(nx):
            if not free[j, i] or label[j, i] >= 0:
                continue
            stack, cells = [(j, i)], []
            label[j, i] = len(out)
            while stack:
                a, b = stack.pop()
                cells.append((a, b))
                for da, db in ((1, 0), (-1, 0), (0, 1), (0, -1)):
                    p, q = a + da, b + db
                    if 0 <= p < ny and 0 <= q < nx and free[p, q] and label[p, q] < 0:
                        label[p, q] = len(out)
                        stack.append((p, q))
            js, is_ = zip(*cells)
            rect = (cx[min(is_)], cy[min(js)], cx[max(is_) + 1], cy[max(js) + 1])
            area = sum((cx[b + 1] - cx[b]) * (cy[a + 1] - cy[a]) for a, b in cells)
            if abs(area - (rect[2] - rect[0]) * (rect[3] - rect[1])) > 1e-6:
                raise RuntimeError("street layout produced a non-rectangular block")
            out.append(rect)
    return out


def _crossings(streets, lane, ws):
    """A crossing over every arm of every junction, continuing the sidewalks across it."""
    out = []
    for v in (s for s in streets if s.axis == "y"):
        for h in (s for s in streets if s.axis == "x"):
            X, Y = v.centre, h.centre
            if not (v.lo <= Y <= v.hi and h.lo <= X <= h.hi):
                continue
            if v.hi > Y + lane:
                out.append((X - lane, Y + lane, X + lane, snap(Y + lane + ws)))
            if v.lo < Y - lane:
                out.append((X - lane, snap(Y - lane - ws), X + lane, Y - lane))
            if h.hi > X + lane:
                out.append((X + lane, Y - lane, snap(X + lane + ws), Y + lane))
            if h.lo < X - lane:
                out.append((snap(X - lane - ws), Y - lane, X - lane, Y + lane))
    return out


def _sides(blocks, roads, crossings, W, H):
    out = []
    for i, (x0, y0, x1, y1) in enumerate(blocks):
        for axis, c, a, b, inward, probe in (
                ("x", y0, x0, x1, 1.0, -0.01), ("x", y1, x0, x1, -1.0, 0.01),
                ("y", x0, y0, y1, 1.0, -0.01), ("y", x1, y0, y1, -1.0, 0.01)):
            us = np.linspace(a, b, 9)[1:-1]
            pts = [(u, c + probe) if axis == "x" else (c + probe, u) for u in us]
            on_road = [any(_inside(p, r) for r in roads) for p in pts]
            if not any(on_road):
                continue
            if not all(on_road):
                raise RuntimeError("a block side faces a road only in part")
            cuts = []
            for cr in crossings:
                edge = (cr[1], cr[3]) if axis == "x" else (cr[0], cr[2])
                span = (cr[0], cr[2]) if axis == "x" else (cr[1], cr[3])
                if min(abs(edge[0] - c), abs(edge[1] - c)) < 1e-6 and span[0] < b and span[1] > a:
                    cuts.append((max(span[0], a), min(span[1], b)))
            out.append(Side(i, axis, c, a, b, inward, merge_intervals(cuts)))
    return out


def _interior(block, sides, ws):
    x0, y0, x1, y1 = block
    for s in sides:
        if s.axis == "x":
            if s.inward > 0:
                y0 = s.c + ws
            else:
                y1 = s.c - ws
        elif s.inward > 0:
            x0 = s.c + ws
        else:
            x1 = s.c - ws
    return (x0, y0, x1, y1)


def _buildings(rng, i, rect, m):
    x0, y0, x1, y1 = rect
    if x1 - x0 < 1.0 or y1 - y0 < 1.0:
        return []
    along_x = (x1 - x0) >= (y1 - y0)
    length = (x1 - x0) if along_x else (y1 - y0)
    k = int(np.clip(rng.integers(1, 5), 1, max(1, int(length // 6))))
    cuts = sorted(snap(v) for v in rng.uniform(0, length, k - 1))
    edges = [0.0] + [c for c in cuts if 3.0 < c < length - 3.0] + [length]
    out = []
    for n, (a, b) in enumerate(zip(edges[:-1], edges[1:])):
        if b - a < 1.0:
            continue
        h = snap(rng.uniform(6.0, 25.0))
        mat = m[f"facade{int(rng.integers(3))}"]
        if along_x:
            out.append(box(f"building{i}_{n}", x0 + a, x0 + b, y0, y1, 0.0, h, mat, category="building"))
        else:
            out.append(box(f"building{i}_{n}", x0, x1, y0 + a, y0 + b, 0.0, h, mat, category="building"))
    return out


def _kerbs(s: Side, height, m):
    out = []
    for k, (u0, u1) in enumerate(subtract([(s.a, s.b)], s.cuts)):
        r = s.rect(u0, u1, 0.0, KERB_WIDTH)
        out.append(box(f"kerb{s.block}_{s.axis}{s.c:g}_{k}", *_xxyy(r), 0.0, height, m["kerb"],
                       category="kerb"))
    return out


def _fences(s: Side, ws, W, H, m):
    """Close a sidewalk where it leaves the map."""
    out = []
    limit = W if s.axis == "x" else H
    for u, lo, hi in ((s.a, s.a, s.a + 0.1), (s.b, s.b - 0.1, s.b)):
        if abs(u) < 1e-6 or abs(u - limit) < 1e-6:
            r = s.rect(lo, hi, 0.0, ws)
            out.append(box(f"fence{s.block}_{s.axis}{s.c:g}_{u:g}", *_xxyy(r), 0.0, 1.0, m["kerb"],
                           category="fence"))
    return out


def _busy(s: Side, ws):
    """Intervals along a side kept free of furniture: crossings' landings and corners."""
    zones = [(a - 1.0, b + 1.0) for a, b in s.cuts]
    zones += [(s.a - 1.0, s.a + ws + 1.0), (s.b - ws - 1.0, s.b + 1.0)]
    return merge_intervals(zones)


def _furniture(rng, sides, ws, density, m):
    out: list[Primitive] = []
    for s in sides:
        free = subtract([(s.a, s.b)], _busy(s, ws))
        for u0, u1 in free:
            n = int(rng.poisson(density * (u1 - u0)))
            taken: list[tuple[float, float]] = []
            for _ in range(n):
                if len(out) >= MAX_FURNITURE:
                    return out
                kind = rng.choice(["pole", "tree", "bench", "bin"], p=[0.35, 0.2, 0.25, 0.2])
                half = {"pole": 0.1, "tree": 0.15, "bench": 0.9, "bin": 0.3}[kind]
                lo, hi = u0 + half + 0.1, u1 - half - 0.1
                if u1 - u0 < 2 * half + 0.2 or hi < lo:  # too short (hi < lo: float sums round)
                    continue
                u = snap(rng.uniform(lo, hi))
                if any(abs(u - t) < half + h2 + 0.8 for t, h2 in taken):
                    continue
                taken.append((u, half))
                name = f"f{len(out)}_"
                if kind == "pole":
                    x, y = s.point(u, KERB_WIDTH + 0.3)
                    out.append(cylinder(name + "pole", x, y, float(rng.uniform(0.05, 0.1)), 0.0,
                                        float(rng.uniform(3.0, 6.0)), m["pole"], "pole"))
                elif kind == "tree":
                    x, y = s.point(u, KERB_WIDTH + 0.45)
                    out.append(cylinder(name + "trunk", x, y, 0.15, 0.0, 2.6, m["trunk"], "tree"))
                    out.append(Primitive(name + "crown", "sphere", (x, y, 3.6), (1.3, 0, 0),
                                         m["leaf"], category="tree"))
                elif kind == "bench":
                    r = s.rect(u - 0.9, u + 0.9, ws - 0.55, ws - 0.05)
                    out.append(box(name + "bench", *_xxyy(r), 0.0, 0.45, m["bench"], category="bench"))
                else:
                    x, y = s.point(u, ws - 0.35)
                    out.append(cylinder(name + "bin", x, y, float(rng.uniform(0.25, 0.3)), 0.0,
                                        float(rng.uniform(0.9, 1.1)), m["bench"], "bin"))
    return out


def _lanes(rng, streets, lane, W, H):
    """Per street and direction: 'traffic' (moving cars, full-length streets only) or 'parking'."""
    out = []
    for s in streets:
        full = s.lo == 0.0 and s.hi == (W if s.axis == "x" else H)
        for direction in (1.0, -1.0):
            use = "traffic" if full and rng.uniform() < 0.6 else "parking"
            out.append((s, direction, use))
    return out


def _lane_offset(s: Street, direction: float, lane: float) -> float:
    """Right-hand traffic: the lane to the right of the centre line in the direction of travel."""
    if s.axis == "x":
        return -direction * lane / 2
    return direction * lane / 2


def _car_parts(rng, m, length, width) -> tuple[Primitive, ...]:
    paint = m[f"paint{int(rng.integers(3))}"]
    hl, hw = length / 2, width / 2
    return (box("body", -hl, hl, -hw, hw, 0.0, 0.85, paint, category="car"),
            box("cabin", -0.55 * hl, 0.35 * hl, -hw + 0.1, hw - 0.1, 0.85, 1.45, m["glass"],
                category="car"))


def _parked(rng, streets, traffic, lane, ws, xs, ys, m):
    out = []
    cars = 0
    for s, direction, use in traffic:
        if use != "parking" or rng.uniform() < 0.3:
            continue
        crosses = ys if s.axis == "y" else xs
        busy = merge_intervals([(c - lane - ws - 2.0, c + lane + ws + 2.0) for c in crosses]
                               + [(s.lo - 1, s.lo + 3.0), (s.hi - 3.0, s.hi + 1)])
        side = np.sign(_lane_offset(s, direction, lane))
        # Across the street: from 0.25 m off the road edge towards the centre line.
        edge = s.centre + side * (lane - 0.25)
        w0, w1 = sorted((snap(edge), snap(edge - side * 1.8)))
        for u0, u1 in subtract([(s.lo, s.hi)], busy):
            u = u0
            while cars < MAX_PARKED:
                length = snap(rng.uniform(4.2, 4.8))
                u = snap(u + rng.uniform(1.0, 6.0))
                if u + length > u1:
                    break
                if rng.uniform() < 0.5:
                    name = f"parked{cars}_"
                    cars += 1
                    paint = m[f"paint{int(rng.integers(3))}"]
                    a1, c0, c1 = snap(u + length), snap(u + 0.2 * length), snap(u + 0.75 * length)
                    for part, (p0, p1), (q0, q1), (z0, z1), mat in (
                            ("body", (u, a1), (w0, w1), (0.0, 0.85), paint),
                            ("cabin", (c0, c1), (w0 + 0.1, w1 - 0.1), (0.85, 1.45), m["glass"])):
                        if s.axis == "x":
                            out.append(box(name + part, p0, p1, q0, q1, z0, z1, mat, category="car"))
                        else:
                            out.append(box(name + part, q0, q1, p0, p1, z0, z1, mat, category="car"))
                u += length
    return out


def _cars(rng, traffic, count, lane, W, H, m):
    lanes = [(s, d) for s, d, use in traffic if use == "traffic"]
    out = []
    # One speed per lane, so that cars sharing a lane never drive through each other.
    speeds = [float(rng.uniform(3.0, 7.0)) for _ in lanes]
    for k in range(count if lanes else 0):
        s, d = lanes[k % len(lanes)]
        off = s.centre + _lane_offset(s, d, lane)
        lim = W if s.axis == "x" else H
        a, b = (-10.0, lim + 10.0) if d > 0 else (lim + 10.0, -10.0)
        path = ((a, off), (b, off)) if s.axis == "x" else ((off, a), (off, b))
        # Cars sharing a lane start half a lap apart.
        lap = lim + 20.0
        phase = (rng.uniform(0, 0.3) + 0.5 * (k // len(lanes))) * lap % lap
        out.append(Agent(name=f"car{k}", kind="car", path=path, speed=speeds[k % len(lanes)],
                         mode="wrap", phase=float(phase),
                         parts=_car_parts(rng, m, snap(rng.uniform(4.2, 4.8)), 1.8)))
    return out


def _pedestrians(rng, sides, ws, count, m):
    out = []
    usable = [s for s in sides if s.b - s.a > 6.0]
    for k in range(count if usable else 0):
        s = usable[int(rng.integers(len(usable)))]
        depth = (KERB_WIDTH + 0.6 + ws - 0.65) / 2
        a, b = s.a + 1.0, s.b - 1.0
        path = (s.point(a, depth), s.point(b, depth))
        r, h = float(rng.uniform(0.2, 0.25)), float(rng.uniform(1.6, 1.9))
        out.append(Agent(name=f"walker{k}", kind="pedestrian", path=path,
                         speed=float(rng.uniform(0.9, 1.5)), mode="pingpong",
                         phase=float(rng.uniform(0, 2 * (b - a))),
                         parts=(Primitive("body", "capsule", (0.0, 0.0, h / 2), (r, h / 2 - r, 0.0),
                                          m[f"paint{int(rng.integers(3))}"], category="pedestrian"),)))
    return out


def _materials(rng, params: DomainParams, randomization: str):
    pal = [np.asarray(c) for c in params.palette]
    spec = [("road", pal[0] * 0.55, 1.0, None), ("sidewalk", pal[1], 2.0, None),
            ("kerb", np.clip(pal[2] + 0.2, 0, 1), 4.0, "flat"),
            ("marking", np.clip(pal[3] * 0.3 + 0.7, 0, 1), 1.0, "flat"),
            ("facade0", pal[4], 0.5, None), ("facade1", pal[5], 0.5, None),
            ("facade2", pal[6], 0.5, None), ("paint0", pal[7], 1.0, "flat"),
            ("paint1", pal[8], 1.0, "flat"), ("paint2", pal[9], 1.0, "flat"),
            ("glass", pal[10] * 0.4, 1.0, "flat"), ("pole", pal[11] * 0.6, 1.0, "flat"),
            ("bench", pal[11], 2.0, None), ("trunk", pal[0] * 0.4 + 0.1, 1.0, "flat"),
            ("leaf", pal[2] * 0.5, 1.0, "flat")]
    mats = [randomize.material(rng, name, tuple(float(v) for v in c), randomization, rep, b)
            for name, c, rep, b in spec]
    return mats, {mm.name: mm.name for mm in mats}
