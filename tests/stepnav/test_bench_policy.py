"""bench/policy.py: every row, the stage breakdown, the floor and the JSON line."""

import importlib.util
import json
from pathlib import Path

_spec = importlib.util.spec_from_file_location(
    "bench_policy", Path(__file__).resolve().parents[2] / "bench" / "policy.py")
bench = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(bench)


def test_policy_bench_reports_every_method_and_step_count(tmp_path, capsys):
    assert bench.main(["--synthetic", "--methods", "stepnav,nomad,vint", "--steps", "1,5",
                       "--repeats", "2", "--warmup", "1", "--threads", "1",
                       "--checkpoints", str(tmp_path), "--json"]) == 0
    out = capsys.readouterr().out.strip().splitlines()
    report = json.loads(out[-1])
    rows = {(r["method"], r["steps"]): r for r in report["rows"]}
    assert set(rows) == {(m, n) for m in ("stepnav", "nomad", "vint") for n in (1, 5)}
    assert all(0 < r["median_ms"] <= r["p95_ms"] for r in rows.values())
    assert report["machine"] and report["threads"] == 1 and report["matmul_gflops"] > 0
    info = report["methods"]
    assert {e["weights"] for e in info.values()} == {"untrained"}
    assert set(info["stepnav"]["stages"]) >= {"encoder", "difp", "field", "prior", "refine"}
    flops = info["stepnav"]["network_flops"]
    assert flops["frame encoder (1 new frame)"] > 0 and flops["field decoder"] > 0
    # the noise net is NoMaD's public size, several times StepNav's velocity net
    assert info["nomad"]["params"]["noise"] > 20 * info["stepnav"]["params"]["velocity"]
    assert info["nomad"]["flops"]["5"]["total"] > info["stepnav"]["flops"]["5"]["total"]
    assert set(report["references"]) == {"stepnav, no frame cache", "nomad, no frame cache",
                                         "nomad sampler, StepNav-size noise net"}
    assert all(set(e["ms"]) == {"5"} for e in report["references"].values())
    assert any(line.startswith("| stepnav | untrained |") for line in out)
    # the ratios are to StepNav at N=5, round by round: its own is 1 in every round
    assert report["reference"] == "stepnav N=5" and report["interleaved_rounds"] == 2
    assert rows["stepnav", 5]["ratio_to_reference"] == {"median": 1.0, "q1": 1.0, "q3": 1.0}
    assert all(r["ratio_to_reference"]["q1"] <= r["ratio_to_reference"]["median"]
               <= r["ratio_to_reference"]["q3"] for r in rows.values())
    assert len(report["load_average"]) == 2 and report["matmul_gflops_end"] > 0


class _Clocked:
    """A subject whose plan takes ``ms`` times the machine's load in its round."""

    def __init__(self, label, ms, log, load):
        self.label, self.ms, self.log, self.load = label, ms, log, load
        self.times, self.stages = [], []

    def plan(self, seq):
        self.log.append(self.label)
        return self.ms * self.load[(len(self.log) - 1) // 3], {}


def test_interleaved_rounds_time_each_subject_once_in_a_fresh_order_and_ratios_survive_load():
    log, load = [], [1.0, 8.0, 3.0, 20.0]  # the load of each round, the warm-up first
    subjects = [_Clocked(name, ms, log, load) for name, ms in (("a", 2.0), ("b", 1.0), ("c", 4.0))]
    bench.interleave(subjects, None, warmup=1, repeats=3)
    rounds = [log[i:i + 3] for i in range(0, len(log), 3)]
    assert len(rounds) == 4 and all(sorted(r) == ["a", "b", "c"] for r in rounds)
    assert len({tuple(r) for r in rounds}) > 1  # the order changes from round to round
    assert all(len(s.times) == 3 for s in subjects)  # the warm-up round is not kept
    a, b, c = subjects
    # load that comes and goes by round moves every time of a round alike: the ratio holds
    assert bench.ratios(a, b) == {"median": 2.0, "q1": 2.0, "q3": 2.0}
    assert bench.ratios(c, b)["median"] == 4.0
