"""What an episode's collision struck, and with which part of the base, from the names of the
two geoms in contact (``episodes.jsonl``'s ``contacts``).

The names are the scene generators' (``scenarios/``): walls, buildings, kerbs and fences are
``wall12``, ``building3_1``, ``kerb2_x4.5_0``, ``fence1_y3_2``; clutter and street furniture
``c40_panel_a``, ``f7_pole``; parked cars ``parked2_body``; the moving agents' geoms are
``walker1/body`` and ``car0/body`` (``sim.scene`` names them ``<agent>/<part>``). Reading the
names keeps the breakdown computable from rows already written, without generating each scene
again.
"""

from __future__ import annotations

import re

from sim.world import ROBOT_PREFIX as ROBOT

STRUCK = (("walker", re.compile(r"walker\d+/")),
          ("car", re.compile(r"(car\d+/|parked\d+_)")),
          ("structure", re.compile(r"(wall|building|kerb|fence)\d")),
          ("object", re.compile(r"[cf]\d+_")))
CLASSES = tuple(name for name, _ in STRUCK) + ("unknown",)
# of the base: a front or rear corner of the hull, the chassis between them, or elsewhere
PARTS = ("front", "rear", "chassis", "elsewhere")


def struck(geom: str) -> str:
    """The class of what the base struck: one of ``CLASSES``."""
    for name, pattern in STRUCK:
        if pattern.match(geom):
            return name
    return CLASSES[-1]


def part(geom: str) -> str:
    """Which part of the base touched: one of ``PARTS``."""
    local = geom[len(ROBOT):] if geom.startswith(ROBOT) else ""
    for name in PARTS[:3]:
        if local.startswith(name):
            return name
    return PARTS[-1]


def classify(contact) -> tuple[str, str]:
    """(what was struck, which part of the base) for one contact pair, in either order."""
    if not isinstance(contact, (list, tuple)) or len(contact) != 2 \
            or not all(isinstance(g, str) for g in contact):
        raise ValueError(f"contact must be a pair of geom names, got {contact!r}")
    a, b = contact
    robot, other = (a, b) if a.startswith(ROBOT) else (b, a)
    if not robot.startswith(ROBOT) or other.startswith(ROBOT):
        raise ValueError(f"contact must pair one geom of the base ({ROBOT}...) with one of the "
                         f"scene, got {contact!r}")
    return struck(other), part(robot)
