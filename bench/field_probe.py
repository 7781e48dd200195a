"""Where the walkers are visible: probes that correct a trained StepNav's field from features of
its current frame, the trained model frozen, scored on the blocked islands in the way.

    python -m bench.field_probe --data DIR --checkpoint PATH [--every-traj 40] [--every 2]
        [--val-every 3] [--epochs 12] [--probes none,raw,enc2,enc3] [--island-weights 1,10]
        [--threads 2] [--json]

The shipped field misses walkers on its own training samples (docs/walkers.md): is what it
needs missing from what its decoder is given (one fused vector a plan), or from the frames as
the encoder sees them? Each probe is a small conv head on the field grid (``GroundLift``'s
head, its cells' floor points in the image) that adds a correction to the frozen field's
logits, fed with the frozen logits themselves and the cells' coordinates, and

- ``none``: nothing else (the floor: what reshaping the field alone buys);
- ``raw``: ``GroundLift``'s own two-layer body on the current frame, trained (stride 4);
- ``enc2``, ``enc3``: the frozen encoder's own feature map of the current frame after its
  second (stride 4, 32 channels) or third (stride 8, 64 channels) stage, sampled at the floor
  points;
- ``flat``: its last map (6 x 6 x 128, what its projection flattens into the frame's feature)
  read out by a trained linear layer to an 8 x 8 x 16 grid, upsampled to the head's: no camera
  geometry, and 4,608 numbers a frame where the decoder sees the fused 128;
- ``ray``: the floor's end along each image column (where the floor meets whatever stands on
  it, a walker's feet or a wall's foot), a softmax over the rows of the stage-2 map per column
  after three trained convs; a cell whose floor point lies below that row in its column is
  seen free, so the head gets each cell's probability of being seen free.

Each probe trains ``--epochs`` on the training subset (every ``--every-traj``-th training
trajectory, every ``--every``-th sample) with the field's own loss (its unseen-cell weight,
each of ``--island-weights`` on the islands), the same seed, batches and schedule; then on
those samples and on the val split (every ``--val-every``-th sample of ``test``) it reports the
share of the islands' cells in view and in the way held blocked (F < 0.5, as
``bench.offline``), the share of those islands whose centre is held blocked (the cell deepest
in the label's inflated disc: where the walker itself stands, which the plan must not cross,
while the disc's rim beside the corridor is the label's margin), and the field IoU on the seen
cells. Row ``frozen`` is the model unchanged.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
import time

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import numpy as np  # noqa: E402

PROBES = ("none", "raw", "enc2", "enc3", "flat", "ray")


def subset_dataset(data, every_traj: int, out) -> int:
    """A dataset folder ``out`` of symlinks: every ``every_traj``-th training trajectory of
    ``data``'s ``sim`` split and all of its ``test`` (val) trajectories, so that only those are
    loaded. Returns the number of training trajectories."""
    import shutil
    from pathlib import Path

    data, out = Path(data).resolve(), Path(out)
    splits = data / "data_splits" / "sim"
    train = (splits / "train" / "traj_names.txt").read_text().split()[every_traj - 1::every_traj]
    test = (splits / "test" / "traj_names.txt").read_text().split()
    for split, names in (("train", train), ("test", test)):
        (out / "data_splits" / "sim" / split).mkdir(parents=True, exist_ok=True)
        (out / "data_splits" / "sim" / split / "traj_names.txt").write_text("\n".join(names) + "\n")
        for n in names:
            (out / n).symlink_to(data / n)
    if (data / "dataset.json").is_file():
        shutil.copy(data / "dataset.json", out / "dataset.json")
    return len(train)


def cache(model, ds, indices, batch: int = 64) -> dict:
    """The frozen model's field logits and the current frame's inputs for each probe, with the
    label, the seen cells and the islands in the way of each sample."""
    import torch
    from torch.utils.data import DataLoader, Subset

    from bench.offline import islands_in_the_way
    from stepnav.nets.images import batch_frames
    from stepnav.planning.islands import blocked_islands

    body = model.encoder.body  # [conv, bn, relu] x 4
    out = {k: [] for k in ("logits", "frame", "enc2", "enc3", "flat", "label", "seen")}
    loader = DataLoader(Subset(ds, indices), batch_size=batch)
    with torch.no_grad():
        for b in loader:
            frames = batch_frames(b)
            cur = frames[:, model.cfg.context - 1]
            feats = model.encoder(frames, sequence=frames.shape[1] - 1)
            cond, _ = model.condition(feats, b)
            out["logits"].append(model.field_logits(cond, b).half())
            x = (cur - 0.5) * 2.0
            e2 = body[:6](x)
            out["enc2"].append(e2.half())
            e3 = body[6:9](e2)
            out["enc3"].append(e3.half())
            out["flat"].append(body[9:12](e3).flatten(1).half())
            out["frame"].append((cur * 255).round().to(torch.uint8))
            out["label"].append(b["field_label"][:, 0].bool())
            out["seen"].append(b["visible"].bool())
    got = {k: torch.cat(v) for k, v in out.items() if v}
    islands, centres = [], []
    for n, i in enumerate(indices):
        occ = ds.occupancy(i)
        label = got["label"][n].numpy()
        whole = np.zeros(label.shape, bool) if occ is None else \
            blocked_islands(ds.label(i)[0], occ, ds.cfg.grid)
        isl = islands_in_the_way(whole, label, got["seen"][n].numpy())  # as bench.offline counts
        islands.append(isl)
        centres.append(island_centres(whole, isl))
    got["islands"] = torch.as_tensor(np.stack(islands))
    got["centres"] = torch.as_tensor(np.stack(centres))
    return got


def island_centres(whole: np.ndarray, in_way: np.ndarray) -> np.ndarray:
    """(H, W) bool: one cell per island with cells in the way, its cell farthest from free
    space (the walker's own position, where the label's inflated disc is deepest)."""
    from scipy import ndimage

    comp, n = ndimage.label(whole, structure=np.ones((3, 3), bool))
    out = np.zeros(whole.shape, bool)
    if n == 0:
        return out
    depth = ndimage.distance_transform_edt(whole)
    for k in np.unique(comp[in_way]):
        if k == 0:
            continue
        cells = np.flatnonzero(comp.ravel() == k)
        out.flat[cells[np.argmax(depth.ravel()[cells])]] = True
    return out


def build_probe(kind: str, grid, image_size: int, last_channels: int = 128):
    """A GroundLift whose body is the probe's input (``kind``) and whose head also reads the
    frozen logits; ``last_channels``: the encoder's last stage's (``flat`` reads its map)."""
    import torch
    from torch import nn

    from stepnav.nets.ground import GroundLift, correction_head

    channels = {"none": 0, "raw": 32, "enc2": 32, "enc3": 64, "flat": 16, "ray": 1}[kind]
    lift = GroundLift(grid, image_size)
    width = 16
    if kind == "flat":
        side = -(-image_size // 16)  # the encoder's four stride-2 stages
        lift.readout = nn.Linear(last_channels * side * side, 16 * 8 * 8)
    lift.head = correction_head(channels + 4, width)  # the frozen logits are one more input
    if kind == "ray":  # per column, which row of the stage-2 map the floor ends at
        lift.body = nn.Sequential(nn.Conv2d(32, 32, 3, padding=1), nn.ReLU(inplace=True),
                                  nn.Conv2d(32, 32, (7, 3), padding=(3, 1)), nn.ReLU(inplace=True),
                                  nn.Conv2d(32, 1, (7, 1), padding=(3, 0)))
    elif kind != "raw":
        lift.body = nn.Identity()  # the cached map is the input, or nothing

    def correct(c: dict, idx) -> torch.Tensor:
        import torch.nn.functional as F

        logits = c["logits"][idx].float()
        b = logits.shape[0]
        coarse = F.avg_pool2d(logits[:, None], 2)
        extra = [coarse, lift.inside.expand(b, -1, -1, -1), lift.coords.expand(b, -1, -1, -1)]
        if kind == "raw":
            x = lift.body((c["frame"][idx].float() / 255 - 0.5) * 2.0)  # GroundLift.lifted's
        elif kind in ("enc2", "enc3"):
            x = c[kind][idx].float()
        elif kind == "ray":
            end = torch.softmax(lift.body(c["enc2"][idx].float()), dim=2)  # over the rows
            x = end.cumsum(dim=2) - end  # P(the floor ends above this row): seen free here
        if kind == "flat":
            grid8 = lift.readout(c["flat"][idx].float()).view(b, 16, 8, 8)
            extra.insert(0, F.interpolate(grid8, size=lift.inside.shape[-2:], mode="bilinear",
                                          align_corners=False))
        elif kind != "none":
            extra.insert(0, lift.at_floor_points(x))
        out = lift.head(torch.cat(extra, dim=1))
        return logits + F.interpolate(out, size=lift.shape, mode="bilinear",
                                      align_corners=False)[:, 0]

    return lift, correct


def scores(fields, c) -> dict:
    """Islands in the way held blocked (mean over samples with some), their centres held
    blocked (over all centres) and IoU on the seen cells (mean over samples); F in [0, 1]."""
    f = fields.numpy()
    label, seen, islands = c["label"].numpy(), c["seen"].numpy(), c["islands"].numpy()
    centres = c["centres"].numpy() if "centres" in c else np.zeros_like(islands)
    blocked, ious, held = [], [], []
    for n in range(len(f)):
        if islands[n].any():
            blocked.append(float(np.mean(f[n][islands[n]] < 0.5)))
        held.extend((f[n][centres[n]] < 0.5).tolist())
        pred, lab = (f[n] > 0.5) & seen[n], label[n] & seen[n]
        union = (pred | lab).sum()
        if union:
            ious.append(float((pred & lab).sum() / union))
    return {"islands_blocked": float(np.mean(blocked)) if blocked else None,
            "island_samples": len(blocked), "iou_seen": float(np.mean(ious)) if ious else None,
            "centres_blocked": float(np.mean(held)) if held else None, "centres": len(held)}


def train_probe(kind, c_train, model_cfg, grid, epochs: int, island_weight: float,
                batch: int = 32, lr: float = 2e-3, seed: int = 0):
    import torch

    from stepnav.nets.field import field_loss

    torch.manual_seed(seed)
    lift, correct = build_probe(kind, grid, model_cfg.encoder.image_size,
                                model_cfg.encoder.channels[-1])
    params = [p for p in lift.parameters() if p.requires_grad]
    n = len(c_train["logits"])
    steps = epochs * ((n + batch - 1) // batch)
    opt = torch.optim.AdamW(params, lr=lr)
    sched = torch.optim.lr_scheduler.CosineAnnealingLR(opt, steps)
    gen = torch.Generator().manual_seed(seed)
    unseen = getattr(model_cfg, "field_unseen_weight", 1.0)
    for _ in range(epochs):
        for idx in torch.randperm(n, generator=gen).split(batch):
            logits = correct(c_train, idx)
            seen = c_train["seen"][idx].float()
            weight = (seen + unseen * (1 - seen)) * \
                (1 + (island_weight - 1) * c_train["islands"][idx].float())
            loss = field_loss(logits, c_train["label"][idx].float(), model_cfg.field_mu,
                              model_cfg.field_nu, weight)
            opt.zero_grad()
            loss.backward()
            opt.step()
            sched.step()
    return correct


def fields_of(correct, c, batch: int = 256):
    import torch

    with torch.no_grad():
        return torch.cat([torch.sigmoid(correct(c, idx)) for idx in
                          torch.arange(len(c["logits"])).split(batch)])


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m bench.field_probe", description=__doc__.split("\n")[0])
    ap.add_argument("--data", required=True, help="the dataset folder (a recipe's runs/<name>/data)")
    ap.add_argument("--checkpoint", required=True, help="a StepNav checkpoint with a learned field")
    ap.add_argument("--every-traj", type=int, default=40)
    ap.add_argument("--every", type=int, default=2, help="every n-th sample of the subset")
    ap.add_argument("--val-every", type=int, default=3)
    ap.add_argument("--epochs", type=int, default=12)
    ap.add_argument("--probes", default=",".join(PROBES))
    ap.add_argument("--island-weights", default="1", help="the probes' weights on the island cells, "
                    "each a run of every probe (e.g. 1,10)")
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--json", action="store_true", help="print one JSON object last")
    args = ap.parse_args(argv)
    probes = [p for p in args.probes.split(",") if p]
    if not probes or any(p not in PROBES for p in probes):
        ap.error(f"--probes must list some of {','.join(PROBES)}, got {args.probes!r}")
    if min(args.every_traj, args.every, args.val_every, args.epochs) < 1:
        ap.error("--every-traj, --every, --val-every and --epochs must be >= 1")
    try:
        weights = [float(w) for w in args.island_weights.split(",")]
    except ValueError:
        weights = []
    if not weights or min(weights) < 1:
        ap.error(f"--island-weights must list numbers >= 1, got {args.island_weights!r}")
    if args.threads < 1:
        ap.error(f"--threads must be >= 1, got {args.threads}")

    import dataclasses

    import torch

    from bench.machine import describe
    from stepnav import methods
    from stepnav.training.data import TrajectoryDataset
    from stepnav.training.train import data_config_for

    torch.set_num_threads(args.threads)
    try:
        policy = methods.load_policy(checkpoint=args.checkpoint, device="cpu")
    except (FileNotFoundError, ValueError) as exc:
        ap.error(f"--checkpoint: {exc}")
    model, cfg = policy.model.eval(), policy.cfg
    if getattr(cfg, "field_kind", None) != "learned" or cfg.encoder.kind != "cnn" \
            or len(cfg.encoder.channels) != 4:
        ap.error("--checkpoint must hold a StepNav with a learned field and the CNN encoder of "
                 "four stages (the probes read its maps after stages 2, 3 and 4)")
    for p in model.parameters():
        p.requires_grad_(False)
    t0 = time.perf_counter()
    dcfg = dataclasses.replace(data_config_for(cfg), visibility=True)
    with tempfile.TemporaryDirectory(prefix="field-probe-") as sub:
        n_traj = subset_dataset(args.data, args.every_traj, sub)
        train_ds = TrajectoryDataset(sub, "train", dcfg, name="sim")
        val_ds = TrajectoryDataset(sub, "test", dcfg, name="sim")
        train_idx = list(range(0, len(train_ds), args.every))
        val_idx = list(range(0, len(val_ds), args.val_every))
        c_train, c_val = cache(model, train_ds, train_idx), cache(model, val_ds, val_idx)
    print(f"{describe()}; {n_traj} training trajectories, {len(train_idx)} samples; "
          f"{len(val_idx)} val samples; cached in {time.perf_counter() - t0:.0f} s", flush=True)
    rows = [{"probe": "frozen", **{f"train_{k}": v for k, v in
                                   scores(torch.sigmoid(c_train["logits"].float()), c_train).items()},
             **{f"val_{k}": v for k, v in scores(torch.sigmoid(c_val["logits"].float()), c_val).items()}}]
    for weight, kind in ((w, k) for w in weights for k in probes):
        t = time.perf_counter()
        correct = train_probe(kind, c_train, cfg, cfg.grid, args.epochs, weight)
        rows.append({"probe": kind, "island_weight": weight,
                     **{f"train_{k}": v for k, v in scores(fields_of(correct, c_train), c_train).items()},
                     **{f"val_{k}": v for k, v in scores(fields_of(correct, c_val), c_val).items()},
                     "train_s": round(time.perf_counter() - t, 1)})
        print(json.dumps(rows[-1]), flush=True)

    def pct(v):
        return "n/a" if v is None else f"{v:.0%}"

    print("| probe | island weight | train: islands blocked | walker centres blocked | IoU seen "
          "| val: islands blocked | walker centres blocked | IoU seen |")
    print("|---|---|---|---|---|---|---|---|")
    for r in rows:
        print(f"| {r['probe']} | {r.get('island_weight', '')} | {pct(r['train_islands_blocked'])} | "
              f"{pct(r['train_centres_blocked'])} | {r['train_iou_seen']:.3f} | "
              f"{pct(r['val_islands_blocked'])} | {pct(r['val_centres_blocked'])} | "
              f"{r['val_iou_seen']:.3f} |")
    if args.json:
        print(json.dumps({"checkpoint": str(args.checkpoint), "epochs": args.epochs,
                          "machine": describe(), "rows": rows}))
    return 0


if __name__ == "__main__":
    sys.exit(main())
