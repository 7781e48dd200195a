"""The paper's table and claims from evaluation records (sim/pipelines/paper.py)."""

import json
import subprocess
import sys

import pytest

from sim.pipelines.paper import PAPER_KINDS, PAPER_METHODS, PAPER_TASKS, claims, table, wilson, write


def record(method, task, kind, seed, outcome, steps=5, snap=1e4, seconds=20.0):
    ok = outcome == "success"
    return {"key": f"{method}|{steps}|{task}|{kind}|{seed}", "method": method, "steps": steps,
            "task": task, "kind": kind, "seed": seed, "group": seed % 3, "outcome": outcome,
            "success": float(ok), "spl": 0.9 * ok, "collision": float(outcome == "collision"),
            "snap": snap, "sim_seconds": seconds}


def run(winner: str, seeds: int = 30, steps=(5,)) -> list[dict]:
    """Every paper method on every cell; ``winner`` reaches every goal, the others collide
    on every seed but the first three."""
    return [record(m, t, k, s, "success" if m == winner or s < 3 else "collision", n)
            for m in PAPER_METHODS for t in PAPER_TASKS for k in PAPER_KINDS
            for s in range(seeds) for n in steps]


def verdicts(found):
    return {c["claim"].split(" (")[0]: c["verdict"] for c in found}


def test_wilson_interval_matches_its_closed_form_values():
    assert wilson(0, 10) == pytest.approx((0.0, 0.2775), abs=1e-4)
    assert wilson(5, 10) == pytest.approx((0.2366, 0.7634), abs=1e-4)
    assert wilson(50, 50) == pytest.approx((0.9287, 1.0), abs=1e-4)
    lo, hi = wilson(49, 50)  # the expert's 98%: its interval reaches below 90%
    assert lo == pytest.approx(0.8950, abs=1e-4) and hi == pytest.approx(0.9965, abs=1e-4)
    for k, n in ((-1, 10), (11, 10), (0, 0)):
        with pytest.raises(ValueError, match="must be"):
            wilson(k, n)


def test_a_method_that_wins_every_seed_confirms_and_one_that_loses_refutes():
    found = verdicts(claims(run("stepnav")))
    assert found["StepNav has the highest SR of the five methods in both tasks and both kinds"] \
        == "confirmed"
    assert found["StepNav has the lowest collision rate"] == "confirmed"
    found = verdicts(claims(run("flownav")))
    assert found["StepNav has the highest SR of the five methods in both tasks and both kinds"] \
        == "refuted"
    assert found["StepNav has the lowest collision rate"] == "refuted"
    # nothing to tell apart: every method reaches the same three goals
    found = verdicts(claims(run("nobody")))
    assert found["StepNav has the highest SR of the five methods in both tasks and both kinds"] \
        == "inconclusive"
    assert found["Each ablation costs SR"] == "not measured"  # no ablation in the records


def test_convergence_needs_the_others_better_at_ten_steps_and_stepnav_not():
    records = [r for r in run("nobody", steps=(5, 10))
               if not (r["method"] != "stepnav" and r["steps"] == 10)]
    # the baselines reach every goal at 10 steps and 3 of 30 at 5; StepNav the same at both
    records += [record(m, t, k, s, "success", 10) for m in ("flownav", "navibridger", "nomad")
                for t in PAPER_TASKS for k in PAPER_KINDS for s in range(30)]
    found = verdicts(claims(records))
    assert found["StepNav converges within 5 refinement steps while the others need more"] \
        == "confirmed"
    # StepNav itself better at 10: refuted
    records += [record("stepnav", t, k, s, "success", 10) for t in PAPER_TASKS
                for k in PAPER_KINDS for s in range(30)]
    found = verdicts(claims(records))
    assert found["StepNav converges within 5 refinement steps while the others need more"] \
        == "refuted"


def test_table_has_the_papers_layout_numbers_and_intervals(tmp_path):
    records = run("stepnav")
    text = table(records)
    lines = text.splitlines()
    assert len(lines) == 2 + len(PAPER_TASKS) * len(PAPER_METHODS)
    stepnav_basic = next(line for line in lines if line.startswith("| basic | stepnav |"))
    # 30 of 30: 100 over the groups, the Wilson interval of 30/30 [89, 100], the paper's 95
    assert "100 ± 0, 100 [89, 100] (95 ± 1.1)" in stepnav_basic
    vint = next(line for line in lines if line.startswith("| basic | vint |"))
    assert "10 [3, 26] (68 ± 2.7)" in vint  # 3 of 30
    payload = write(records, tmp_path, ["synthetic"])
    assert {p.name for p in tmp_path.iterdir()} == {"table.md", "claims.md", "summary.json"}
    assert json.loads((tmp_path / "summary.json").read_text())["episodes_per_cell"] == [30]
    assert payload["claims"][0]["verdict"] == "confirmed"


def test_the_table_at_published_steps_takes_each_methods_own_count(tmp_path):
    """NoMaD at 10, NaviBridger at 10, FlowNav at 2, StepNav at 5 (ViNT regresses: at the
    first count); where a run lacks a method's count its cells are -."""
    from sim.pipelines.evaluate import PUBLISHED

    records = run("stepnav", seeds=6, steps=(2, 5, 10))
    records = [r for r in records if not (r["method"] == "flownav" and r["steps"] == 2
                                          and r["outcome"] == "collision")]
    lines = table(records, PUBLISHED).splitlines()
    row = {line.split(" | ")[1]: line for line in lines if line.startswith("| basic |")}
    assert set(row) == {"vint (N=5)", "nomad (N=10)", "navibridger (N=10)", "flownav (N=2)",
                        "stepnav (N=5)"}
    assert row["flownav (N=2)"].count("100 ± 0") == 2  # only its 3 goals a cell are left
    assert "- (" in table([r for r in records if r["steps"] != 10], PUBLISHED).split(
        "nomad (N=10)")[1].splitlines()[0]
    write(records, tmp_path, ["synthetic"])
    assert "## Each method at its paper's step count" in (tmp_path / "table.md").read_text()


def test_cli_refuses_a_folder_without_episodes_in_one_line(tmp_path):
    proc = subprocess.run([sys.executable, "-m", "stepnav.cli", "paper", "--results",
                           str(tmp_path / "nothing"), "--also", "", "--out", str(tmp_path / "out")],
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2
    assert proc.stderr.strip().count("\n") == 0 and "holds no episodes.jsonl" in proc.stderr
    assert not (tmp_path / "out" / "table.md").exists()


def test_an_ablation_pairs_with_stepnav_of_its_own_run():
    main = run("stepnav")  # this run's StepNav reaches every goal
    # another run: its StepNav (other weights) fails where its ablation succeeds
    other = [record(m, t, k, s, "success" if m == "stepnav-nodifp" else "collision")
             for m in ("stepnav", "stepnav-nodifp") for t in PAPER_TASKS for k in PAPER_KINDS
             for s in range(30)]
    found = verdicts(claims(main, more=[other]))
    assert found["Each ablation costs SR"] == "refuted"
