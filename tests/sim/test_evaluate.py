"""The evaluation harness end to end, with the privileged expert (no checkpoint needed)."""

import dataclasses
import json

import numpy as np
import pytest

from sim.pipelines.evaluate import EvalSpec, jobs_of, read_episodes, run
from sim.pipelines.report import goals_table, steps_table, summarise

SPEC = EvalSpec(methods=("expert",), tasks=("basic",), kinds=("indoor",), episodes=2, groups=2,
                max_plans=40)


@pytest.fixture(scope="module")
def serial(tmp_path_factory):
    out = tmp_path_factory.mktemp("serial")
    return out, run(SPEC, out, workers=1, progress=False)


def test_outputs_and_metrics(serial):
    out, payload = serial
    records = list(read_episodes(out).values())
    assert len(records) == 2
    for r in records:
        assert r["outcome"] in ("success", "collision", "timeout")
        assert 0.0 <= r["spl"] <= r["success"]  # SPL is zero unless the episode succeeded
        assert r["collision"] == float(r["outcome"] == "collision")
        assert r["plans"] <= 40 and r["path_length"] > 0
    cell = payload["cells"]["expert|5|basic|indoor"]
    assert cell["episodes"] == 2 and cell["groups"] == 2
    table = (out / "table.md").read_text()
    assert "| basic | expert |" in table and "indoor SR" in table
    assert "## Collisions" in table and "| basic | expert | indoor | " in table
    assert json.loads((out / "summary.json").read_text())["cells"] == payload["cells"]


def test_results_do_not_depend_on_the_number_of_workers(serial, tmp_path):
    _, payload = serial
    parallel = run(SPEC, tmp_path, workers=2, progress=False)
    assert parallel["cells"] == payload["cells"]


def test_learned_episodes_do_not_depend_on_the_number_of_workers(tmp_path):
    """StepNav and a baseline: in process (``workers=1``) and in a pool of two, every record is
    the same, because one setting decides the policy's torch threads on both paths."""
    from pathlib import Path

    shipped = str(Path(__file__).resolve().parents[2] / "checkpoints")
    spec = EvalSpec(methods=("stepnav", "flownav"), tasks=("basic",), kinds=("indoor",),
                    episodes=2, groups=1, max_plans=12, checkpoints=shipped)
    run(spec, tmp_path / "one", workers=1, progress=False)
    run(spec, tmp_path / "two", workers=2, progress=False)
    one, two = read_episodes(tmp_path / "one"), read_episodes(tmp_path / "two")
    assert one.keys() == two.keys() and len(one) == 4
    varying = ("plan_ms_median", "machine")  # wall-clock figures
    for key in one:
        a, b = ({k: v for k, v in r.items() if k not in varying} for r in (one[key], two[key]))
        assert a == b, key
        assert one[key]["threads"] == 1


def test_the_thread_count_is_one_setting_with_its_own_key():
    (job,) = jobs_of(dataclasses.replace(SPEC, methods=("stepnav",), episodes=1, groups=1,
                                          threads=2))
    assert job.threads == 2 and job.key.endswith("|w0.3|t2")
    (job,) = jobs_of(dataclasses.replace(SPEC, methods=("stepnav",), episodes=1, groups=1))
    assert job.threads == 1 and job.key.endswith("|w0.3")  # the key rows had before it existed
    with pytest.raises(ValueError, match="threads must be a positive integer"):
        EvalSpec(threads=0)


def test_resume_skips_finished_episodes(serial):
    out, payload = serial
    before = (out / "episodes.jsonl").read_text()
    again = run(SPEC, out, workers=1, progress=False)
    assert (out / "episodes.jsonl").read_text() == before  # nothing was rerun
    assert again["cells"] == payload["cells"]
    assert "Ran on " in (out / "table.md").read_text() and len(again["machines"]) == 1


def test_rows_from_another_machine_are_kept_and_reported(serial, tmp_path):
    import shutil

    from sim.pipelines.provenance import machine

    out, _ = serial
    copy = tmp_path / "resumed"
    shutil.copytree(out, copy)
    rows = (copy / "episodes.jsonl").read_text().splitlines()
    assert all(json.loads(r)["machine"] == machine() for r in rows)
    foreign = {**json.loads(rows[0]), "machine": "another CPU; mujoco 0"}
    (copy / "episodes.jsonl").write_text("\n".join([json.dumps(foreign), *rows[1:]]) + "\n")
    with pytest.warns(UserWarning, match="1 of the 2 finished episodes ran on another machine"):
        again = run(SPEC, copy, workers=1, progress=False)
    assert again["machines"] == {"another CPU; mujoco 0": 1, machine(): 1}
    assert "Episodes from 2 machines" in (copy / "table.md").read_text()
    assert len((copy / "episodes.jsonl").read_text().splitlines()) == 2  # nothing rerun or lost


def test_cells_use_the_same_test_seeds_for_every_method():
    from scenarios.splits import split_of

    jobs = jobs_of(EvalSpec(methods=("expert", "stepnav"), tasks=("basic", "adaptation"),
                            episodes=4, groups=3))
    seeds = {(j.method, j.task, j.kind): [x.seed for x in jobs if (x.method, x.task, x.kind)
                                          == (j.method, j.task, j.kind)] for j in jobs}
    assert len({tuple(v) for v in seeds.values()}) == 1
    assert all(split_of(s) == "test" for v in seeds.values() for s in v)
    assert {j.group for j in jobs} == {0, 1, 2}
    tuning = jobs_of(EvalSpec(methods=("expert",), episodes=4, split="val"))
    assert all(split_of(j.seed) == "val" for j in tuning)


def test_summary_reports_mean_and_std_over_groups():
    rows = [dict(method="m", steps=5, task="basic", kind="indoor", group=g, success=s, spl=s,
                 collision=1 - s, snap=10.0 * (g + 1), sim_seconds=2.0 + 3.0 * g,
                 outcome="success" if s else "collision")
            for g, s in ((0, 1.0), (0, 1.0), (1, 0.0), (1, 1.0), (2, 0.0), (2, 0.0))]
    cell = summarise(rows)["m|5|basic|indoor"]
    assert cell["success"][0] == pytest.approx(0.5)
    assert cell["success"][1] == pytest.approx(0.5)  # std of group means 1, 0.5, 0
    assert cell["outcomes"] == {"success": 3, "collision": 3, "timeout": 0}
    assert cell["snap_rate"] == pytest.approx(5.0)  # successes: 10/2, 10/2, 20/5


@pytest.mark.parametrize("kwargs, match", [
    (dict(tasks=("hard",)), "tasks"), (dict(kinds=("forest",)), "kind"),
    (dict(episodes=0), "episodes"), (dict(steps=(0,)), "steps"), (dict(latency="x"), "latency"),
    (dict(methods=()), "methods"), (dict(plan_weight=0.0), "plan_weight"),
    (dict(plan_weight=1.5), "plan_weight"), (dict(plan_weight=True), "plan_weight"),
    (dict(split="train"), "split"), (dict(runtime="tensorrt"), "runtime must be one of"),
    (dict(methods=("stepnav", "navibridger"), runtime="onnx"), "navibridger run on 'torch' only")])
def test_bad_specs(kwargs, match):
    with pytest.raises(ValueError, match=match):
        EvalSpec(**kwargs)


def test_a_missing_checkpoint_is_a_clear_error(tmp_path):
    from pathlib import Path

    shipped = str(Path(__file__).resolve().parents[2] / "checkpoints")
    spec = EvalSpec(methods=("stepnav",), tasks=("basic",), kinds=("indoor",), episodes=1,
                    groups=1, max_plans=1, checkpoints=shipped)
    run(spec, tmp_path / "shipped", progress=False)  # loads and keeps the shipped policy
    # a policy loaded in this process from one folder never answers for another
    spec = dataclasses.replace(spec, checkpoints=str(tmp_path))
    with pytest.raises(FileNotFoundError, match="stepnav-sim.pt"):
        run(spec, tmp_path / "out", progress=False)


@pytest.mark.parametrize("method", ["stepnav-depthfield", "stepnav-depthrelax",
                                    "stepnav-depthsafe", "stepnav-mapfield",
                                    "stepnav-mapfield-static"])
def test_a_method_on_a_simulated_sensor_gets_it_in_closed_loop(method):
    from pathlib import Path

    from sim.pipelines.evaluate import Job, run_job

    shipped = Path(__file__).resolve().parents[2] / "checkpoints"
    rec = run_job(Job(method, 5, "basic", "indoor", seed=jobs_of(SPEC)[0].seed,
                      group=0, checkpoints=str(shipped), max_plans=6))
    # every plan slot planned (a missing depth image or map field raises) and the robot moved
    assert rec["outcome"] == "timeout" and rec["plans"] == 6 and rec["rejected_plans"] == 0
    assert rec["path_length"] > 0.02


def test_steps_table_pools_each_cell_over_its_episodes():
    rows = [dict(method="m", steps=n, task="basic", kind="urban", group=i % 3, seed=i,
                 success=float(i < n), spl=0.0, collision=float(i >= n), snap=1.0,
                 sim_seconds=1.0, outcome="success" if i < n else "collision")
            for n in (1, 2) for i in range(4)]
    text = steps_table(summarise(rows), ("m",), (1, 2), ("basic",), ("urban",))
    assert "| basic | m | urban | 25 / 75 | 50 / 50 |" in text


def test_goals_table_counts_successes_and_collisions_per_task_and_kind():
    outcomes = ("success", "success", "collision", "timeout")
    rows = [dict(method="m", steps=5, task=t, kind="indoor", group=i % 2, seed=i,
                 success=float(o == "success"), spl=0.0, collision=float(o == "collision"),
                 snap=1.0, sim_seconds=1.0, outcome=o)
            for t, shift in (("basic", 0), ("crowd", 1)) for i, o in enumerate(outcomes[shift:])]
    text = goals_table(summarise(rows), ("m", "absent"), 5, ("basic", "crowd"), ("indoor",))
    assert text.splitlines()[0] == "| method | basic indoor | crowd indoor |"
    assert "| m | 2 / 1 | 1 / 1 |" in text and "| absent | - | - |" in text


def test_plan_weight_applies_to_the_learned_methods_and_keys_their_rows():
    from dataclasses import replace
    from pathlib import Path

    from sim.pipelines.evaluate import run_job

    jobs = jobs_of(EvalSpec(methods=("expert", "stepnav"), tasks=("basic",), kinds=("indoor",),
                            episodes=1, groups=1, plan_weight=0.3, max_plans=6))
    expert, learned = jobs
    # the expert's plans are exact, so they are executed as they come, under the key they had
    assert expert.plan_weight == 1.0 and expert.key.endswith(f"|{expert.seed}")
    assert learned.plan_weight == 0.3 and learned.key.endswith(f"|{learned.seed}|w0.3")
    shipped = Path(__file__).resolve().parents[2] / "checkpoints"
    smoothed = run_job(replace(learned, checkpoints=str(shipped)))
    raw = run_job(replace(learned, checkpoints=str(shipped), plan_weight=1.0))
    assert smoothed["plan_weight"] == 0.3 and raw["plan_weight"] == 1.0
    assert smoothed["plans"] == raw["plans"] == 6
    assert smoothed["path_length"] != raw["path_length"]  # the same views, another drive


def test_frames_through_jpeg_are_what_the_vehicle_camera_delivers():
    """``--camera-jpeg 90``: each frame after the sensor model, JPEG-encoded and decoded as the
    simulated vehicle's MJPEG side channel does it; the rows key apart from the plain ones."""
    import cv2

    from sim.pipelines.evaluate import EvalSpec, jobs_of, through_jpeg

    from sim.randomize import PerturbedBase

    class Base:
        pass

    rng = np.random.default_rng(0)
    y, x = np.mgrid[:96, :96]
    rgb = np.stack([2 * x, 2 * y, 255 - x - y], axis=-1).astype(np.uint8)  # a smooth view
    rgb[30:60, 40:70] = (200, 40, 40)  # and an edge
    base = PerturbedBase(Base(), image_filter=lambda rgb, rng: rgb // 2)  # a sensor model
    base._frame = (0.0, rgb // 2)  # the frame held since the reset is coded too
    through_jpeg(base, 90)
    got = base.image_filter(rgb, rng)
    assert np.array_equal(base._frame[1], got)
    ok, jpeg = cv2.imencode(".jpg", cv2.cvtColor(rgb // 2, cv2.COLOR_RGB2BGR), [cv2.IMWRITE_JPEG_QUALITY, 90])
    assert np.array_equal(got, cv2.cvtColor(cv2.imdecode(jpeg, cv2.IMREAD_COLOR), cv2.COLOR_BGR2RGB))
    assert 0 < np.abs(got.astype(int) - rgb // 2).mean() < 2  # lossy, but the same picture
    plain, = jobs_of(EvalSpec(methods=("stepnav",), tasks=("basic",), kinds=("indoor",), episodes=1))
    coded, = jobs_of(EvalSpec(methods=("stepnav",), tasks=("basic",), kinds=("indoor",), episodes=1,
                              camera_jpeg=90))
    assert coded.key == plain.key + "|jpeg90"
    with pytest.raises(ValueError, match="camera_jpeg must be a JPEG quality in"):
        EvalSpec(camera_jpeg=0)


def test_the_onnx_runtime_plans_in_closed_loop_what_torch_plans(monkeypatch, tmp_path):
    """``--runtime onnx``: a small StepNav's networks in onnxruntime drive six plans of an
    episode under their own key, and every one of its plans is, to 1e-4 m, the plan PyTorch
    makes of the same observation. (The two drives part all the same: a 1e-7 m difference in
    the first plan moves an edge in the next frame by a pixel level, as another thread count
    would.)"""
    from dataclasses import replace

    import torch

    from sim.pipelines.evaluate import run_job
    from stepnav import checkpoint, methods
    from stepnav.config import to_dict
    from stepnav.methods import load_policy
    from stepnav.nets.encoders import EncoderConfig
    from stepnav.nets.model import StepNavConfig
    from stepnav.nets.normalisation import Normalisation
    from stepnav.policy import StepNavPolicy

    cfg = StepNavConfig(encoder=EncoderConfig(dim=16, channels=(8, 16, 16, 16)), cond_dim=32,
                        frame_mlp=True)
    torch.manual_seed(0)
    model = methods.get("stepnav").build_model(cfg, Normalisation((1.3, 0.6)))
    with torch.no_grad():
        for p in model.parameters():  # zero-initialised output layers would hide mistakes
            p.add_(0.05 * torch.randn_like(p))
    checkpoint.save(tmp_path / "stepnav-sim.pt", {"method": "stepnav", "config": to_dict(cfg),
                                                  "normalisation": to_dict(model.norm),
                                                  "model": model.state_dict()})
    job, = jobs_of(EvalSpec(methods=("stepnav",), tasks=("basic",), kinds=("indoor",), episodes=1,
                            groups=1, max_plans=6, checkpoints=str(tmp_path)))
    onnx = replace(job, runtime="onnx")
    assert onnx.key == job.key + "|onnx"
    reference = load_policy("stepnav", checkpoints=str(tmp_path), device="cpu")
    served = StepNavPolicy.plan_batch
    gaps, reach = [], []

    def plan_both(policy, observations, steps=None):
        plans = served(policy, observations, steps)
        if policy.runtime == "onnx":
            want = served(reference, observations, steps)
            gaps.append(max(float(abs(a.waypoints - b.waypoints).max()) for a, b in zip(plans, want)))
            reach.append(max(float(abs(b.waypoints).max()) for b in want))
        return plans

    monkeypatch.setattr(StepNavPolicy, "plan_batch", plan_both)
    row = run_job(onnx)
    assert row["plans"] == 6 and len(gaps) == 6 and min(reach) > 0.1
    assert max(gaps) < 1e-4


def test_an_episode_gets_the_papers_500_plans_or_three_times_a_long_routes_drive():
    from sim.pipelines.evaluate import episode_plans, plan_budget

    # 500 plans at 4 Hz are 125 s: a route longer than 125 / 3 m at 1 m/s gets 3x its drive
    assert [plan_budget(m) for m in (0.0, 10.0, 41.6, 125 / 3)] == [500] * 4 and plan_budget(41.7) == 501
    assert plan_budget(50.0) == 600 and plan_budget(86.2) == 1035
    assert episode_plans(None, 86.2) == 1035 and episode_plans(6, 86.2) == 6  # a set limit holds
    assert EvalSpec(methods=("expert",)).max_plans is None
    with pytest.raises(ValueError, match="max_plans must be a positive integer"):
        EvalSpec(methods=("expert",), max_plans=0)


def test_published_steps_run_each_method_at_its_papers_count():
    from stepnav.arguments import eval_steps
    from sim.pipelines.evaluate import PUBLISHED, steps_of

    spec = EvalSpec(methods=("stepnav", "nomad", "flownav", "navibridger", "vint", "expert"),
                    tasks=("basic",), kinds=("indoor",), episodes=1, groups=1,
                    steps=(5, PUBLISHED))
    runs = {(j.method, j.steps) for j in jobs_of(spec)}
    assert runs == {("stepnav", 5), ("nomad", 5), ("nomad", 10), ("flownav", 5), ("flownav", 2),
                    ("navibridger", 5), ("navibridger", 10), ("vint", 5), ("expert", 5)}
    assert steps_of("flownav-smoothed", (PUBLISHED,)) == [2]  # a variant takes its base's
    assert steps_of("vint", (PUBLISHED,)) == [5]
    assert eval_steps("2, published") == (2, PUBLISHED)
    with pytest.raises(ValueError, match="--steps must list positive integers or 'published'"):
        eval_steps("0,5")
    with pytest.raises(ValueError, match="steps must be positive integers or 'published'"):
        EvalSpec(steps=("fast",))
