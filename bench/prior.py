"""The structured prior's extraction, the compiled graph searches against the Python reference.

    python -m bench.prior [--scenes 3] [--poses 5] [--random 6] [--rounds 30] [--warmup 3]
        [--json]

Times ``PriorExtractor.extract`` with ``PriorConfig(selection="horizon")`` (the Dijkstra
searches, Yen's K shortest paths, scoring and the diversity selection) on a fixed set of fields:
the label fields (``stepnav.planning.prior.label_field`` of the connected free space,
``sim.privileged.map_field.connected_free``) at ``--poses`` poses spread along the path of the
first ``--scenes`` val-split scenes of each kind, the route's goal in each pose's robot frame;
and ``--random`` smooth random fields (uniform noise box-filtered over 9 x 9 cells, stretched
to [0, 1]) with goals ahead.

Interleaved, one thread: each round extracts every field once with the compiled kernel
(``stepnav.planning.prior.compiled()``) and once with the Python reference
(``use_compiled = False``), the fields in an order shuffled anew per round and each field's two
runs back to back in a random order, after ``--warmup`` rounds of the same. Reports each one's
median and p95 over all timed extracts, and Python's time over the compiled kernel's per round
(each round's total), median and quartiles over the rounds: a ratio survives a busy machine where
two medians taken apart do not. Also checks that both give the same priors on every field. The
load average is taken at the start and the end. ``--json`` prints one JSON object last.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import numpy as np  # noqa: E402

from bench.machine import describe  # noqa: E402
from stepnav.planning import prior  # noqa: E402

KINDS = ("indoor", "urban")


def poses_along(path: np.ndarray, count: int) -> list[np.ndarray]:
    """``count`` poses (x, y, yaw) spread along a polyline, strictly inside it, each facing
    along the path."""
    s = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(path, axis=0), axis=1))])
    at = np.linspace(0.0, s[-1], count + 2)[1:-1]
    ahead = np.minimum(at + 0.3, s[-1])
    xy = np.stack([np.interp(at, s, path[:, 0]), np.interp(at, s, path[:, 1])], axis=1)
    nxt = np.stack([np.interp(ahead, s, path[:, 0]), np.interp(ahead, s, path[:, 1])], axis=1)
    yaw = np.arctan2(nxt[:, 1] - xy[:, 1], nxt[:, 0] - xy[:, 0])
    return [np.array([x, y, a]) for (x, y), a in zip(xy, yaw)]


def scene_fields(scenes: int, poses: int):
    """Label fields and robot-frame goals along val-split scenes of each kind."""
    import scenarios
    from scenarios.splits import seeds
    from sim.privileged.map_field import connected_free
    from stepnav.planning.geometry import to_robot_frame

    fields, goals, names = [], [], []
    for kind in KINDS:
        for seed in seeds("val", scenes):
            layout = scenarios.generate(kind, seed, "basic")
            goal = np.array(layout.route[-1].as_tuple()[:2])
            for pose in poses_along(np.asarray(layout.path, float), poses):
                fields.append(prior.label_field(connected_free(layout, pose)))
                goals.append(to_robot_frame(pose, goal))
            names.append(f"{kind} {seed}")
    return fields, goals, names


def random_fields(count: int, shape: tuple[int, int], seed: int = 1000):
    """Smooth random fields in [0, 1] and goals ahead of the robot."""
    from scipy.ndimage import uniform_filter

    rng = np.random.default_rng(seed)
    fields, goals = [], []
    for _ in range(count):
        f = uniform_filter(rng.random(shape), size=9, mode="nearest")
        fields.append((f - f.min()) / (f.max() - f.min()))
        goals.append(np.array([rng.uniform(2.0, 10.0), rng.uniform(-5.0, 5.0)]))
    return fields, goals


def extract_ms(extractor, field, goal, compiled: bool) -> tuple[float, object]:
    prior.use_compiled = compiled
    try:
        t0 = time.perf_counter()
        result = extractor.extract(field, goal)
        return (time.perf_counter() - t0) * 1e3, result
    finally:
        prior.use_compiled = True


def same_priors(a, b) -> bool:
    return (np.array_equal(a.priors, b.priors) and np.array_equal(a.weights, b.weights)
            and all(np.array_equal(p, q) for p, q in zip(a.paths, b.paths)))


def interleave(extractor, fields, goals, rounds: int, warmup: int, seed: int = 0) -> dict:
    """Per-extract times of both implementations and each round's totals."""
    rng = np.random.default_rng(seed)
    times = {"compiled": [], "python": []}
    totals = {"compiled": [], "python": []}
    same = True
    for r in range(warmup + rounds):
        total = {"compiled": 0.0, "python": 0.0}
        for i in rng.permutation(len(fields)):
            runs = {}
            for compiled in rng.permutation([True, False]):
                name = "compiled" if compiled else "python"
                ms, runs[name] = extract_ms(extractor, fields[i], goals[i], bool(compiled))
                total[name] += ms
                if r >= warmup:
                    times[name].append(ms)
            same &= same_priors(runs["compiled"], runs["python"])
        if r >= warmup:
            for name in total:
                totals[name].append(total[name])
    return {"times": times, "totals": totals, "same": bool(same)}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m bench.prior", description=__doc__.split("\n")[0])
    ap.add_argument("--scenes", type=int, default=3, help="val-split scenes of each kind")
    ap.add_argument("--poses", type=int, default=5, help="poses along each scene's path")
    ap.add_argument("--random", type=int, default=6, help="smooth random fields")
    ap.add_argument("--rounds", type=int, default=30)
    ap.add_argument("--warmup", type=int, default=3)
    ap.add_argument("--json", action="store_true", help="print one JSON object last")
    args = ap.parse_args(argv)
    if args.rounds < 2 or args.warmup < 0 or args.scenes < 0 or args.poses < 1 or args.random < 0:
        ap.error("--rounds must be >= 2, --poses >= 1, --warmup, --scenes and --random >= 0")
    if args.scenes + args.random == 0:
        ap.error("--scenes and --random leave no field to time")
    if not prior.compiled():
        ap.error("the compiled kernel is not built (pip install -e . builds it)")

    extractor = prior.PriorExtractor(config=prior.PriorConfig(selection="horizon"))
    fields, goals, scenes = scene_fields(args.scenes, args.poses) if args.scenes else ([], [], [])
    n_scene = len(fields)
    extra_fields, extra_goals = random_fields(args.random, extractor.grid.shape)
    fields, goals = fields + extra_fields, goals + extra_goals

    load_start = os.getloadavg()
    run = interleave(extractor, fields, goals, args.rounds, args.warmup)
    load_end = os.getloadavg()
    rows = {name: {"median_ms": float(np.median(t)), "p95_ms": float(np.percentile(t, 95))}
            for name, t in run["times"].items()}
    per_round = np.asarray(run["totals"]["python"]) / np.asarray(run["totals"]["compiled"])
    q1, med, q3 = np.percentile(per_round, [25, 50, 75])
    report = {"machine": describe(), "load_average": [load_start, load_end],
              "selection": "horizon", "rounds": args.rounds, "warmup": args.warmup,
              "fields": {"scene_label_fields": n_scene, "scenes": scenes,
                         "smooth_random_fields": len(extra_fields)},
              "rows": rows, "ratio_python_over_compiled": {"median": float(med), "q1": float(q1),
                                                           "q3": float(q3)},
              "same_priors": run["same"]}
    print_report(report)
    if args.json:
        print(json.dumps(report))
    return 0 if run["same"] else 1


def print_report(r: dict) -> None:
    (a1, a5, a15), (b1, b5, b15) = r["load_average"]
    f = r["fields"]
    print(f"Machine: {r['machine']}; one thread; load average (1, 5, 15 min) {a1:.2f}, {a5:.2f}, "
          f"{a15:.2f} at the start and {b1:.2f}, {b5:.2f}, {b15:.2f} at the end")
    print(f"Fields: {f['scene_label_fields']} label fields along val scenes "
          f"({', '.join(f['scenes']) or 'none'}) and {f['smooth_random_fields']} smooth random "
          f"fields; selection {r['selection']}; {r['rounds']} interleaved rounds after "
          f"{r['warmup']} warm-up rounds\n")
    print("| searches | extract median ms | p95 ms |")
    print("|---|---|---|")
    for name, row in r["rows"].items():
        print(f"| {name} | {row['median_ms']:.3f} | {row['p95_ms']:.3f} |")
    q = r["ratio_python_over_compiled"]
    print(f"\nPython over compiled, per round: median {q['median']:.2f}x "
          f"[{q['q1']:.2f}, {q['q3']:.2f}]; the same priors on every field: {r['same_priors']}")


if __name__ == "__main__":
    sys.exit(main())
