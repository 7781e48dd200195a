"""The training subcommands: ``train`` and ``ship``. Handlers import torch when they run."""

from __future__ import annotations

import argparse
from pathlib import Path


def spacing_argument(text: str | None) -> float | dict | None:
    """--metric-waypoint-spacing: "0.25", or "recon=0.25,scand=0.38"."""
    if text is None:
        return None
    try:
        if "=" not in text:
            value = float(text)
        else:
            value = {k.strip(): float(v) for k, v in (part.split("=") for part in text.split(","))}
    except ValueError:
        raise ValueError(f"--metric-waypoint-spacing must be metres (0.25) or NAME=M pairs "
                         f"(recon=0.25,scand=0.38), got {text!r}") from None
    values = [value] if isinstance(value, float) else list(value.values())
    if not all(v > 0 for v in values):
        raise ValueError(f"--metric-waypoint-spacing must be positive, got {text!r}")
    return value


def _train(args: argparse.Namespace) -> int:
    from stepnav import methods
    from stepnav.arguments import writable_file
    from stepnav.config import split_assignments, with_overrides
    from stepnav.training.train import TrainConfig, train

    writable_file(args.out, "out")  # before an epoch is spent, not after
    spacing = spacing_argument(args.metric_waypoint_spacing)

    model_config = None
    if args.set:
        model_config = with_overrides(methods.get(args.method).default_config(),
                                      [a for part in args.set for a in split_assignments(part)])

    cfg = TrainConfig(epochs=args.epochs, batch_size=args.batch_size, lr=args.lr, seed=args.seed,
                      workers=args.workers, threads=args.threads, max_samples=args.max_samples,
                      device=args.device, lr_schedule=args.lr_schedule, init=args.init or "",
                      warm_start=args.warm_start or "", own_priors=args.own_priors,
                      freeze_encoder=args.freeze_encoder, checkpoint_s=args.checkpoint_every)
    summary = train(args.method, Path(args.data), Path(args.out), cfg, model_config=model_config,
                    resume=not args.no_resume,
                    progress=not args.no_progress,
                    metric_waypoint_spacing=spacing, dataset=args.dataset)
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
    p.add_argument("--set", action="append", default=[], metavar="FIELD=VALUE",
                   help="a model config field other than the method's default, e.g. "
                        "prior.selection=horizon or cfm.barrier_input=distance; repeat it, or "
                        "separate several by commas (stored in the checkpoint)")
    p.add_argument("--own-priors", type=float, default=0.0, metavar="SHARE",
                   help="share of samples whose structured prior is extracted from the model's "
                        "own field, as at inference, instead of the label's (default: 0)")
    p.add_argument("--freeze-encoder", action="store_true",
                   help="keep the --init or --warm-start encoder fixed and encode every frame "
                        "once before training (epochs cost the heads alone; no augmentation)")
    p.add_argument("--seed", type=int, default=0, help="(default: 0)")
    p.add_argument("--workers", type=int, default=0, help="loader processes (default: 0)")
    p.add_argument("--threads", type=int, default=0, help="torch threads (default: all cores)")
    p.add_argument("--max-samples", type=int, default=0, help="cap training samples (default: all)")
    p.add_argument("--device", default="auto", help="auto, cpu or cuda (default: auto)")
    p.add_argument("--dataset", default=None, metavar="NAME[,NAME...]",
                   help="the dataset under data_splits/ to train on, or several mixed (the "
                        "public layout: ROOT/NAME/<trajectory>/); default: dataset.json's, or "
                        "the only one")
    p.add_argument("--metric-waypoint-spacing", default=None, metavar="M|NAME=M[,NAME=M...]",
                   help="metres between frames, one per dataset when mixing several; default: "
                        "dataset.json's, else the public data config's (recon, scand, "
                        "go_stanford, sacson)")
    p.add_argument("--checkpoint-every", type=float, default=600.0, metavar="SECONDS",
                   help="training seconds between checkpoints inside an epoch, which a killed "
                        "run resumes from (default: 600; 0: after every step)")
    p.add_argument("--no-resume", action="store_true", help="start afresh even if --out exists")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.set_defaults(handler=_train)


def _ship(args: argparse.Namespace) -> int:
    from stepnav.arguments import writable_file
    from stepnav.checkpoint import ship

    writable_file(args.out, "out")

    notes = Path(args.notes).read_text() if args.notes else ""
    info = ship(Path(args.checkpoint), Path(args.out), notes, dtype=args.dtype)
    print(f"wrote {info['path']} ({info['bytes'] / 1e6:.1f} MB, {info['parameters']:,} "
          f"parameters) and its model card")
    return 0


def _add_ship(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("ship", help="a training checkpoint as a shipped model with its card")
    p.add_argument("--checkpoint", required=True, help="checkpoint written by stepnav train")
    p.add_argument("--out", required=True, help="e.g. checkpoints/stepnav-sim.pt")
    p.add_argument("--notes", default=None, help="Markdown file appended to the model card")
    p.add_argument("--dtype", default="float32",
                   help="storage precision of the weights: float32 or float16 (default: float32)")
    p.set_defaults(handler=_ship)


def add_parsers(sub: argparse._SubParsersAction) -> None:
    for add in (_add_train, _add_ship):
        add(sub)
