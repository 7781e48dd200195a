"""The paper's main table regenerated from evaluation folders, beside the paper's own numbers,
and the paper's claims checked against it: ``stepnav paper`` writes ``table.md``,
``claims.md`` and ``summary.json``.

The table has the layout of the paper's Table 1: the tasks ``basic`` and ``adaptation`` as rows,
indoor and urban (the paper's Stanford 2D-3D-S and Citysim) as column groups, SR, SPL, collision
rate and minimum snap as mean +- std over the seed groups, with Wilson 95% intervals for SR and
collision rate pooled over a cell's episodes. The paper's minimum snap (0.2-0.4 m²/s⁷) is on
another scale than this stack's integral (`sim/pipelines/metrics.py`), so only its ranking
compares.

A claim is *confirmed* where every comparison it makes goes its way at two-sided p < 0.05,
*refuted* where one goes against it at p < 0.05, and *inconclusive* otherwise (at this sample
size the data cannot tell). Convergence is the exception that cannot be shown by a difference:
StepNav's side of it holds where 10 steps are not significantly better than 5. Success and
collision compare by exact sign tests on the seeds both methods ran; snap by a Mann-Whitney
test of snap per second over the successful episodes.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from sim.pipelines.evaluate import PUBLISHED, steps_of
from sim.pipelines.report import STEP_METHODS, sign_test, summarise
from stepnav import atomic

ALPHA = 0.05
Z95 = 1.959963984540054
PAPER_METHODS = ("vint", "nomad", "navibridger", "flownav", "stepnav")
PAPER_TASKS = ("basic", "adaptation")
PAPER_KINDS = ("indoor", "urban")
# The paper's ablations (its Tables 2-5) that train or switch one part of StepNav.
PAPER_ABLATIONS = ("stepnav-gaussian", "stepnav-peaks", "stepnav-nodifp", "stepnav-regress",
                   "stepnav-depthfield", "stepnav-ddim", "stepnav-cfm", "stepnav-cfm-smooth",
                   "stepnav-cfm-safe")
# The paper's Table 1 (tab:main_results): (SR %, SPL, Coll. %, MS m²/s⁷), each (mean, std).
PAPER_TABLE1 = {
    ("basic", "vint", "indoor"): ((68, 2.7), (0.71, 0.04), (1.0, 0.25), (0.28, 0.04)),
    ("basic", "nomad", "indoor"): ((86, 2.5), (0.69, 0.04), (0.7, 0.24), (0.30, 0.04)),
    ("basic", "navibridger", "indoor"): ((92, 1.9), (0.73, 0.03), (0.6, 0.18), (0.26, 0.03)),
    ("basic", "flownav", "indoor"): ((90, 2.2), (0.81, 0.02), (0.8, 0.22), (0.22, 0.03)),
    ("basic", "stepnav", "indoor"): ((95, 1.1), (0.80, 0.02), (0.6, 0.12), (0.20, 0.02)),
    ("basic", "vint", "urban"): ((20, 3.1), (0.68, 0.05), (0.8, 0.22), (0.35, 0.05)),
    ("basic", "nomad", "urban"): ((22, 3.4), (0.65, 0.05), (0.6, 0.21), (0.37, 0.05)),
    ("basic", "navibridger", "urban"): ((44, 3.6), (0.69, 0.04), (0.6, 0.20), (0.33, 0.04)),
    ("basic", "flownav", "urban"): ((40, 3.1), (0.73, 0.04), (0.5, 0.18), (0.30, 0.04)),
    ("basic", "stepnav", "urban"): ((57, 3.0), (0.76, 0.03), (0.5, 0.10), (0.28, 0.03)),
    ("adaptation", "vint", "indoor"): ((28, 3.4), (0.63, 0.05), (1.6, 0.35), (0.33, 0.04)),
    ("adaptation", "nomad", "indoor"): ((32, 3.7), (0.61, 0.05), (1.3, 0.33), (0.35, 0.04)),
    ("adaptation", "navibridger", "indoor"): ((88, 2.2), (0.65, 0.04), (0.5, 0.20), (0.31, 0.03)),
    ("adaptation", "flownav", "indoor"): ((85, 2.5), (0.71, 0.04), (0.6, 0.21), (0.33, 0.03)),
    ("adaptation", "stepnav", "indoor"): ((90, 1.6), (0.74, 0.03), (0.4, 0.12), (0.24, 0.02)),
    ("adaptation", "vint", "urban"): ((38, 3.8), (0.60, 0.06), (0.4, 0.13), (0.40, 0.05)),
    ("adaptation", "nomad", "urban"): ((52, 4.1), (0.58, 0.06), (0.3, 0.12), (0.42, 0.05)),
    ("adaptation", "navibridger", "urban"): ((64, 4.2), (0.62, 0.05), (0.3, 0.11), (0.38, 0.04)),
    ("adaptation", "flownav", "urban"): ((65, 4.0), (0.70, 0.05), (0.4, 0.12), (0.36, 0.04)),
    ("adaptation", "stepnav", "urban"): ((68, 3.5), (0.71, 0.04), (0.3, 0.10), (0.32, 0.03)),
}
VERDICTS = ("confirmed", "refuted", "inconclusive", "not measured")


def wilson(k: int, n: int, z: float = Z95) -> tuple[float, float]:
    """The Wilson score interval of a proportion k / n (both ends in [0, 1])."""
    if n <= 0:
        raise ValueError(f"n must be a positive count, got {n!r}")
    if not 0 <= k <= n:
        raise ValueError(f"k must be in [0, n], got {k!r} of {n!r}")
    p = k / n
    centre = (p + z * z / (2 * n)) / (1 + z * z / n)
    half = z * np.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / (1 + z * z / n)
    return float(max(centre - half, 0.0)), float(min(centre + half, 1.0))


def read_records(folders) -> list[dict]:
    """The episodes of evaluation folders, one per key (a later folder's row wins)."""
    rows = {}
    for folder in folders:
        path = Path(folder) / "episodes.jsonl"
        if not path.is_file():
            raise FileNotFoundError(f"{str(folder)!r} holds no episodes.jsonl: give a stepnav eval "
                                    f"output folder")
        for line in path.read_text().splitlines():
            if line.strip():
                row = json.loads(line)
                rows[row["key"]] = row
    return list(rows.values())


def _side(test, better_is_more: bool = True) -> str:
    """'for' / 'against' / 'tie' of a sign test of a (the claim's method) against b."""
    if test is None:
        return "missing"
    only_a, only_b, _, p = test
    if p >= ALPHA or only_a == only_b:
        return "tie"
    return "for" if (only_a > only_b) == better_is_more else "against"


def _verdict(sides: list[str]) -> str:
    sides = [s for s in sides if s != "missing"]
    if not sides:
        return "not measured"
    if "against" in sides:
        return "refuted"
    return "confirmed" if all(s == "for" for s in sides) else "inconclusive"


def _fmt_test(test) -> str:
    if test is None:
        return "-"
    only_a, only_b, n, p = test
    return f"{only_a} : {only_b} of {n} (p {p:.2g})"


def _cell(summary: dict, method: str, steps: int, task: str, kind: str) -> dict | None:
    return summary.get(f"{method}|{steps}|{task}|{kind}")


def _rate(cell: dict, outcome: str) -> str:
    k, n = cell["outcomes"][outcome], cell["episodes"]
    lo, hi = wilson(k, n)
    return f"{100 * k / n:.0f} [{100 * lo:.0f}, {100 * hi:.0f}]"


def table(records: list[dict], steps: int | str = 5) -> str:
    """The paper's Table 1 from ``records`` at ``steps`` (or, at ``PUBLISHED``, each method at
    its paper's count), the paper's numbers in brackets."""
    summary = summarise(records)
    head = ["task", "method"] + [f"{k} {m}" for k in PAPER_KINDS
                                 for m in ("SR %", "SPL", "Coll. %", "MS")]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for task in PAPER_TASKS:
        for m in PAPER_METHODS:
            n = steps_of(m, (steps,))[0]
            row = [task, m if steps != PUBLISHED else f"{m} (N={n})"]
            for k in PAPER_KINDS:
                c = _cell(summary, m, n, task, k)
                paper = PAPER_TABLE1[task, m, k]
                if c is None:
                    row += [f"- ({paper[0][0]:g})", f"- ({paper[1][0]:g})",
                            f"- ({paper[2][0]:g})", f"- ({paper[3][0]:g})"]
                    continue
                sr, spl, coll, snap = (c[x] for x in ("success", "spl", "collision", "snap"))
                row += [f"{100 * sr[0]:.0f} ± {100 * sr[1]:.0f}, {_rate(c, 'success')} "
                        f"({paper[0][0]:g} ± {paper[0][1]:g})",
                        f"{spl[0]:.2f} ± {spl[1]:.2f} ({paper[1][0]:.2f})",
                        f"{100 * coll[0]:.0f} ± {100 * coll[1]:.0f}, {_rate(c, 'collision')} "
                        f"({paper[2][0]:g})",
                        f"{snap[0]:.3g} ({paper[3][0]:.2f})"]
            lines.append("| " + " | ".join(row) + " |")
    return "\n".join(lines)


def _snap_test(records, a, b, task, kind):
    """Mann-Whitney of snap per second over the successes of (method, steps) ``a`` and ``b``:
    (a's median, b's median, p), or None where either has fewer than 3 successes."""
    from scipy.stats import mannwhitneyu

    def rates(m):
        return [r["snap"] / r["sim_seconds"] for r in records
                if (r["method"], r["steps"], r["task"], r["kind"]) == (*m, task, kind)
                and r["outcome"] == "success" and r.get("snap") is not None
                and r["sim_seconds"] > 0]

    ra, rb = rates(a), rates(b)
    if len(ra) < 3 or len(rb) < 3:
        return None
    return float(np.median(ra)), float(np.median(rb)), float(mannwhitneyu(ra, rb).pvalue)


def _paired(runs: list[list[dict]], a: tuple[str, int], b: tuple[str, int], *args, **kwargs):
    """``sign_test`` of ``a`` against ``b`` in the first run that holds both: seeds pair within
    one run only, since another run may hold the same method from other weights."""
    for records in runs:
        held = {(r["method"], r["steps"]) for r in records}
        if tuple(a) in held and tuple(b) in held:
            return sign_test(records, a, b, *args, **kwargs)
    return None


def claims(records: list[dict], steps: int = 5, more: list[list[dict]] = ()) -> list[dict]:
    """Each claim of the paper: its comparisons and the verdict. Table 1's claims read
    ``records`` (the table's); convergence and the ablations read the runs of ``more`` too
    (the steps and ablation runs, each a list of records), paired within one run."""
    ref = ("stepnav", steps)
    cells = [(t, k) for t in PAPER_TASKS for k in PAPER_KINDS]
    baselines = [m for m in PAPER_METHODS if m != "stepnav"]
    out = []

    def claim(text, rows):
        out.append({"claim": text, "comparisons": rows,
                    "verdict": _verdict([r["side"] for r in rows])})

    rows = []
    for t, k in cells:
        for m in baselines:
            test = sign_test(records, ref, (m, steps), (t,), (k,))
            rows.append({"what": f"{t} {k}: stepnav vs {m}, successes only one reached",
                         "figure": _fmt_test(test), "side": _side(test)})
    claim("StepNav has the highest SR of the five methods in both tasks and both kinds "
          "(Table 1)", rows)

    rows = []
    for t, k in cells:
        for m in baselines:
            test = sign_test(records, ref, (m, steps), (t,), (k,), outcome="collision")
            rows.append({"what": f"{t} {k}: stepnav vs {m}, collisions only one had",
                         "figure": _fmt_test(test), "side": _side(test, better_is_more=False)})
    claim("StepNav has the lowest collision rate (Table 1: the lowest or tied)", rows)

    rows = []
    for t, k in cells:
        for m in baselines:
            test = _snap_test(records, ref, (m, steps), t, k)
            side = "missing"
            if test is not None:
                side = "tie" if test[2] >= ALPHA else ("for" if test[0] < test[1] else "against")
            rows.append({"what": f"{t} {k}: stepnav vs {m}, median snap/s of successes",
                         "figure": "-" if test is None else
                         f"{test[0]:.3g} vs {test[1]:.3g} (p {test[2]:.2g})", "side": side})
    claim("StepNav's trajectories are the smoothest: the lowest minimum snap (Table 1)", rows)

    runs = [list(records)] + [list(run) for run in more]
    rows = []
    for m in STEP_METHODS:
        # (m, 5) against (m, 10): "against" (fewer successes at 5) means 5 steps are not enough
        test = _paired(runs, (m, 5), (m, 10), PAPER_TASKS, PAPER_KINDS)
        side = _side(test)
        if m == "stepnav":  # converged: 10 steps are not significantly better than 5
            side = {"against": "against", "missing": "missing"}.get(side, "for")
        else:  # not converged: significantly better at 10
            side = {"against": "for", "for": "against"}.get(side, side)
        rows.append({"what": f"{m}: N=5 vs N=10, successes only one reached",
                     "figure": _fmt_test(test), "side": side})
    claim("StepNav converges within 5 refinement steps while the others need more", rows)

    rows = []
    for m in PAPER_ABLATIONS:
        test = _paired(runs, ref, (m, steps), PAPER_TASKS, PAPER_KINDS)
        if test is not None:
            rows.append({"what": f"stepnav vs {m}, successes only one reached",
                         "figure": _fmt_test(test), "side": _side(test)})
    claim("Each ablation costs SR (Tables 2-5)", rows)
    return out


def claims_markdown(found: list[dict]) -> str:
    lines = ["| claim | verdict |", "|---|---|"]
    lines += [f"| {c['claim']} | **{c['verdict']}** |" for c in found]
    for c in found:
        lines += ["", f"### {c['claim']}: {c['verdict']}", "",
                  "| comparison | figure | for the claim |", "|---|---|---|"]
        lines += [f"| {r['what']} | {r['figure']} | {r['side']} |" for r in c["comparisons"]]
    return "\n".join(lines)


def write(records: list[dict], out: Path | str, sources, steps: int = 5,
          more: list[list[dict]] = (), more_sources=()) -> dict:
    """``table.md``, ``claims.md`` and ``summary.json`` of ``records`` (the table's) and the runs
    of ``more`` (the steps and ablation runs the claims read too) under ``out``."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    summary = summarise(records)
    counts = sorted({v["episodes"] for key, v in summary.items()
                     if key.split("|")[0] in PAPER_METHODS and key.split("|")[2] in PAPER_TASKS})
    source = ", ".join(f"`{s}`" for s in sources)
    found = claims(records, steps, more)
    header = (f"From {source}; N={steps}; episodes per cell: "
              f"{', '.join(map(str, counts)) or 'none'}.")
    claims_header = header + ("" if not more_sources else " Convergence and ablations also from "
                              + ", ".join(f"`{s}`" for s in more_sources) + ".")
    atomic.write_text(out / "table.md", "# The paper's Table 1\n\n" + header + " SR and "
                      "collision: mean ± std over the seed groups, then pooled % [Wilson 95%]; "
                      "the paper's number in brackets. MS: this stack's snap integral (its "
                      "scale is not the paper's), the paper's beside.\n\n" + table(records, steps)
                      + "\n\n## Each method at its paper's step count\n\n" + "The same cells, "
                      "each method at the steps its paper runs it at (`stepnav.methods."
                      "published_steps`; a cell is - where the run holds no such episodes).\n\n"
                      + table(records, PUBLISHED) + "\n")
    atomic.write_text(out / "claims.md", "# The paper's claims\n\n" + claims_header + " p < 0.05 "
                      "decides (sim/pipelines/paper.py).\n\n" + claims_markdown(found) + "\n")
    payload = {"sources": [str(s) for s in sources], "also": [str(s) for s in more_sources],
               "steps": steps, "episodes_per_cell": counts,
               "claims": found,
               "cells": {k: v for k, v in summary.items() if k.split("|")[0] in PAPER_METHODS}}
    atomic.write_text(out / "summary.json", json.dumps(payload, indent=1) + "\n")
    return payload

