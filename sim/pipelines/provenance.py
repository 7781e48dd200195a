"""What an episode ran on. MuJoCo's contacts, numpy's and torch's kernels all take
CPU-specific paths, and an episode's rollout amplifies their last-bit differences: an episode
repeats exactly on one machine and library set, not across them. Every row records its
``machine`` so that a results folder resumed elsewhere says so instead of mixing silently."""

from __future__ import annotations

import platform
from functools import lru_cache
from importlib import metadata

# The packages whose numerics reach an episode's outcome.
NUMERIC_PACKAGES = ("mujoco", "numpy", "scipy", "ruckig", "torch")


def cpu_model() -> str:
    try:
        with open("/proc/cpuinfo") as f:
            return next(line.split(":", 1)[1].strip() for line in f
                        if line.startswith("model name"))
    except (OSError, StopIteration):
        return platform.processor() or platform.machine()


def _version(package: str) -> str:
    try:
        return metadata.version(package)
    except metadata.PackageNotFoundError:
        return "absent"


@lru_cache(maxsize=1)
def machine() -> str:
    """The CPU model and the numeric packages' versions, read without importing them."""
    versions = ", ".join(f"{p} {_version(p)}" for p in NUMERIC_PACKAGES)
    return f"{cpu_model()}; {versions}"
