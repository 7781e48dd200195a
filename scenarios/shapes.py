"""Small constructors shared by the generators: snapping, boxes from bounds, wall merging."""

from __future__ import annotations

from collections import defaultdict

import numpy as np

from scenarios.layout import Primitive
from scenarios.occupancy import RESOLUTION

SNAP = RESOLUTION  # faces on the occupancy lattice make the grid exact for axis-aligned geometry


def snap(v: float) -> float:
    return round(round(float(v) / SNAP) * SNAP, 6)


def box(name: str, x0: float, x1: float, y0: float, y1: float, z0: float, z1: float,
        material: str, collides: bool = True, category: str = "") -> Primitive:
    return Primitive(name, "box", (round((x0 + x1) / 2, 6), round((y0 + y1) / 2, 6),
                                   round((z0 + z1) / 2, 6)),
                     (round((x1 - x0) / 2, 6), round((y1 - y0) / 2, 6), round((z1 - z0) / 2, 6)),
                     material, 0.0, collides, category)


def cylinder(name: str, x: float, y: float, radius: float, z0: float, z1: float, material: str,
             category: str = "", collides: bool = True) -> Primitive:
    return Primitive(name, "cylinder", (x, y, (z0 + z1) / 2), (radius, (z1 - z0) / 2, 0.0),
                     material, 0.0, collides, category)


def overlaps(a, b, gap: float = 0.0) -> bool:
    """Rectangles (x0, y0, x1, y1) closer than ``gap``."""
    return a[0] < b[2] + gap and b[0] < a[2] + gap and a[1] < b[3] + gap and b[1] < a[3] + gap


def merge_intervals(intervals):
    out = []
    for lo, hi in sorted(intervals):
        if out and lo <= out[-1][1] + 1e-9:
            out[-1][1] = max(out[-1][1], hi)
        else:
            out.append([lo, hi])
    return out


def subtract(intervals, gaps):
    out = []
    for lo, hi in intervals:
        pieces = [(lo, hi)]
        for g0, g1 in gaps:
            nxt = []
            for a, b in pieces:
                if g1 <= a or g0 >= b:
                    nxt.append((a, b))
                    continue
                if g0 > a:
                    nxt.append((a, g0))
                if g1 < b:
                    nxt.append((g1, b))
            pieces = nxt
        out.extend(p for p in pieces if p[1] - p[0] > 1e-6)
    return out


def walls(segments, doors, thickness: float, height: float, material: str,
          prefix: str = "wall") -> list[Primitive]:
    """Merge collinear wall segments into long boxes and cut the door gaps out of them.

    ``segments`` and ``doors``: (axis, coordinate, lo, hi) with axis "x" for a wall along x at
    y = coordinate and "y" for one along y at x = coordinate. Each merged wall is extended by
    half its thickness at both ends so that corners and T-joints close.
    """
    lines: dict = defaultdict(list)
    gaps: dict = defaultdict(list)
    for axis, c, lo, hi in segments:
        lines[(axis, round(c, 6))].append((lo, hi))
    for axis, c, lo, hi in doors:
        gaps[(axis, round(c, 6))].append((lo, hi))
    half = thickness / 2
    out = []
    for key in sorted(lines):
        axis, c = key
        merged = [(lo - half, hi + half) for lo, hi in merge_intervals(lines[key])]
        for lo, hi in subtract(merged, gaps.get(key, [])):
            name = f"{prefix}{len(out)}"
            if axis == "x":
                out.append(box(name, lo, hi, c - half, c + half, 0.0, height, material,
                               category="wall"))
            else:
                out.append(box(name, c - half, c + half, lo, hi, 0.0, height, material,
                               category="wall"))
    return out


def yaw_box(name, x, y, hx, hy, z0, z1, yaw, material, category="") -> Primitive:
    return Primitive(name, "box", (x, y, (z0 + z1) / 2), (hx, hy, (z1 - z0) / 2), material,
                     float(np.angle(np.exp(1j * yaw))), True, category)
