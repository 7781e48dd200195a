"""The StepNav stack: simulate, collect, train, evaluate and drive the Jackal.

Each subcommand imports what it needs inside its handler, so that `stepnav --help` stays instant
and the robot never loads the simulator.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

PLAN_WEIGHT_HELP = ("share of each new plan in the executed one, the rest the last executed plan "
                    "(default: 0.3, stepnav.navigator.LEARNED_PLAN_WEIGHT; 1 executes plans as "
                    "they come)")


def _demo(args: argparse.Namespace) -> int:
    from sim.demo import run_demo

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


def _add_hil(sub: argparse._SubParsersAction) -> None:
    def run_hil(args: argparse.Namespace) -> int:
        from hil import commands

        try:
            return getattr(commands, args.hil_command.replace("-", "_"))(args)
        except (TimeoutError, ConnectionError, RuntimeError) as exc:  # the vehicle, not the arguments
            print(f"stepnav hil {args.hil_command}: {exc}", file=sys.stderr)
            return 1

    p = sub.add_parser("hil", help="hardware in the loop: MAVLink bridge, simulated vehicle, checks")
    hil = p.add_subparsers(dest="hil_command", required=True, metavar="HIL_COMMAND")

    def link_args(q: argparse.ArgumentParser, camera: bool = True) -> None:
        q.add_argument("--connect", required=True,
                       help="pymavlink connection string, e.g. udpout:127.0.0.1:14550 or /dev/ttyTHS0,921600")
        q.add_argument("--key", default=None, help="MAVLink 2 signing key file (32 bytes or 64 hex digits, mode 600)")
        q.add_argument("--require-signing", action="store_true", help="refuse to run without signing")
        q.add_argument("--system-id", type=int, default=255, help="our system id (default: 255, a GCS)")
        q.add_argument("--target-system", type=int, default=1, help="the vehicle's system id (default: 1)")
        q.add_argument("--verbose", action="store_true")
        if camera:
            q.add_argument("--camera", default=None,
                           help="OpenCV VideoCapture source: device index, file, HTTP/RTSP URL or GStreamer pipeline")
            q.add_argument("--width", type=int, default=96, help="policy input width (default: 96)")
            q.add_argument("--height", type=int, default=96, help="policy input height (default: 96)")

    q = hil.add_parser("sim-vehicle", help="serve the simulator as an ArduPilot-Rover-like MAVLink vehicle")
    q.add_argument("--listen", default="udpin:127.0.0.1:14550",
                   help="udpin:HOST:PORT to serve MAVLink on; port 0 picks a free one (default: %(default)s)")
    q.add_argument("--camera-port", type=int, default=8554,
                   help="MJPEG-over-HTTP camera port on the same host; 0 picks a free one, -1 none (default: 8554)")
    q.add_argument("--camera-hz", type=float, default=None, help="camera rate (default: the simulator's, 4 Hz)")
    q.add_argument("--key", default=None, help="signing key file: with it, unsigned packets are rejected")
    q.add_argument("--world", choices=("default", "flat"), default="default",
                   help="robots/jackal/scene.xml or an empty 30 m arena, when no --scene (default: default)")
    q.add_argument("--scene", choices=("indoor", "urban"), default=None,
                   help="serve a procedural scene instead, with its moving agents, from its start pose")
    q.add_argument("--seed", type=int, default=0, help="scene seed (default: 0)")
    q.add_argument("--randomization", default="basic", help="scene randomisation (default: basic)")
    q.add_argument("--pose", type=float, nargs=3, default=None, metavar=("X", "Y", "YAW"),
                   help="start pose, ENU metres and radians (default: the scene's start, else the origin)")
    q.add_argument("--system-id", type=int, default=1)
    q.add_argument("--gcs-system-id", type=int, default=255, help="the only system id obeyed (default: 255)")
    q.add_argument("--gcs-timeout", type=float, default=1.5, help="GCS heartbeat failsafe, s (default: 1.5)")
    q.add_argument("--setpoint-timeout", type=float, default=1.0, help="stop without setpoints, s (default: 1.0)")
    q.add_argument("--odometry-hz", type=float, default=50.0, help="ODOMETRY rate (default: 50)")
    q.add_argument("--verbose", action="store_true")

    q = hil.add_parser("run", help="drive any MAVLink base with the navigator")
    link_args(q)
    q.add_argument("--method", default="stepnav", help="registered method (default: stepnav)")
    q.add_argument("--checkpoint", default=None,
                   help="policy checkpoint (default: CHECKPOINTS/<method>-sim.pt)")
    q.add_argument("--checkpoints", default="checkpoints", help="checkpoint folder (default: checkpoints)")
    q.add_argument("--steps", type=int, default=None, help="refinement steps (default: the method's)")
    q.add_argument("--device", default="auto", help="auto, cpu or cuda[:N] (default: auto)")
    q.add_argument("--goal", default="5,0", metavar="X,Y",
                   help="goal in metres; in the start frame (x forward, y left) unless --goal-frame odom "
                        "(default: 5,0)")
    q.add_argument("--goal-frame", choices=("start", "odom"), default="start",
                   help="start: relative to the robot's pose at start; odom: the odometry frame, ENU")
    q.add_argument("--max-plans", type=int, default=500,
                   help="give up after this many plans, 4 a second (default: 500, the paper's budget)")
    q.add_argument("--plan-weight", type=float, default=None, help=PLAN_WEIGHT_HELP)
    q.add_argument("--out", default=None, help="write the run's summary here as JSON")
    q.add_argument("--arm", action="store_true", help="switch to GUIDED and arm (never done without it)")

    q = hil.add_parser("check", help="pre-field-trial validation suite; writes report.json and report.md")
    link_args(q)
    q.add_argument("--out", default="runs/hil-check", help="report folder (default: runs/hil-check)")
    q.add_argument("--yes", action="store_true", help="run the motion checks without asking")
    q.add_argument("--speed", type=float, default=0.3, help="motion test speed, m/s (default: 0.3)")
    q.add_argument("--distance", type=float, default=1.0, help="motion test bound, m (default: 1.0)")

    q = hil.add_parser("stop", help="e-stop: zero velocity and a forced disarm sent straight to the vehicle")
    link_args(q, camera=False)
    q.add_argument("--retries", type=int, default=10)

    q = hil.add_parser("keygen", help="write a fresh 32-byte signing key (mode 600)")
    q.add_argument("--out", required=True, help="key file, outside the repository")
    q.add_argument("--force", action="store_true", help="replace an existing file")
    p.set_defaults(handler=run_hil)


def _scenes(args: argparse.Namespace) -> int:
    import json

    from scenarios import check_kind, check_seed
    from scenarios.randomize import distribution
    from scenarios.splits import parse_seeds

    check_kind(args.kind)
    distribution(args.randomization)
    if args.action == "preview":
        from sim.scene_tools import preview

        seed = check_seed(args.seed)
        info = preview(args.kind, seed, Path(args.out), args.randomization)
        print(f"wrote {info['out']}: {args.kind} seed {seed}, path {info['path_length_m']:.1f} m, "
              f"{info['geoms']} geoms, {info['agents']} agents")
        return 0
    from sim.scene_tools import stats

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
        a.add_argument("--randomization", default="basic", help="basic or adaptation (default: basic)")
        if name == "preview":
            a.add_argument("--seed", type=int, default=0, help="scene seed (default: 0)")
            a.add_argument("--out", default="scene.png", help="PNG path (default: scene.png)")
        else:
            a.add_argument("--seeds", default="0-99", help="e.g. 0-99 or 1,4,10-12 (default: 0-99)")
            a.add_argument("--json", action="store_true", help="print the figures as JSON")
        a.set_defaults(handler=_scenes)


def _train(args: argparse.Namespace) -> int:
    from stepnav.train import TrainConfig, train

    cfg = TrainConfig(epochs=args.epochs, batch_size=args.batch_size, lr=args.lr, seed=args.seed,
                      workers=args.workers, threads=args.threads, max_samples=args.max_samples,
                      device=args.device, lr_schedule=args.lr_schedule, init=args.init or "",
                      warm_start=args.warm_start or "")
    summary = train(args.method, Path(args.data), Path(args.out), cfg, resume=not args.no_resume,
                    progress=not args.no_progress,
                    metric_waypoint_spacing=args.metric_waypoint_spacing)
    if summary["rank"] != 0:  # under torchrun, rank 0 speaks for all
        return 0
    last = summary["history"][-1] if summary["history"] else {}
    print(f"wrote {summary['out']}: {len(summary['history'])} epochs, "
          f"train loss {last.get('train_loss', float('nan')):.4f}, "
          f"val loss {last.get('val_loss', float('nan')):.4f}, {summary['threads']} threads, "
          f"{summary['skipped']} trajectories skipped")
    return 0


def _add_train(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("train", help="train a method on a dataset in the GNM trajectory format")
    p.add_argument("--method", default="stepnav", help="registered method (default: stepnav)")
    p.add_argument("--data", required=True, help="dataset folder (trajectories + data_splits/)")
    p.add_argument("--out", required=True, help="checkpoint path, resumed when it exists")
    p.add_argument("--epochs", type=int, default=20, help="epochs in total (default: 20)")
    p.add_argument("--batch-size", type=int, default=64, help="(default: 64)")
    p.add_argument("--lr", type=float, default=1e-3, help="AdamW learning rate (default: 1e-3)")
    p.add_argument("--lr-schedule", choices=("constant", "cosine"), default="constant",
                   help="constant, or cosine decay to 0 over all steps (default: constant)")
    p.add_argument("--init", default=None, metavar="CHECKPOINT",
                   help="start from this checkpoint's weights and normalisation (same method "
                        "and config), e.g. to fine-tune on new data")
    p.add_argument("--warm-start", default=None, metavar="CHECKPOINT",
                   help="start from a checkpoint of another method or config: its frame encoder, "
                        "and for the same model class every tensor of equal name and shape")
    p.add_argument("--seed", type=int, default=0, help="(default: 0)")
    p.add_argument("--workers", type=int, default=0, help="loader processes (default: 0)")
    p.add_argument("--threads", type=int, default=0, help="torch threads (default: all cores)")
    p.add_argument("--max-samples", type=int, default=0, help="cap training samples (default: all)")
    p.add_argument("--device", default="auto", help="auto, cpu or cuda (default: auto)")
    p.add_argument("--metric-waypoint-spacing", type=float, default=None,
                   help="metres between frames, when the data has no dataset.json")
    p.add_argument("--no-resume", action="store_true", help="start afresh even if --out exists")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.set_defaults(handler=_train)


def _collect(args: argparse.Namespace) -> int:
    from sim.collect import collect

    kinds = [k.strip() for k in args.kinds.split(",") if k.strip()]
    if not kinds:
        raise ValueError(f"--kinds must list kinds separated by commas, got {args.kinds!r}")
    summary = collect(kinds, args.split, args.episodes, Path(args.out), workers=args.workers,
                      randomization=args.randomization, start=args.start,
                      progress=not args.no_progress, replicas=args.replicas, noise=args.noise,
                      backend=args.backend, address=args.address, driver=args.driver,
                      beta=args.beta, checkpoints=args.checkpoints,
                      plan_weight=plan_weight(args))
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
    _backend_args(p)
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.set_defaults(handler=_collect)


def _backend_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("--backend", default="local",
                   help="local (a process pool) or ray (one task per episode; pip install "
                        "'.[cluster]') (default: local)")
    p.add_argument("--address", default=None,
                   help="Ray cluster to join, e.g. auto or HOST:6379 (default: a local Ray "
                        "instance of --workers CPUs)")


def plan_weight(args: argparse.Namespace) -> float:
    """``--plan-weight``, or the navigator's default for learned plans (the argument's default
    is None so that parsing needs no import of the navigator)."""
    from stepnav.navigator import LEARNED_PLAN_WEIGHT

    return LEARNED_PLAN_WEIGHT if args.plan_weight is None else args.plan_weight


def _csv(text: str, what: str) -> tuple[str, ...]:
    items = tuple(x.strip() for x in text.split(",") if x.strip())
    if not items:
        raise ValueError(f"--{what} must list values separated by commas, got {text!r}")
    return items


def _eval(args: argparse.Namespace) -> int:
    from sim.evaluate import EvalSpec, run

    try:
        steps = tuple(int(s) for s in _csv(args.steps, "steps"))
    except ValueError:
        raise ValueError(f"--steps must list integers like 1,2,5,10, got {args.steps!r}") from None
    spec = EvalSpec(methods=_csv(args.methods, "methods"), tasks=_csv(args.tasks, "tasks"),
                    kinds=_csv(args.kinds, "kinds"), episodes=args.episodes, groups=args.groups,
                    steps=steps, latency=args.latency, checkpoints=args.checkpoints,
                    device=args.device, plan_weight=plan_weight(args), split=args.split)
    run(spec, Path(args.out), workers=args.workers, progress=not args.no_progress,
        rerun=args.rerun, backend=args.backend, address=args.address)
    print((Path(args.out) / "table.md").read_text())
    return 0


def _ship(args: argparse.Namespace) -> int:
    from stepnav.checkpoint import ship

    notes = Path(args.notes).read_text() if args.notes else ""
    info = ship(Path(args.checkpoint), Path(args.out), notes, dtype=args.dtype)
    print(f"wrote {info['path']} ({info['bytes'] / 1e6:.1f} MB, {info['parameters']:,} "
          f"parameters) and its model card")
    return 0


def _relabel(args: argparse.Namespace) -> int:
    from sim.relabel import relabel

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


def _add_ship(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("ship", help="a training checkpoint as a shipped model with its card")
    p.add_argument("--checkpoint", required=True, help="checkpoint written by stepnav train")
    p.add_argument("--out", required=True, help="e.g. checkpoints/stepnav-sim.pt")
    p.add_argument("--notes", default=None, help="Markdown file appended to the model card")
    p.add_argument("--dtype", default="float32",
                   help="storage precision of the weights: float32 or float16 (default: float32)")
    p.set_defaults(handler=_ship)


def _add_eval(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("eval", help="closed-loop evaluation with SR, SPL, collision and snap")
    p.add_argument("--methods", default="stepnav,flownav", help="(default: stepnav,flownav)")
    p.add_argument("--tasks", default="basic,adaptation", help="(default: basic,adaptation)")
    p.add_argument("--kinds", default="indoor,urban", help="(default: indoor,urban)")
    p.add_argument("--episodes", type=int, default=3, help="seeds per cell (default: 3)")
    p.add_argument("--split", default="test",
                   help="test, or val to tune a setting on other seeds (default: test)")
    p.add_argument("--groups", type=int, default=3, help="disjoint seed groups (default: 3)")
    p.add_argument("--steps", default="5", help="refinement steps, e.g. 1,2,3,5,10 (default: 5)")
    p.add_argument("--latency", default="fixed", help="fixed or measured (default: fixed)")
    p.add_argument("--plan-weight", type=float, default=None,
                   help=PLAN_WEIGHT_HELP + "; the expert's plans always run as they come")
    p.add_argument("--checkpoints", default="checkpoints", help="(default: checkpoints)")
    p.add_argument("--device", default="cpu", help="auto, cpu or cuda (default: cpu)")
    p.add_argument("--workers", type=int, default=1,
                   help="episodes at once: processes, or Ray tasks (default: 1)")
    p.add_argument("--out", default="results", help="(default: results)")
    p.add_argument("--rerun", default=None, help="record the first episode run to this .rrd")
    _backend_args(p)
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.set_defaults(handler=_eval)


def _export(args: argparse.Namespace) -> int:
    from stepnav.export import export

    manifest = export(Path(args.checkpoint), args.format, Path(args.out))
    print(f"wrote {', '.join(g['file'] for g in manifest['graphs'].values())} and manifest.json "
          f"to {args.out} ({manifest['method']}, {args.format})")
    return 0


def _add_export(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("export", help="a checkpoint's networks as ONNX (TensorRT) or TorchScript")
    p.add_argument("--checkpoint", required=True, help="e.g. checkpoints/stepnav-sim.pt")
    p.add_argument("--format", choices=("onnx", "torchscript"), default="onnx",
                   help="(default: onnx)")
    p.add_argument("--out", required=True, help="output folder (graphs and manifest.json)")
    p.set_defaults(handler=_export)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="stepnav", description=__doc__.split("\n")[0])
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for add in (_add_demo, _add_hil, _add_scenes, _add_collect, _add_relabel, _add_train,
                _add_ship, _add_eval, _add_export):
        add(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return args.handler(args)
    except (ValueError, FileNotFoundError, ImportError) as exc:  # ImportError: a missing extra
        parser.exit(2, f"stepnav {args.command}: error: {exc}\n")


if __name__ == "__main__":
    sys.exit(main())
