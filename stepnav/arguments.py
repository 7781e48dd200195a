"""What the command-line parsers of every package share: comma lists, the plan weight's help,
the job backend's options. Imports nothing heavy, so that building a parser stays instant."""

from __future__ import annotations

import argparse
from typing import Callable

# --steps: each method at its paper's step count (stepnav.methods.published_steps)
PUBLISHED = "published"

PLAN_WEIGHT_HELP = ("share of each new plan in the executed one, the rest the last executed plan "
                    "(default: the navigator's, 0.3 for learned plans, "
                    "stepnav.navigator.LEARNED_PLAN_WEIGHT; exact plans, the expert's, always run "
                    "as they come; 1 executes every plan as it comes)")


def comma_list(text: str, what: str, convert: Callable = str) -> tuple:
    """``text`` split at commas, blanks dropped, each item through ``convert``; a list with no
    item, or an item ``convert`` refuses, is a ValueError that names ``--what``."""
    items = tuple(x.strip() for x in str(text).split(",") if x.strip())
    if not items:
        raise ValueError(f"--{what} must list values separated by commas, got {text!r}")
    try:
        return tuple(convert(x) for x in items)
    except (TypeError, ValueError):
        kind = getattr(convert, "__name__", "value")
        raise ValueError(f"--{what} must list values of type {kind} separated by commas, "
                         f"got {text!r}") from None


def add_backend_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("--backend", default="local",
                   help="local (a process pool) or ray (one task per episode; pip install "
                        "'.[cluster]') (default: local)")
    p.add_argument("--address", default=None,
                   help="Ray cluster to join, e.g. auto or HOST:6379 (default: a local Ray "
                        "instance of --workers CPUs)")


def method_names(text: str) -> tuple[str, ...]:
    """``--methods``: the registered methods ``text`` lists, each checked by name, or every
    registered method when it is blank."""
    from stepnav import methods

    names = comma_list(text, "methods") if text.strip() else tuple(methods.names())
    for name in names:
        methods.get(name)  # an unknown name is refused, naming the registered ones
    return names


def writable_folder(path, what: str, shown=None):
    """``path`` as a Path, once it is a folder that exists or can be made and can be written,
    else ValueError naming ``--what`` (its value ``shown``, by default ``path``, when it cannot
    be written). Checked before any work, so that a long run does not fail at its first write."""
    import tempfile
    from pathlib import Path

    p = Path(path)
    probe = p
    while not probe.exists():  # the nearest existing ancestor must let us make the rest
        probe = probe.parent
    if not probe.is_dir():
        raise ValueError(f"--{what} {str(path)!r} must be a folder, but {str(probe)!r} is a file")
    path = path if shown is None else shown
    try:  # a file made and gone at once: permission bits do not bind root, nor say read-only
        with tempfile.NamedTemporaryFile(dir=probe, prefix=".write-probe-"):
            pass
    except OSError as exc:
        raise ValueError(f"--{what} {str(path)!r} is not writable ({str(probe)!r} refuses writes: "
                         f"{exc.strerror or exc})") from None
    return p


def writable_file(path, what: str):
    """``path`` as a Path, once its folder is writable (``writable_folder``) and it is not a
    folder itself, else ValueError naming ``--what``."""
    from pathlib import Path

    p = Path(path)
    if p.is_dir():
        raise ValueError(f"--{what} {str(path)!r} must be a file, but it is a folder")
    writable_folder(p.parent, what, shown=path)
    if p.exists():
        try:
            open(p, "ab").close()  # opened to append, nothing written
        except OSError as exc:
            raise ValueError(f"--{what} {str(path)!r} is not writable ({exc.strerror or exc})") from None
    return p


def positive_count(value: int, what: str) -> int:
    """``value`` when it is a whole number >= 1, else ValueError naming ``--what``."""
    if isinstance(value, bool) or not isinstance(value, int) or value < 1:
        raise ValueError(f"--{what} must be a whole number >= 1, got {value!r}")
    return value


def jpeg_quality(value: int | None, what: str) -> int | None:
    """``value`` if None or a JPEG quality in [1, 100]; else ValueError naming ``what``."""
    if value is not None and (isinstance(value, bool) or not isinstance(value, int)
                              or not 1 <= value <= 100):
        raise ValueError(f"--{what} must be a JPEG quality in [1, 100], got {value!r}")
    return value


def eval_steps(text: str) -> tuple:
    """--steps: positive step counts and/or ``published`` (each method's paper's count)."""

    def step(item: str):
        if item == PUBLISHED:
            return item
        n = int(item)
        if n < 1:
            raise ValueError(item)
        return n

    try:
        return comma_list(text, "steps", step)
    except ValueError:
        raise ValueError(f"--steps must list positive integers or {PUBLISHED!r} separated by "
                         f"commas, got {text!r}") from None
