"""Plan latency of every registered method, StepNav's stages, memory, parameters, FLOP floor.

    python -m bench.policy [--methods a,b] [--steps 1,2,5,10] [--repeats 60] [--warmup 10]
        [--threads 2] [--reference stepnav:5] [--checkpoints checkpoints] [--device cpu] [--json]

One plan is batch 1 on a realistic observation: the camera frames (96 x 96) along the shortest
path of a test-seed indoor scene, 4 context frames plus the goal image and the goal position.
Plans replan as the navigator does: each one's context is the previous one's shifted by a
frame, so one frame is new per plan (the frame cache's steady state); ``--no-cache`` turns the
cache off. A method runs from its shipped checkpoint (``checkpoints/<base>-sim.pt``) where it
loads, otherwise untrained with the same architecture; the table says which. Every
observation carries a flat synthetic depth image (3 m), for the variants that read depth.

Interleaved: every (method, N) is its own policy instance with its own frame cache, and each
repeat times one plan of every one of them, in an order shuffled anew per repeat, after
``--warmup`` rounds of the same. Load that comes and goes thus lands on all of them alike. Each
gets its median and p95 over ``--repeats`` plans, and its ratio to ``--reference`` computed per
repeat (the median and quartiles of the ratios): a ratio survives a busy machine where two
medians taken minutes apart do not.

Also: the median of each stage at N=5; StepNav and NoMaD without the frame cache; NoMaD's
sampler on a noise net of StepNav's velocity-net size (a reference, not a registered method),
timed in the same interleaved rounds; parameters per network; RSS growth per method and the
tracemalloc peak of one plan; and the floor: the FLOPs of one plan
(``torch.utils.flop_counter``; the prior's graph search is numpy and has no FLOP count) divided
by the fp32 matmul rate measured in the same run at the same thread count, with measured /
floor. The load average and the matmul rate are taken at the start and the end. ``--json``
prints one JSON object last.
"""

from __future__ import annotations

import argparse
import gc
import json
import os
import sys
import time
import tracemalloc

import numpy as np

os.environ.setdefault("MUJOCO_GL", "egl")

from bench.machine import describe  # noqa: E402
from stepnav.arguments import comma_list, method_names  # noqa: E402

CONTEXT = 4


def scene_sequence(count: int, kind: str = "indoor"):
    """``count`` frames along the shortest path of the first test seed, 12 cm apart (about a
    plan period at 0.5 m/s), with the goal in each frame's robot frame and the goal image."""
    from scenarios.splits import seeds
    from sim.episode import build
    from stepnav.planning.geometry import to_robot_frame

    ep = build(kind, seeds("test", 1)[0], "basic")
    try:
        path = np.asarray(ep.layout.path, float)
        s = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(path, axis=0), axis=1))])
        t = np.minimum(0.12 * np.arange(count + 1), s[-1] - 1e-6)
        xy = np.stack([np.interp(t, s, path[:, 0]), np.interp(t, s, path[:, 1])], axis=1)
        yaw = np.arctan2(*(np.diff(xy, axis=0)[:, ::-1].T))
        poses = [(xy[i, 0], xy[i, 1], yaw[i]) for i in range(count)]
        frames = np.stack([ep.sim.view_from(p) for p in poses])
        goal = ep.route[-1]
        goals = np.stack([to_robot_frame(np.array(p), goal.position) for p in poses])
        return frames, goals, goal.image, f"{kind} test seed {ep.layout.seed}"
    finally:
        ep.close()


def synthetic_sequence(count: int, size: int = 96):
    rng = np.random.default_rng(0)
    frames = rng.integers(0, 255, (count, size, size, 3), dtype=np.uint8)
    return frames, np.tile([3.0, 0.5], (count, 1)), frames[0].copy(), "synthetic noise"


def observation(seq, i: int):
    from stepnav.plan import PolicyObservation

    frames, goals, goal_image, _ = seq
    j = i % (len(frames) - CONTEXT + 1)
    return PolicyObservation(np.stack(frames[j:j + CONTEXT]), goal_image=goal_image,
                             goal_position=goals[j + CONTEXT - 1], speed=0.4,
                             depth=np.full(frames.shape[1:3], 3.0, np.float32))


def load(name: str, checkpoints: str, device: str, **runtime):
    from stepnav import methods

    path = methods.checkpoint_path(name, checkpoints)
    if path.is_file():
        try:
            return methods.load_policy(name, path, device=device, **runtime), path.name
        except (ValueError, RuntimeError) as exc:  # e.g. a checkpoint of another architecture
            note = f"untrained ({path.name} does not load: {str(exc).splitlines()[0][:80]})"
            return methods.untrained_policy(name, device=device, **runtime), note
    return methods.untrained_policy(name, device=device, **runtime), "untrained"


class Subject:
    """One (method, N) timed in the interleaved rounds: its own policy, frame cache and place
    in the observation sequence."""

    def __init__(self, label: str, method: str, steps: int, policy, weights: str):
        self.label, self.method, self.steps, self.policy, self.weights = label, method, steps, policy, weights
        self.times: list[float] = []
        self.stages: list[dict] = []
        self._next = 0

    def plan(self, seq) -> tuple[float, dict]:
        ob = observation(seq, self._next)
        self._next += 1
        t0 = time.perf_counter()
        plan = self.policy.plan(ob, steps=self.steps)
        return (time.perf_counter() - t0) * 1e3, plan.timings

    def summary(self) -> tuple[float, float, dict]:
        stage = {k[:-3]: float(np.median([s[k] for s in self.stages])) for k in self.stages[0]
                 if k.endswith("_ms") and k != "total_ms"}
        return float(np.median(self.times)), float(np.percentile(self.times, 95)), stage


def interleave(subjects: list[Subject], seq, warmup: int, repeats: int, seed: int = 0) -> None:
    """``warmup`` then ``repeats`` rounds, each one plan of every subject in a fresh shuffled
    order; the repeats' times and stage timings are kept on each subject."""
    rng = np.random.default_rng(seed)
    for r in range(warmup + repeats):
        for k in rng.permutation(len(subjects)):
            ms, stages = subjects[k].plan(seq)
            if r >= warmup:
                subjects[k].times.append(ms)
                subjects[k].stages.append(stages)


def ratios(subject: Subject, reference: Subject) -> dict:
    """The subject's time over the reference's, round by round: median and quartiles."""
    per_round = np.asarray(subject.times) / np.asarray(reference.times)
    q1, med, q3 = np.percentile(per_round, [25, 50, 75])
    return {"median": float(med), "q1": float(q1), "q3": float(q3)}


def rss_mb() -> float:
    with open("/proc/self/statm") as f:
        return int(f.read().split()[1]) * os.sysconf("SC_PAGE_SIZE") / 2 ** 20


def matmul_gflops(n: int = 2048, repeats: int = 5) -> float:
    import torch

    a, b = torch.rand(n, n), torch.rand(n, n)
    torch.mm(a, b)
    rates = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        torch.mm(a, b)
        rates.append(2 * n ** 3 / (time.perf_counter() - t0) / 1e9)
    return float(np.median(rates))


def plan_flops(policy, seq, i: int, steps: int) -> dict:
    """FLOPs of the plan for observation ``i`` (after the one before it, as when replanning),
    by network (the model's top-level module classes)."""
    import torch
    from torch.utils.flop_counter import FlopCounterMode

    policy.frames.clear()
    policy.plan(observation(seq, i - 1), steps=steps)
    fast = torch.backends.mha.get_fastpath_enabled()
    torch.backends.mha.set_fastpath_enabled(False)  # the fused path is invisible to the counter
    try:
        with FlopCounterMode(display=False) as counter:
            policy.plan(observation(seq, i), steps=steps)
    finally:
        torch.backends.mha.set_fastpath_enabled(fast)
    return {"total": int(counter.get_total_flops())}


def network_flops(policy, seq, steps: int) -> dict:
    """FLOPs of each network of a replan, counted stage by stage (StepNav and NoMaD)."""
    import torch
    from torch.utils.flop_counter import FlopCounterMode

    from stepnav.nets.cfm import integrate
    from stepnav.nets.images import resize_frames, to_tensor
    from stepnav.policy import observation_batch

    def count(fn):
        with FlopCounterMode(display=False) as counter:
            out = fn()
        return out, int(counter.get_total_flops())

    model, ob, frames = policy.model, observation(seq, 1), policy.frames
    batch = observation_batch([ob], policy.cfg, policy.device, images=False)
    tau = torch.zeros(1, policy.cfg.plan.waypoints, 2)
    with torch.inference_mode():  # as in a plan
        feats = frames.features([ob])
        # one frame through the encoder, batch 1, as the frame cache encodes a new frame
        new = to_tensor(resize_frames(ob.context[-1], frames.size)[None, None], frames.device)
        out = {"frame encoder (1 new frame)": count(lambda: frames.encoder(new))[1]}
        if hasattr(model, "field_logits"):
            cond, out["DIFP and fusion"] = count(lambda: model.condition(feats, batch)[0])
            out["field decoder"] = count(lambda: model.field_logits(cond, batch))[1]
            out[f"velocity net x{steps}"] = count(lambda: integrate(model.velocity, tau, cond,
                                                                    steps))[1]
        elif hasattr(model, "noise"):
            cond, out["context transformer"] = count(lambda: model.condition(batch, feats))
            out[f"noise net x{steps}"] = count(lambda: model.diffusion.ddim(model.noise, tau, cond,
                                                                            steps))[1]
    return out


def parameters(model) -> dict:
    count = lambda m: int(sum(p.numel() for p in m.parameters()))
    out = {name: count(child) for name, child in model.named_children()}
    if hasattr(model, "context_encoder"):  # the baselines: frame encoder and the rest
        out["context_encoder.encoder"] = count(model.context_encoder.encoder)
        out["context_encoder.rest"] = out["context_encoder"] - out["context_encoder.encoder"]
    out["total"] = count(model)
    return out


def nomad_small_reference(device: str):
    """NoMaD's sampler on a noise net of StepNav's velocity-net size (the size this baseline
    had before it took NoMaD's public U-Net): how much of the gap is the network's size."""
    from stepnav import methods
    from stepnav.nets.cfm import CFMConfig, VelocityNet

    policy = methods.untrained_policy("nomad", device=device)
    policy.model.noise = VelocityNet(policy.cfg.cond_dim, CFMConfig()).to(policy.device).eval()
    return policy


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m bench.policy",
                                 description=__doc__.split("\n")[0])
    ap.add_argument("--methods", default="", help="comma-separated (default: all registered)")
    ap.add_argument("--steps", default="1,2,5,10")
    ap.add_argument("--repeats", type=int, default=60)
    ap.add_argument("--warmup", type=int, default=10)
    ap.add_argument("--threads", type=int, default=2, help="torch threads (default: 2)")
    ap.add_argument("--reference", default="stepnav:5",
                    help="METHOD:N the ratios are taken to (default: stepnav:5, else the first timed)")
    ap.add_argument("--checkpoints", default="checkpoints")
    ap.add_argument("--device", default="cpu")
    ap.add_argument("--synthetic", action="store_true", help="noise frames instead of a scene")
    ap.add_argument("--no-cache", action="store_true", help="every plan encodes every frame")
    ap.add_argument("--onnx", action="store_true",
                    help="also time StepNav with its networks in onnxruntime (CPU), interleaved")
    ap.add_argument("--json", action="store_true", help="print one JSON object last")
    args = ap.parse_args(argv)
    if args.onnx and args.device != "cpu":
        ap.error("--onnx times onnxruntime on the CPU: use --device cpu")
    if args.repeats < 2 or args.warmup < 1 or args.threads < 1:
        ap.error("--repeats must be >= 2, --warmup >= 1 and --threads >= 1")

    import torch

    try:
        names = method_names(args.methods)
        steps_list = list(comma_list(args.steps, "steps", int))
    except ValueError as exc:
        ap.error(str(exc))
    torch.set_num_threads(args.threads)
    count = args.warmup + args.repeats + CONTEXT
    try:
        seq = synthetic_sequence(count) if args.synthetic else scene_sequence(count)
    except Exception as exc:  # no EGL or no simulator here: still time the networks
        print(f"(scene frames unavailable: {exc}; using synthetic frames)", file=sys.stderr)
        seq = synthetic_sequence(count)
    load_start, rate_start = os.getloadavg(), matmul_gflops()
    cache = not args.no_cache
    subjects, info = [], {}
    for name in names:
        gc.collect()
        rss0 = rss_mb()
        for n in steps_list:  # an instance per N, each with its own frame cache
            policy, weights = load(name, args.checkpoints, args.device, frame_cache=cache)
            subjects.append(Subject(name, name, n, policy, weights))
            if n == steps_list[0]:
                info[name] = {"weights": weights, "params": parameters(policy.model), "ms": {},
                              "p95": {}, "rss_growth_mb": rss_mb() - rss0}
    references = {"stepnav, no frame cache": ("stepnav", lambda: load(
                      "stepnav", args.checkpoints, args.device, frame_cache=False)[0]),
                  "nomad, no frame cache": ("nomad", lambda: load(
                      "nomad", args.checkpoints, args.device, frame_cache=False)[0]),
                  "nomad sampler, StepNav-size noise net": ("nomad", lambda: nomad_small_reference(
                      args.device))}
    # the same checkpoints' networks in onnxruntime (stepnav.runtime), one thread a torch
    # thread: the runtime comparison, and the methods compared on one runtime, in the same rounds
    for name in ("stepnav", "flownav", "nomad"):
        references[f"{name}, onnx runtime"] = (name, lambda name=name: load(
            name, args.checkpoints, args.device, frame_cache=cache, runtime="onnx")[0])
    extra = {}
    for label, (base, make) in references.items():
        if base not in names or (not cache and "no frame cache" in label):
            continue
        onnx = "onnx" in label
        if onnx and not args.onnx:
            continue
        for n in [n for n in steps_list if onnx or n in (5, 10)]:
            policy = make()
            subjects.append(Subject(label, base, n, policy, ""))
            extra.setdefault(label, {"params": parameters(policy.model)["total"], "ms": {}})
    reference = pick_reference(subjects, args.reference)
    interleave(subjects, seq, args.warmup, args.repeats)
    rows = []
    for sub in subjects:
        med, p95, stage = sub.summary()
        ratio = ratios(sub, reference)
        row = {"method": sub.method, "steps": sub.steps, "median_ms": round(med, 3),
               "p95_ms": round(p95, 3), "ratio_to_reference": ratio,
               "runtime": "onnx" if "onnx" in sub.label else "torch"}
        if sub.label in extra:
            extra[sub.label]["ms"][sub.steps] = (med, p95)
            extra[sub.label].setdefault("ratio", {})[sub.steps] = ratio
            if row["runtime"] == "onnx":  # the same method on the other runtime: a row too
                rows.append(row)
                if sub.steps == 5:
                    extra[sub.label]["stages"] = stage
            continue
        rows.append(row)
        entry = info[sub.method]
        entry["ms"][sub.steps], entry["p95"][sub.steps] = med, p95
        if sub.steps == 5 or (sub.steps == steps_list[-1] and 5 not in steps_list):
            entry["stages"], entry["stage_steps"] = stage, sub.steps
    for name, entry in info.items():
        policy = next(s.policy for s in subjects if s.label == name)
        entry["flops"] = {n: plan_flops(policy, seq, args.warmup + 1, n) for n in steps_list}
        if name in ("stepnav", "nomad"):
            fast = torch.backends.mha.get_fastpath_enabled()
            torch.backends.mha.set_fastpath_enabled(False)
            entry["network_flops"] = network_flops(policy, seq, entry["stage_steps"])
            torch.backends.mha.set_fastpath_enabled(fast)
        tracemalloc.start()
        policy.plan(observation(seq, 1), steps=steps_list[-1])
        entry["tracemalloc_peak_mb"] = tracemalloc.get_traced_memory()[1] / 2 ** 20
        tracemalloc.stop()
    load_end, rate_end = os.getloadavg(), matmul_gflops()
    report = {"rows": rows, "machine": describe(), "threads": args.threads,
              "device": args.device, "observation": seq[3], "frame_cache": cache,
              "matmul_gflops": rate_start, "matmul_gflops_end": rate_end,
              "load_average": [load_start, load_end], "interleaved_rounds": args.repeats,
              "reference": f"{reference.label} N={reference.steps}",
              "methods": info, "references": extra}
    print_tables(report, steps_list)
    if args.json:
        print(json.dumps(report))
    return 0


def pick_reference(subjects: list[Subject], text: str) -> Subject:
    """The subject named by ``--reference`` (METHOD:N), or the first one timed."""
    method, _, steps = str(text).partition(":")
    for sub in subjects:
        if sub.label == method and str(sub.steps) == steps:
            return sub
    return subjects[0]


def print_tables(r: dict, steps_list) -> None:
    info, rate = r["methods"], r["matmul_gflops"]
    start, end = r["load_average"]
    print(f"Machine: {r['machine']}; torch threads {r['threads']}; device {r['device']}; "
          f"observation: {r['observation']}; frame cache {'on' if r['frame_cache'] else 'off'}; "
          f"{r['interleaved_rounds']} interleaved rounds; load average (1, 5, 15 min) "
          f"{start[0]:.2f}, {start[1]:.2f}, {start[2]:.2f} at the start and {end[0]:.2f}, "
          f"{end[1]:.2f}, {end[2]:.2f} at the end; fp32 matmul {rate:.1f} GFLOP/s at the start "
          f"and {r['matmul_gflops_end']:.1f} at the end\n")
    print(f"Ratio: a plan's time over {r['reference']}'s in the same round, median [quartiles] "
          f"over the rounds.\n")
    print("| method | weights | parameters | " + " | ".join(
        f"N={n} median (p95) ms | N={n} ratio" for n in steps_list)
        + " | floor @ N=5 ms | measured/floor |")
    print("|" + "---|" * (5 + 2 * len(steps_list)))
    ratio = {(row["method"], row["steps"]): row["ratio_to_reference"] for row in r["rows"]
             if row["runtime"] == "torch"}
    for name, e in info.items():
        cells = " | ".join(f"{e['ms'][n]:.2f} ({e['p95'][n]:.2f}) | {_ratio(ratio[name, n])}"
                           for n in steps_list)
        n5 = 5 if 5 in e["flops"] else steps_list[-1]
        floor = e["flops"][n5]["total"] / (rate * 1e9) * 1e3
        print(f"| {name} | {e['weights']} | {e['params']['total']:,} | {cells} | {floor:.3f} | "
              f"{e['ms'][n5] / floor if floor else float('nan'):.0f}x |")
    for label, e in r["references"].items():
        print(f"\n{label} ({e['params']:,} parameters): " + ", ".join(
            f"N={n} {m:.2f} ms (p95 {p:.2f}), ratio {_ratio(e['ratio'][n])}"
            for n, (m, p) in e["ms"].items()))
        if "stages" in e:
            print(f"{label} at N=5, median per stage (ms): " + ", ".join(
                f"{k} {v:.2f}" for k, v in e["stages"].items()))
    for name in ("stepnav", "nomad"):
        if name not in info:
            continue
        e = info[name]
        n = e["stage_steps"]
        print(f"\n{name} at N={n}, median per stage (ms): " + ", ".join(
            f"{k} {v:.2f}" for k, v in e["stages"].items()))
        print(f"{name} parameters: " + ", ".join(f"{k} {v:,}" for k, v in e["params"].items()))
        print(f"{name} FLOPs of one replan at N={n}: " + ", ".join(
            f"{k} {v / 1e6:.1f} M (floor {v / (rate * 1e9) * 1e3:.3f} ms)"
            for k, v in e["network_flops"].items()))
    print("\n| method | RSS growth MB | tracemalloc peak of one plan MB |")
    print("|---|---|---|")
    for name, e in info.items():
        print(f"| {name} | {e['rss_growth_mb']:.1f} | {e['tracemalloc_peak_mb']:.2f} |")


def _ratio(q: dict) -> str:
    return f"{q['median']:.2f} [{q['q1']:.2f}, {q['q3']:.2f}]"


if __name__ == "__main__":
    sys.exit(main())
