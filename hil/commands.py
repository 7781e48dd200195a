"""What the ``stepnav hil ...`` subcommands do; stepnav/cli.py only declares their arguments."""

from __future__ import annotations

import argparse
import json
import logging
import math
import signal
import sys
import time
from pathlib import Path


def _logging(args: argparse.Namespace) -> None:
    logging.basicConfig(level=logging.DEBUG if getattr(args, "verbose", False) else logging.INFO,
                        format="%(asctime)s %(name)s %(levelname)s %(message)s", stream=sys.stderr)
    # PyOpenGL (under MuJoCo's EGL) says at import that its optional accelerator is missing
    logging.getLogger("OpenGL").setLevel(logging.WARNING)


def _warn(text: str) -> None:
    logging.getLogger("hil").warning(text)


def signing_key(path) -> bytes | None:
    """The key of ``--key``, read and checked before anything connects (None without one)."""
    if path is None:
        return None
    from hil import link

    try:
        return link.load_key(path)
    except (FileNotFoundError, ValueError) as exc:
        raise ValueError(f"--key: {exc}") from None


def bridge_config(args: argparse.Namespace, **overrides):
    """The bridge's settings from the link arguments, each checked: a bad connection string or
    key file is a one-line error before anything connects."""
    from hil.addresses import check_connect, check_signing

    check_connect(args.connect)
    check_signing(args.connect, "--connect", signing_key(args.key), args.unsigned, _warn)
    from hil.bridge import BridgeConfig
    return BridgeConfig(connect=args.connect, key_file=args.key, require_signing=args.require_signing,
                        system_id=args.system_id, target_system=args.target_system, **overrides)


def camera_config(args: argparse.Namespace):
    from hil.camera import CameraConfig

    if args.depth and not args.camera:
        raise ValueError("--depth needs --camera: depth is read aligned to the colour frames")
    return CameraConfig(args.camera, width=args.width, height=args.height,
                        depth=args.depth) if args.camera else None


def sim_vehicle(args: argparse.Namespace) -> int:
    _logging(args)
    from hil.params import parse_assignment
    from hil.vehicle import VehicleConfig, serve

    params = tuple(parse_assignment(a) for a in args.param)
    origin = {}
    if args.origin is not None:
        parts = str(args.origin).split(",")
        try:
            origin["origin"] = tuple(float(v) for v in parts)
        except ValueError:
            parts = []
        if len(parts) != 3:
            raise ValueError(f"--origin must be LAT,LON,ALT in degrees and metres, got {args.origin!r}")
    try:
        config = VehicleConfig(system_id=args.system_id, setpoint_timeout=args.setpoint_timeout,
                               odometry_hz=args.odometry_hz, odometry=not args.no_odometry,
                               params=params, start_on_arm=args.start_on_arm, **origin)
    except ValueError as exc:  # a field's message, named as its option: system_id -> --system-id
        name, _, rest = str(exc).partition(" ")
        raise ValueError(f"--{name.replace('_', '-')} {rest}") from None
    key = signing_key(args.key)
    from hil.addresses import check_listen, check_signing

    check_listen(args.listen)
    check_signing(args.listen, "--listen", key, args.unsigned, _warn)
    stopping = []
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: stopping.append(True))
    camera_port = None if args.camera_port == -1 else args.camera_port  # -1: no camera
    summary = serve(args.listen, camera_port, config, key, world=args.world, pose=args.pose,
                    camera_hz=args.camera_hz, should_stop=lambda: bool(stopping), scene=args.scene,
                    seed=args.seed, randomization=args.randomization, depth=args.depth,
                    camera_quality=args.camera_quality)
    print(json.dumps({"summary": summary}), flush=True)
    return 0


def reads_depth(method: str, option: str = "--method") -> bool:
    """Whether ``method`` reads a depth camera; one that plans on the simulator's map, which a
    MAVLink base does not give, is refused, named as ``option``."""
    from stepnav import methods

    spec = methods.get(method)  # an unknown name fails before any file is looked for
    source = spec.runtime.get("field_source", "learned")
    if source not in ("learned", "depth"):
        raise ValueError(f"{option} {method} plans on the simulator's map, which a "
                         f"MAVLink base does not give; evaluate it with stepnav eval")
    return source == "depth" or any(spec.runtime.get(k) for k in ("relax_depth", "stop_depth"))


def load_run_policy(args: argparse.Namespace):
    from stepnav import methods

    depth = reads_depth(args.method)
    if depth and not getattr(args, "depth", None):
        raise ValueError(f"--method {args.method} reads a depth camera: give --depth URL, the "
                         f"depth stream aligned to --camera (stepnav hil sim-vehicle --depth "
                         f"serves one)")
    runtime = {"device": args.device}
    if args.steps is not None:
        runtime["steps"] = args.steps
    if getattr(args, "runtime", "torch") != "torch":
        from stepnav.methods import check_runtime

        check_runtime(args.runtime, [args.method])
        runtime["runtime"] = args.runtime
    if args.checkpoint is not None:
        path = Path(args.checkpoint)
        if not path.is_file():
            raise FileNotFoundError(f"--checkpoint {str(path)!r} does not exist (train one with: "
                                    f"stepnav train --method {args.method} --out {path})")
        return methods.load_policy(args.method, path, **runtime)
    return methods.load_policy(args.method, checkpoints=args.checkpoints, **runtime)


def parse_goal(text: str) -> tuple[float, float]:
    parts = str(text).split(",")
    try:
        values = tuple(float(p) for p in parts)
    except ValueError:
        values = ()
    if len(values) != 2 or not all(math.isfinite(v) for v in values):
        raise ValueError(f"--goal must be X,Y in metres, got {text!r}")
    return values


def check_route(targets, start_xy) -> None:
    """Every hop of the route (from the start to the first subgoal, then between subgoals) lies
    within the goal range the policy was trained on: beyond it a plan is an extrapolation (a
    905 m waypoint for a 300 m goal), every plan is rejected and the robot sits still."""
    import numpy as np

    from stepnav.plan import GOAL_RANGE_M

    points = np.vstack([np.asarray(start_xy, float)[None], np.asarray(targets, float)])
    hops = np.linalg.norm(np.diff(points, axis=0), axis=1)
    far = np.flatnonzero(hops > GOAL_RANGE_M + 1e-9)
    if len(far):
        k = int(far[0])
        raise ValueError(f"--goal: {'the goal' if len(targets) == 1 else f'subgoal {k + 1}'} "
                         f"lies {hops[k]:.1f} m from {'the start' if k == 0 else 'the one before'}"
                         f", beyond the {GOAL_RANGE_M:g} m goal range the policy was trained on: give "
                         f"subgoals in between (repeat --goal X,Y)")


def goal_in_odometry(goal: tuple[float, float], start_pose, frame: str):
    """The goal in the odometry frame (ENU): ``start`` goals are FLU offsets from ``start_pose``."""
    import numpy as np

    g = np.asarray(goal, float)
    if frame == "odom":
        return g
    if frame != "start":
        raise ValueError(f"--goal-frame must be 'start' or 'odom', got {frame!r}")
    x, y, yaw = (float(v) for v in start_pose)
    c, s = math.cos(yaw), math.sin(yaw)
    return np.array([x + c * g[0] - s * g[1], y + s * g[0] + c * g[1]])


def summarise(trace, goal, seconds: float) -> dict:
    import numpy as np

    final = trace.poses[-1] if trace.poses else np.full(3, math.nan)
    return {"outcome": trace.outcome, "goal": [round(float(v), 4) for v in goal],
            "final_pose": [round(float(v), 4) for v in final],
            "final_distance_m": round(float(np.linalg.norm(np.asarray(goal) - final[:2])), 4),
            "seconds": round(seconds, 3), "ticks": len(trace.stamps), "plans": len(trace.compute_ms),
            "plan_ms_median": round(float(np.median(trace.compute_ms)), 3) if trace.compute_ms else None,
            "rejected_plans": len(trace.rejected), "subgoals_passed": trace.subgoals_passed}


def run(args: argparse.Namespace) -> int:
    """The navigator over MAVLink: load the policy, connect, optionally arm, drive to the goal."""
    from stepnav.arguments import writable_file

    if args.out:
        writable_file(args.out, "out")  # the summary of a drive is not lost after it
    goals = [parse_goal(g) for g in (args.goal or ["5,0"])]
    if args.goal_frame == "start":  # checked before connecting; odometry goals once it is known
        check_route(goals, (0.0, 0.0))
    if not args.camera:
        raise ValueError("--camera is required: the policy plans from camera frames")
    if args.max_plans < 1:
        raise ValueError(f"--max-plans must be a positive integer, got {args.max_plans}")
    if args.command_latency is not None and not 0 <= args.command_latency < 1:
        raise ValueError(f"--command-latency must be in [0, 1) s, got {args.command_latency}")
    bridge = bridge_config(args)  # the link and its key, checked before anything is loaded
    _logging(args)
    policy = load_run_policy(args)  # before connecting: a missing checkpoint never arms the robot
    from hil.bridge import CommandRejected, MavlinkBase, install_signal_stop
    from hil.link import MODE_GUIDED
    from stepnav.navigator import Navigator, NavigatorConfig, Waypoint

    from controllers.tracker import TrackerConfig

    with MavlinkBase(bridge, camera_config(args)) as base:
        install_signal_stop(base)
        start = base.reset()
        # The tracker compensates the command latency: given, or the link's, measured now.
        latency = (base.command_latency() if args.command_latency is None
                   else args.command_latency)
        logging.getLogger("hil.run").info("compensating %.1f ms of command latency", 1e3 * latency)
        # On hardware a plan takes effect when it is ready, so its latency is the time it took,
        # and the policy plans beside the control loop, which keeps its 50 Hz meanwhile.
        config = NavigatorConfig(latency="measured", planning="thread", max_plans=args.max_plans,
                                 plan_weight=args.plan_weight,
                                 tracker=TrackerConfig(command_latency=latency))
        route = [goal_in_odometry(g, start.pose, args.goal_frame) for g in goals]
        check_route(route, start.pose[:2])  # before arming
        if args.arm:
            base.set_mode(MODE_GUIDED)
            base.arm()
        t0 = time.monotonic()
        try:
            trace = Navigator(base, policy, config).run([Waypoint(t) for t in route])
        finally:
            base.stop()
            if args.arm:  # whatever ended the run, we armed it, so we disarm it
                base.advance(0.3)  # let the zero land before the disarm
                try:
                    base.disarm()
                except (TimeoutError, CommandRejected) as exc:
                    logging.getLogger("hil.run").error("disarm not confirmed: %s", exc)
        result = summarise(trace, route[-1], time.monotonic() - t0)
        result["command_latency_s"] = round(latency, 4)
        result["collision"] = base.collision  # what the vehicle reported, or the stall seen
    text = json.dumps(result)
    if args.out:
        from stepnav.atomic import write_text

        write_text(Path(args.out), text + "\n")
    print(text, flush=True)
    return 0 if trace.outcome == "success" else 1


def evaluate(args: argparse.Namespace) -> int:
    """``stepnav eval``'s episodes over MAVLink, each against its own simulated vehicle."""
    from stepnav.arguments import (comma_list, eval_steps, jpeg_quality, positive_count,
                                   writable_folder)

    methods = comma_list(args.methods, "methods")
    jpeg_quality(args.camera_jpeg, "camera-jpeg")
    for m in methods:
        if m != "expert":
            reads_depth(m, "--methods")  # the vehicle serves depth to a method that reads it
    positive_count(args.episodes, "episodes")
    steps = eval_steps(args.steps)  # a bad list is refused before any vehicle starts
    if args.max_plans is not None:
        positive_count(args.max_plans, "max-plans")
    against = None
    if args.against is not None:
        against = Path(args.against)
        if not (against / "episodes.jsonl").is_file():
            raise FileNotFoundError(f"--against {str(against)!r} holds no episodes.jsonl: give a "
                                    f"stepnav eval output folder")
    out = writable_folder(args.out, "out")
    _logging(args)
    from hil.evaluate import comparison_path, run
    from hil.evaluate import spec as eval_spec

    spec = eval_spec(latency=args.latency, methods=methods, tasks=comma_list(args.tasks, "tasks"),
                     kinds=comma_list(args.kinds, "kinds"), episodes=args.episodes,
                     groups=args.groups, steps=steps, checkpoints=args.checkpoints,
                     device=args.device, max_plans=args.max_plans, plan_weight=args.plan_weight,
                     split=args.split, threads=args.threads, camera_jpeg=args.camera_jpeg)
    run(spec, out, against=against, progress=not args.no_progress)
    print((out / "table.md").read_text())
    if against is not None:
        print(comparison_path(out, against).read_text())
    return 0


def check(args: argparse.Namespace) -> int:
    from stepnav.arguments import writable_folder

    writable_folder(args.out, "out")
    _logging(args)
    from hil.check import CheckConfig, run_checks

    config = CheckConfig(speed=args.speed, distance=args.distance)
    confirm = None if args.yes else _ask
    report = run_checks(bridge_config(args), camera_config(args), Path(args.out), config, confirm=confirm)
    checks = report["checks"]
    # what did not pass is named here, with its reason, not only in the report
    for c in checks:
        if not c["passed"]:
            print(f"{'SKIPPED' if c['skipped'] else 'FAIL'}: {c['name']}: {c['detail']}")
    passed = sum(bool(c["passed"]) for c in checks)
    skipped = sum(c["skipped"] for c in checks)
    print(f"{passed}/{len(checks)} checks passed, {skipped} skipped, overall {report['verdict']}; "
          f"report: {args.out}/report.md")
    return CHECK_EXIT[report["verdict"]]


# ``stepnav hil check``'s exit status: 2 stays the CLI's for bad arguments
CHECK_EXIT = {"PASS": 0, "FAIL": 1, "INCOMPLETE": 3}


def _ask(question: str) -> bool:
    if not sys.stdin.isatty():
        return False
    return input(f"{question} [y/N] ").strip().lower() in ("y", "yes")


def stop(args: argparse.Namespace) -> int:
    """Zero velocity and a forced disarm straight to the vehicle, whoever else is driving it."""
    from hil.addresses import check_connect, check_signing

    check_connect(args.connect)
    key = signing_key(args.key)
    # a stop is never refused: unsigned, off this machine, it is only warned of
    check_signing(args.connect, "--connect", key, True, _warn)
    _logging(args)
    from hil import link
    from hil.link import mavlink as M

    # Its own component and signing link, so it never shares a replay window with a running bridge.
    conn = link.open_connection(args.connect, args.system_id, M.MAV_COMP_ID_MISSIONPLANNER + 1, key, link_id=3)
    t0 = time.monotonic()
    try:
        for attempt in range(args.retries):
            for _ in range(3):  # zero first: it stops the wheels even before the disarm lands
                link.velocity_setpoint_send(conn.mav, 0, args.target_system, M.MAV_COMP_ID_AUTOPILOT1,
                                            0.0, 0.0, 0.0)
            conn.mav.command_long_send(args.target_system, M.MAV_COMP_ID_AUTOPILOT1,
                                       M.MAV_CMD_COMPONENT_ARM_DISARM, attempt, 0, link.FORCE_DISARM, 0, 0, 0, 0, 0)
            ack = conn.recv_match(type="COMMAND_ACK", blocking=True, timeout=0.3,
                                  condition=f"COMMAND_ACK.command=={M.MAV_CMD_COMPONENT_ARM_DISARM}")
            if ack is not None and ack.get_srcSystem() == args.target_system:
                ok = ack.result == M.MAV_RESULT_ACCEPTED
                print(f"stop: {'disarmed' if ok else 'disarm refused'} after "
                      f"{time.monotonic() - t0:.3f} s", flush=True)
                return 0 if ok else 1
    finally:
        conn.close()
    print(f"stop: zero sent but no disarm acknowledgement after {args.retries} tries", flush=True)
    return 1


def keygen(args: argparse.Namespace) -> int:
    from hil import link

    from stepnav.arguments import writable_file

    path = writable_file(args.out, "out")
    if path.exists() and not args.force:
        raise ValueError(f"--out {str(path)!r} exists; pass --force to replace it")
    link.write_key(path)
    print(f"wrote a 32-byte signing key to {path} (mode 600); keep it out of the repository")
    return 0
