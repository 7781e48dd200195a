"""Plan error on the expert's own drive: how far a method's plans lie from the expert's, on
train seeds (the fit) and on val seeds (new scenes).

    python -m bench.plan_error [--method stepnav] [--checkpoints checkpoints]
        [--kinds indoor,urban] [--splits train,val] [--episodes 10] [--reach 1.0]
        [--tolerance 0.15] [--threads 1]

The expert drives each seed in closed loop (basic randomisation, as in ``stepnav eval``). At
every planning step the method plans from the same observation the expert got: the same
frames, route subgoal and goal image. A plan's error is the largest distance between its
waypoints and the expert's, index by index, over the first ``--reach`` metres (both plans
space their waypoints alike). The states are the expert's, so the figures say how well the
model fits the demonstrations, not how a drive of its own would go: a small gap between train
and val seeds with a large error on both is a model that underfits, which more scenes will
not cure. ``--tolerance`` 0.15 m is about what a 0.9 m door leaves either side of the base's
turning disc. Prints a Markdown table, then the same figures as one JSON line, last.
"""

from __future__ import annotations

import argparse
import json
import os
import sys

os.environ.setdefault("MUJOCO_GL", "egl")

import numpy as np  # noqa: E402

from bench.machine import describe  # noqa: E402
from stepnav.arguments import comma_list  # noqa: E402

SPLITS = ("train", "val")  # the test seeds are for the closed-loop tables only


def plan_error(plan: np.ndarray, reference: np.ndarray, count: int) -> float:
    """Largest distance between the first ``count`` waypoints of two plans (K, 2), index by
    index; a shorter plan (one ending on the goal) limits the count."""
    n = min(count, len(plan), len(reference))
    if n < 1:
        raise ValueError("plan and reference must each hold at least one waypoint")
    return float(np.linalg.norm(np.asarray(plan[:n]) - np.asarray(reference[:n]), axis=1).max())


def _policy_under_test(method: str, checkpoints: str, steps, device: str):
    if method == "expert":
        return None  # built per episode, beside the driving expert
    from stepnav.methods import load_policy

    runtime = {"device": device} if steps is None else {"device": device, "steps": steps}
    return load_policy(method, checkpoints=checkpoints, **runtime)


def drive(kind: str, seed: int, policy, count: int,
          max_plans: int = 500) -> tuple[str, list[float]]:
    """The expert's drive of one seed and the error of ``policy``'s plan at each of its plans
    (``policy`` None: a second expert, which must plan exactly as the driving one)."""
    from sim.camera import CameraConfig
    from sim.episode import build
    from sim.pipelines.evaluate import FIXED_LATENCY_S
    from sim.privileged.expert import ExpertPolicy
    from sim.privileged.map_field import base_for
    from stepnav.navigator import Navigator, NavigatorConfig

    episode = build(kind, seed, "basic",
                    camera=CameraConfig(depth=bool(getattr(policy, "needs_depth", False))))

    def expert_of():
        return ExpertPolicy(episode.layout, pose=episode.sim.pose, agents=episode.agents.circles)

    expert, tested = expert_of(), policy if policy is not None else expert_of()
    if hasattr(tested, "reseed"):
        tested.reseed(seed)
    errors = []

    class Paired:
        def plan(self, observation):
            reference = expert.plan(observation)
            errors.append(plan_error(tested.plan(observation).waypoints, reference.waypoints,
                                     count))
            return reference

    cfg = NavigatorConfig(fixed_latency=FIXED_LATENCY_S["expert"], max_plans=max_plans)
    try:
        trace = Navigator(base_for(episode, tested), Paired(), cfg).run(episode.route)
    finally:
        episode.close()
    return trace.outcome, errors


def summarise(errors: list[float], tolerance: float) -> dict:
    e = np.asarray(errors, float)
    return {"plans": int(e.size), "median_m": float(np.median(e)),
            "p90_m": float(np.quantile(e, 0.9)), "over_tolerance": float((e > tolerance).mean())}


def _positive(kind):
    def parse(text):
        value = kind(text)
        if not value > 0:
            raise argparse.ArgumentTypeError(f"must be positive, got {text!r}")
        return value
    return parse


def _names(what: str, allowed):
    def parse(text):
        try:
            names = list(comma_list(text, what))
        except ValueError as exc:
            raise argparse.ArgumentTypeError(str(exc)) from None
        bad = [n for n in names if n not in allowed]
        if bad:
            raise argparse.ArgumentTypeError(f"--{what} must list names among {list(allowed)}, "
                                             f"got {text!r}")
        return names
    return parse


def main(argv=None) -> int:
    from scenarios import KINDS
    from scenarios.splits import seeds
    from stepnav.plan import PlanSpec

    ap = argparse.ArgumentParser(prog="python -m bench.plan_error",
                                 description=__doc__.split("\n")[0])
    ap.add_argument("--method", default="stepnav", help="a registered method, or expert")
    ap.add_argument("--checkpoints", default="checkpoints")
    ap.add_argument("--kinds", type=_names("kinds", tuple(KINDS)), default=["indoor", "urban"])
    ap.add_argument("--splits", type=_names("splits", SPLITS), default=list(SPLITS))
    ap.add_argument("--episodes", type=_positive(int), default=10, help="seeds per split and kind")
    ap.add_argument("--reach", type=_positive(float), default=1.0, help="metres of plan compared")
    ap.add_argument("--tolerance", type=_positive(float), default=0.15, help="metres")
    ap.add_argument("--max-plans", type=_positive(int), default=500, help="per episode")
    ap.add_argument("--steps", type=_positive(int), default=None, help="refinement steps")
    ap.add_argument("--threads", type=_positive(int), default=1)
    ap.add_argument("--device", default="cpu")
    args = ap.parse_args(argv)

    import torch

    torch.set_num_threads(args.threads)
    if args.method != "expert":
        from stepnav import methods

        methods.get(args.method)  # an unknown name fails here, naming the registered ones
    policy = _policy_under_test(args.method, args.checkpoints, args.steps, args.device)
    count = max(1, int(round(args.reach / PlanSpec().spacing)))
    rows = []
    for split in args.splits:
        for kind in args.kinds:
            errors, outcomes = [], []
            for seed in seeds(split, args.episodes):
                outcome, e = drive(kind, seed, policy, count, args.max_plans)
                errors += e
                outcomes.append(outcome)
            rows.append({"split": split, "kind": kind, "seeds": len(outcomes),
                         "expert_successes": outcomes.count("success"),
                         **summarise(errors, args.tolerance)})

    print(f"Machine: {describe()}; method {args.method} ({args.checkpoints}); first "
          f"{args.reach:g} m of each plan; tolerance {args.tolerance:g} m\n")
    print(f"| split | kind | seeds | plans | median error (m) | p90 error (m) | "
          f"share > {args.tolerance:g} m |")
    print("|---|---|---|---|---|---|---|")
    for r in rows:
        print(f"| {r['split']} | {r['kind']} | {r['seeds']} | {r['plans']} | "
              f"{r['median_m']:.3f} | {r['p90_m']:.3f} | {r['over_tolerance']:.1%} |")
    print(json.dumps({"machine": describe(), "method": args.method,
                      "checkpoints": args.checkpoints, "reach_m": args.reach,
                      "tolerance_m": args.tolerance, "rows": rows}))
    return 0


if __name__ == "__main__":
    sys.exit(main())
