"""Scene generation, compilation and rendering figures: `python -m bench.scenes [--scenes N]`.

Prints, per kind, the median generation time, compile time (arena + Jackal), their sum's worst
case (all three from ``sim.pipelines.scene_tools.stats``, the figures of `stepnav scenes stats`),
and the median render time of one 96x96 frame from the robot's camera along its path.
"""

from __future__ import annotations

import argparse
import os
import platform
import statistics
import time

os.environ.setdefault("MUJOCO_GL", "egl")

import mujoco  # noqa: E402
import numpy as np  # noqa: E402

from sim import randomize, scene  # noqa: E402
from sim.camera import Camera  # noqa: E402
from sim.pipelines.scene_tools import stats  # noqa: E402


def render_times(layout, w, frames: int) -> list[float]:
    """Seconds per 96x96 render of the robot's camera at ``frames`` points along the path."""
    cam = Camera(w.model, w.name("front"), w.camera)
    try:
        randomize.apply_render_flags(cam.scene, layout)
        driver = scene.AgentDriver(w, layout)
        qadr = w.model.jnt_qposadr[w.model.body(w.root_body).jntadr[0]]
        cam.render(w.data)  # first frame uploads textures
        out = []
        for k in range(frames):
            p = layout.path[min(k * len(layout.path) // frames, len(layout.path) - 1)]
            w.data.qpos[qadr:qadr + 2] = p
            driver.update(0.25 * k)
            mujoco.mj_kinematics(w.model, w.data)
            mujoco.mj_camlight(w.model, w.data)
            t = time.perf_counter()
            cam.render(w.data)
            out.append(time.perf_counter() - t)
        return out
    finally:
        cam.close()


def bench(kind: str, scenes: int, frames: int) -> dict:
    render: list[float] = []
    s = stats(kind, range(scenes),
              each=lambda layout, w: render.extend(render_times(layout, w, frames)))
    return {"kind": kind, "scenes": s["scenes"], "gen_ms": s["generate_ms_median"],
            "compile_ms": s["compile_ms_median"], "worst_total_ms": s["total_ms_max"],
            "render_ms": 1000 * statistics.median(render), "geoms": s["geoms_median"]}


def main() -> None:
    ap = argparse.ArgumentParser(prog="python -m bench.scenes",
                                 description=__doc__.split("\n")[0])
    ap.add_argument("--scenes", type=int, default=20)
    ap.add_argument("--frames", type=int, default=20)
    args = ap.parse_args()
    if args.scenes < 1 or args.frames < 1:
        ap.error("--scenes and --frames must be at least 1")
    print(f"# {platform.node()} {platform.processor() or platform.machine()}, mujoco "
          f"{mujoco.__version__}, MUJOCO_GL={os.environ['MUJOCO_GL']}, numpy {np.__version__}")
    print("| kind | scenes | generate ms (median) | compile ms (median) | worst generate+compile ms "
          "| render ms/frame 96x96 (median) | geoms (median) |")
    print("|---|---|---|---|---|---|---|")
    for kind in ("indoor", "urban"):
        r = bench(kind, args.scenes, args.frames)
        print(f"| {kind} | {r['scenes']} | {r['gen_ms']:.1f} | {r['compile_ms']:.1f} | "
              f"{r['worst_total_ms']:.0f} | {r['render_ms']:.2f} | {r['geoms']:.0f} |")


if __name__ == "__main__":
    main()
