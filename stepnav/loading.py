"""Load a registered method's policy from its shipped checkpoint.

A variant that differs from another method only at inference time reuses that method's
checkpoint (``Method.checkpoint_of``); its ``Method.runtime`` options then supply the
inference-time switches (the stored config is the base method's).
"""

from __future__ import annotations

from pathlib import Path


def checkpoint_path(name: str, checkpoints: Path | str) -> Path:
    from stepnav import methods

    method = methods.get(name)
    base = getattr(method, "checkpoint_of", None) or name
    return Path(checkpoints) / f"{base}-sim.pt"


def load_policy(name: str, checkpoints: Path | str = "checkpoints", **runtime):
    """The Policy of method ``name``; ``runtime`` (steps, device, seed, ...) goes to its builder."""
    from stepnav import checkpoint, methods
    from stepnav.config import from_dict
    from stepnav.normalisation import Normalisation

    method = methods.get(name)
    path = checkpoint_path(name, checkpoints)
    if not path.is_file():
        raise FileNotFoundError(f"method {name!r} needs the checkpoint {str(path)!r}, which does "
                                f"not exist (train it with: stepnav train --method "
                                f"{path.stem.removesuffix('-sim')} --out {path})")
    ck = checkpoint.load(path)
    config = from_dict(method.config_cls, ck["config"])
    model = method.build_model(config, from_dict(Normalisation, ck["normalisation"]))
    model.load_state_dict(ck["model"])
    # the variant's inference switches (Method.runtime) apply on top of the reused checkpoint
    return method.build_policy(model, **{**method.runtime, **runtime})
