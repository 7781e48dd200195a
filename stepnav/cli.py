"""The StepNav stack: simulate, collect, train, evaluate and drive the Jackal.

Each package declares its own subcommands (sim/pipelines/cli.py, stepnav/training/cli.py,
hil/cli.py); each handler imports what it needs when it runs, so that `stepnav --help` stays
instant and the robot never loads the simulator.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path


def _export(args: argparse.Namespace) -> int:
    from stepnav.arguments import writable_folder
    from stepnav.export import export

    writable_folder(args.out, "out")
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
    from hil import cli as hil_cli
    from sim.pipelines import cli as sim_cli
    from stepnav.training import cli as training_cli

    parser = argparse.ArgumentParser(prog="stepnav", description=__doc__.split("\n")[0])
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    sim_cli.add_parsers(sub)
    hil_cli.add_parser(sub)
    training_cli.add_parsers(sub)
    _add_export(sub)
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
