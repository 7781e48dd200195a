"""Simulator throughput: physics steps/s, 96x96 renders/s and closed-loop control steps/s;
with ``--closed-loop METHODS``, closed-loop evaluation episodes too.

Each figure is the median of --repeats runs. Usage: python -m bench.simulator [--repeats 5]
[--json] [--closed-loop expert,stepnav] [--episodes 2] [--kinds indoor,urban] [--max-plans 500]
[--checkpoints checkpoints] [--threads 2]

Closed-loop episode throughput: whole evaluation episodes (``sim.pipelines.evaluate.run_job``:
scene generation and compilation, goal images, rendering at 4 Hz, the policy every 0.25 s, the
tracker at 50 Hz, physics) on the first ``--episodes`` test seeds of each kind, basic task,
N = 5, in this one process: sim seconds per wall second, i.e. per worker. The policy is loaded
before the clock starts, as a worker keeps it loaded across episodes: a warm-up episode of one
plan (``run_job``, which keeps the policy for the episodes after it) runs first.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import statistics
import time

os.environ.setdefault("MUJOCO_GL", "egl")

import mujoco  # noqa: E402
import numpy as np  # noqa: E402

from bench.machine import describe  # noqa: E402
from sim.base import SimBase  # noqa: E402
from stepnav.arguments import comma_list  # noqa: E402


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


def closed_loop(method: str, episodes: int, kinds=("indoor", "urban"), max_plans: int = 500,
                checkpoints: str = "checkpoints", runtime: str = "torch", threads: int = 1) -> dict:
    from scenarios.splits import seeds
    from sim.episode import build
    from sim.pipelines.evaluate import TASKS, Job, run_job

    jobs = [Job(method, 5, "basic", kind, seed, 0, checkpoints=checkpoints, max_plans=max_plans,
                runtime=runtime, threads=threads)
            for kind in kinds for seed in seeds("test", episodes)]
    if method != "expert":  # loaded once per worker, outside the episodes: run_job keeps it
        run_job(dataclasses.replace(jobs[0], max_plans=1))
    sim_s = wall = setup = 0.0
    outcomes, plan_ms, policy_s = [], [], 0.0
    for job in jobs:
        t = time.perf_counter()  # the scene setup alone, timed apart (run_job builds it again)
        build(job.kind, job.seed, TASKS[job.task]).close()
        setup += time.perf_counter() - t
        t = time.perf_counter()
        rec = run_job(job)
        wall += time.perf_counter() - t
        sim_s += rec["sim_seconds"]
        outcomes.append(rec["outcome"])
        if rec.get("plan_ms_median") is not None:
            plan_ms.append(rec["plan_ms_median"])
            policy_s += 1e-3 * rec["plan_ms_median"] * rec["plans"]  # about the policy's share
    return {"episodes": len(jobs), "sim_seconds": sim_s, "wall_seconds": wall,
            "real_time_factor": sim_s / wall, "setup_seconds": setup,
            "loop_real_time_factor": sim_s / max(wall - setup, 1e-9), "outcomes": outcomes,
            "plan_ms_median": statistics.median(plan_ms) if plan_ms else None,
            "policy_seconds": policy_s, "runtime": runtime}


def main() -> None:
    parser = argparse.ArgumentParser(prog="python -m bench.simulator",
                                     description=__doc__.split("\n")[0])
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--json", action="store_true", help="print one JSON object last")
    parser.add_argument("--closed-loop", default="", metavar="METHODS",
                        help="also time closed-loop episodes of these methods, e.g. "
                             "expert,stepnav,stepnav:onnx (METHOD:RUNTIME runs a learned "
                             "method's networks in onnxruntime)")
    parser.add_argument("--episodes", type=int, default=2, help="test seeds per kind (default: 2)")
    parser.add_argument("--kinds", default="indoor,urban",
                        help="scene kinds of the closed-loop episodes (default: indoor,urban)")
    parser.add_argument("--max-plans", type=int, default=500,
                        help="planning steps per closed-loop episode at most (default: 500)")
    parser.add_argument("--checkpoints", default="checkpoints",
                        help="folder of <base>-sim.pt checkpoints (default: checkpoints)")
    parser.add_argument("--threads", type=int, default=2, help="torch threads (default: 2)")
    args = parser.parse_args()
    if args.repeats < 1 or args.episodes < 1 or args.threads < 1 or args.max_plans < 1:
        parser.error("--repeats, --episodes, --max-plans and --threads must be at least 1")
    import scenarios
    from stepnav import methods as registry

    try:
        methods = comma_list(args.closed_loop, "closed-loop") if args.closed_loop.strip() else ()
        kinds = comma_list(args.kinds, "kinds")
        for kind in kinds:
            scenarios.check_kind(kind)
        subjects = [tuple(m.split(":", 1)) if ":" in m else (m, "torch") for m in methods]
        for m, runtime in subjects:
            if m != "expert":
                registry.get(m)  # an unknown name fails here, before the timings
            if runtime != "torch":
                registry.check_runtime(runtime, [m])
    except ValueError as exc:
        parser.error(str(exc))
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
    loops = {}
    if methods:
        import torch

        torch.set_num_threads(args.threads)
        load = os.getloadavg()[0]
        for (m, runtime), name in zip(subjects, methods):
            loops[name] = r = closed_loop(m, args.episodes, kinds, args.max_plans,
                                          args.checkpoints, runtime, args.threads)
            plan = "" if r["plan_ms_median"] is None else (
                f", plan {r['plan_ms_median']:.1f} ms, policy about "
                f"{r['policy_seconds'] / r['wall_seconds']:.0%} of the wall time")
            print(f"closed loop {name}: {r['real_time_factor']:.1f}x real time per worker, "
                  f"{r['loop_real_time_factor']:.1f}x without the scene setup "
                  f"({r['sim_seconds']:.0f} sim s in {r['wall_seconds']:.1f} s wall, of which "
                  f"setup {r['setup_seconds']:.1f} s; {r['episodes']} episodes: "
                  f"{', '.join(r['outcomes'])}{plan})")
        print(f"(torch threads {args.threads}; load average {load:.2f} at the start, "
              f"{os.getloadavg()[0]:.2f} at the end)")
    if args.json:
        print(json.dumps({"rows": rows, "machine": machine, "closed_loop": loops}))


if __name__ == "__main__":
    main()
