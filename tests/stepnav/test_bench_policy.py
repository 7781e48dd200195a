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
    assert set(report["reference"]) == {"stepnav, no frame cache", "nomad, no frame cache",
                                        "nomad sampler, StepNav-size noise net"}
    assert any(line.startswith("| stepnav | untrained |") for line in out)
