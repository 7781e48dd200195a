"""Resumable batches of episodes: one JSON line per finished job, processes that each own an
EGL context, and a progress bar. Collection and evaluation both run through here."""

from __future__ import annotations

import json
import multiprocessing as mp
from pathlib import Path
from typing import Callable, Iterable


def read_jsonl(path: Path, key: str) -> dict[str, dict]:
    """Records of a log by ``record[key]``; a line cut short by a kill is ignored (it reruns)."""
    records = {}
    if Path(path).is_file():
        for line in Path(path).read_text().splitlines():
            try:
                rec = json.loads(line)
            except json.JSONDecodeError:
                continue
            records[rec[key]] = rec
    return records


def run_logged(fn: Callable, todo: list, log: Path, workers: int, total: int, desc: str,
               progress: bool = True) -> Iterable[dict]:
    """Run ``fn`` on every job of ``todo`` and append each result to ``log`` as it arrives."""
    from tqdm import tqdm

    if isinstance(workers, bool) or not isinstance(workers, int) or workers < 1:
        raise ValueError(f"workers must be a positive integer, got {workers!r}")
    bar = tqdm(total=total, initial=total - len(todo), desc=desc, disable=not progress)
    # spawn: every worker opens its own EGL context; none is inherited through fork.
    pool = mp.get_context("spawn").Pool(workers) if workers > 1 and len(todo) > 1 else None
    try:
        results = pool.imap_unordered(fn, todo) if pool else map(fn, todo)
        with open(log, "a") as f:
            for rec in results:
                f.write(json.dumps(rec) + "\n")
                f.flush()
                bar.update(1)
                yield rec
    finally:
        if pool:
            pool.terminate()
            pool.join()
        bar.close()
