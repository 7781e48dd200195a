"""Load a registered method's policy from the shipped checkpoints folder.

A variant that differs from another method only at inference time reuses that method's
checkpoint (``Method.base``); its runtime switches then apply (``stepnav.methods.load_policy``).
"""

from __future__ import annotations

from pathlib import Path


def checkpoint_path(name: str, checkpoints: Path | str = "checkpoints") -> Path:
    from stepnav import methods

    return methods.checkpoint_path(name, checkpoints)


def load_policy(name: str, checkpoints: Path | str = "checkpoints", **runtime):
    """The Policy of method ``name`` from ``checkpoints/<base>-sim.pt``; ``runtime`` (steps,
    device, seed, ...) goes to its builder."""
    from stepnav import methods

    return methods.load_policy(name, checkpoint_path(name, checkpoints), **runtime)
