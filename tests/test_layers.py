"""The dependency rules of docs/DESIGN.md, read off every module's imports in the source.

Lazy imports (inside functions) count as much as top-level ones: a handler that imports the
simulator is as much a dependency as a module that does so at import time.
"""

from __future__ import annotations

import ast
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PROJECT = ("robots", "scenarios", "controllers", "stepnav", "sim", "hil", "bench")
SIM_CORE_EXCLUDED = ("sim.pipelines", "sim.privileged")
NAVIGATOR_LOOP = ("stepnav.navigator", "stepnav.robot_base", "stepnav.plan")


def _module_name(path: Path, root: Path) -> str:
    parts = list(path.relative_to(root).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def imports_of(path: Path, root: Path = ROOT) -> list[tuple[str, int]]:
    """(module imported, line) for every import in ``path``; ``from p import name`` counts as
    importing ``p.name`` where that is a module of the project, else ``p``."""
    name = _module_name(path, root)
    package = name if path.name == "__init__.py" else name.rpartition(".")[0]
    out = []
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            out += [(a.name, node.lineno) for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                anchor = package.split(".")[:len(package.split(".")) - node.level + 1]
                base = ".".join(anchor + ([node.module] if node.module else []))
            for a in node.names:
                sub = f"{base}.{a.name}"
                is_module = (root / sub.replace(".", "/")).with_suffix(".py").is_file() or \
                    (root / sub.replace(".", "/") / "__init__.py").is_file()
                out.append((sub if is_module else base, node.lineno))
    return out


def project_modules(root: Path = ROOT) -> dict[str, Path]:
    found = {}
    for top in PROJECT:
        for path in sorted((root / top).rglob("*.py")):
            found[_module_name(path, root)] = path
    return found


def _within(module: str, room: str) -> bool:
    return module == room or module.startswith(room + ".")


def _top(module: str) -> str:
    return module.split(".")[0]


def violation(module: str, imported: str) -> str | None:
    """Why ``module`` must not import ``imported``, or None where the rules allow it."""
    top, target = _top(module), _top(imported)
    if top == "tests" or imported.startswith("__future__"):
        return None
    third = target not in PROJECT
    if top == "robots":
        if not third:
            return "robots/ is model files only"
        return None
    if top in ("scenarios", "controllers"):
        allowed = {"scenarios": {"numpy", "scipy"}, "controllers": {"numpy", "ruckig"}}[top]
        if not third and target != top:
            return f"{top}/ imports no other room of the project"
        if third and target not in allowed and target not in sys.stdlib_module_names:
            return f"{top}/ may use only {sorted(allowed)} beyond the standard library"
        return None
    if top == "stepnav":
        if target in ("mujoco", "dm_control", "dm_env"):
            return "stepnav/ runs on the robot without a simulator"
        if module == "stepnav.cli":
            if target in ("sim", "hil") and imported not in ("sim.pipelines.cli", "hil.cli"):
                return "stepnav.cli reaches sim and hil only through their own parsers"
            return None
        if target in ("sim", "hil", "scenarios", "robots"):
            return f"stepnav/ must not import {target}"
        if _within(module, "stepnav.planning") and any(
                _within(imported, r) for r in ("stepnav.nets", "stepnav.training",
                                               "stepnav.policy", "stepnav.methods")):
            return "stepnav.planning sits below the networks and the policies"
        if not _within(module, "stepnav.training") and _within(imported, "stepnav.training"):
            return "what runs on the robot never imports stepnav.training"
        if _within(module, "stepnav.nets") and any(
                _within(imported, r) for r in ("stepnav.policy", "stepnav.methods",
                                               "stepnav.baselines")):
            return "stepnav.nets sits below the policies"
        if module in NAVIGATOR_LOOP and target in ("torch", "cv2"):
            return "the navigator loop runs without torch"
        return None
    if top == "sim":
        if target == "hil":
            return "sim/ must not import hil"
        core = not any(_within(module, r) for r in SIM_CORE_EXCLUDED)
        if core and any(_within(imported, r) for r in SIM_CORE_EXCLUDED):
            return "the simulator core imports nothing of sim.pipelines or sim.privileged"
        if core and target == "torch":
            return "the simulator core runs without torch"
        if not _within(module, "sim.pipelines") and _within(imported, "stepnav.training"):
            return "only sim.pipelines may use stepnav.training"
        if _within(module, "sim.privileged") and _within(imported, "sim.pipelines"):
            return "sim.privileged sits below sim.pipelines"
        return None
    if top == "hil":
        if module == "hil.evaluate":  # the evaluation over the link: the simulator's side of it
            return None if not _within(imported, "stepnav.training") else \
                "hil/ runs on the robot: no training, no top-level CLI"
        if any(_within(imported, r) for r in SIM_CORE_EXCLUDED):
            return "hil/ uses the simulator core only (hil.evaluate excepted)"
        if target in ("sim", "scenarios") and module not in ("hil.vehicle", "hil.commands"):
            return "only hil.vehicle (and hil.commands, which starts it) reaches the simulator"
        if _within(imported, "stepnav.training") or imported == "stepnav.cli":
            return "hil/ runs on the robot: no training, no top-level CLI"
        return None
    if top == "bench":
        return None
    return f"{module} is in no room of the rules"


def private_imports(path: Path) -> list[tuple[str, int]]:
    """``from m import _name`` of another module: benchmarks use public APIs only."""
    out = []
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.ImportFrom) and not node.level:
            out += [(f"{node.module}.{a.name}", node.lineno) for a in node.names
                    if a.name.startswith("_") and not a.name.startswith("__")]
    return out


def violations(root: Path = ROOT) -> list[str]:
    found = []
    for module, path in project_modules(root).items():
        for imported, line in imports_of(path, root):
            why = violation(module, imported)
            if why:
                found.append(f"{path.relative_to(root)}:{line} imports {imported}: {why}")
        if _top(module) == "bench":
            found += [f"{path.relative_to(root)}:{line} imports {name}: benchmarks use public "
                      f"APIs only" for name, line in private_imports(path)]
    return found


def cycles(root: Path = ROOT) -> list[list[str]]:
    """Import cycles between project modules (strongly connected components of size > 1)."""
    modules = project_modules(root)
    graph = {m: sorted({i for i, _ in imports_of(p, root) if i in modules and i != m})
             for m, p in modules.items()}
    index, low, stack, on, out, counter = {}, {}, [], set(), [], [0]

    def visit(v):  # Tarjan's algorithm
        index[v] = low[v] = counter[0]
        counter[0] += 1
        stack.append(v)
        on.add(v)
        for w in graph[v]:
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                out.append(sorted(comp))

    for v in graph:
        if v not in index:
            visit(v)
    return out


def test_every_import_keeps_the_dependency_rules():
    assert violations() == []


def test_no_import_cycles():
    assert cycles() == []


def test_the_rules_catch_a_planted_bad_import(tmp_path):
    """A copy of the tree with one bad import planted in each room fails for that reason."""
    import shutil

    for top in PROJECT:
        shutil.copytree(ROOT / top, tmp_path / top, ignore=shutil.ignore_patterns("__pycache__"))
    plants = {
        "controllers/limits.py": ("import mujoco", "controllers/ may use only"),
        "stepnav/planning/relax.py": ("from stepnav.nets import model", "below the networks"),
        "stepnav/policy.py": ("from stepnav.training import train", "never imports stepnav.training"),
        "stepnav/navigator.py": ("import torch", "runs without torch"),
        "stepnav/nets/field.py": ("import mujoco", "without a simulator"),
        "sim/base.py": ("from sim.pipelines import evaluate", "simulator core imports nothing"),
        "sim/pipelines/report.py": ("import hil.bridge", "must not import hil"),
        "hil/bridge.py": ("from sim.privileged import expert", "simulator core only"),
        "bench/policy.py": ("from sim.pipelines.evaluate import _warn_of_foreign_rows", "public APIs only"),
    }
    for rel, (line, _) in plants.items():
        path = tmp_path / rel
        path.write_text(path.read_text() + f"\n\ndef _planted():\n    {line}\n")
    found = "\n".join(violations(tmp_path))
    for rel, (_, why) in plants.items():
        assert any(rel in v and why in v for v in found.splitlines()), (rel, found)
    # and a circle: scenarios.layout back onto a module that imports it
    (tmp_path / "scenarios/layout.py").write_text(
        (tmp_path / "scenarios/layout.py").read_text() + "\n\ndef _planted():\n"
        "    from scenarios import occupancy\n")
    assert any({"scenarios.layout", "scenarios.occupancy"} <= set(c) for c in cycles(tmp_path))


@pytest.mark.parametrize("module, imported, allowed", [
    ("stepnav.cli", "sim.pipelines.cli", True),
    ("stepnav.cli", "sim.pipelines.evaluate", False),
    ("hil.vehicle", "sim.episode", True),
    ("hil.bridge", "sim.episode", False),
    ("hil.evaluate", "sim.pipelines.evaluate", True),
    ("hil.commands", "sim.pipelines.evaluate", False),
    ("hil.evaluate", "stepnav.training.train", False),
    ("sim.pipelines.collect", "stepnav.training.data", True),
    ("sim.episode", "stepnav.navigator", True),
    ("stepnav.nets.model", "stepnav.planning.prior", True),
    ("scenarios.layout", "numpy", True),
    ("scenarios.layout", "torch", False),
])
def test_rules_by_example(module, imported, allowed):
    assert (violation(module, imported) is None) == allowed
