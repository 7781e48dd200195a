"""The rerun recording of `make run` (sim/pipelines/record.py), read back from the .rrd file.

`make run` records the first episode it runs: the shipped StepNav on the first indoor test seed
of the basic task. The same here, cut to 3 plans (under a second of simulated time), then the
file is opened with the rerun SDK's reader and every entity is counted and checked against the
episode's own record and layout."""

import math
from collections import defaultdict

import numpy as np
import pyarrow as pa
import pytest
import rerun.chunk as rrc

import scenarios
from sim.pipelines.evaluate import TASKS, EvalSpec, read_episodes, run

PLANS = 3
TICK_S = 0.02  # the navigator's control period: one tick a step of the tracker
STATIC = {"/map/occupancy", "/world/ground_truth_path", "/__properties"}
PER_TICK = {"/world/robot", "/robot/v", "/robot/omega", "/metrics/distance_to_goal"}
PER_PLAN = {"/robot/camera", "/robot/field", "/world/prior_candidates", "/world/plan",
            "/metrics/plan_ms"}
FINAL = {f"/metrics/final/{m}" for m in ("success", "spl", "collision", "snap")}


@pytest.fixture(scope="module")
def recording(tmp_path_factory):
    out = tmp_path_factory.mktemp("run")
    path = out / "episode.rrd"
    spec = EvalSpec(methods=("stepnav",), tasks=("basic",), kinds=("indoor",), episodes=1,
                    groups=1, max_plans=PLANS)
    run(spec, out, workers=1, progress=False, rerun=path)
    (record,) = read_episodes(out).values()
    rows = defaultdict(list)  # entity path -> its rows, as Python values, in logging order
    static = {}
    for chunk in rrc.RrdReader(path).stream().collect().stream().to_chunks():
        batch = chunk.to_record_batch()
        static[chunk.entity_path] = chunk.is_static
        for i in range(batch.num_rows):
            row = {}
            for name in batch.schema.names:
                if name == "rerun.controls.RowId":
                    continue
                col = batch.column(name)
                if name in ("sim_time", "log_time"):
                    col = col.cast(pa.int64())  # nanoseconds
                row[name] = col[i].as_py()
            rows[chunk.entity_path].append(row)
    for r in rows.values():
        if "sim_time" in r[0]:
            r.sort(key=lambda x: x["sim_time"])
    return out, record, dict(rows), static


def test_the_recording_is_the_first_episode_and_written_atomically(recording):
    out, record, _, _ = recording
    assert (record["method"], record["task"], record["kind"]) == ("stepnav", "basic", "indoor")
    assert record["seed"] == scenarios.splits.seeds("test", 1)[0]
    assert record["plans"] == PLANS
    assert sorted(p.name for p in out.iterdir() if p.suffix == ".rrd") == ["episode.rrd"]
    assert not [p for p in out.iterdir() if p.name.startswith(".") or p.suffix == ".tmp"]


def test_entity_paths_and_which_are_static(recording):
    _, _, rows, static = recording
    assert set(rows) == STATIC | PER_TICK | PER_PLAN | FINAL | {"/world/executed_path"}
    assert {e for e, s in static.items() if s} == STATIC
    assert all(len(rows[e]) == 1 for e in STATIC | FINAL)


def test_one_row_per_tick_on_the_sim_time_line(recording):
    _, record, rows, _ = recording
    ticks = round(record["sim_seconds"] / TICK_S) + 1
    times = [r["sim_time"] for r in rows["/world/robot"]]
    assert times == [round(i * TICK_S * 1e9) for i in range(ticks)]
    for e in PER_TICK:
        assert [r["sim_time"] for r in rows[e]] == times, e
    # the executed path is re-logged every 10 ticks (ticks 1, 11, 21, ...), each time in full
    pose = np.array([r["Transform3D:translation"][0] for r in rows["/world/robot"]])
    strips = [np.array(r["LineStrips3D:strips"][0]) for r in rows["/world/executed_path"]]
    assert len(strips) == math.ceil(ticks / 10)
    for k, strip in enumerate(strips):
        assert strip.shape == (10 * k + 1, 3)
        np.testing.assert_allclose(strip, pose[:10 * k + 1], atol=1e-5)
    # the robot's trajectory is the one measured in the episode record
    path = np.linalg.norm(np.diff(pose[:, :2], axis=0), axis=1).sum()
    assert path == pytest.approx(record["path_length"], rel=0.02, abs=1e-3)


def test_one_camera_image_and_one_plan_per_plan(recording):
    _, record, rows, _ = recording
    plan_times = [r["sim_time"] for r in rows["/world/plan"]]
    assert len(plan_times) == record["plans"] == PLANS and plan_times == sorted(set(plan_times))
    for e in PER_PLAN:
        assert [r["sim_time"] for r in rows[e]] == plan_times, e
    for r in rows["/robot/camera"]:
        (fmt,) = r["Image:format"]
        assert (fmt["width"], fmt["height"]) == (96, 96)
        assert len(r["Image:buffer"][0]) == 96 * 96 * 3  # RGB, one byte a channel
    for r in rows["/world/plan"]:
        (plan,) = r["LineStrips3D:strips"]
        plan = np.array(plan)
        assert plan.shape == (8, 3)
        np.testing.assert_allclose(plan[:, 2], 0.04, atol=1e-6)  # drawn above the priors
    for r in rows["/world/prior_candidates"]:
        assert len(r["LineStrips3D:strips"]) >= 1
        assert all(np.array(c).shape == (8, 3) for c in r["LineStrips3D:strips"])
    for r in rows["/robot/field"]:
        (fmt,) = r["Image:format"]
        assert fmt["width"] > 1 and len(r["Image:buffer"][0]) == fmt["width"] * fmt["height"]
    ms = [r["Scalars:scalars"][0] for r in rows["/metrics/plan_ms"]]
    assert all(0 < m < 60_000 for m in ms)


def test_layout_and_final_metrics_match_the_episode(recording):
    _, record, rows, _ = recording
    layout = scenarios.generate("indoor", record["seed"], TASKS["basic"])
    (gt,) = rows["/world/ground_truth_path"][0]["LineStrips3D:strips"]
    np.testing.assert_allclose(np.array(gt)[:, :2], np.asarray(layout.path), atol=1e-5)
    (fmt,) = rows["/map/occupancy"][0]["Image:format"]
    assert (fmt["height"], fmt["width"]) == layout.grid.occupied.shape
    for e in FINAL:
        (value,) = rows[e][0]["Scalars:scalars"]
        assert value == pytest.approx(record[e.rsplit("/", 1)[1]], rel=1e-9)
    goal = np.array(layout.goal.as_tuple()[:2])
    pose = np.array([r["Transform3D:translation"][0][:2] for r in rows["/world/robot"]])
    dist = [r["Scalars:scalars"][0] for r in rows["/metrics/distance_to_goal"]]
    np.testing.assert_allclose(dist, np.linalg.norm(goal - pose, axis=1), atol=1e-4)
