"""`stepnav scenes preview` and `stepnav scenes stats`: a top-down picture and generation figures."""

from __future__ import annotations

import os
import statistics
import struct
import tempfile
import time
import zlib
from pathlib import Path
from typing import TYPE_CHECKING, Callable

import numpy as np

import scenarios
from scenarios.layout import SceneLayout

if TYPE_CHECKING:
    from sim.world import World

_FREE, _INFLATED, _OCCUPIED, _OFFLIMITS = (235, 235, 235), (200, 205, 215), (40, 40, 45), (120, 125, 135)


def top_down(layout: SceneLayout, max_side: int = 720) -> np.ndarray:
    """The map: occupancy (dark), inflation (blue-grey), off the walkable set (slate), free
    (light); path (blue), route subgoals (orange), agents' paths (violet) and positions at t = 0,
    start (green) and goal (red). North up."""
    g = layout.grid
    ny, nx = g.shape
    step = max(1, int(np.ceil(max(ny, nx) / max_side)))
    occ = g.occupied[::step, ::step]
    trav = g.traversable[::step, ::step]
    img = np.empty(occ.shape + (3,), np.uint8)
    img[:] = _OFFLIMITS if layout.walkable else _INFLATED
    if layout.walkable:
        from scenarios.occupancy import rect_mask

        walk = rect_mask(layout.walkable, g.origin, g.resolution, g.shape)[::step, ::step]
        img[walk] = _INFLATED
    img[trav] = _FREE
    img[occ] = _OCCUPIED
    scale = 1.0 / (g.resolution * step)

    def px(xy):
        xy = np.atleast_2d(np.asarray(xy, float))
        return np.column_stack([(xy[:, 0] - g.origin[0]) * scale, (xy[:, 1] - g.origin[1]) * scale])

    for a in layout.agents:
        _polyline(img, px(a.path), (150, 90, 200))
    _polyline(img, px(layout.path), (30, 90, 230), width=2)
    for p in layout.route[:-1]:
        _disc(img, px((p.x, p.y))[0], 4, (250, 150, 20))
    for a in layout.agents:
        p = a.pose_at(0.0)
        _disc(img, px((p.x, p.y))[0], 5 if a.kind == "car" else 3, (120, 40, 170))
    s, goal = layout.start, layout.goal
    _disc(img, px((s.x, s.y))[0], 6, (20, 170, 60))
    _polyline(img, px([(s.x, s.y), (s.x + 1.2 * np.cos(s.yaw), s.y + 1.2 * np.sin(s.yaw))]),
              (20, 120, 40), width=2)
    _disc(img, px((goal.x, goal.y))[0], 6, (220, 40, 40))
    return img[::-1]  # row 0 at the top = north


def _disc(img, c, r, colour):
    h, w = img.shape[:2]
    y, x = np.ogrid[:h, :w]
    img[(x - c[0]) ** 2 + (y - c[1]) ** 2 <= r * r] = colour


def _polyline(img, pts, colour, width=1):
    h, w = img.shape[:2]
    for a, b in zip(pts[:-1], pts[1:]):
        n = int(np.ceil(np.abs(b - a).max())) + 1
        s = np.linspace(0, 1, n)[:, None]
        q = np.rint(a + s * (b - a)).astype(int)
        for dy in range(-(width // 2), width - width // 2):
            for dx in range(-(width // 2), width - width // 2):
                x, y = q[:, 0] + dx, q[:, 1] + dy
                ok = (x >= 0) & (x < w) & (y >= 0) & (y < h)
                img[y[ok], x[ok]] = colour


def first_view(layout: SceneLayout, size: int = 256) -> np.ndarray:
    """The robot's camera at the start pose (``size`` pixels square, the layout's sensor model)."""
    import dataclasses

    from sim import randomize, scene
    from sim.camera import Camera, CameraConfig

    config = dataclasses.replace(CameraConfig(), width=size, height=size)
    w = scene.world(layout, config)
    cam = Camera(w.model, w.name("front"), w.camera)
    try:
        randomize.apply_render_flags(cam.scene, layout)
        rgb = cam.render(w.data)["rgb"]
    finally:
        cam.close()
    return randomize.degrade(rgb, layout, np.random.default_rng(layout.seed))


def preview(kind: str, seed: int, out: Path, randomization: str = "basic") -> dict:
    layout = scenarios.generate(kind, seed, randomization)
    top = top_down(layout)
    view = first_view(layout, size=min(max(top.shape[0], 128), 512))
    h = max(top.shape[0], view.shape[0])
    canvas = np.full((h, top.shape[1] + 8 + view.shape[1], 3), 255, np.uint8)
    canvas[:top.shape[0], :top.shape[1]] = top
    canvas[:view.shape[0], top.shape[1] + 8:] = view
    write_png(Path(out), canvas)
    return {"kind": kind, "seed": seed, "out": str(out), "path_length_m": layout.shortest_path_length,
            "geoms": layout.geom_count, "agents": len(layout.agents)}


def write_png(path: Path, rgb: np.ndarray) -> None:
    """An 8-bit RGB PNG, written to a temporary name in the same folder and renamed."""
    rgb = np.ascontiguousarray(rgb, np.uint8)
    h, w, _ = rgb.shape
    raw = b"".join(b"\x00" + rgb[i].tobytes() for i in range(h))

    def chunk(tag, data):
        return struct.pack(">I", len(data)) + tag + data + struct.pack(">I", zlib.crc32(tag + data))

    png = (b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", struct.pack(">IIBBBBB", w, h, 8, 2, 0, 0, 0))
           + chunk(b"IDAT", zlib.compress(raw, 6)) + chunk(b"IEND", b""))
    path = Path(path)
    if not path.parent.is_dir():
        raise FileNotFoundError(f"out folder {str(path.parent)!r} does not exist")
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(png)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def stats(kind: str, seeds, randomization: str = "basic",
          each: Callable[[SceneLayout, World], None] | None = None) -> dict:
    """Generation and compile time and feasibility figures over ``seeds``. ``each(layout,
    world)``, if given, is called on every compiled scene outside the timed part (bench.scenes
    times its rendering there)."""
    from sim import scene

    gen, comp, rows = [], [], []
    for seed in seeds:
        t0 = time.perf_counter()
        layout = scenarios.generate(kind, seed, randomization)
        t1 = time.perf_counter()
        w = scene.world(layout)
        t2 = time.perf_counter()
        gen.append(t1 - t0)
        comp.append(t2 - t1)
        rows.append(feasibility(layout) | {"geoms": int(w.model.ngeom)})
        if each is not None:
            each(layout, w)
    if not rows:
        raise ValueError("stats needs at least one seed")
    n = len(rows)
    straight = [r["straight_m"] for r in rows]
    length = [r["path_m"] for r in rows]
    return {
        "kind": kind, "randomization": randomization, "scenes": n,
        "generate_ms_median": 1000 * statistics.median(gen),
        "compile_ms_median": 1000 * statistics.median(comp),
        "total_ms_max": 1000 * max(a + b for a, b in zip(gen, comp)),
        "feasible": sum(r["feasible"] for r in rows),
        "path_m_median": statistics.median(length), "straight_m_median": statistics.median(straight),
        "detour_ratio_median": statistics.median(r["path_m"] / r["straight_m"] for r in rows),
        "geoms_median": statistics.median(r["geoms"] for r in rows),
        "agents_median": statistics.median(r["agents"] for r in rows),
    }


def feasibility(layout: SceneLayout) -> dict:
    """Independent check of an episode: start and goal traversable and free, connected in the
    fine traversability map (8-connected labelling), straight-line distance above the minimum."""
    from scipy import ndimage

    g = layout.grid
    s = np.array([layout.start.x, layout.start.y])
    goal = np.array([layout.goal.x, layout.goal.y])
    labels, _ = ndimage.label(g.traversable, structure=np.ones((3, 3)))
    (sy, sx), (gy, gx) = g.cell_of(s), g.cell_of(goal)
    connected = bool(labels[sy, sx] > 0 and labels[sy, sx] == labels[gy, gx])
    free = bool(not g.is_occupied(s) and not g.is_occupied(goal)
                and g.is_traversable(s) and g.is_traversable(goal))
    straight = float(np.linalg.norm(goal - s))
    ok = connected and free and straight >= scenarios.EPISODES[layout.kind].min_goal_distance
    return {"feasible": ok, "connected": connected, "free": free, "straight_m": straight,
            "path_m": layout.shortest_path_length, "agents": len(layout.agents)}
