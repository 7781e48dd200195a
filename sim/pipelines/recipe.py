"""Training recipes: collection, training, DAgger rounds and shipping, stage by stage.

A recipe is a TOML file (``recipes/``): a name, a method and an ordered list of stages, each a
``stepnav`` subcommand (``collect``, ``train`` or ``ship``) with its arguments. The runner gives
every stage its paths under the work folder (``runs/NAME`` unless told otherwise):

- ``collect`` appends trajectories to the dataset ``dataset`` (default ``data``);
- ``train`` reads that dataset and writes ``STAGE.pt``;
- ``ship`` writes the model and its card to ``STAGE/BASE-sim.pt`` (``stepnav.methods.
  checkpoint_path``), a checkpoint folder that a later ``collect`` with ``driver = METHOD``
  drives with, or to ``out``.

An argument ``"@STAGE"`` stands for that earlier stage's output: ``init = "@train"`` fine-tunes
from it, ``checkpoints = "@ship1"`` drives with it, ``checkpoint = "@train2"`` ships it.
Lists of ``--set`` assignments that several stages share are named once in a ``[sets]`` table;
a stage's ``sets = ["model", "augment"]`` puts those lists, in order, before its own ``set``
(the stage's arguments, and so its fingerprint, are the expanded ones).

Each stage has a fingerprint: a hash of its command and arguments, of the fingerprints of the
stages it names, of the bytes of every committed file it reads in place of a stage (``init =
"checkpoints/stepnav-sim.pt"``: a recipe that goes on from another's shipped model; of a
``checkpoints`` folder, the driver's file), and for ``train`` of every collection into its
dataset so far. A finished stage leaves a record (``stages/STAGE.json``: fingerprint, command
line, the commit of the code it ran, asked of its own interpreter in the runner's folder, and
wall time); a rerun skips a stage whose record matches, and reruns a stage that was cut off
(no record), which resumes by itself: collection skips the episodes it logged, training
continues from its checkpoint. So a recipe spans as many working sessions as it needs. A
stage whose arguments (or input files) changed after it ran is redone from scratch (``train``,
``ship``), or refused (``collect``: its trajectories are mixed into a dataset that later stages
read, so the error says to start a new work folder).
"""

from __future__ import annotations

import hashlib
import json
import shlex
import subprocess
import sys
import time
import tomllib
from dataclasses import dataclass, field
from pathlib import Path

from stepnav.atomic import write_text

COMMANDS = ("collect", "train", "ship")
# Arguments that name a model to read: a path there (not "@STAGE") is fingerprinted by content.
MODEL_INPUTS = ("init", "warm_start", "checkpoint", "checkpoints")
# Arguments the runner sets itself: a recipe that sets them would write outside its folder.
RESERVED = {"collect": ("out",), "train": ("data", "out"), "ship": ()}
STAGES_DIR = "stages"


class RecipeError(ValueError):
    """A recipe that cannot run, with the reason; raised before any stage runs."""


@dataclass(frozen=True)
class Stage:
    name: str
    command: str
    args: dict = field(default_factory=dict)
    dataset: str = "data"

    def refs(self) -> list[str]:
        return [v[1:] for v in self.args.values() if isinstance(v, str) and v.startswith("@")]


@dataclass(frozen=True)
class Recipe:
    name: str
    method: str
    stages: tuple[Stage, ...]
    path: Path

    def stage(self, name: str) -> Stage:
        for s in self.stages:
            if s.name == name:
                return s
        raise RecipeError(f"--until must name a stage of {self.path.name} "
                          f"({', '.join(s.name for s in self.stages)}), got {name!r}")


def load(path: Path | str) -> Recipe:
    path = Path(path)
    if not path.is_file():
        raise RecipeError(f"recipe: no such file {str(path)!r}")
    try:
        raw = tomllib.loads(path.read_text())
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as e:
        raise RecipeError(f"recipe: {path.name} is not valid TOML ({e})") from None
    for key in ("name", "method"):
        if not isinstance(raw.get(key), str) or not raw[key]:
            raise RecipeError(f"recipe: {path.name} needs a string {key!r}")
    named = raw.get("sets", {})
    if not isinstance(named, dict) or not all(
            isinstance(v, list) and v and all(isinstance(x, str) for x in v) for v in named.values()):
        raise RecipeError(f"recipe: [sets] of {path.name} must name lists of FIELD=VALUE strings, "
                          f"got {named!r}")
    stages, seen = [], set()
    for i, entry in enumerate(raw.get("stages", [])):
        name, command = entry.get("name"), entry.get("command")
        where = f"recipe: stage {i + 1} of {path.name}"
        if not isinstance(name, str) or not name.replace("-", "").replace("_", "").isalnum():
            raise RecipeError(f"{where} needs a name of letters, digits, - and _, got {name!r}")
        if name in seen:
            raise RecipeError(f"{where}: the name {name!r} is taken by an earlier stage")
        if command not in COMMANDS:
            raise RecipeError(f"{where} ({name}): command must be one of {COMMANDS}, "
                              f"got {command!r}")
        args = entry.get("args", {})
        if not isinstance(args, dict):
            raise RecipeError(f"{where} ({name}): args must be a table, got {args!r}")
        args = _expand_sets(dict(args), named, f"{where} ({name})")
        for key, value in args.items():
            if key in RESERVED[command]:
                raise RecipeError(f"{where} ({name}): {key!r} is set by the runner, not the "
                                  "recipe")
            scalars = value if isinstance(value, list) else [value]
            if not scalars or not all(isinstance(v, (str, int, float, bool)) for v in scalars):
                raise RecipeError(f"{where} ({name}): argument {key!r} must be a string, "
                                  f"number or boolean, or a list of them (the flag repeated), "
                                  f"got {value!r}")
        stage = Stage(name, command, dict(args), str(entry.get("dataset", "data")))
        for ref in stage.refs():
            if ref not in seen:
                raise RecipeError(f"{where} ({name}): @{ref} names no earlier stage")
        seen.add(name)
        stages.append(stage)
    if not stages:
        raise RecipeError(f"recipe: {path.name} has no [[stages]]")
    return Recipe(raw["name"], raw["method"], tuple(stages), path)


def started_here(started: dict, stage: Stage, out: Path, commit: str) -> dict:
    """What a resumed stage's first try left, ``started``, with the commit it starts from: a
    ``train`` or ``ship`` stage cut off before it wrote its output kept nothing, so this run
    starts it afresh on ``commit``; otherwise it goes on from the first try's."""
    if stage.command in ("train", "ship") and not Path(out).exists():
        return started | {"commit": commit}
    return started


def _expand_sets(args: dict, named: dict, where: str) -> dict:
    """``args`` with ``sets`` (names of the recipe's [sets] lists) expanded in order in front
    of its own ``set``."""
    if "sets" not in args:
        return args
    names = args.pop("sets")
    if not isinstance(names, list) or not all(isinstance(n, str) for n in names):
        raise RecipeError(f"{where}: sets must be a list of names of [sets], got {names!r}")
    unknown = [n for n in names if n not in named]
    if unknown:
        raise RecipeError(f"{where}: sets names {unknown[0]!r}, which [sets] does not define "
                          f"({', '.join(named) or 'none'})")
    own = args.get("set", [])
    args["set"] = [item for n in names for item in named[n]] + (own if isinstance(own, list)
                                                                  else [own])
    return args


class Runner:
    """Runs a recipe's stages in order in ``workdir``; see the module docstring."""

    def __init__(self, recipe: Recipe, workdir: Path | str | None = None,
                 python: str = sys.executable):
        self.recipe = recipe
        self.workdir = Path(workdir) if workdir else Path("runs") / recipe.name
        self.python = python

    # -- paths and fingerprints ------------------------------------------------------------
    def output(self, stage: Stage) -> Path:
        if stage.command == "collect":
            return self.workdir / stage.dataset
        if stage.command == "train":
            return self.workdir / f"{stage.name}.pt"
        out = stage.args.get("out")
        if out:
            return Path(out)
        from stepnav.methods import (
            checkpoint_path,  # the name a driver's folder must hold
        )

        return checkpoint_path(self.recipe.method, self.workdir / stage.name)

    def _value(self, stage: Stage, key: str, value):
        if isinstance(value, str) and value.startswith("@"):
            target = self.output(self.recipe.stage(value[1:]))
            # a driver reads a checkpoint folder; everything else reads the file itself
            return target.parent if key == "checkpoints" else target
        return value

    def argv(self, stage: Stage) -> list[str]:
        argv = [self.python, "-m", "stepnav.cli", stage.command]
        args = {k: self._value(stage, k, v) for k, v in stage.args.items()}
        if stage.command == "train":
            args = {"method": self.recipe.method, **args, "data": self.workdir / stage.dataset}
        args["out"] = self.output(stage)
        for key, value in args.items():
            flag = "--" + key.replace("_", "-")
            if value is True:
                argv.append(flag)
            elif isinstance(value, list):  # a repeatable flag: --set A=1 --set B=2
                for item in value:
                    argv += [flag, str(item)]
            elif value is not False:
                argv += [flag, str(value)]
        return argv + (["--no-progress"] if stage.command in ("collect", "train") else [])

    def fingerprints(self) -> dict[str, str]:
        prints: dict[str, str] = {}
        for i, stage in enumerate(self.recipe.stages):
            inputs = {ref: prints[ref] for ref in stage.refs()}
            if stage.command == "train":  # every collection into its dataset so far
                inputs.update({s.name: prints[s.name] for s in self.recipe.stages[:i]
                               if s.command == "collect" and s.dataset == stage.dataset})
            payload = {"command": stage.command, "args": stage.args, "dataset": stage.dataset,
                       "method": self.recipe.method, "inputs": inputs}
            files = _input_files(stage)
            if files:  # only then, so that the fingerprints of recipes without them stay
                payload["files"] = files
            prints[stage.name] = hashlib.sha256(
                json.dumps(payload, sort_keys=True).encode()).hexdigest()[:16]
        return prints

    # -- bookkeeping -----------------------------------------------------------------------
    def record_path(self, stage: Stage) -> Path:
        return self.workdir / STAGES_DIR / f"{stage.name}.json"

    def record(self, stage: Stage) -> dict | None:
        path = self.record_path(stage)
        return json.loads(path.read_text()) if path.is_file() else None

    def _started_path(self, stage: Stage) -> Path:
        return self.workdir / STAGES_DIR / f"{stage.name}.started.json"

    def status(self, stage: Stage, fingerprint: str) -> str:
        """done, resume (cut off, same arguments), run (never started) or stale (changed)."""
        record = self.record(stage)
        if record is not None:
            return "done" if record["fingerprint"] == fingerprint else "stale"
        started = self._started_path(stage)
        if started.is_file():
            return "resume" if json.loads(started.read_text())["fingerprint"] == fingerprint \
                else "stale"
        return "run"

    def plan(self, until: str | None = None) -> list[tuple[Stage, str, str]]:
        """(stage, fingerprint, status) of every stage up to ``until``, in order."""
        last = self.recipe.stages.index(self.recipe.stage(until)) if until else \
            len(self.recipe.stages) - 1
        prints = self.fingerprints()
        return [(s, prints[s.name], self.status(s, prints[s.name]))
                for s in self.recipe.stages[:last + 1]]

    # -- running ---------------------------------------------------------------------------
    def run(self, until: str | None = None, dry_run: bool = False, log=print) -> list[dict]:
        steps = self.plan(until)
        for stage, fingerprint, status in steps:
            if status == "stale" and stage.command == "collect":
                raise RecipeError(
                    f"recipe: stage {stage.name!r} changed since it collected into "
                    f"{self.output(stage)} (fingerprint {fingerprint}): its trajectories are in "
                    f"the dataset already; run the recipe in a new --workdir")
        done = []
        for stage, fingerprint, status in steps:
            line = shlex.join(self.argv(stage))
            if dry_run or status == "done":
                log(f"{stage.name}: {status} ({fingerprint})" + ("" if status == "done"
                                                                 else f": {line}"))
                if status == "done":
                    done.append(self.record(stage))
                continue
            log(f"{stage.name}: {status} ({fingerprint}): {line}")
            done.append(self._run_stage(stage, fingerprint, status))
        return done

    def code_commit(self) -> str:
        """The commit of the code a stage runs: its interpreter's ``stepnav`` in this folder,
        which need not be the runner's own (a checkout beside the installed one)."""
        probe = subprocess.run([self.python, "-c", "from stepnav.checkpoint import git_commit; "
                                "print(git_commit())"], capture_output=True, text=True, timeout=60)
        return probe.stdout.strip() if probe.returncode == 0 and probe.stdout.strip() else "unknown"

    def _run_stage(self, stage: Stage, fingerprint: str, status: str) -> dict:
        out = self.output(stage)
        if status == "stale":  # a train or ship stage whose arguments changed: start afresh
            for path in (out, out.with_suffix(".md"), self.record_path(stage)):
                path.unlink(missing_ok=True)
        argv = self.argv(stage)
        if stage.command == "ship":
            argv = self._with_card_notes(stage, argv)
        started_path = self._started_path(stage)
        commit = self.code_commit()
        if status == "resume":  # keep what the first try counted before it began
            first = json.loads(started_path.read_text())
            started = started_here(first, stage, out, commit)
            if started != first:
                write_text(started_path, json.dumps(started, indent=1) + "\n")
        else:
            started = {"fingerprint": fingerprint, "command": shlex.join(argv),
                       "logged_before": self._logged(stage), "commit": commit}
            write_text(started_path, json.dumps(started, indent=1) + "\n")
        t0 = time.monotonic()
        result = subprocess.run(argv)
        if result.returncode != 0:
            raise RecipeError(f"recipe: stage {stage.name!r} failed (exit {result.returncode}): "
                              f"{shlex.join(argv)}")
        record = {"stage": stage.name, "command": stage.command, "fingerprint": fingerprint,
                  "argv": shlex.join(argv[1:]), "output": str(out), "commit": commit,
                  "wall_s": round(time.monotonic() - t0, 1),
                  "resumed": status == "resume",
                  # a stage resumed from other code ran partly on the code it started with
                  **({"started_at_commit": started["commit"]}
                     if started.get("commit", commit) != commit else {}),
                  **self._summary(stage, out, started.get("logged_before", 0))}
        write_text(self.record_path(stage), json.dumps(record, indent=1) + "\n")
        self._started_path(stage).unlink(missing_ok=True)
        return record

    def _logged(self, stage: Stage) -> int:
        """Lines in the collection log of a collect stage's dataset (0 for other stages)."""
        log = self.output(stage) / "collect_log.jsonl"
        if stage.command != "collect" or not log.is_file():
            return 0
        return sum(1 for line in log.read_text().splitlines() if line.strip())

    def _summary(self, stage: Stage, out: Path, logged_before: int) -> dict:
        if stage.command == "collect":  # this stage's own lines, the dataset being shared
            return {"trajectories_logged": self._logged(stage) - logged_before}
        if stage.command == "train":
            from stepnav.checkpoint import load

            history = load(out).get("history", [])
            last = history[-1] if history else {}
            return {"epochs": len(history), "train_loss": last.get("train_loss"),
                    "val_loss": last.get("val_loss")}
        return {}

    def _with_card_notes(self, stage: Stage, argv: list[str]) -> list[str]:
        """The ship command with the recipe's stage table as the model card's notes."""
        notes = self.workdir / STAGES_DIR / f"{stage.name}.notes.md"
        write_text(notes, self.card_notes())
        return argv + ["--notes", str(notes)]

    def card_notes(self) -> str:
        from stepnav.checkpoint import card_commit

        prints = self.fingerprints()
        rows, dirty = [], False
        for s in self.recipe.stages:
            r = self.record(s)
            if r is None:
                continue
            loss = f"{r['train_loss']:.4f} / {r['val_loss']:.4f}" if r.get("train_loss") is not None \
                and r.get("val_loss") is not None else ""
            commit, note = card_commit(r["commit"])
            dirty = dirty or bool(note)
            earlier = ""
            if r.get("started_at_commit"):
                first, first_note = card_commit(r["started_at_commit"])
                dirty = dirty or bool(first_note)
                earlier = (f", started at `{first}`"
                           f"{' (uncommitted changes)' if first_note else ''}")
            # a resumed stage's runner timed its last run only: the tries before it died with it
            wall = f"{r['wall_s']:.0f}" + (" (its last run)" if r.get("resumed") else "")
            rows.append(f"| {s.name} | `{s.command}` | `{r['fingerprint']}` | `{commit}`"
                        f"{' (uncommitted changes)' if note else ''}{earlier} | {wall} | "
                        f"{loss} |")
        words = ("\nA stage marked (uncommitted changes) ran from a working tree with changes "
                 "beyond its commit: the commit alone does not reproduce that stage.\n" if dirty else "")
        return (f"## Recipe\n\nMade by `stepnav pipeline {self.recipe.path.name}` (recipe "
                f"`{self.recipe.name}`, fingerprint `{_recipe_print(prints)}`), stage by stage:\n\n"
                "| stage | command | fingerprint | commit | wall s | last train / val loss |\n"
                "|---|---|---|---|---|---|\n" + "\n".join(rows) + "\n" + words)


def _input_files(stage: Stage) -> dict[str, str]:
    """The SHA-256 of every file a stage reads by path in ``MODEL_INPUTS``, by path (of a
    driver's ``checkpoints`` folder, the driver's own checkpoint); a path that does not exist
    is left to the command to refuse."""
    digests = {}
    for key in MODEL_INPUTS:
        value = stage.args.get(key)
        if not isinstance(value, str) or value.startswith("@"):
            continue
        path = Path(value)
        if key == "checkpoints":
            from stepnav.methods import checkpoint_path

            path = checkpoint_path(str(stage.args.get("driver", "expert")), path)
        if path.is_file():
            digests[str(path)] = hashlib.sha256(path.read_bytes()).hexdigest()
    return digests


def _recipe_print(prints: dict[str, str]) -> str:
    return hashlib.sha256(json.dumps(prints, sort_keys=True).encode()).hexdigest()[:16]
