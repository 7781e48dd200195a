"""Results for machines and people: summary.json, table.md (the paper's layout), ablation
tables, and steps.png (success and collision rate against refinement steps)."""

from __future__ import annotations

import json
from collections import defaultdict
from pathlib import Path

import numpy as np

from sim.pipelines.metrics import aggregate
from stepnav import atomic

METRICS = (("success", "SR", 100.0), ("spl", "SPL", 100.0), ("collision", "Coll.", 100.0),
           ("snap", "Snap", 1.0))
# The paper's ablation tables: which methods each compares.
ABLATIONS = {
    "prior": ("stepnav", "stepnav-gaussian", "stepnav-peaks"),
    "features": ("stepnav", "stepnav-nodifp", "stepnav-difp-off"),
    "field": ("stepnav", "stepnav-regress", "stepnav-depthfield", "stepnav-depthrelax",
              "stepnav-depthsafe", "stepnav-mapfield", "stepnav-mapfield-static"),
    "refinement": ("stepnav", "stepnav-ddim", "stepnav-cfm", "stepnav-cfm-smooth",
                   "stepnav-cfm-safe", "stepnav-unrelaxed"),
}
STEP_METHODS = ("stepnav", "flownav", "navibridger", "nomad")


def by_cell(records: list[dict]) -> dict[str, list[dict]]:
    """Records grouped by cell, 'method|steps|task|kind'."""
    cells = defaultdict(list)
    for r in records:
        cells[f"{r['method']}|{r['steps']}|{r['task']}|{r['kind']}"].append(r)
    return cells


def summarise(records: list[dict]) -> dict:
    """{cell: {metric: [mean, std], "episodes": n, "groups": g}} with cell 'method|steps|task|kind'."""
    cells = by_cell(records)
    out = {}
    for cell, rs in sorted(cells.items()):
        groups = np.array([r["group"] for r in rs])
        entry = {"episodes": len(rs), "groups": int(len(set(groups.tolist())))}
        for name, _, _ in METRICS:
            values = np.array([np.nan if r[name] is None else r[name] for r in rs], float)
            entry[name] = list(aggregate(values, groups))
        entry["outcomes"] = {o: sum(r["outcome"] == o for r in rs)
                             for o in ("success", "collision", "timeout")}
        entry["snap_rate"] = snap_rate(rs)
        out[cell] = entry
    return out


def snap_rate(records: list[dict]) -> float | None:
    """Median snap per second of sim time over the successful episodes, m²/s⁸.

    The snap metric is an integral, so it grows with an episode's length: an early collision
    scores low. Per second and on successes only, methods compare on the driving itself."""
    rates = [r["snap"] / r["sim_seconds"] for r in records if r["outcome"] == "success"
             and r.get("snap") is not None and np.isfinite(r["snap"]) and r["sim_seconds"] > 0]
    return float(np.median(rates)) if rates else None


def snap_rate_table(summary: dict, methods, steps: int, tasks, kinds) -> str:
    lines = ["| task | method | " + " | ".join(f"{k} snap/s (successes)" for k in kinds) + " |",
             "|" + "---|" * (2 + len(kinds))]
    for task in tasks:
        for m in methods:
            row = []
            for k in kinds:
                c = summary.get(f"{m}|{steps}|{task}|{k}")
                rate = None if c is None else c.get("snap_rate")
                row.append("-" if rate is None else f"{rate:.3g} ({c['outcomes']['success']})")
            lines.append(f"| {task} | {m} | " + " | ".join(row) + " |")
    return "\n".join(lines)


def collisions_table(records: list[dict], methods, steps: int, tasks, kinds) -> str:
    """Per cell: the collisions, what each struck and with which part of the base (its first
    contact, ``sim.pipelines.collisions``), and when: the median sim seconds and the median share of the
    route's shortest length driven by then."""
    from sim.pipelines.collisions import CLASSES, PARTS, classify

    lines = ["| task | method | kind | collisions | " + " | ".join(CLASSES) + " | "
             + " | ".join(PARTS) + " | median s | median driven / shortest |",
             "|" + "---|" * (6 + len(CLASSES) + len(PARTS))]
    cells = by_cell(records)
    for task in tasks:
        for m in methods:
            for k in kinds:
                cell = cells.get(f"{m}|{steps}|{task}|{k}")
                if not cell:
                    continue
                hit = [r for r in cell if r["outcome"] == "collision"]
                found = [classify(r["contacts"][0]) if r.get("contacts") else
                         (CLASSES[-1], PARTS[-1]) for r in hit]
                what = [sum(x == c for x, _ in found) for c in CLASSES]
                where = [sum(y == p for _, y in found) for p in PARTS]
                when = (f"{np.median([r['sim_seconds'] for r in hit]):.1f} | "
                        f"{np.median([r['path_length'] / r['shortest_path_length'] for r in hit]):.2f}"
                        if hit else "- | -")
                lines.append(f"| {task} | {m} | {k} | {len(hit)} of {len(cell)} | "
                             + " | ".join(map(str, what + where)) + f" | {when} |")
    return "\n".join(lines)


def pooled_rate(cell: dict, outcome: str) -> float:
    """The share of a cell's episodes that ended in ``outcome``."""
    return cell["outcomes"][outcome] / cell["episodes"]


def steps_table(summary: dict, methods, steps, tasks, kinds) -> str:
    """SR / collision rate (%) of every method at every number of refinement steps, pooled
    over a cell's episodes (the seed groups of a small cell are too uneven to average)."""
    lines = ["| task | method | kind | " + " | ".join(f"N={n}" for n in steps) + " |",
             "|" + "---|" * (3 + len(steps))]
    for task in tasks:
        for m in methods:
            for k in kinds:
                cells = [summary.get(f"{m}|{n}|{task}|{k}") for n in steps]
                row = ["-" if c is None else
                       f"{100 * pooled_rate(c, 'success'):.0f} / "
                       f"{100 * pooled_rate(c, 'collision'):.0f}" for c in cells]
                lines.append(f"| {task} | {m} | {k} | " + " | ".join(row) + " |")
    return "\n".join(lines)


def goals_table(summary: dict, methods, steps: int, tasks, kinds) -> str:
    """Goals reached / collisions of the episodes, a column per task and kind, a row per
    method: the counts behind SR and collision rate, compact enough for a README."""
    spans = [(t, k) for t in tasks for k in kinds]
    lines = ["| method | " + " | ".join(f"{t} {k}" for t, k in spans) + " |",
             "|" + "---|" * (1 + len(spans))]
    for m in methods:
        cells = [summary.get(f"{m}|{steps}|{t}|{k}") for t, k in spans]
        row = ["-" if c is None else
               f"{c['outcomes']['success']} / {c['outcomes']['collision']}" for c in cells]
        lines.append(f"| {m} | " + " | ".join(row) + " |")
    return "\n".join(lines)


def sign_test(records: list[dict], a: tuple[str, int], b: tuple[str, int], tasks, kinds,
              outcome: str = "success") -> tuple[int, int, int, float] | None:
    """``a`` and ``b`` (method, steps) on the seeds both ran, in ``tasks`` x ``kinds``: the
    episodes only ``a`` ended in ``outcome``, those only ``b`` did, the pairs, and the exact
    two-sided sign test's p on the discordant ones; None where they share no seed. Pairing
    removes the between-seed spread that dominates the group std."""
    from scipy.stats import binomtest

    ended = {(r["method"], r["steps"], r["task"], r["kind"], r["seed"]): r["outcome"] == outcome
             for r in records if r["task"] in tasks and r["kind"] in kinds}
    pairs = [(v, ended.get((*b, t, k, seed))) for (m, n, t, k, seed), v in ended.items()
             if (m, n) == tuple(a)]
    pairs = [(x, y) for x, y in pairs if y is not None]
    if not pairs:
        return None
    only_a = sum(x and not y for x, y in pairs)
    only_b = sum(y and not x for x, y in pairs)
    n = only_a + only_b
    return only_a, only_b, len(pairs), (binomtest(only_a, n).pvalue if n else 1.0)


def paired_table(records: list[dict], reference: str, methods, steps: int, tasks, kinds) -> str:
    """Each method against ``reference`` on the same seeds (``sign_test`` of their successes):
    the episodes only the reference succeeds in, those only the other one does, and p."""

    def cell(m, task, ks) -> str:
        test = sign_test(records, (reference, steps), (m, steps), (task,), ks)
        if test is None:
            return "-"
        only_ref, only_other, _, p = test
        return f"{only_ref} : {only_other} (p {p:.2g})"

    spans = [(k, (k,)) for k in kinds] + ([("all", tuple(kinds))] if len(kinds) > 1 else [])
    lines = ["| task | method | " + " | ".join(f"{name}" for name, _ in spans) + " |",
             "|" + "---|" * (2 + len(spans))]
    for task in tasks:
        for m in methods:
            if m != reference:
                lines.append(f"| {task} | {m} | "
                             + " | ".join(cell(m, task, ks) for _, ks in spans) + " |")
    return "\n".join(lines)


def _fmt(entry: dict | None, name: str, scale: float) -> str:
    if entry is None:
        return "-"
    mean, std = entry[name]
    if not np.isfinite(mean):
        return "n/a"
    if scale == 1.0:
        return f"{mean:.3g} ± {std:.2g}"
    return f"{scale * mean:.1f} ± {scale * std:.1f}"


def main_table(summary: dict, methods, steps: int, tasks, kinds) -> str:
    head = "| task | method | " + " | ".join(f"{k} {label}" for k in kinds
                                             for _, label, _ in METRICS) + " |"
    lines = [head, "|" + "---|" * (2 + len(kinds) * len(METRICS))]
    for task in tasks:
        for m in methods:
            cells = [summary.get(f"{m}|{steps}|{task}|{k}") for k in kinds]
            row = [_fmt(c, name, scale) for c in cells for name, _, scale in METRICS]
            lines.append(f"| {task} | {m} | " + " | ".join(row) + " |")
    return "\n".join(lines)


def machines(records: list[dict]) -> dict[str, int]:
    """Episodes per machine (sim/pipelines/provenance.py), most first; rows without one are 'unrecorded'."""
    counts: dict[str, int] = defaultdict(int)
    for r in records:
        counts[r.get("machine") or "unrecorded"] += 1
    return dict(sorted(counts.items(), key=lambda kv: (-kv[1], kv[0])))


def machines_line(counts: dict[str, int]) -> str:
    if len(counts) == 1:
        return f"Ran on {next(iter(counts))}.\n"
    listed = "; ".join(f"{m} ({n} episodes)" for m, n in counts.items())
    return (f"**Episodes from {len(counts)} machines**: {listed}. An episode repeats exactly "
            f"only on one machine, so cells that mix them are not paired comparisons.\n")


def _weight_clause(spec) -> str:
    from stepnav.navigator import plan_weight

    weight = plan_weight(spec.plan_weight)
    return "" if weight == 1 else (f"; each new plan weighs {weight:g} in "
                                   f"the executed one (the learned methods)")


def ablation_sections(methods) -> dict[str, list[str]]:
    """The paper's ablation tables that apply to a run of ``methods``: those it holds two
    methods of, and only in a run that compares at least two of them (an ablation run). A run
    with one ablation's variants beside the baselines has them all in its main table already."""
    tables = {name: [m for m in members if m in methods] for name, members in ABLATIONS.items()}
    tables = {name: present for name, present in tables.items() if len(present) >= 2}
    return tables if len(tables) >= 2 else {}


def write_reports(records: list[dict], spec, out: Path) -> dict:
    summary = summarise(records)
    ran_on = machines(records)
    steps = spec.steps[len(spec.steps) // 2] if 5 not in spec.steps else 5
    n = {len({r["seed"] for r in records if r["method"] == m}) for m in spec.methods}
    text = ["# Closed-loop evaluation\n",
            f"SR, SPL and collision rate in %, minimum snap in m²/s⁷; mean ± std over "
            f"{spec.groups} disjoint seed groups; {max(n)} {spec.split} seeds per cell; "
            f"{steps} refinement steps; latency {spec.latency}"
            f"{_weight_clause(spec)}.\n",
            machines_line(ran_on),
            main_table(summary, spec.methods, steps, spec.tasks, spec.kinds), "",
            "\n## Goals and collisions\n",
            f"Goals reached / collisions of the {max(n)} episodes of a cell (the rest timed "
            f"out).\n",
            goals_table(summary, spec.methods, steps, spec.tasks, spec.kinds), "",
            "\n## Snap per second of driving\n",
            "Median of snap / sim seconds over the successful episodes (their count in "
            "brackets), m²/s⁸: the integral above grows with an episode's length, so an early "
            "collision scores low on it.\n",
            snap_rate_table(summary, spec.methods, steps, spec.tasks, spec.kinds), "",
            "\n## Collisions\n",
            "What each collision struck (its first contact: structure is walls, buildings, "
            "kerbs and fences; objects are clutter and street furniture; cars include parked "
            "ones), with which part of the base (a front or rear corner of the hull, or the "
            "chassis between them), and when: the median sim seconds, and the median of the "
            "length driven over the route's shortest length.\n",
            collisions_table(records, spec.methods, steps, spec.tasks, spec.kinds), ""]
    if len(spec.steps) > 1:
        text += ["\n## Refinement steps\n",
                 "SR / collision rate in %, pooled over the test seeds of a cell.\n",
                 steps_table(summary, spec.methods, spec.steps, spec.tasks, spec.kinds), ""]
    reference = spec.methods[0]
    if len(spec.methods) > 1:
        text += [f"\n## Paired with {reference}\n",
                 f"Test seeds on which only {reference} succeeds : those on which only the "
                 f"other method does, and the exact two-sided sign test on them.\n",
                 paired_table(records, reference, spec.methods, steps, spec.tasks, spec.kinds),
                 ""]
    for name, present in ablation_sections(spec.methods).items():
        text += [f"\n## Ablation: {name}\n",
                 main_table(summary, present, steps, spec.tasks, spec.kinds), ""]
    atomic.write_text(out / "table.md", "\n".join(text) + "\n")
    payload = {"spec": {k: list(v) if isinstance(v, tuple) else v
                        for k, v in spec.__dict__.items()}, "machines": ran_on, "cells": summary}
    atomic.write_text(out / "summary.json", json.dumps(payload, indent=2, sort_keys=True) + "\n")
    if len(spec.steps) > 1:
        steps_plot(summary, spec, out / "steps.png")
    return payload


def steps_plot(summary: dict, spec, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.lines import Line2D

    methods = [x for x in STEP_METHODS if x in spec.methods]
    fig, axes = plt.subplots(1, len(spec.tasks), figsize=(5 * len(spec.tasks), 4.4), squeeze=False)
    for ax, task in zip(axes[0], spec.tasks):
        for i, m in enumerate(methods):
            for name, style in (("success", "--"), ("collision", "-")):
                ys = []
                for s in spec.steps:
                    rates = [pooled_rate(summary[c], name) for c in
                             (f"{m}|{s}|{task}|{k}" for k in spec.kinds) if c in summary]
                    ys.append(100 * np.mean(rates) if rates else np.nan)
                ax.plot(spec.steps, ys, style, color=f"C{i}", marker="o")
        ax.set_xlabel("refinement steps")
        ax.set_ylabel("%")
        ax.set_ylim(-3, 103)
        ax.set_xticks(list(spec.steps))
        ax.set_title(f"{task}: {' and '.join(spec.kinds)}, mean of the kinds")
        ax.grid(alpha=0.3)
    # one entry per method (its colour) and one per line style, under the plots: a legend of
    # every method-metric pair covered the curves at the size docs/ablations.md shows the figure
    handles = [Line2D([], [], color=f"C{i}", marker="o", label=m) for i, m in enumerate(methods)]
    handles += [Line2D([], [], color="k", linestyle="--", label="SR"),
                Line2D([], [], color="k", linestyle="-", label="collision rate")]
    fig.legend(handles=handles, loc="lower center", ncol=3 * len(spec.tasks), frameon=False)
    fig.tight_layout(rect=(0, 0.14 / len(spec.tasks), 1, 1))
    with atomic.atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=120, format="png")
    plt.close(fig)
