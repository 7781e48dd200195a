"""Scene generation, compilation and rendering figures: `python bench/scenes.py [--scenes N]`.

Prints, per kind, the median generation time, compile time (arena + Jackal), their sum's worst
case, and the median render time of one 96x96 frame from the robot's camera along its path.
"""

from __future__ import annotations

import argparse
import os
import platform
import statistics
import sys
import time
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import mujoco  # noqa: E402
import numpy as np  # noqa: E402

import scenarios  # noqa: E402
from sim import scene  # noqa: E402
from sim.camera import Camera, CameraConfig  # noqa: E402


def bench(kind: str, scenes: int, frames: int) -> dict:
    gen, comp, render, geoms = [], [], [], []
    for seed in range(scenes):
        t0 = time.perf_counter()
        layout = scenarios.generate(kind, seed)
        t1 = time.perf_counter()
        w = scene.world(layout)
        t2 = time.perf_counter()
        gen.append(t1 - t0)
        comp.append(t2 - t1)
        geoms.append(w.model.ngeom)
        cam = Camera(w.model, w.name("front"), scene.camera_config(layout, CameraConfig()))
        scene.apply_render_flags(cam.scene, layout)
        driver = scene.AgentDriver(w, layout)
        qadr = w.model.jnt_qposadr[w.model.body(w.root_body).jntadr[0]]
        cam.render(w.data)  # first frame uploads textures
        for k in range(frames):
            p = layout.path[min(k * len(layout.path) // frames, len(layout.path) - 1)]
            w.data.qpos[qadr:qadr + 2] = p
            driver.update(0.25 * k)
            mujoco.mj_kinematics(w.model, w.data)
            mujoco.mj_camlight(w.model, w.data)
            t = time.perf_counter()
            cam.render(w.data)
            render.append(time.perf_counter() - t)
        cam.close()
    ms = lambda v: 1000 * statistics.median(v)  # noqa: E731
    return {"kind": kind, "scenes": scenes, "gen_ms": ms(gen), "compile_ms": ms(comp),
            "worst_total_ms": 1000 * max(a + b for a, b in zip(gen, comp)),
            "render_ms": ms(render), "geoms": statistics.median(geoms)}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--scenes", type=int, default=20)
    ap.add_argument("--frames", type=int, default=20)
    args = ap.parse_args()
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
