"""Training any registered method on a dataset in the GNM trajectory format.

One epoch per pass over the training split, a validation loss on the test split after each,
and a checkpoint written atomically after each (so a killed run resumes from its last epoch).
The checkpoint stores the method's config, the waypoint normalisation, the data fingerprint
and the git commit; resuming refuses a different config or different data.

Launched by ``torchrun``, the same function trains data-parallel (stepnav/training/distributed.py):
``batch_size`` stays the global batch, each rank takes its share of it, and rank 0 alone logs
and writes the checkpoint.
"""

from __future__ import annotations

import itertools
import math
import os
import time
import warnings
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

from stepnav import checkpoint, methods
from stepnav.config import from_dict, to_dict
from stepnav.nets.normalisation import Normalisation
from stepnav.training import distributed
from stepnav.planning.success_field import SuccessFieldConfig
from stepnav.training.data import DataConfig, TrajectoryDataset, path_label_warning
from stepnav.training.warm_start import warm_start


@dataclass(frozen=True)
class TrainConfig:
    epochs: int = 20
    batch_size: int = 64
    lr: float = 1e-3
    weight_decay: float = 1e-4
    grad_clip: float = 1.0
    seed: int = 0
    workers: int = 0  # DataLoader processes; 0 loads in the training process
    threads: int = 0  # torch threads; 0 = every core this process may use
    max_samples: int = 0  # cap on training samples (0: all)
    device: str = "auto"
    lr_schedule: str = "constant"  # or "cosine": from lr to 0 over all epochs' steps
    init: str = ""  # a checkpoint of the same method and config to start from (fine-tuning)
    warm_start: str = ""  # a checkpoint of any method whose fitting weights start this one
    own_priors: float = 0.0  # share of samples whose prior comes from the model's own field
    # The encoder of the initial checkpoint kept as it is and run once over every frame before
    # the first step (its features cached by the loader): an epoch then costs the heads alone,
    # about a third of a full step, but frames are not augmented
    freeze_encoder: bool = False
    # Training seconds between checkpoints inside an epoch (0: after every step), so that a run
    # killed part way through a long epoch resumes at its last step, with the weights an
    # uninterrupted run would reach (the batches and the step generator's draws restored)
    checkpoint_s: float = 600.0

    def __post_init__(self):
        for name in ("epochs", "batch_size"):
            if getattr(self, name) < 1:
                raise ValueError(f"{name} must be >= 1, got {getattr(self, name)}")
        if not self.lr > 0:
            raise ValueError(f"lr must be positive, got {self.lr}")
        if self.lr_schedule not in ("constant", "cosine"):
            raise ValueError(f"lr_schedule must be constant or cosine, got {self.lr_schedule!r}")
        if not 0.0 <= self.own_priors <= 1.0:
            raise ValueError(f"own_priors must be a share in [0, 1], got {self.own_priors!r}")
        if self.freeze_encoder and not (self.init or self.warm_start):
            raise ValueError("freeze_encoder keeps a trained encoder: give --init or --warm-start")
        if not self.checkpoint_s >= 0:
            raise ValueError(f"checkpoint_s (--checkpoint-every) must be seconds >= 0, "
                             f"got {self.checkpoint_s!r}")
        if self.init and self.warm_start:
            raise ValueError("init and warm_start are exclusive: init continues a run of the same "
                             "method and config, warm_start starts another from its weights")

    def lr_at(self, step: int, total: int) -> float:
        """The learning rate of optimiser step ``step`` of ``total``: a function of the step
        alone, so that a resumed run follows the schedule of an uninterrupted one."""
        if self.lr_schedule == "constant":
            return self.lr
        return 0.5 * self.lr * (1.0 + math.cos(math.pi * min(step / max(total, 1), 1.0)))


def data_config_for(cfg) -> DataConfig:
    return DataConfig(grid=cfg.grid, plan=cfg.plan, prior=cfg.prior, context=cfg.context,
                      image_size=cfg.encoder.image_size, goal_sigma=cfg.goal_sigma,
                      visibility=getattr(cfg, "field_unseen_weight", 1.0) < 1.0,
                      islands=getattr(cfg, "field_island_weight", 1.0) != 1.0,
                      field_target=getattr(cfg, "field_target", "free"),
                      success=getattr(cfg, "success", SuccessFieldConfig()))


def _frozen_encode(encoder, device, batch: int = 256):
    """uint8 frames (N, S, S, 3) -> (N, D) float32 features of ``encoder`` in eval mode, as
    at inference (batch norm on its running statistics)."""
    from stepnav.nets.images import to_tensor

    encoder.eval()

    def encode(frames: np.ndarray) -> np.ndarray:
        out = []
        with torch.no_grad():
            for i in range(0, len(frames), batch):
                x = to_tensor(frames[i:i + batch], device)[:, None]
                out.append(encoder(x)[:, 0].float().cpu().numpy())
        return np.concatenate(out) if out else np.zeros((0, encoder.dim), np.float32)

    return encode


def _cores() -> int:
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:
        return os.cpu_count() or 1


def _to_device(batch: dict, device) -> dict:
    return {k: v.to(device, non_blocking=True) for k, v in batch.items()}


def _rank_seed(seed: int, world) -> int:
    # ranks draw different noise; rank 0 draws what a single process draws
    return seed + 1_000_003 * world.rank


def _run_record(ck: dict, path) -> dict:
    """What a model card says of an earlier run this one starts from."""
    return {k: ck.get(k) for k in ("data", "data_fingerprint", "git_commit", "history")} \
        | {"checkpoint": str(path)}


class _Batches(torch.utils.data.Sampler):
    """The batches ``DataLoader(batch_size=, sampler=, drop_last=)`` would draw from ``sampler``,
    from batch ``skip`` on: a resumed epoch loads none of the batches it had already taken."""

    def __init__(self, sampler, batch_size: int, drop_last: bool):
        self.batches = torch.utils.data.BatchSampler(sampler, batch_size, drop_last)
        self.skip = 0

    def __len__(self) -> int:
        return len(self.batches) - self.skip

    def __iter__(self):
        return itertools.islice(iter(self.batches), self.skip, None)


def evaluate(model, loader, device, seed: int, world=distributed.World()) -> float:
    """Mean validation loss over every rank's share; fixed draws (prior choice, t, noise) so
    epochs compare."""
    model.eval()
    gen = torch.Generator(device=device).manual_seed(_rank_seed(seed + 7919, world))
    total, n = 0.0, 0
    with torch.no_grad():
        for batch in loader:
            batch = _to_device(batch, device)
            out = model.loss(batch, gen)
            b = batch["waypoints"].shape[0]
            total += float(out["loss"]) * b
            n += b
    total, n = distributed.sum_all([total, n], world, device)
    return total / max(n, 1)


def train(method: str, data_dir: Path | str, out: Path | str, cfg: TrainConfig = TrainConfig(),
          model_config=None, resume: bool = True, progress: bool = True,
          metric_waypoint_spacing: float | dict | None = None, log=print,
          dataset=None) -> dict:
    from stepnav.policy import resolve_device

    world = distributed.from_env()
    with distributed.session(world, resolve_device(cfg.device)) as device:
        return _train(method, data_dir, out, cfg, model_config, resume, progress and world.main,
                      metric_waypoint_spacing, log if world.main else (lambda *_: None),
                      world, device, dataset)


def _train(method, data_dir, out, cfg, model_config, resume, progress, metric_waypoint_spacing,
           log, world, device, dataset=None) -> dict:
    from torch.utils.data import DataLoader, DistributedSampler, Subset
    from tqdm import tqdm

    spec = methods.get(method)
    if not spec.trainable:
        raise ValueError(f"method {method!r} differs from {spec.base!r} only at inference and "
                         f"runs from its checkpoint: train {spec.base!r} instead")
    model_cfg = model_config or spec.default_config()
    if cfg.freeze_encoder and getattr(model_cfg, "reads_current_frame", False):
        raise ValueError("freeze_encoder caches features, and field_lift or field_readout reads "
                         "the current frame itself: train it without --freeze-encoder")
    out = Path(out)
    rank_batch = distributed.rank_batch(cfg.batch_size, world)
    threads = cfg.threads or max(1, _cores() // world.local_size)  # ranks share the cores
    torch.set_num_threads(threads)
    torch.manual_seed(cfg.seed)

    dcfg = data_config_for(model_cfg)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        train_ds = TrajectoryDataset(data_dir, "train", dcfg, name=dataset,
                                     max_samples=cfg.max_samples,
                                     metric_waypoint_spacing=metric_waypoint_spacing,
                                     warn_labels=False)
        val_ds = TrajectoryDataset(data_dir, "test", dcfg, name=dataset,
                                   metric_waypoint_spacing=metric_waypoint_spacing,
                                   warn_labels=False)
    labels = path_label_warning(train_ds, val_ds)  # once for both splits
    for text in [str(w.message) for w in caught] + ([labels] if labels else []):
        log(f"warning: {text}")
    log(f"train {train_ds.report()}")
    log(f"val   {val_ds.report()}")
    if len(train_ds) == 0:
        raise ValueError(f"data {str(data_dir)!r} has no usable training samples")
    fingerprint = f"{train_ds.fingerprint}-{val_ds.fingerprint}"

    start_epoch, history, state, lineage = 0, [], None, []
    if out.exists() and resume:
        state = checkpoint.load(out, method=method, config=to_dict(model_cfg),
                                config_cls=type(model_cfg))
        if state.get("data_fingerprint") != fingerprint:
            raise ValueError(f"checkpoint {str(out)!r} was trained on other data (fingerprint "
                             f"{state.get('data_fingerprint')}, this data {fingerprint}); "
                             "use another --out or --no-resume")
        norm = from_dict(Normalisation, state["normalisation"])
        start_epoch, history = int(state["epoch"]), list(state["history"])
        lineage = list(state.get("lineage", []))
        within = int(state.get("epoch_step", 0))
        log(f"resuming {out} after epoch {start_epoch}"
            + (f" and {within} steps of epoch {start_epoch + 1}" if within else ""))
    elif cfg.init:
        # Fine-tuning keeps the initial model's normalisation: its outputs mean what they meant.
        initial = checkpoint.load(cfg.init, method=method, config=to_dict(model_cfg),
                                  config_cls=type(model_cfg))
        checkpoint.refuse_unfinished(initial, cfg.init, "starting another run from it")
        norm = from_dict(Normalisation, initial["normalisation"])
        # The runs this one continues, oldest first, for the model card.
        lineage = [*initial.get("lineage", []), _run_record(initial, cfg.init)]
        log(f"starting from {cfg.init} (epoch {initial.get('epoch')} of its run)")
    elif cfg.warm_start:
        initial = checkpoint.load(cfg.warm_start)
        checkpoint.refuse_unfinished(initial, cfg.warm_start, "starting another run from it")
        norm = from_dict(Normalisation, initial["normalisation"])  # the copied heads' units
        lineage = [*initial.get("lineage", []), _run_record(initial, cfg.warm_start)
                   | {"method": initial.get("method"), "start": "warm start"}]
    else:
        norm = Normalisation.fit(train_ds.all_waypoints())

    model = spec.build_model(model_cfg, norm).to(device)
    if cfg.own_priors:
        mc = model_cfg
        if not (getattr(mc, "prior_kind", "") == "structured" and getattr(mc, "field_kind", "")
                == "learned" and getattr(mc, "refinement", "") != "ddim"):
            raise ValueError(f"own_priors: method {method!r} refines no structured prior drawn "
                             "from a learned field")
        model.own_prior_share = cfg.own_priors  # validation draws the same mix, so it measures it
    if cfg.freeze_encoder:
        model.frame_encoder.requires_grad_(False)
    loss_fn = distributed.loss_fn(model, world, device)
    opt = torch.optim.AdamW([p for p in model.parameters() if p.requires_grad], lr=cfg.lr,
                            weight_decay=cfg.weight_decay)
    if state is not None:
        model.load_state_dict(state["model"])
        opt.load_state_dict(state["optimizer"])
    elif cfg.init:
        model.load_state_dict(initial["model"])
    elif cfg.warm_start:
        source = methods.get(initial["method"])
        source_model = source.build_model(from_dict(source.config_cls, initial["config"]), norm)
        source_model.load_state_dict(initial["model"])
        moved = warm_start(model, source_model.to(device))
        log(f"warm start from {cfg.warm_start} ({initial['method']}): "
            f"{len(moved['copied'])} tensors copied, {len(moved['kept'])} initialised afresh")

    if cfg.freeze_encoder:  # with the weights loaded above
        t0 = time.perf_counter()
        encode = _frozen_encode(model.frame_encoder, device)
        frames = train_ds.cache_features(encode) + val_ds.cache_features(encode)
        log(f"frozen encoder: {frames} frames encoded once in {time.perf_counter() - t0:.0f} s; "
            "frames are not augmented")

    # One permutation per epoch for all ranks; rank r takes every world.size-th sample, so
    # that its j-th batch is its share of the global batch j of a single process.
    sampler = DistributedSampler(train_ds, num_replicas=world.size, rank=world.rank,
                                 shuffle=True, seed=cfg.seed * 1000, drop_last=True)
    batches = _Batches(sampler, rank_batch, drop_last=len(train_ds) > cfg.batch_size)
    steps_per_epoch = len(batches)
    train_loader = DataLoader(train_ds, batch_sampler=batches, num_workers=cfg.workers,
                              persistent_workers=cfg.workers > 0)
    # Validation: disjoint shares without the padding DistributedSampler would add.
    val_share = Subset(val_ds, range(world.rank, len(val_ds), world.size))
    val_loader = DataLoader(val_share, batch_size=rank_batch, num_workers=cfg.workers) \
        if len(val_ds) else None
    commit = checkpoint.git_commit()
    step_gen = torch.Generator(device=device)
    # the training time of the run so far, interruptions left out
    before = history[-1]["wall_s"] if history else 0.0
    t_start = time.perf_counter() - float(state.get("wall_s", before) if state else before)
    # Inside an epoch only in one process: ranks draw from generators of their own, which a
    # checkpoint written by rank 0 alone does not hold
    within_epoch = world.size == 1

    def save(epochs_done: int, within: dict | None = None) -> None:
        if not world.main:  # the ranks hold the same weights: one writes them
            return
        checkpoint.save(out, {
            "method": method, "config": to_dict(model_cfg), "normalisation": to_dict(norm),
            "data_fingerprint": fingerprint, "git_commit": commit, "data": str(data_dir),
            "model": model.state_dict(), "optimizer": opt.state_dict(), "epoch": epochs_done,
            "history": history, "lineage": lineage, "train_config": to_dict(cfg),
            "dataset": train_ds.name, "field_labels": train_ds.label_source(),
            "threads": threads, "world_size": world.size,
            "wall_s": time.perf_counter() - t_start, **(within or {})})

    for epoch in range(start_epoch, cfg.epochs):
        # per-epoch seeds: a resumed run draws what an uninterrupted one would have
        sampler.set_epoch(epoch)
        step_gen.manual_seed(_rank_seed(cfg.seed * 1000 + epoch + 1, world))
        batches.skip, losses = 0, []
        if state is not None and epoch == start_epoch and state.get("epoch_step"):
            # inside an epoch: its batches from where it stopped, the generator as it was then
            batches.skip, losses = int(state["epoch_step"]), list(state["epoch_losses"])
            step_gen.set_state(state["step_generator"])
        model.train()
        bar = tqdm(train_loader, desc=f"{method} epoch {epoch + 1}/{cfg.epochs}",
                   disable=not progress, leave=False)
        saved = time.perf_counter()
        for i, batch in enumerate(bar, start=batches.skip):
            for group in opt.param_groups:
                group["lr"] = cfg.lr_at(epoch * steps_per_epoch + i, cfg.epochs * steps_per_epoch)
            batch = _to_device(batch, device)
            out_loss = loss_fn(batch, step_gen)
            opt.zero_grad(set_to_none=True)
            out_loss["loss"].backward()
            torch.nn.utils.clip_grad_norm_(model.parameters(), cfg.grad_clip)
            opt.step()
            losses.append(float(out_loss["loss"].detach()))
            bar.set_postfix(loss=f"{losses[-1]:.4f}")
            if within_epoch and i + 1 < steps_per_epoch \
                    and time.perf_counter() - saved >= cfg.checkpoint_s:
                save(epoch, {"epoch_step": i + 1, "epoch_losses": losses,
                             "step_generator": step_gen.get_state()})
                saved = time.perf_counter()
        val = evaluate(model, val_loader, device, cfg.seed, world) if val_loader else float("nan")
        # every rank takes as many steps, so the mean over ranks is the global batches' mean
        total, steps = distributed.sum_all([float(np.sum(losses)), len(losses)], world, device)
        history.append({"epoch": epoch + 1, "train_loss": total / max(steps, 1),
                        "val_loss": val, "wall_s": time.perf_counter() - t_start})
        log(f"epoch {epoch + 1}: train {history[-1]['train_loss']:.4f}  val {val:.4f}")
        save(epoch + 1)
    return {"out": str(out), "history": history, "threads": threads,
            "train_samples": len(train_ds), "val_samples": len(val_ds),
            "skipped": len(train_ds.skipped) + len(val_ds.skipped),
            "rank": world.rank, "world_size": world.size}
