"""Checkpoints: weights plus everything needed to trust them.

A checkpoint is a ``torch.save`` dict of plain data: ``method``, ``config`` (dict),
``normalisation`` (dict), ``data_fingerprint``, ``git_commit``, ``model`` (state dict) and, for
resuming, ``optimizer``, ``epoch``, ``history``. It is written atomically. Loading with an
expected config refuses a mismatch and lists each differing field.
"""

from __future__ import annotations

import subprocess
from pathlib import Path

import torch

from stepnav.atomic import atomic_path
from stepnav.config import differences, from_dict, to_dict

FORMAT = 1


def git_commit(cwd: Path | str | None = None) -> str:
    """The current commit (with ``-dirty`` when the tree has changes), or ``unknown``."""
    cwd = Path(cwd or Path(__file__).resolve().parent)
    try:
        rev = subprocess.run(["git", "rev-parse", "HEAD"], cwd=cwd, capture_output=True,
                             text=True, timeout=10)
        if rev.returncode != 0:
            return "unknown"
        dirty = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no"], cwd=cwd,
                               capture_output=True, text=True, timeout=10).stdout.strip()
        return rev.stdout.strip() + ("-dirty" if dirty else "")
    except (OSError, subprocess.SubprocessError):
        return "unknown"


def save(path: Path | str, payload: dict) -> None:
    payload = {"format": FORMAT, **payload}
    with atomic_path(path) as tmp:
        torch.save(payload, tmp)


def load(path: Path | str, method: str | None = None, config: dict | None = None,
         config_cls=None) -> dict:
    """A checkpoint, refused unless it holds ``method`` trained with ``config`` (a dict of
    ``config_cls``). With ``config_cls`` the stored config is read through it first, so that a
    field added since with a default that keeps the old behaviour is no difference."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"checkpoint {str(path)!r} does not exist")
    try:
        ck = torch.load(path, map_location="cpu", weights_only=True)
    except Exception:  # a truncated or foreign file; torch's own advice (weights_only=False)
        # would run whatever code the file holds, so it is not passed on
        raise ValueError(f"checkpoint {str(path)!r} is not a checkpoint of this stack (it "
                         "could not be read as one)") from None
    if not isinstance(ck, dict) or ck.get("format") != FORMAT:
        raise ValueError(f"checkpoint {str(path)!r} is not a stepnav checkpoint of format {FORMAT}")
    if method is not None and ck.get("method") != method:
        raise ValueError(f"checkpoint {str(path)!r} holds method {ck.get('method')!r}, "
                         f"expected {method!r}")
    if config is not None:
        stored = to_dict(from_dict(config_cls, ck["config"])) if config_cls else ck["config"]
        diff = differences(stored, config)
        if diff:
            raise ValueError(f"checkpoint {str(path)!r} was trained with a different config: "
                             + "; ".join(diff))
    return ck


def refuse_unfinished(ck: dict, path, use: str) -> None:
    """A checkpoint written part way through an epoch (to resume from) holds weights no epoch
    ended with: ``use`` (shipping, a fine-tuning start) needs the run finished first."""
    step = int(ck.get("epoch_step", 0))
    if step:
        raise ValueError(f"checkpoint {str(path)!r} stopped {step} steps into epoch "
                         f"{int(ck.get('epoch', 0)) + 1}: resume its training (stepnav train "
                         f"with the same --out) before {use}")


def card_path(path) -> str:
    """A path as a model card shows it: relative to the working directory where it lies under
    it, else its last two parts; a card never names the training machine's folders."""
    if path is None:
        return "?"
    p = Path(str(path))
    if not p.is_absolute():
        return p.as_posix()
    try:
        return p.relative_to(Path.cwd()).as_posix()
    except ValueError:
        return Path(*p.parts[-2:]).as_posix()


def card_commit(commit: str | None) -> tuple[str, str]:
    """(the commit, a note or ""): a tree with uncommitted changes is said in words, since the
    commit alone does not reproduce it."""
    commit = commit or "?"
    if commit.endswith("-dirty"):
        return commit[:-len("-dirty")], ("\nTrained from a working tree with uncommitted changes: "
                                         "the commit alone does not reproduce this model.\n")
    return commit, ""


def _loss_rows(history: list[dict]) -> str:
    return "\n".join(f"| {h['epoch']} | {h['train_loss']:.4f} | {h['val_loss']:.4f} | "
                     f"{h['wall_s'] / 60:.1f} |" for h in history)


SHIP_DTYPES = ("float32", "float16")


def ship(src: Path | str, dst: Path | str, notes: str = "", dtype: str = "float32") -> dict:
    """A training checkpoint as a shipped model: the optimiser state dropped, and a model card
    (``dst`` with ``.md``) written beside it from what the checkpoint records.

    ``dtype="float16"`` stores floating-point weights at half the size; loading casts them
    back to the model's float32 parameters (``load_state_dict`` copies into them)."""
    if dtype not in SHIP_DTYPES:
        raise ValueError(f"dtype must be one of {SHIP_DTYPES}, got {dtype!r}")
    ck = load(src)
    refuse_unfinished(ck, src, "shipping it")
    shipped = {k: v for k, v in ck.items() if k != "optimizer"}
    shipped.pop("format", None)
    cast = getattr(torch, dtype)
    shipped["model"] = {k: v.to(cast) if v.is_floating_point() else v
                        for k, v in ck["model"].items()}
    shipped["stored_dtype"] = dtype
    save(dst, shipped)
    dst = Path(dst)
    params = sum(t.numel() for t in ck["model"].values())
    history = ck.get("history", [])
    rows = _loss_rows(history)
    lineage = ck.get("lineage", [])
    if lineage:  # a fine-tuned model: the runs it continues, oldest first, each on its data
        # Runs up to a warm start are the source method's; the warm start's weights start this one.
        warm = max((i for i, run in enumerate(lineage) if run.get("start")), default=-1)
        parts = [f"| *`{lineage[warm]['method'] if i <= warm else ck['method']}` run "
                 f"{card_path(run.get('checkpoint'))}"
                 f"{' (the warm start)' if i == warm else ''}, on `{card_path(run.get('data'))}` "
                 f"(fingerprint `{run.get('data_fingerprint')}`):* | | | |\n"
                 f"{_loss_rows(run.get('history', []))}"
                 for i, run in enumerate(lineage)]
        last = f"| *then this run, on `{card_path(ck.get('data'))}`:* | | | |\n{rows}"
        rows = "\n".join(parts + [last])
    commit, commit_note = card_commit(ck.get("git_commit"))
    card = f"""# {dst.name}

Method: `{ck['method']}`, trained by `stepnav train` on data from `stepnav collect` (train
seeds only; validation on val seeds, which the loader reads as the format's `test` split).

| field | value |
|---|---|
| data | `{card_path(ck.get('data'))}`{f" ({ck['dataset']})" if ck.get('dataset') else ""} |
| field labels | {ck.get('field_labels', '?')} |
| data fingerprint | `{ck.get('data_fingerprint', '?')}` |
| git commit | `{commit}` |
| epochs | {ck.get('epoch', '?')} |
| parameters | {params:,} (stored as {dtype}) |
| torch threads | {ck.get('threads', '?')} |
| file size | {dst.stat().st_size / 1e6:.1f} MB |
{commit_note}
## Losses

| epoch | train loss | val loss | wall time (min, cumulative) |
|---|---|---|---|
{rows}
{notes}
"""
    from stepnav.atomic import write_text

    write_text(dst.with_suffix(".md"), card)
    return {"path": str(dst), "parameters": params, "bytes": dst.stat().st_size}
