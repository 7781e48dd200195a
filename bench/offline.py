"""Offline comparison of methods on a dataset split: ADE, waypoint collisions, plan latency.

    python -m bench.offline --data DIR [--split test] [--methods stepnav,vint,...]
        [--checkpoints DIR | --checkpoint NAME=PATH ...] [--max-samples 64] [--every 1]
        [--steps 1,2,5,10] [--repeats 5] [--threads 1] [--device cpu]

For each method: ADE (mean distance in metres between the plan's K waypoints and the expert's,
at the method's default number of steps, over the split's first ``--max-samples`` samples);
the waypoint collision fraction (waypoints in an occupied cell of the sidecar's ground-truth
occupancy at that frame; n/a without occupancy); and the median latency of one plan, batch 1,
at each step count. A learned field is scored by its IoU with the label, on every cell and
on those the context sees, and by the share of the label's blocked islands in view and in the
way (``stepnav.planning.islands``: the agents' discs, mostly) that it holds blocked (F < 0.5).
A method's checkpoint is ``--checkpoint NAME=PATH``, else the one it runs
from under ``--checkpoints`` (``checkpoints/<base>-sim.pt``), else it runs untrained (the
table says so), which is what a smoke test uses. Without ``--data`` only latencies are
measured, on a synthetic observation. Methods that need a depth image (stepnav-depthfield)
get ADE n/a on datasets without depth and are timed on a synthetic one; the map-field variant
(stepnav-mapfield) plans on each sample's label field, which has no agents in it. Prints a Markdown
table, then the same figures as one JSON line, last.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
import time
from pathlib import Path

import numpy as np
from scipy import ndimage

from bench.machine import describe
from stepnav.planning.prior import hausdorff_matrix
from stepnav.arguments import comma_list, method_names

ISLAND_REACH_CELLS = 3  # an island this close to the label's cells (0.375 m) is in the way


def islands_in_the_way(islands: np.ndarray, label: np.ndarray, seen: np.ndarray) -> np.ndarray:
    """The island cells in view and in the way: seen, and beside the label's cells (a success
    field's label is 0 off the goal's corridors, where any field holds an island blocked at no
    merit)."""
    return islands & seen & ndimage.binary_dilation(label, iterations=ISLAND_REACH_CELLS)


def _synthetic(field_shape: tuple[int, int], seed: int = 0, size: int = 96):
    from stepnav.plan import PolicyObservation

    rng = np.random.default_rng(seed)
    return PolicyObservation(rng.integers(0, 255, (4, size, size, 3), dtype=np.uint8),
                             goal_image=rng.integers(0, 255, (size, size, 3), dtype=np.uint8),
                             goal_position=np.array([3.0, 0.5]), speed=0.3,
                             depth=np.full((size, size), 3.0, np.float32),
                             field=np.ones(field_shape, np.float32))


def _needs_depth(policy) -> bool:
    return getattr(policy, "needs_depth", False)


def _policy(name, checkpoint, device, seed):
    from stepnav import methods

    if checkpoint is not None:
        return methods.load_policy(name, checkpoint, device=device, seed=seed), str(checkpoint)
    return methods.untrained_policy(name, device=device, seed=seed), "untrained"


def _observations(ds, count, every: int = 1):
    """``count`` samples of ``ds``, every ``every``-th from the first: (observation, expert
    waypoints, occupancy, label, seen cells, seen blocked islands or None)."""
    from stepnav.plan import PolicyObservation
    from stepnav.planning.islands import blocked_islands

    out = []
    for i in range(0, len(ds), every)[:count]:
        s = ds[i]
        occ = ds.occupancy(i)
        seen = np.asarray(s["visible"]).astype(bool)
        ob = PolicyObservation(np.asarray(s["context"]), goal_image=np.asarray(s["goal_image"]),
                               goal_position=np.asarray(s["goal_position"], np.float64),
                               speed=float(s["speed"]), field=np.asarray(s["clearance"]))
        label = np.asarray(s["field_label"])[0].astype(bool)
        islands = None if occ is None else \
            islands_in_the_way(blocked_islands(ds.label(i)[0], occ, ds.cfg.grid), label, seen)
        out.append((ob, np.asarray(s["waypoints"]), occ, label, seen, islands))
    return out


def field_iou(field: np.ndarray, label: np.ndarray, threshold: float = 0.5,
              cells: np.ndarray | None = None) -> float | None:
    """IoU of the field's confident cells (F > threshold) with the label (the model's own
    training target: free space or success field), over ``cells`` only where given (the
    cells the context frames see)."""
    if field.size == 0:
        return None
    pred, label = field > threshold, np.asarray(label, bool)
    if cells is not None:
        pred, label = pred & cells, label & cells
    union = (pred | label).sum()
    return float((pred & label).sum() / union) if union else 1.0


def prior_diversity(priors: np.ndarray, weights: np.ndarray) -> tuple[float, bool] | None:
    """The mean pairwise Hausdorff distance (m) of a plan's priors that carry weight, each
    from the robot (0 with a single one), and whether two of them weigh >= 0.1 (two modes).
    None for a plan without priors."""
    if priors.size == 0:
        return None
    keep = np.asarray(weights) > 0
    pts = np.asarray(priors, np.float64)[keep]
    if len(pts) < 2:
        return 0.0, False
    pts = np.concatenate([np.zeros((len(pts), 1, 2)), pts], axis=1)
    h = hausdorff_matrix(pts)
    mean = float(h[np.triu_indices(len(pts), 1)].mean())
    return mean, int((np.asarray(weights) >= 0.1).sum()) >= 2


def collision_fraction(waypoints: np.ndarray, occupancy: np.ndarray, grid) -> float:
    """Share of waypoints (K, 2) m in occupied cells; waypoints off the grid count as free."""
    inside = grid.contains(waypoints)
    if not inside.any():
        return 0.0
    cells = grid.to_cell(waypoints[inside])
    return float(occupancy[cells[:, 0], cells[:, 1]].astype(bool).sum() / len(waypoints))


def evaluate(name, policy, samples, steps_list, repeats):
    row = {"method": name, "params": int(sum(p.numel() for p in policy.model.parameters()))}
    if samples is None or (_needs_depth(policy) and samples):
        row["ade_m"], row["collision"], row["field_iou"] = None, None, None
        row["note"] = "no data" if samples is None else "needs depth, the data has none"
    else:
        # Quality at every step count: refinement is where the methods differ.
        ious, seen_ious, spreads, two_modes, island_blocked = [], [], [], [], []
        for n in steps_list:
            ade, coll = [], []
            for ob, expert, occ, label, seen, islands in samples:
                plan = policy.plan(ob, steps=n)
                wp = plan.waypoints
                ade.append(float(np.linalg.norm(wp - expert, axis=1).mean()))
                if occ is not None:
                    coll.append(collision_fraction(wp, occ, policy.cfg.grid))
                if n == steps_list[0]:
                    iou = field_iou(np.asarray(plan.field), label)
                    if iou is not None:
                        ious.append(iou)
                        seen_ious.append(field_iou(np.asarray(plan.field), label, cells=seen))
                        if islands is not None and islands.any():
                            island_blocked.append(float(np.mean(np.asarray(plan.field)[islands]
                                                                < 0.5)))
                    diversity = prior_diversity(np.asarray(plan.priors), np.asarray(plan.weights))
                    if diversity is not None:
                        spreads.append(diversity[0])
                        two_modes.append(diversity[1])
            row[f"ade_{n}"] = float(np.mean(ade)) if ade else None
            row[f"collision_{n}"] = float(np.mean(coll)) if coll else None
        row["ade_m"] = row[f"ade_{steps_list[-1]}"]
        row["collision"] = row[f"collision_{steps_list[-1]}"]
        row["field_iou"] = float(np.mean(ious)) if ious else None
        row["field_iou_seen"] = float(np.mean(seen_ious)) if seen_ious else None
        # the share of the blocked islands in view and in the way (agents, mostly) that the
        # field holds blocked
        row["islands_blocked"] = float(np.mean(island_blocked)) if island_blocked else None
        row["island_samples"] = len(island_blocked)
        row["prior_spread_m"] = float(np.mean(spreads)) if spreads else None
        row["two_modes"] = float(np.mean(two_modes)) if two_modes else None
        row["samples"] = len(samples)
    ob = (samples[0][0] if samples and not _needs_depth(policy)
          else _synthetic(policy.cfg.grid.shape))  # every method's config has its FieldGrid
    policy.plan(ob)  # warm up
    for n in steps_list:
        times = []
        for _ in range(repeats):
            t0 = time.perf_counter()
            policy.plan(ob, steps=n)
            times.append((time.perf_counter() - t0) * 1e3)
        row[f"ms_{n}"] = float(np.median(times))
    return row


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m bench.offline",
                                 description=__doc__.split("\n")[0])
    ap.add_argument("--data", default=None, help="dataset folder in the GNM format")
    ap.add_argument("--split", default="test")
    ap.add_argument("--methods", default="", help="comma-separated (default: all registered)")
    ap.add_argument("--checkpoints", default=None, help="folder of <base>-sim.pt checkpoints")
    ap.add_argument("--checkpoint", action="append", default=[], metavar="NAME=PATH")
    ap.add_argument("--max-samples", type=int, default=64)
    ap.add_argument("--every", type=int, default=1, metavar="K",
                    help="take every K-th sample of the split (default: 1, the first ones)")
    ap.add_argument("--steps", default="1,2,5,10")
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--device", default="cpu")
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args(argv)

    import torch

    from stepnav import methods
    from stepnav.training.data import TrajectoryDataset
    from stepnav.training.train import data_config_for

    if args.every < 1:
        ap.error(f"--every must be a positive integer, got {args.every}")
    try:
        names = method_names(args.methods)
        steps_list = list(comma_list(args.steps, "steps", int))
    except ValueError as exc:
        ap.error(str(exc))
    torch.set_num_threads(args.threads)
    explicit = {}
    for item in args.checkpoint:
        if "=" not in item:
            raise SystemExit(f"--checkpoint must be NAME=PATH, got {item!r}")
        k, v = item.split("=", 1)
        explicit[k] = Path(v)
    datasets, rows = {}, []
    for name in names:
        ck = explicit.get(name)
        if ck is None and args.checkpoints:
            cand = methods.checkpoint_path(name, args.checkpoints)
            ck = cand if cand.is_file() else None
        policy, source = _policy(name, ck, args.device, args.seed)
        samples = None
        if args.data:
            # the model's own label target, and the cells its context sees
            dcfg = dataclasses.replace(data_config_for(policy.cfg), visibility=True)
            if dcfg not in datasets:
                ds = TrajectoryDataset(args.data, args.split, dcfg)
                datasets[dcfg] = _observations(ds, args.max_samples, args.every)
            samples = datasets[dcfg]
        row = evaluate(name, policy, samples, steps_list, args.repeats)
        row["checkpoint"] = source
        rows.append(row)

    fmt = lambda v, f: "n/a" if v is None else f.format(v)
    print(f"Machine: {describe()}; torch threads {args.threads}; device {args.device}; "
          f"data {args.data or 'none'} ({args.split}); median of {args.repeats}\n")
    print("| method | checkpoint | params | field IoU | IoU seen | islands blocked | "
          "prior spread (m) | two modes | "
          + " | ".join(
        f"ADE @ N={n} (m) | coll. @ N={n}" for n in steps_list) + " | " +
        " | ".join(f"ms @ N={n}" for n in steps_list) + " |")
    print("|" + "---|" * (8 + 3 * len(steps_list)))
    for r in rows:
        quality = " | ".join(f"{fmt(r.get(f'ade_{n}'), '{:.3f}')} | "
                             f"{fmt(r.get(f'collision_{n}'), '{:.1%}')}" for n in steps_list)
        print(f"| {r['method']} | {Path(r['checkpoint']).name} | {r['params']:,} | "
              f"{fmt(r.get('field_iou'), '{:.3f}')} | {fmt(r.get('field_iou_seen'), '{:.3f}')} | "
              f"{fmt(r.get('islands_blocked'), '{:.0%}')} | "
              f"{fmt(r.get('prior_spread_m'), '{:.2f}')} | {fmt(r.get('two_modes'), '{:.0%}')} | "
              f"{quality} | "
              + " | ".join(f"{r[f'ms_{n}']:.1f}" for n in steps_list) + " |")
    print(json.dumps({"machine": describe(), "threads": args.threads, "device": args.device,
                      "data": args.data, "split": args.split, "rows": rows}))
    return 0


if __name__ == "__main__":
    sys.exit(main())
