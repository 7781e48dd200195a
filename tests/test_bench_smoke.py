"""Every benchmark runs as a module (`python -m bench.<name>`), at a tiny size, in a process of
its own from the repository root: exit code 0 and figures of the right shape in its output."""

import importlib.util
import json
import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
NOT_BENCHMARKS = {"__init__", "machine"}  # bench/ modules that are not benchmarks themselves
RAY = importlib.util.find_spec("ray") is not None


def last_json(out: str) -> dict:
    return json.loads(out.strip().splitlines()[-1])


def positive(*values) -> bool:
    return all(isinstance(v, (int, float)) and v > 0 for v in values)


def check_simulator(out: str) -> None:
    report = last_json(out)
    rows = report["rows"]
    assert set(rows) == {"physics_steps_per_s", "renders_per_s_96x96", "control_steps_per_s",
                         "real_time_factor"} and positive(*rows.values())
    loops = report["closed_loop"]
    assert set(loops) == {"stepnav", "expert"}
    for r in loops.values():
        assert r["episodes"] == 1 and r["outcomes"] == ["timeout"]  # 8 plans are not enough
        assert positive(r["sim_seconds"], r["wall_seconds"], r["real_time_factor"],
                        r["plan_ms_median"])
    assert "closed loop stepnav:" in out and "closed loop expert:" in out


def check_scenes(out: str) -> None:
    rows = {line.split("|")[1].strip(): line for line in out.splitlines()
            if line.startswith(("| indoor ", "| urban "))}
    assert set(rows) == {"indoor", "urban"}
    for line in rows.values():
        cells = [c.strip() for c in line.strip("|").split("|")]
        assert cells[1] == "1" and positive(*(float(c) for c in cells[2:]))


def check_tracker(out: str) -> None:
    figures = re.findall(r":\s+([0-9.]+) us", out)
    assert len(figures) == 4 and positive(*(float(f) for f in figures))


def check_policy(out: str) -> None:
    report = last_json(out)
    assert [(r["method"], r["steps"], r["runtime"]) for r in report["rows"]] == [
        ("stepnav", 1, "torch"), ("stepnav", 1, "onnx")]  # the same plans on both runtimes
    assert all(0 < r["median_ms"] <= r["p95_ms"] for r in report["rows"])
    stepnav = report["methods"]["stepnav"]
    assert stepnav["weights"] == "stepnav-sim.pt"  # the shipped checkpoint
    assert positive(stepnav["network_flops"]["frame encoder (1 new frame)"],
                    stepnav["params"]["total"], report["matmul_gflops"])


def check_offline(out: str) -> None:
    row, = last_json(out)["rows"]
    assert row["method"] == "stepnav" and row["checkpoint"].endswith("stepnav-sim.pt")
    assert row["note"] == "no data" and positive(row["ms_1"], row["params"])


def check_plan_error(out: str) -> None:
    row, = last_json(out)["rows"]
    assert (row["split"], row["kind"], row["seeds"], row["plans"]) == ("train", "indoor", 1, 5)
    assert 0 <= row["median_m"] <= row["p90_m"]


def check_mavlink(out: str) -> None:
    rows = last_json(out)["rows"]
    for name in ("link_rtt_timesync", "link_rtt_command_ack", "frame_to_setpoint_sent",
                 "camera_transport"):
        assert rows[name]["n"] > 0 and positive(rows[name]["median_ms"]), name
    assert positive(rows["budget_median_ms"]["total_excluding_policy"],
                    rows["budget_with_policy_median_ms"]["total"])
    nav = rows["navigator_with_policy"]
    assert nav["policy"].startswith("StepNav from") and nav["steps"] == 1
    assert nav["plans"] >= 1 and positive(nav["policy_compute"]["median_ms"])


def check_scaleout(out: str) -> None:
    report = json.loads(out)  # --json prints one indented object, nothing else
    assert [(r["backend"], r["workers"], r["episodes"]) for r in report["rows"]] == [
        (b, 1, 1) for b in (("local", "ray") if RAY else ("local",))]
    assert report["same_summary"] is True
    assert all(positive(r["run_s"], r["per_min"], r["per_min_warm"]) for r in report["rows"])


def check_prior(out: str) -> None:
    report = last_json(out)
    assert report["same_priors"] is True
    assert positive(report["rows"]["compiled"]["median_ms"], report["rows"]["python"]["median_ms"],
                    report["ratio_python_over_compiled"]["median"])


def check_field_probe(out: str) -> None:
    report = last_json(out)
    assert [r["probe"] for r in report["rows"]] == ["frozen", "none", "enc2"]
    for r in report["rows"]:
        assert 0 <= r["train_iou_seen"] <= 1 and 0 <= r["val_iou_seen"] <= 1
        assert r["train_island_samples"] == 0  # the fixture's trajectories carry no occupancy


def field_probe_args(tmp_path: Path) -> list[str]:
    from fixture_data import write_dataset

    write_dataset(tmp_path / "data", n_traj=3, frames=12, test_names=1, name="sim")
    return ["--data", str(tmp_path / "data"), "--checkpoint", "checkpoints/stepnav-sim.pt",
            "--every-traj", "1", "--epochs", "1", "--probes", "none,enc2", "--threads", "1", "--json"]


def check_loader(out: str) -> None:
    report = last_json(out)
    assert report["same_samples"] is True and report["samples"] == 8
    assert positive(report["rows"]["compiled"]["median_ms"],
                    report["rows"]["reference"]["median_ms"],
                    report["ratio_reference_over_compiled"]["median"])


def loader_args(tmp_path: Path) -> list[str]:
    """One real drive (its sidecar's occupancy is what the visibility rays read)."""
    data = tmp_path / "data"
    subprocess.run([sys.executable, "-m", "stepnav.cli", "collect", "--kinds", "indoor",
                    "--episodes", "1", "--out", str(data), "--no-progress"], check=True,
                   capture_output=True, timeout=300, cwd=ROOT,
                   env={**os.environ, "MUJOCO_GL": "egl", "OMP_NUM_THREADS": "1"})
    return ["--data", str(data), "--samples", "8", "--rounds", "1", "--json"]


BENCHMARKS = {
    "simulator": (["--repeats", "1", "--closed-loop", "stepnav,expert", "--episodes", "1",
                   "--kinds", "indoor", "--max-plans", "8", "--threads", "1", "--json"],
                  check_simulator),
    "scenes": (["--scenes", "1", "--frames", "2"], check_scenes),
    "tracker": (["--steps", "100", "--repeats", "1"], check_tracker),
    "policy": (["--methods", "stepnav", "--steps", "1", "--repeats", "2", "--warmup", "1",
                "--threads", "1", "--checkpoints", "checkpoints", "--onnx", "--json"], check_policy),
    "offline": (["--methods", "stepnav", "--steps", "1", "--repeats", "1",
                 "--checkpoints", "checkpoints"], check_offline),
    "plan_error": (["--method", "stepnav", "--kinds", "indoor", "--splits", "train",
                    "--episodes", "1", "--max-plans", "5"], check_plan_error),
    "mavlink": (["--seconds", "0.5", "--policy", "--steps", "1", "--device", "cpu", "--json"],
                check_mavlink),
    "prior": (["--scenes", "1", "--poses", "1", "--random", "1", "--rounds", "2", "--warmup", "0",
               "--json"], check_prior),
    "field_probe": (field_probe_args, check_field_probe),  # its arguments: a dataset written here
    "loader": (loader_args, check_loader),
    "scaleout": (["--episodes", "1", "--workers", "1", "--max-plans", "8",
                  "--backends", "local,ray" if RAY else "local", "--json"], check_scaleout),
}


def test_every_benchmark_module_has_a_smoke_run():
    modules = {p.stem for p in (ROOT / "bench").glob("*.py")} - NOT_BENCHMARKS
    assert modules == set(BENCHMARKS)


@pytest.mark.parametrize("name", sorted(BENCHMARKS))
def test_benchmark_runs_as_a_module(name, tmp_path):
    args, check = BENCHMARKS[name]
    args = args(tmp_path) if callable(args) else args
    env = {**os.environ, "MUJOCO_GL": "egl", "OMP_NUM_THREADS": "1"}
    proc = subprocess.run([sys.executable, "-m", f"bench.{name}", *args], cwd=ROOT, env=env,
                          capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, f"exit {proc.returncode}\n{proc.stdout[-3000:]}\n{proc.stderr[-3000:]}"
    check(proc.stdout)
