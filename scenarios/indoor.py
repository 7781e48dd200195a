"""Office floors from a seeded floor-plan generator.

Scale from Stanford 2D-3D-S office areas: corridors 1.5-2.5 m wide, rooms 3-6 m, doors
0.9-1.0 m, storey height 2.5-3.2 m. A floor of 10-40 m per side is cut into horizontal bands,
each a corridor with a row of rooms on either side; vertical corridors join the bands (T and
4-way junctions) or branch off into the outer rows and end there (dead ends), and corridors may
stop at an end room. Every room has a door onto a corridor; some rooms connect to their
neighbours. Walls are merged into long boxes so a 40 m floor stays within ~150 wall geoms.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from scenarios import randomize
from scenarios.draft import Draft
from scenarios.layout import Agent, Primitive
from scenarios.randomize import DomainParams
from scenarios.shapes import box, cylinder, overlaps, snap, walls, yaw_box

SIZE_RANGE = (10.0, 40.0)
ROOM_WIDTH = (3.0, 6.0)
MARGIN = 0.5  # grid margin outside the outer walls
GAP = 0.7  # free space kept between clutter items and walls: wider than the robot (0.42 m)
MAX_CLUTTER = 110


@dataclass
class Room:
    x0: float
    y0: float
    x1: float
    y1: float

    @property
    def rect(self):
        return (self.x0, self.y0, self.x1, self.y1)

    @property
    def area(self) -> float:
        return (self.x1 - self.x0) * (self.y1 - self.y0)


def generate(rng: np.random.Generator, params: DomainParams, randomization: str) -> Draft:
    g = params.geometry
    W, H = snap(rng.uniform(*SIZE_RANGE)), snap(rng.uniform(*SIZE_RANGE))
    wc = snap(g.corridor_width)
    dw = snap(g.door_width)
    t = float(rng.choice([0.1, 0.2]))
    height = snap(rng.uniform(2.5, 3.2))
    plan = _FloorPlan(rng, W, H, wc, dw, t)
    mats, pick = _materials(rng, params, randomization)
    prims = walls(plan.segments(), plan.doors, t, height, "wall")
    # Ceiling: visual only, so that the upper part of the image looks like an interior.
    prims.append(box("ceiling", -t, W + t, -t, H + t, height, height + 0.05, "ceiling",
                     collides=False, category="ceiling"))
    prims += _clutter(rng, plan, g.clutter_density, pick)
    agents = _walkers(rng, plan, g.pedestrians // 2, pick)
    bounds = (-MARGIN, -MARGIN, snap(W + MARGIN), snap(H + MARGIN))
    appearance = randomize.appearance(rng, randomization, "floor", bounds, outdoor=False)
    walkable = [(t / 2, t / 2, W - t / 2, H - t / 2)]
    return Draft(bounds, prims, mats, appearance, agents, walkable)


class _FloorPlan:
    def __init__(self, rng, W, H, wc, dw, t):
        self.rng, self.W, self.H, self.wc, self.dw, self.t = rng, W, H, wc, dw, t
        self.rooms: list[Room] = []
        self.doors: list[tuple[str, float, float, float]] = []
        self.corridors: list[tuple[float, float, float, float]] = []  # horizontal, x0 y0 x1 y1
        self.junctions: list[tuple[float, float, float, float]] = []
        self._build()

    # -- layout ------------------------------------------------------------------------------
    def _build(self):
        rng, W, H, wc = self.rng, self.W, self.H, self.wc
        n = max(1, int(round(H / 11.0)))
        groups, y = [], 0.0
        for i in range(n):
            top = H if i == n - 1 else snap((i + 1) * H / n)
            yc0 = snap(y + (top - y - wc) * rng.uniform(0.42, 0.58))
            groups.append((y, yc0, snap(yc0 + wc), top))
            y = top
        ends = []
        for _ in groups:
            xa = snap(rng.uniform(3.0, 5.0)) if W >= 16 and rng.uniform() < 0.35 else 0.0
            xb = snap(W - rng.uniform(3.0, 5.0)) if W >= 16 and rng.uniform() < 0.35 else W
            ends.append((xa, xb))
        lo = max(e[0] for e in ends) + 2.5
        hi = min(e[1] for e in ends) - 2.5 - wc
        verticals = self._vertical_positions(max(1, int(round(W / 14.0))), lo, hi)
        # Which vertical corridor crosses which room band: gaps between corridors need one link
        # at least (the floor must be connected); outer bands get branches that end there.
        n_bands = 2 * n
        pieces = {b: [] for b in range(n_bands)}  # band -> (x, stub end or None)
        for gap in range(n - 1):
            links = [v for v in verticals if rng.uniform() < 0.6] or [verticals[int(rng.integers(len(verticals)))]]
            for v in links:
                pieces[2 * gap + 1].append((v, None))
                pieces[2 * gap + 2].append((v, None))
        outer = [0, n_bands - 1]
        branched = False
        for b in outer:
            for v in verticals:
                if rng.uniform() < 0.4:
                    pieces[b].append((v, "stub" if rng.uniform() < 0.4 else None))
                    branched = True
        if n == 1 and not branched:
            pieces[int(rng.choice(outer))].append((verticals[0], None))
        for i, (y0, yc0, yc1, y1) in enumerate(groups):
            xa, xb = ends[i]
            self.corridors.append((xa, yc0, xb, yc1))
            for b, (ya, yb, side) in ((2 * i, (y0, yc0, "top")), (2 * i + 1, (yc1, y1, "bottom"))):
                self._band(b, ya, yb, side, xa, xb, sorted(pieces[b]))
            if xa > 0:
                self._end_room(Room(0.0, y0, xa, y1), xa, yc0, yc1)
            if xb < W:
                self._end_room(Room(xb, y0, W, y1), xb, yc0, yc1)

    def _vertical_positions(self, k, lo, hi):
        rng, wc = self.rng, self.wc
        if hi <= lo:
            return [snap((self.W - wc) / 2)]
        out = []
        for _ in range(50):
            if len(out) == k:
                break
            x = snap(rng.uniform(lo, hi))
            if all(abs(x - o) >= wc + 3.0 for o in out):
                out.append(x)
        return sorted(out)

    def _band(self, b, ya, yb, side, xa, xb, pieces):
        """Rooms of one band between its vertical corridor pieces; ``side`` faces the corridor."""
        rng, wc = self.rng, self.wc
        x = xa
        for v, stub in pieces:
            self._block(ya, yb, side, x, v)
            if stub and yb - ya > 4.0:
                # The branch stops part-way: a closet beyond the dead end, reached through it.
                if side == "top":  # corridor above: branch goes down from yb
                    ys = snap(ya + (yb - ya) * rng.uniform(0.35, 0.6))
                    room, door_y = Room(v, ya, v + wc, ys), ys
                else:
                    ys = snap(ya + (yb - ya) * rng.uniform(0.4, 0.65))
                    room, door_y = Room(v, ys, v + wc, yb), ys
                self.rooms.append(room)
                if rng.uniform() < 0.6:
                    self._door_in("x", door_y, v, v + wc)
                else:  # a closed dead end; the closet opens to a neighbouring room instead
                    self._door_in("y", v, room.y0, room.y1)
            self.junctions.append((v, ya, v + wc, yb))
            x = snap(v + wc)
        self._block(ya, yb, side, x, xb)

    def _block(self, ya, yb, side, x0, x1):
        rng = self.rng
        if x1 - x0 < 1.5:
            return
        xs, x = [x0], x0
        while x1 - x > 7.5:
            w = snap(rng.uniform(*ROOM_WIDTH))
            if x1 - (x + w) < ROOM_WIDTH[0]:
                w = snap((x1 - x) / 2)
            x = snap(x + w)
            xs.append(x)
        xs.append(x1)
        y_door = yb if side == "top" else ya
        for i in range(len(xs) - 1):
            room = Room(xs[i], ya, xs[i + 1], yb)
            self.rooms.append(room)
            self._door_in("x", y_door, room.x0, room.x1)
            if i > 0 and rng.uniform() < 0.25:
                self._door_in("y", xs[i], ya, yb)

    def _end_room(self, room, x, yc0, yc1):
        self.rooms.append(room)
        c = snap((yc0 + yc1) / 2 - self.dw / 2)
        self._door("y", x, c, snap(c + self.dw))

    def _door_in(self, axis, c, lo, hi):
        """A door somewhere along the wall segment [lo, hi], clear of the corners."""
        m = self.t / 2 + 0.3
        span = hi - lo - 2 * m - self.dw
        start = lo + m + (self.rng.uniform(0, span) if span > 0 else (hi - lo - self.dw) / 2 - m)
        d0 = snap(start)
        self._door(axis, c, d0, snap(d0 + self.dw))

    def _door(self, axis, c, lo, hi):
        self.doors.append((axis, c, lo, hi))

    def segments(self):
        segs = []
        for r in self.rooms:
            segs += [("x", r.y0, r.x0, r.x1), ("x", r.y1, r.x0, r.x1),
                     ("y", r.x0, r.y0, r.y1), ("y", r.x1, r.y0, r.y1)]
        W, H = self.W, self.H
        segs += [("x", 0.0, 0.0, W), ("x", H, 0.0, W), ("y", 0.0, 0.0, H), ("y", W, 0.0, H)]
        return segs

    def keepouts(self, depth=1.0):
        """Rectangles in front of and behind each door that clutter must leave free."""
        out = []
        for axis, c, lo, hi in self.doors:
            if axis == "x":
                out.append((lo - 0.2, c - depth, hi + 0.2, c + depth))
            else:
                out.append((c - depth, lo - 0.2, c + depth, hi + 0.2))
        return out


def _materials(rng, params: DomainParams, randomization: str):
    pal = params.palette
    names = ["floor", "wall", "ceiling", "desk", "chair", "shelf", "carton", "pillar", "pot",
             "leaf", "person"]
    mats = []
    for i, name in enumerate(names):
        builtin = "flat" if name in ("leaf", "person", "ceiling") else None
        rep = 1.0 if name == "floor" else 2.0
        mats.append(randomize.material(rng, name, pal[i % len(pal)], randomization, rep, builtin))
    return mats, {m.name: m.name for m in mats}


def _clutter(rng, plan: _FloorPlan, density: float, mat) -> list[Primitive]:
    keep = plan.keepouts()
    placed: list[tuple] = []
    out: list[Primitive] = []
    t = plan.t
    rooms = list(plan.rooms)
    rng.shuffle(rooms)
    for r in rooms:
        inner = (r.x0 + t / 2, r.y0 + t / 2, r.x1 - t / 2, r.y1 - t / 2)
        count = min(int(rng.poisson(density * r.area)), 6)
        for _ in range(count):
            if len(out) >= MAX_CLUTTER:
                return out
            out += _place_item(rng, inner, keep, placed, mat, f"c{len(out)}_")
    # Corridors: small items on the lower side only, leaving the upper side for walkers.
    for k, (x0, y0, x1, y1) in enumerate(plan.corridors):
        if y1 - y0 < 2.0:
            continue
        for _ in range(int(rng.poisson(density * (x1 - x0)))):
            if len(out) >= MAX_CLUTTER:
                return out
            w, d = snap(rng.uniform(0.3, 0.6)), snap(rng.uniform(0.3, 0.45))
            x = snap(rng.uniform(x0 + t / 2, x1 - t / 2 - w))
            fp = (x, y0 + t / 2, snap(x + w), snap(y0 + t / 2 + d))
            if any(overlaps(fp, j, 1.0) for j in plan.junctions) or any(
                    overlaps(fp, z) for z in keep) or any(overlaps(fp, p, GAP) for p in placed):
                continue
            placed.append(fp)
            name = f"c{len(out)}_"
            if rng.uniform() < 0.5:
                out.append(box(name + "box", fp[0], fp[2], fp[1], fp[3], 0.0,
                               snap(rng.uniform(0.4, 1.0)), mat["carton"], category="clutter"))
            else:
                out += _plant(name, (fp[0] + fp[2]) / 2, (fp[1] + fp[3]) / 2,
                              min(w, d) / 2, mat)
    return out


def _plant(name, x, y, r, mat):
    return [cylinder(name + "pot", x, y, r, 0.0, 0.45, mat["pot"], "clutter"),
            Primitive(name + "leaves", "sphere", (x, y, 0.45 + 0.35), (0.35, 0, 0), mat["leaf"],
                      category="clutter")]


def _place_item(rng, inner, keep, placed, mat, name) -> list[Primitive]:
    """One furniture item in a room: against a wall or free-standing, GAP away from others."""
    ix0, iy0, ix1, iy1 = inner
    kind = rng.choice(["desk", "shelf", "carton", "pillar", "plant"], p=[0.4, 0.2, 0.2, 0.08, 0.12])
    if kind == "desk":
        w, d = float(rng.choice([1.2, 1.4, 1.6])), float(rng.choice([0.6, 0.7, 0.8]))
    elif kind == "shelf":
        w, d = snap(rng.uniform(0.8, 1.8)), snap(rng.uniform(0.35, 0.45))
    elif kind == "carton":
        w = d = snap(rng.uniform(0.3, 0.6))
    elif kind == "pillar":
        w = d = 2 * snap(rng.uniform(0.2, 0.3))
    else:
        w = d = 0.5
    if rng.uniform() < 0.5:
        w, d = d, w
    against = kind in ("shelf", "desk") or (kind != "pillar" and rng.uniform() < 0.5)
    for _ in range(12):
        if against:
            side = int(rng.integers(4))
            if side in (0, 1):  # along a wall at y = iy0 or iy1
                x = snap(rng.uniform(ix0, max(ix1 - w, ix0)))
                y = iy0 if side == 0 else snap(iy1 - d)
            else:
                y = snap(rng.uniform(iy0, max(iy1 - d, iy0)))
                x = ix0 if side == 2 else snap(ix1 - w)
            fp = (x, y, snap(x + w), snap(y + d))
            if fp[0] < ix0 - 1e-6 or fp[2] > ix1 + 1e-6 or fp[1] < iy0 - 1e-6 or fp[3] > iy1 + 1e-6:
                continue
        else:
            if ix1 - ix0 < w + 2 * GAP or iy1 - iy0 < d + 2 * GAP:
                return []
            x = snap(rng.uniform(ix0 + GAP, ix1 - GAP - w))
            y = snap(rng.uniform(iy0 + GAP, iy1 - GAP - d))
            fp = (x, y, snap(x + w), snap(y + d))
        if any(overlaps(fp, z) for z in keep) or any(overlaps(fp, p, GAP) for p in placed):
            continue
        placed.append(fp)
        return _item(rng, kind, fp, mat, name)
    return []


def _item(rng, kind, fp, mat, name) -> list[Primitive]:
    x0, y0, x1, y1 = fp
    cx, cy = (x0 + x1) / 2, (y0 + y1) / 2
    if kind == "desk":
        top = snap(rng.uniform(0.7, 0.75))
        out = [box(name + "top", x0, x1, y0, y1, top - 0.03, top, mat["desk"], category="furniture")]
        # Side panels along the short dimension; the floor under the top stays free.
        if x1 - x0 >= y1 - y0:
            out += [box(name + "panel_a", x0, x0 + 0.05, y0, y1, 0.0, top - 0.03, mat["desk"], category="furniture"),
                    box(name + "panel_b", x1 - 0.05, x1, y0, y1, 0.0, top - 0.03, mat["desk"], category="furniture")]
        else:
            out += [box(name + "panel_a", x0, x1, y0, y0 + 0.05, 0.0, top - 0.03, mat["desk"], category="furniture"),
                    box(name + "panel_b", x0, x1, y1 - 0.05, y1, 0.0, top - 0.03, mat["desk"], category="furniture")]
        if rng.uniform() < 0.7:  # a chair beside the desk, turned anyhow
            yaw = float(rng.uniform(-np.pi, np.pi))
            out.append(yaw_box(name + "chair", cx, cy, 0.22, 0.22, 0.0, 0.46, yaw, mat["chair"], "furniture"))
        return out
    if kind == "shelf":
        return [box(name + "shelf", x0, x1, y0, y1, 0.0, snap(rng.uniform(1.6, 2.1)), mat["shelf"],
                    category="furniture")]
    if kind == "carton":
        h = snap(rng.uniform(0.3, 0.6))
        out = [box(name + "carton", x0, x1, y0, y1, 0.0, h, mat["carton"], category="clutter")]
        if rng.uniform() < 0.3:
            out.append(box(name + "carton2", x0 + 0.05, x1 - 0.05, y0 + 0.05, y1 - 0.05, h,
                           snap(h + rng.uniform(0.2, 0.4)), mat["carton"], category="clutter"))
        return out
    if kind == "pillar":
        return [cylinder(name + "pillar", cx, cy, (x1 - x0) / 2, 0.0, 3.2, mat["pillar"], "pillar")]
    return _plant(name, cx, cy, 0.2, mat)


def _walkers(rng, plan: _FloorPlan, count: int, mat) -> list[Agent]:
    out = []
    corridors = [c for c in plan.corridors if c[2] - c[0] > 4.0]
    for k in range(count if corridors else 0):
        x0, y0, x1, y1 = corridors[int(rng.integers(len(corridors)))]
        y = (y0 + y1) / 2 + (y1 - y0) / 4
        path = ((x0 + 0.6, y), (x1 - 0.6, y))
        out.append(Agent(name=f"walker{k}", kind="pedestrian", path=path,
                         speed=float(rng.uniform(0.8, 1.4)), mode="pingpong",
                         phase=float(rng.uniform(0, 2 * (x1 - x0 - 1.2))),
                         parts=_person(rng, mat["person"])))
    return out


def _person(rng, material) -> tuple[Primitive, ...]:
    r = float(rng.uniform(0.2, 0.25))
    h = float(rng.uniform(1.6, 1.9))
    return (Primitive("body", "capsule", (0.0, 0.0, h / 2), (r, h / 2 - r, 0.0), material,
                      category="pedestrian"),)
