"""A fixed partition of all seeds into train, val and test.

A seed's split is a hash of the seed alone (SplitMix64, the same on every machine and numpy
version), so the partition never changes when more seeds are drawn, and collection and training
can refuse test seeds while the evaluation draws from test (or, for tuning, val) only.
"""

from __future__ import annotations

import re

SPLITS = ("train", "val", "test")
FRACTIONS = {"train": 0.8, "val": 0.1, "test": 0.1}
_MASK = (1 << 64) - 1


def _mix(seed: int) -> int:
    z = (seed + 0x9E3779B97F4A7C15) & _MASK
    z = ((z ^ (z >> 30)) * 0xBF58476D1CE4E5B9) & _MASK
    z = ((z ^ (z >> 27)) * 0x94D049BB133111EB) & _MASK
    return z ^ (z >> 31)


def split_of(seed: int) -> str:
    from scenarios import check_seed

    u = _mix(check_seed(seed)) / 2.0 ** 64
    if u < FRACTIONS["train"]:
        return "train"
    return "val" if u < FRACTIONS["train"] + FRACTIONS["val"] else "test"


def seeds(split: str, count: int, start: int = 0) -> list[int]:
    """The first ``count`` seeds of ``split`` at or after ``start``."""
    check_split(split)
    if isinstance(count, bool) or not isinstance(count, int) or count < 0:
        raise ValueError(f"count must be a non-negative integer, got {count!r}")
    out, s = [], start
    while len(out) < count:
        if split_of(s) == split:
            out.append(s)
        s += 1
    return out


def check_split(split: str) -> str:
    if split not in SPLITS:
        raise ValueError(f"split must be one of {SPLITS}, got {split!r}")
    return split


def require(split: str, seed_list) -> None:
    """ValueError naming the first seed of ``seed_list`` that is not in ``split``."""
    check_split(split)
    for s in seed_list:
        if split_of(s) != split:
            raise ValueError(f"seeds: seed {s} belongs to the {split_of(s)} split, not {split}")


def parse_seeds(text: str) -> list[int]:
    """'0-99', '7' or '1,4,10-12' -> the seeds in order; ValueError for anything else."""
    if not isinstance(text, str) or not text.strip():
        raise ValueError(f"seeds must look like '0-99', '7' or '1,4,10-12', got {text!r}")
    out: list[int] = []
    for part in text.split(","):
        m = re.fullmatch(r"\s*(\d+)\s*(?:-\s*(\d+)\s*)?", part)
        if not m:
            raise ValueError(f"seeds must look like '0-99', '7' or '1,4,10-12' with non-negative "
                             f"integers, got {text!r}")
        lo = int(m.group(1))
        hi = int(m.group(2)) if m.group(2) is not None else lo
        if hi < lo:
            raise ValueError(f"seeds range {part.strip()!r} ends before it starts")
        out.extend(range(lo, hi + 1))
    return out
