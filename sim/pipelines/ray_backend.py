"""Jobs as Ray tasks: one task per episode or trajectory, results back as each one finishes.

The only module that imports ray (an optional extra), and only sim/pipelines/jobs.py imports it, when
asked for ``backend="ray"``. A job's function is sent by reference, so every node of a
cluster needs this stack installed; collection writes its trajectories on the node that ran
them, so its output folder must be one that every node sees.
"""

from __future__ import annotations

import os
from typing import Callable, Iterator

# What a task needs in its environment: headless rendering, one EGL context per process.
_ENV = ("MUJOCO_GL", "PYOPENGL_PLATFORM", "EGL_DEVICE_ID")
_LOCAL_OBJECT_STORE = 128 * 2 ** 20  # results are small records


def _ray():
    try:
        import ray
    except ImportError:
        raise ImportError("backend 'ray' needs Ray, an optional extra: "
                          "pip install '.[cluster]'") from None
    return ray


def _env_vars() -> dict[str, str]:
    env = {k: os.environ[k] for k in _ENV if k in os.environ}
    env.setdefault("MUJOCO_GL", "egl")
    return env


def check_address(address: str) -> None:
    """A "HOST:PORT" head address must have something listening: ``ray.init`` would otherwise
    retry for minutes before it gives up. ("auto" and "ray://" client addresses are Ray's.)"""
    import socket

    if address == "auto" or "://" in address:
        return
    host, _, port = address.rpartition(":")
    if not host or not port.isdigit():
        raise ValueError(f"--address must be HOST:PORT, auto or ray://HOST:PORT, got {address!r}")
    try:
        socket.create_connection((host, int(port)), timeout=5).close()
    except OSError as exc:
        raise ValueError(f"--address {address}: no Ray head answers there ({exc.strerror or exc}"
                         f"); start one with: ray start --head --port {port}") from None


def _join(ray, address: str) -> None:
    """``ray.init`` on a cluster's address; a refused token is one line naming what to set.

    Ray 2.59 turns token authentication on for clusters started on this machine, and a client
    must then run in the same mode with the same token: without it, ``ray.init`` retries for
    about 20 s and ends in a ConnectionError whose cause says "InvalidAuthToken"."""
    import sys
    import tempfile

    # Ray's core writes a warning a second to the process's stderr while it retries: held back
    # while it connects, and passed on unless the failure is the one said below in one line
    sys.stderr.flush()
    saved = os.dup(2)
    with tempfile.TemporaryFile() as held:
        os.dup2(held.fileno(), 2)
        try:
            ray.init(address=address)
            failure = None
        except (ConnectionError, RuntimeError) as exc:
            failure = exc
        finally:
            sys.stderr.flush()
            os.dup2(saved, 2)
            os.close(saved)
        held.seek(0)
        said = held.read()
    if failure is None or not _refused_token(failure):
        sys.stderr.buffer.write(said)
        sys.stderr.flush()
    if failure is None:
        return
    if not _refused_token(failure):
        raise failure
    raise ValueError(f"--address {address}: the Ray cluster refused this client's token; set "
                     f"RAY_AUTH_MODE=token and the cluster's token (RAY_AUTH_TOKEN, or the file "
                     f"~/.ray/auth_token; on the head: ray get-auth-token)") from None


def _refused_token(exc: BaseException) -> bool:
    """Whether ``exc`` (or what caused it) is the GCS refusing the client's token."""
    while exc is not None:
        if "InvalidAuthToken" in str(exc) or "uthentication token" in str(exc):
            return True
        exc = exc.__cause__ or exc.__context__
    return False


def imap_unordered(fn: Callable, todo: list, workers: int,
                   address: str | None = None) -> Iterator:
    """``fn(job)`` for every job, at most ``workers`` running at once, in completion order.

    Joins the Ray instance already started in this process, else the cluster at ``address``
    ("auto" or "HOST:PORT" of its head; a "ray://" client address needs ``ray[client]``), else
    starts a local one with ``workers`` CPUs, shut down again at the end."""
    ray = _ray()
    started = False
    if not ray.is_initialized():
        if address:
            check_address(address)
            _join(ray, address)
        else:
            ray.init(num_cpus=workers, include_dashboard=False,
                     object_store_memory=_LOCAL_OBJECT_STORE)
        started = True
    task = ray.remote(fn).options(num_cpus=1, max_retries=0,
                                  runtime_env={"env_vars": _env_vars()})
    pending, queue = [], list(todo)
    try:
        while queue or pending:
            # A bounded window: an interrupted run leaves few episodes to throw away.
            while queue and len(pending) < workers:
                pending.append(task.remote(queue.pop(0)))
            done, pending = ray.wait(pending, num_returns=1)
            try:
                yield ray.get(done[0])
            except ray.exceptions.RayTaskError as exc:
                # the job's own error (a missing checkpoint, a bad scene), not Ray's wrapper
                cause = getattr(exc, "cause", None)
                raise (cause if isinstance(cause, Exception) else exc) from None
    finally:
        for ref in pending:
            ray.cancel(ref, force=True)
        if started:
            ray.shutdown()
