"""The simulator's subcommands: ``scenes``, ``collect``, ``relabel``, ``eval``, ``demo`` and
``pipeline`` (training recipes).

Each handler imports what it needs when it runs, so that building the parser stays instant.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from stepnav.arguments import (PLAN_WEIGHT_HELP, add_backend_args, comma_list, eval_steps,
                               jpeg_quality, positive_count, writable_folder)


def _demo(args: argparse.Namespace) -> int:
    from sim.pipelines.demo import run_demo

    summary = run_demo(Path(args.out), seconds=args.seconds, rerun_path=args.rerun)
    print(f"wrote {summary['frames']} frames to {summary['frames_dir']} and {summary['recording']}; "
          f"travelled {summary['distance_m']:.2f} m, collided: {summary['collided']}")
    return 0


def _add_demo(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("demo", help="drive the Jackal along a scripted path in scene.xml, "
                                    "writing camera frames (PNG) and a rerun recording")
    p.add_argument("--out", default="runs/demo", help="output folder (default: runs/demo)")
    p.add_argument("--seconds", type=float, default=12.0, help="sim time to drive (default: 12)")
    p.add_argument("--rerun", default=None, help="recording path (default: OUT/demo.rrd)")
    p.set_defaults(handler=_demo)


def _scenes(args: argparse.Namespace) -> int:
    import json

    from scenarios import check_kind, check_seed
    from scenarios.randomize import distribution
    from scenarios.splits import parse_seeds

    check_kind(args.kind)
    distribution(args.randomization)
    if args.action == "preview":
        from sim.pipelines.scene_tools import preview

        seed = check_seed(args.seed)
        info = preview(args.kind, seed, Path(args.out), args.randomization)
        print(f"wrote {info['out']}: {args.kind} seed {seed}, path {info['path_length_m']:.1f} m, "
              f"{info['geoms']} geoms, {info['agents']} agents")
        return 0
    from sim.pipelines.scene_tools import stats

    report = stats(args.kind, parse_seeds(args.seeds), args.randomization)
    if args.json:
        print(json.dumps(report, indent=2))
        return 0
    print(f"{report['scenes']} {report['kind']} scenes ({report['randomization']})")
    print(f"  generation  median {report['generate_ms_median']:.1f} ms")
    print(f"  compilation median {report['compile_ms_median']:.1f} ms "
          f"(generation + compilation at most {report['total_ms_max']:.0f} ms)")
    print(f"  feasible    {report['feasible']}/{report['scenes']}")
    print(f"  path        median {report['path_m_median']:.1f} m, straight "
          f"{report['straight_m_median']:.1f} m, detour x{report['detour_ratio_median']:.2f}")
    print(f"  geoms       median {report['geoms_median']:.0f}, agents {report['agents_median']:.0f}")
    return 0


def _add_scenes(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("scenes", help="procedural scenes: preview one, or time and check many")
    acts = p.add_subparsers(dest="action", required=True, metavar="ACTION")
    for name, text in (("preview", "top-down map beside the robot's first camera view (PNG)"),
                       ("stats", "generation and compile times and feasibility over seeds")):
        a = acts.add_parser(name, help=text)
        a.add_argument("--kind", required=True, help="indoor or urban")
        a.add_argument("--randomization", default="basic", help="basic, adaptation, dynamics, crowd or stress (default: basic)")
        if name == "preview":
            a.add_argument("--seed", type=int, default=0, help="scene seed (default: 0)")
            a.add_argument("--out", default="scene.png", help="PNG path (default: scene.png)")
        else:
            a.add_argument("--seeds", default="0-99", help="e.g. 0-99 or 1,4,10-12 (default: 0-99)")
            a.add_argument("--json", action="store_true", help="print the figures as JSON")
        a.set_defaults(handler=_scenes)


def _collect(args: argparse.Namespace) -> int:
    from sim.pipelines.collect import collect

    kinds = list(comma_list(args.kinds, "kinds"))
    positive_count(args.episodes, "episodes")
    out = writable_folder(args.out, "out")
    summary = collect(kinds, args.split, args.episodes, out, workers=args.workers,
                      randomization=args.randomization, start=args.start,
                      progress=not args.no_progress, replicas=args.replicas, noise=args.noise,
                      backend=args.backend, address=args.address, driver=args.driver,
                      beta=args.beta, checkpoints=args.checkpoints,
                      plan_weight=args.plan_weight)
    print(f"{summary['trajectories']} of {summary['episodes']} episodes are trajectories in "
          f"{args.out}; failed: {summary['failed'] or 'none'}")
    return 0


def _add_collect(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("collect", help="expert demonstrations in the GNM trajectory format")
    p.add_argument("--kinds", default="indoor,urban", help="scene kinds (default: indoor,urban)")
    p.add_argument("--split", default="train", help="train or val (default: train)")
    p.add_argument("--episodes", type=int, required=True, help="seeds per kind")
    p.add_argument("--workers", type=int, default=1,
                   help="episodes at once: processes, or Ray tasks (default: 1)")
    p.add_argument("--out", default="data/sim", help="dataset folder (default: data/sim)")
    p.add_argument("--randomization", default="basic", help="(default: basic)")
    p.add_argument("--start", type=int, default=0, help="first seed to consider (default: 0)")
    p.add_argument("--replicas", type=int, default=0,
                   help="extra drives of each seed with turn-rate noise, for recoveries (default: 0)")
    p.add_argument("--noise", type=float, default=0.3,
                   help="std of the replicas' turn-rate noise, rad/s (default: 0.3)")
    p.add_argument("--driver", default="expert",
                   help="who drives: the expert, or a registered method whose every plan the "
                        "expert labels (DAgger data; --replicas drives per seed) (default: expert)")
    p.add_argument("--beta", type=float, default=0.0,
                   help="with a learned driver: share of plan slots the expert drives (default: 0)")
    p.add_argument("--checkpoints", default="checkpoints",
                   help="the learned driver's checkpoint folder (default: checkpoints)")
    p.add_argument("--plan-weight", type=float, default=None,
                   help="with a learned driver: " + PLAN_WEIGHT_HELP)
    add_backend_args(p)
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.set_defaults(handler=_collect)


def _relabel(args: argparse.Namespace) -> int:
    from sim.pipelines.relabel import relabel

    t = relabel(Path(args.data), workers=args.workers, progress=not args.no_progress)
    print(f"{t['relabelled']} of {t['trajectories']} trajectories relabelled ({t['current']} "
          f"were current); frames with an empty label: {t['empty_before']} before, "
          f"{t['empty_after']} after; median share of cells changed "
          f"{t['median_cells_changed']:.4f}")
    return 0


def _add_relabel(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("relabel", help="a collected dataset's success-field labels, computed "
                                       "again with today's definition (no new drives)")
    p.add_argument("--data", default="data/sim", help="dataset folder (default: data/sim)")
    p.add_argument("--workers", type=int, default=1, help="processes (default: 1)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.set_defaults(handler=_relabel)


def _eval(args: argparse.Namespace) -> int:
    from sim.pipelines.evaluate import EvalSpec, run

    steps = eval_steps(args.steps)
    positive_count(args.episodes, "episodes")
    jpeg_quality(args.camera_jpeg, "camera-jpeg")
    writable_folder(args.out, "out")
    spec = EvalSpec(methods=comma_list(args.methods, "methods"), tasks=comma_list(args.tasks, "tasks"),
                    kinds=comma_list(args.kinds, "kinds"), episodes=args.episodes, groups=args.groups,
                    steps=steps, latency=args.latency, checkpoints=args.checkpoints,
                    device=args.device, plan_weight=args.plan_weight, split=args.split,
                    threads=args.threads, camera_jpeg=args.camera_jpeg,
                    runtime=args.runtime)
    run(spec, Path(args.out), workers=args.workers, progress=not args.no_progress,
        rerun=args.rerun, backend=args.backend, address=args.address)
    print((Path(args.out) / "table.md").read_text())
    return 0


def _add_eval(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("eval", help="closed-loop evaluation with SR, SPL, collision and snap")
    p.add_argument("--methods", default="stepnav,flownav", help="(default: stepnav,flownav)")
    p.add_argument("--tasks", default="basic,adaptation",
                   help="any of basic, adaptation (appearance), dynamics, crowd, stress (all shifts at once) (default: basic,adaptation, the paper's two)")
    p.add_argument("--kinds", default="indoor,urban", help="(default: indoor,urban)")
    p.add_argument("--episodes", type=int, default=3, help="seeds per cell (default: 3)")
    p.add_argument("--split", default="test",
                   help="test, or val to tune a setting on other seeds (default: test)")
    p.add_argument("--groups", type=int, default=3, help="disjoint seed groups (default: 3)")
    p.add_argument("--steps", default="5", help="refinement steps, e.g. 1,2,3,5,10; 'published': "
                   "each method's paper's count (StepNav 5, NoMaD 10, NaviBridger 10, FlowNav 2) "
                   "(default: 5)")
    p.add_argument("--latency", default="fixed", help="fixed or measured (default: fixed)")
    p.add_argument("--plan-weight", type=float, default=None,
                   help=PLAN_WEIGHT_HELP + "; the expert's plans always run as they come")
    p.add_argument("--checkpoints", default="checkpoints", help="(default: checkpoints)")
    p.add_argument("--device", default="cpu", help="auto, cpu or cuda (default: cpu)")
    p.add_argument("--threads", type=int, default=1,
                   help="torch threads of each learned policy, in process, in a worker or a Ray "
                        "task alike; an episode repeats only at the same count (default: 1)")
    p.add_argument("--workers", type=int, default=1,
                   help="episodes at once: processes, or Ray tasks (default: 1)")
    p.add_argument("--runtime", choices=("torch", "onnx"), default="torch",
                   help="where a learned StepNav's networks run: PyTorch or onnxruntime "
                        "(stepnav.runtime; default: torch)")
    p.add_argument("--camera-jpeg", type=int, default=None, metavar="QUALITY",
                   help="pass the camera frames through JPEG at this quality, as the simulated "
                        "vehicle's camera side channel does (90) for stepnav hil eval "
                        "(default: the rendered frames)")
    p.add_argument("--out", default="results", help="(default: results)")
    p.add_argument("--rerun", default=None, help="record the first episode run to this .rrd")
    add_backend_args(p)
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.set_defaults(handler=_eval)


def _pipeline(args: argparse.Namespace) -> int:
    from sim.pipelines.recipe import Runner, load

    runner = Runner(load(args.recipe), args.workdir)
    writable_folder(runner.workdir, "workdir")
    if args.until is not None:
        runner.recipe.stage(args.until)  # a bad name is refused before anything runs
    runner.run(until=args.until, dry_run=args.dry_run)
    return 0


def _add_pipeline(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("pipeline", help="a training recipe (recipes/*.toml): collection, "
                                        "training, DAgger rounds and shipping, stage by stage, "
                                        "resumed where it stopped")
    p.add_argument("recipe", help="the recipe, e.g. recipes/stepnav-sim.toml")
    p.add_argument("--workdir", default=None,
                   help="where the stages write (default: runs/NAME, NAME the recipe's)")
    p.add_argument("--until", default=None, metavar="STAGE",
                   help="stop after this stage (default: run them all)")
    p.add_argument("--dry-run", action="store_true",
                   help="say what each stage would do, and which are done, without running")
    p.set_defaults(handler=_pipeline)


def _paper(args: argparse.Namespace) -> int:
    from sim.pipelines.paper import read_records, write

    sources = comma_list(args.results, "results")
    also = comma_list(args.also, "also") if args.also else ()
    positive_count(args.steps, "steps")
    out = writable_folder(args.out, "out")
    records = read_records(sources)  # a folder without episodes is refused before any writing
    more = [read_records([folder]) for folder in also]
    write(records, out, sources, args.steps, more, also)
    print((out / "table.md").read_text())
    print((out / "claims.md").read_text())
    return 0


def _add_paper(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("paper", help="the paper's main table from evaluation folders, beside "
                                     "the paper's numbers, and its claims checked")
    p.add_argument("--results", default="results/main",
                   help="the stepnav eval output folder(s) of the table, comma-separated "
                        "(default: results/main)")
    p.add_argument("--also", default="results/steps,results/ablations",
                   help="folders whose episodes the convergence and ablation claims read too, "
                        "each paired within itself; '' for none "
                        "(default: results/steps,results/ablations)")
    p.add_argument("--steps", type=int, default=5, help="refinement steps of the table (default: 5)")
    p.add_argument("--out", default="results/paper", help="(default: results/paper)")
    p.set_defaults(handler=_paper)


def add_parsers(sub: argparse._SubParsersAction) -> None:
    for add in (_add_demo, _add_scenes, _add_collect, _add_relabel, _add_eval, _add_pipeline,
                _add_paper):
        add(sub)
