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


def bridge_config(args: argparse.Namespace, **overrides):
    from hil.bridge import BridgeConfig

    return BridgeConfig(connect=args.connect, key_file=args.key, require_signing=args.require_signing,
                        system_id=args.system_id, target_system=args.target_system, **overrides)


def camera_config(args: argparse.Namespace):
    from hil.camera import CameraConfig

    return CameraConfig(args.camera, width=args.width, height=args.height) if args.camera else None


def sim_vehicle(args: argparse.Namespace) -> int:
    _logging(args)
    from hil import link
    from hil.vehicle import VehicleConfig, serve

    config = VehicleConfig(system_id=args.system_id, gcs_system_id=args.gcs_system_id,
                           gcs_timeout=args.gcs_timeout, setpoint_timeout=args.setpoint_timeout,
                           odometry_hz=args.odometry_hz)
    key = link.load_key(args.key) if args.key else None
    stopping = []
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: stopping.append(True))
    camera_port = None if args.camera_port < 0 else args.camera_port
    summary = serve(args.listen, camera_port, config, key, world=args.world, pose=args.pose,
                    camera_hz=args.camera_hz, should_stop=lambda: bool(stopping))
    print(json.dumps({"summary": summary}), flush=True)
    return 0


def run(args: argparse.Namespace) -> int:
    checkpoint = Path(args.checkpoint)
    if not checkpoint.exists():
        raise FileNotFoundError(f"--checkpoint {str(checkpoint)!r} does not exist")
    try:
        from stepnav import navigator
    except ImportError as exc:
        raise ValueError(f"the navigator is unavailable: stepnav.navigator cannot be imported ({exc}); "
                         "hil run drives the robot with it and has no substitute") from None
    drive = getattr(navigator, "run_on_base", None)
    if drive is None:
        raise ValueError("the navigator is unavailable: stepnav.navigator has no run_on_base(base, "
                         "checkpoint, goal) entry point")
    _logging(args)
    from hil.bridge import MavlinkBase, install_signal_stop
    from hil.link import MODE_GUIDED

    with MavlinkBase(bridge_config(args), camera_config(args)) as base:
        install_signal_stop(base)
        if args.arm:
            base.set_mode(MODE_GUIDED)
            base.arm()
        base.reset()
        try:
            drive(base, checkpoint, goal=(args.goal_x, args.goal_y))
        finally:
            base.stop()
    return 0


def check(args: argparse.Namespace) -> int:
    _logging(args)
    from hil.check import CheckConfig, run_checks

    config = CheckConfig(speed=args.speed, distance=args.distance)
    confirm = None if args.yes else _ask
    report = run_checks(bridge_config(args), camera_config(args), Path(args.out), config, confirm=confirm)
    failed = [c["name"] for c in report["checks"] if not c["passed"]]
    print(f"{len(report['checks']) - len(failed)}/{len(report['checks'])} checks passed; "
          f"report: {args.out}/report.md" + (f"; failed: {', '.join(failed)}" if failed else ""))
    return 0 if not failed else 1


def _ask(question: str) -> bool:
    if not sys.stdin.isatty():
        return False
    return input(f"{question} [y/N] ").strip().lower() in ("y", "yes")


def stop(args: argparse.Namespace) -> int:
    """Zero velocity and a forced disarm straight to the vehicle, whoever else is driving it."""
    _logging(args)
    from hil import link
    from hil.link import mavlink as M
    from hil.link import mavutil

    key = link.load_key(args.key) if args.key else None
    conn = mavutil.mavlink_connection(args.connect, source_system=args.system_id,
                                      source_component=M.MAV_COMP_ID_MISSIONPLANNER + 1,
                                      dialect="ardupilotmega")
    conn.first_byte = False
    if key is not None:
        link.setup_signing(conn.mav, key, link_id=3)
    t0 = time.monotonic()
    try:
        for attempt in range(args.retries):
            for _ in range(3):  # zero first: it stops the wheels even before the disarm lands
                conn.mav.set_position_target_local_ned_send(
                    0, args.target_system, M.MAV_COMP_ID_AUTOPILOT1, M.MAV_FRAME_BODY_NED,
                    link.VELOCITY_YAW_RATE_MASK, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0)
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

    path = Path(args.out)
    if path.exists() and not args.force:
        raise ValueError(f"--out {str(path)!r} exists; pass --force to replace it")
    link.write_key(path)
    print(f"wrote a 32-byte signing key to {path} (mode 600); keep it out of the repository")
    return 0


def finite_pose(text: str) -> tuple[float, float, float]:
    parts = text.split(",")
    try:
        values = tuple(float(p) for p in parts)
    except ValueError:
        values = ()
    if len(values) != 3 or not all(math.isfinite(v) for v in values):
        raise argparse.ArgumentTypeError(f"expected x,y,yaw in metres and radians, got {text!r}")
    return values
