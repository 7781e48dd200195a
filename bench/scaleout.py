"""Evaluation throughput by backend and worker count: `python -m bench.scaleout [--json]`.

One fixed evaluation (the expert, basic task, indoor scenes, 8 test seeds) runs on each backend
(local process pool, local Ray instance) with 1 and 2 workers, each into a fresh folder. Prints
episodes per minute with and without the Ray instance's start-up (a process pool's start-up
counts in both), the load average around each run (other jobs on the machine skew these
figures), and whether every run gave the same summary.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import tempfile
import time

os.environ.setdefault("MUJOCO_GL", "egl")

from bench.machine import describe  # noqa: E402
from sim.pipelines.evaluate import EvalSpec, run  # noqa: E402
from stepnav.arguments import comma_list  # noqa: E402

BACKENDS = ("local", "ray")


def one(spec: EvalSpec, backend: str, workers: int) -> dict:
    load0 = os.getloadavg()[0]
    t0 = time.perf_counter()
    if backend == "ray":
        import ray

        # Ray starts its workers at niceness 15; at 0 they compete for the cores on the same
        # terms as the process pool's, which matters when other jobs share the machine.
        ray.init(num_cpus=workers, include_dashboard=False, object_store_memory=128 * 2 ** 20,
                 log_to_driver=False, _system_config={"worker_niceness": 0})
    t1 = time.perf_counter()
    with tempfile.TemporaryDirectory() as out:
        payload = run(spec, out, workers=workers, progress=False, backend=backend)
    t2 = time.perf_counter()
    if backend == "ray":
        ray.shutdown()
    n = len(spec.methods) * len(spec.tasks) * len(spec.kinds) * spec.episodes
    return {"backend": backend, "workers": workers, "episodes": n, "start_s": t1 - t0,
            "run_s": t2 - t1, "per_min": 60 * n / (t2 - t0), "per_min_warm": 60 * n / (t2 - t1),
            "load_before": load0, "load_after": os.getloadavg()[0], "cells": payload["cells"]}


def main() -> None:
    ap = argparse.ArgumentParser(prog="python -m bench.scaleout",
                                 description=__doc__.split("\n")[0])
    ap.add_argument("--episodes", type=int, default=8, help="test seeds (default: 8)")
    ap.add_argument("--repeats", type=int, default=1, help="runs of each row; medians (default: 1)")
    ap.add_argument("--backends", default="local,ray", help="(default: local,ray)")
    ap.add_argument("--workers", default="1,2", help="(default: 1,2)")
    ap.add_argument("--max-plans", type=int, default=500,
                    help="planning steps per episode at most (default: 500)")
    ap.add_argument("--json", action="store_true", help="print the figures as JSON")
    args = ap.parse_args()
    try:
        backends = comma_list(args.backends, "backends")
        workers_list = comma_list(args.workers, "workers", int)
        if any(b not in BACKENDS for b in backends):
            raise ValueError(f"--backends must list backends among {list(BACKENDS)}, "
                             f"got {args.backends!r}")
        if any(w < 1 for w in workers_list) or args.repeats < 1:
            raise ValueError("--workers and --repeats must be at least 1")
        spec = EvalSpec(methods=("expert",), tasks=("basic",), kinds=("indoor",),
                        episodes=args.episodes, groups=2, max_plans=args.max_plans)
    except ValueError as exc:
        ap.error(str(exc))
    rows = []
    for backend in backends:
        for workers in workers_list:
            runs = [one(spec, backend, workers) for _ in range(args.repeats)]
            row = {k: statistics.median(r[k] for r in runs) for k in
                   ("start_s", "run_s", "per_min", "per_min_warm")}
            row.update(backend=backend, workers=workers, episodes=runs[0]["episodes"],
                       load=[round(x, 2) for r in runs for x in (r["load_before"], r["load_after"])],
                       cells=runs[0]["cells"], same=all(r["cells"] == runs[0]["cells"] for r in runs))
            rows.append(row)
    for r in rows:
        r["same"] = r["same"] and r["cells"] == rows[0]["cells"]
    same = all(r["same"] for r in rows)
    if args.json:
        print(json.dumps({"machine": describe(), "same_summary": same,
                          "rows": [{k: v for k, v in r.items() if k != "cells"} for r in rows]},
                         indent=2))
        return
    print(f"# {describe()}; {spec.episodes} episodes (expert, basic, indoor), "
          f"{args.repeats} run(s) a row, medians")
    print("| backend | workers | start-up s | episodes s | episodes/min | episodes/min after "
          "start-up | load average before, after | summary as row 1 |")
    print("|---|---|---|---|---|---|---|---|")
    for r in rows:
        print(f"| {r['backend']} | {r['workers']} | {r['start_s']:.1f} | {r['run_s']:.1f} | "
              f"{r['per_min']:.1f} | {r['per_min_warm']:.1f} | "
              f"{', '.join(f'{x:.1f}' for x in r['load'])} | {'yes' if r['same'] else 'NO'} |")
    print(f"\nsame summary.json on every row: {'yes' if same else 'NO'}")


if __name__ == "__main__":
    main()
