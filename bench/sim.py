"""Simulator throughput: physics steps/s, 96x96 renders/s and closed-loop control steps/s.

Each figure is the median of --repeats runs. Usage: python bench/sim.py [--repeats 5] [--json]
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import sys
import time
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")
# This file's folder would shadow the `sim` package: put the repository root there instead.
sys.path[0] = str(Path(__file__).resolve().parents[1])

import mujoco  # noqa: E402
import numpy as np  # noqa: E402

from bench._machine import describe  # noqa: E402
from sim.base import SimBase  # noqa: E402


def physics_steps_per_s(base: SimBase, n: int = 5000) -> float:
    m, d = base.world.model, base.world.data
    base.reset()
    base.command(1.0, 0.5)
    t = time.perf_counter()
    mujoco.mj_step(m, d, nstep=n)
    return n / (time.perf_counter() - t)


def renders_per_s(base: SimBase, n: int = 300) -> float:
    base.reset()
    t = time.perf_counter()
    for _ in range(n):
        base.camera.render(base.world.data)
    return n / (time.perf_counter() - t)


def control_steps_per_s(base: SimBase, seconds: float = 10.0) -> float:
    """50 Hz command + 10 physics steps + contact check + observe, camera at 4 Hz."""
    base.reset()
    n = int(seconds / base.control_period)
    t = time.perf_counter()
    for i in range(n):
        base.command(0.8, 0.3 * np.sin(0.05 * i))
        base.step()
        base.observe()
    return n / (time.perf_counter() - t)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--json", action="store_true", help="print one JSON object last")
    args = parser.parse_args()
    if args.repeats < 1:
        parser.error("--repeats must be at least 1")
    base = SimBase()
    rows = {}
    for name, fn in (("physics_steps_per_s", physics_steps_per_s),
                     ("renders_per_s_96x96", renders_per_s),
                     ("control_steps_per_s", control_steps_per_s)):
        fn(base)  # warm-up
        rows[name] = statistics.median(fn(base) for _ in range(args.repeats))
    rows["real_time_factor"] = rows["control_steps_per_s"] * base.control_period
    base.close()
    machine = describe()
    print(f"machine: {machine}; MUJOCO_GL={os.environ['MUJOCO_GL']}; scene: robots/jackal/scene.xml")
    for name, value in rows.items():
        print(f"{name:>22}: {value:12,.1f}")
    if args.json:
        print(json.dumps({"rows": rows, "machine": machine}))


if __name__ == "__main__":
    main()
