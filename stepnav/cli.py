"""The `stepnav` command. Each subcommand imports what it needs inside its handler, so that
`stepnav --help` stays instant and the robot never loads the simulator."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path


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


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="stepnav", description=__doc__.split("\n")[0])
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for add in (_add_demo,):
        add(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return args.handler(args)
    except (ValueError, FileNotFoundError) as exc:
        parser.exit(2, f"stepnav {args.command}: error: {exc}\n")


if __name__ == "__main__":
    sys.exit(main())
