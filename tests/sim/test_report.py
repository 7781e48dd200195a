"""The report's same-seed sign test (sim.pipelines.report.paired_table) on known counts, with the
exact two-sided p-values computed here from the binomial distribution, independently of scipy."""

from fractions import Fraction
from math import comb

import pytest

from sim.pipelines.report import paired_table


def sign_test_p(k: int, n: int) -> Fraction:
    """Exact two-sided sign test of k successes in n untied pairs under p = 1/2: twice the
    smaller tail, at most 1 (no untied pairs: 1)."""
    if n == 0:
        return Fraction(1)
    tail = sum(comb(n, i) for i in range(min(k, n - k) + 1))
    return min(Fraction(1), Fraction(2 * tail, 2 ** n))


def test_the_reference_p_values():
    assert sign_test_p(5, 5) == Fraction(1, 16)  # 2 / 2**5
    assert sign_test_p(1, 5) == Fraction(3, 8)  # 2 * (1 + 5) / 2**5
    assert sign_test_p(6, 4 + 6) == Fraction(772, 1024)  # 2 * (1 + 10 + 45 + 120 + 210) / 2**10
    assert sign_test_p(10, 12) == Fraction(158, 4096)  # 2 * (1 + 12 + 66) / 2**12
    assert sign_test_p(3, 6) == 1 and sign_test_p(0, 0) == 1


# (task, kind) -> per method: (only the reference succeeds, only the other does,
# both succeed, both fail) on that cell's seeds
COUNTS = {
    ("basic", "indoor"): {"b": (5, 0, 3, 2), "c": (0, 2, 1, 0)},
    ("basic", "urban"): {"b": (1, 4, 1, 0), "c": (3, 3, 0, 1)},
    ("adaptation", "indoor"): {"b": (0, 0, 2, 2), "c": (2, 0, 0, 0)},  # b: ties only
    ("adaptation", "urban"): {"b": (10, 2, 0, 0), "c": (0, 0, 0, 0)},  # c: no pairs at all
}


def _records() -> list[dict]:
    rows = []

    def row(method, task, kind, seed, won, steps=5):
        # a failure is a collision on even seeds and a timeout on odd ones: both count as lost
        lost = "collision" if seed % 2 == 0 else "timeout"
        rows.append(dict(method=method, steps=steps, task=task, kind=kind, seed=seed,
                         outcome="success" if won else lost))

    for (task, kind), per_method in COUNTS.items():
        seed = 0
        for m, counts in per_method.items():
            for (ref_won, other_won), count in zip(((True, False), (False, True), (True, True),
                                                    (False, False)), counts):
                for _ in range(count):
                    row("a", task, kind, seed, ref_won)
                    row(m, task, kind, seed, other_won)
                    seed += 1
        # noise the table must ignore: another number of steps (which would flip b's counts),
        # and a seed only the reference ran
        row("a", task, kind, 900, True, steps=10)
        row("b", task, kind, 900, False, steps=10)
        row("a", task, kind, 901, True)
    return rows


def _table(text: str) -> dict[tuple[str, str], list[str]]:
    lines = text.splitlines()
    assert lines[0] == "| task | method | indoor | urban | all |"
    out = {}
    for line in lines[2:]:
        task, method, *cells = [c.strip() for c in line.strip("|").split("|")]
        out[task, method] = cells
    return out


def _expected(only_ref: int, only_other: int) -> str:
    p = sign_test_p(only_ref, only_ref + only_other)
    return f"{only_ref} : {only_other} (p {float(p):.2g})"


@pytest.mark.parametrize("task", ["basic", "adaptation"])
@pytest.mark.parametrize("method", ["b", "c"])
def test_paired_table_on_every_cell_and_the_pooled_column(task, method):
    table = _table(paired_table(_records(), "a", ("a", "b", "c"), 5, ("basic", "adaptation"),
                                ("indoor", "urban")))
    assert set(table) == {(t, m) for t in ("basic", "adaptation") for m in ("b", "c")}
    indoor, urban = (COUNTS[task, k][method] for k in ("indoor", "urban"))
    want = [_expected(c[0], c[1]) if sum(c) else "-" for c in (indoor, urban)]
    want.append(_expected(indoor[0] + urban[0], indoor[1] + urban[1]))
    assert table[task, method] == want


def test_the_known_cells_read_as_computed_by_hand():
    table = _table(paired_table(_records(), "a", ("a", "b", "c"), 5, ("basic", "adaptation"),
                                ("indoor", "urban")))
    assert table["basic", "b"] == ["5 : 0 (p 0.062)", "1 : 4 (p 0.38)", "6 : 4 (p 0.75)"]
    assert table["adaptation", "b"] == ["0 : 0 (p 1)", "10 : 2 (p 0.039)", "10 : 2 (p 0.039)"]
    assert table["basic", "c"] == ["0 : 2 (p 0.5)", "3 : 3 (p 1)", "3 : 5 (p 0.73)"]
    assert table["adaptation", "c"] == ["2 : 0 (p 0.5)", "-", "2 : 0 (p 0.5)"]


def test_one_kind_has_no_pooled_column_and_another_steps_value_is_its_own_table():
    rows = _records()
    text = paired_table(rows, "a", ("a", "b"), 5, ("basic",), ("urban",))
    assert text.splitlines() == ["| task | method | urban |", "|---|---|---|",
                                 "| basic | b | 1 : 4 (p 0.38) |"]
    # at 10 steps the only pair per cell is seed 900, which the reference alone wins
    text = paired_table(rows, "a", ("a", "b"), 10, ("basic",), ("indoor", "urban"))
    assert text.splitlines()[2] == "| basic | b | 1 : 0 (p 1) | 1 : 0 (p 1) | 2 : 0 (p 0.5) |"


def test_paired_table_counts_the_seeds_one_method_alone_succeeds_on():
    def row(method, seed, won):
        return dict(method=method, steps=5, task="basic", kind="indoor", seed=seed,
                    outcome="success" if won else "collision")

    rows = ([row("a", s, True) for s in range(8)] + [row("b", s, s == 0) for s in range(8)]
            + [row("a", 8, False), row("b", 8, True)])
    text = paired_table(rows, "a", ("a", "b"), 5, ("basic",), ("indoor",))
    assert "| basic | b | 7 : 1 (p 0.07) |" in text  # 2 * (8 + 1) / 2**8 = 0.0703
    assert float(sign_test_p(7, 8)) == pytest.approx(0.0703125)
