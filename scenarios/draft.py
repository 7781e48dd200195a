"""What a generator hands back before the ground truth is computed."""

from __future__ import annotations

from dataclasses import dataclass, field

from scenarios.layout import Agent, Appearance, Material, Primitive


@dataclass
class Draft:
    bounds: tuple[float, float, float, float]  # occupancy grid extent, x0, y0, x1, y1
    primitives: list[Primitive]
    materials: list[Material]
    appearance: Appearance
    agents: list[Agent] = field(default_factory=list)
    walkable: list[tuple[float, float, float, float]] | None = None
    # (rect, label) pairs: start and goal must lie in different labels (city blocks)
    regions: list[tuple[tuple[float, float, float, float], int]] | None = None
    crossings: list[tuple[float, float, float, float]] = field(default_factory=list)
