"""Resumable batches of episodes: one JSON line per finished job, processes that each own an
EGL context, and a progress bar. Collection and evaluation both run through here.

Two backends run the jobs: ``local``, a pool of spawned processes on this machine, and
``ray``, one Ray task per job on a local Ray instance or an existing cluster (sim/pipelines/ray_backend.py,
imported only then). Results are logged as they arrive, in whatever order, so both resume alike.
"""

from __future__ import annotations

import json
import multiprocessing as mp
import os
import sys
from pathlib import Path
from typing import Callable, Iterable

# What pins a worker's intra-op threads: OpenMP (torch's CPU kernels) and MKL read these when
# they start, i.e. when torch is first imported.
THREAD_VARIABLES = ("OMP_NUM_THREADS", "MKL_NUM_THREADS")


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


def drop_partial_line(path: Path) -> None:
    """Cut a log back to its last complete line: a record cut short by a kill has no newline,
    and a record appended after it would join it on one line that never parses again."""
    path = Path(path)
    if not path.is_file() or path.stat().st_size == 0:
        return
    with open(path, "rb+") as f:
        f.seek(-1, os.SEEK_END)
        if f.read(1) == b"\n":
            return
        f.seek(0)
        f.truncate(f.read().rfind(b"\n") + 1)


BACKENDS = ("local", "ray")


def check_backend(backend: str, address: str | None) -> None:
    if backend not in BACKENDS:
        raise ValueError(f"backend must be one of {', '.join(BACKENDS)}, got {backend!r}")
    if address and backend != "ray":
        raise ValueError(f"address {address!r} names a Ray cluster: it needs backend 'ray', "
                         f"got backend {backend!r}")


def init_worker() -> None:
    """Initialiser of each local worker process when several run."""
    one_thread_per_worker()
    stop_with_parent()


def stop_with_parent(period: float = 0.5) -> None:
    """Exit this process once its parent is gone: a pool worker of a killed run (SIGKILL leaves
    the pool no chance to stop it) would otherwise finish its episode, write its trajectory
    without a log line, and take the next. A daemon thread watches for the reparenting."""
    import threading
    import time

    parent = os.getppid()

    def watch() -> None:
        while os.getppid() == parent:
            time.sleep(period)
        os._exit(1)

    threading.Thread(target=watch, name="stop-with-parent", daemon=True).start()


def one_thread_per_worker() -> None:
    """Torch at 1 intra-op thread in this worker process.

    Left alone, torch takes one thread per core in every worker: 2 workers of 2 threads on 2
    cores oversubscribe them, and a StepNav plan took 10 to 70 times as long. Torch is not
    imported for this (the expert and collection never need it): the variables are set for
    when it is, and a torch already imported is told directly.
    """
    for name in THREAD_VARIABLES:
        os.environ[name] = "1"
    torch = sys.modules.get("torch")
    if torch is not None:
        torch.set_num_threads(1)


def run_logged(fn: Callable, todo: list, log: Path, workers: int, total: int, desc: str,
               progress: bool = True, backend: str = "local",
               address: str | None = None) -> Iterable[dict]:
    """Run ``fn`` on every job of ``todo`` and append each result to ``log`` as it arrives.
    ``workers`` is the number of jobs running at once, on either backend."""
    from tqdm import tqdm

    if isinstance(workers, bool) or not isinstance(workers, int) or workers < 1:
        raise ValueError(f"workers must be a positive integer, got {workers!r}")
    check_backend(backend, address)
    bar = tqdm(total=total, initial=total - len(todo), desc=desc, disable=not progress)
    pool = None
    if backend == "ray":
        from sim.pipelines import ray_backend

        results = ray_backend.imap_unordered(fn, todo, workers, address) if todo else iter(())
    else:
        # spawn: every worker opens its own EGL context; none is inherited through fork.
        pool = (mp.get_context("spawn").Pool(workers, initializer=init_worker)
                if workers > 1 and len(todo) > 1 else None)
        results = pool.imap_unordered(fn, todo) if pool else map(fn, todo)
    drop_partial_line(log)
    try:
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
        if hasattr(results, "close"):  # the ray backend cancels what is still running
            results.close()
        bar.close()
