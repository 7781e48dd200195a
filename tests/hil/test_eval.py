"""``stepnav hil eval``: an episode of ``stepnav eval`` driven over MAVLink against its own
simulated vehicle process, its record beside the in-process one of the same key.

The drive is real time, so the test is ``wallclock``: 24 plans (6 s) of the expert on the first
basic-indoor test seed, short of its goal, long enough that the path driven is compared (the
record's metrics come from the bridge's odometry, the in-process ones from the simulator).
"""

import json
import time

import numpy as np
import pytest

from hil.camera import MjpegServer
from hil.evaluate import StreamedAgents, comparison, on_control_grid
from sim.pipelines.evaluate import EvalSpec, jobs_of, run_job
from sim.scene import circles_ahead

PLANS = 24


@pytest.mark.wallclock
def test_an_episode_over_mavlink_drives_the_in_process_one(cli, tmp_path):
    in_process = tmp_path / "in-process"
    spec = EvalSpec(methods=("expert",), tasks=("basic",), kinds=("indoor",), episodes=1, groups=1,
                    max_plans=PLANS)
    (job,) = jobs_of(spec)
    in_process.mkdir()
    ref = run_job(job)
    (in_process / "episodes.jsonl").write_text(json.dumps(ref) + "\n")
    out = tmp_path / "hil"
    r = cli("hil", "eval", "--methods", "expert", "--kinds", "indoor", "--episodes", "1", "--groups", "1",
            "--max-plans", str(PLANS), "--against", str(in_process), "--out", str(out), "--no-progress",
            "--steps", "published", timeout=240)  # the expert's: the reference's 5
    assert r.returncode == 0, r.stderr[-3000:]
    (rec,) = [json.loads(line) for line in (out / "episodes.jsonl").read_text().splitlines()]
    assert rec["key"] == ref["key"] and rec["seed"] == ref["seed"] == job.seed
    assert ref["outcome"] == rec["outcome"] == "timeout" and rec["plans"] == PLANS
    link = rec["link"]
    assert link["via"] == "mavlink" and link["vehicle_collisions"] == 0 and link["gcs_failsafes"] == 0
    assert link["frames"] > 0 and 40 < link["loop_hz"] < 55
    # the same start, the same route, the same planner: the same way along it, to 15%, in the
    # same number of plans (the wall clock's plans land a little later or earlier than sim's)
    assert ref["path_length"] > 2.0
    assert abs(rec["path_length"] - ref["path_length"]) < 0.15 * ref["path_length"]
    assert abs(rec["sim_seconds"] - ref["sim_seconds"]) < 1.0
    table = (out / "comparison-in-process.md").read_text()
    assert "| expert | basic | indoor | 1 | 1 of 1 | 0 | 0 | 0 | 0 | none |" in table, table
    assert (out / "table.md").is_file() and "Over MAVLink against in process" in r.stdout


def test_comparison_names_every_seed_whose_outcome_differs():
    def row(seed, outcome, method="stepnav"):
        return {"key": f"{method}|5|basic|urban|{seed}", "method": method, "steps": 5,
                "task": "basic", "kind": "urban", "seed": seed, "outcome": outcome}

    hil = [row(1, "success"), row(2, "collision"), row(3, "timeout"), row(4, "success")]
    proc = {r["key"]: r for r in [row(1, "success"), row(2, "success"), row(3, "timeout")]}
    line = [ln for ln in comparison(hil, proc, "results/main").splitlines() if ln.startswith("| stepnav")]
    # seed 4 ran over MAVLink only: the counts are of the three both ran
    assert line == ["| stepnav | basic | urban | 3 | 2 of 3 | 2 | 1 | 0 | 1 | 2: success -> collision |"]
    assert "not in results/main" in comparison([row(9, "success", "vint")], proc, "results/main")


def test_jittered_ticks_are_resampled_onto_the_control_grid():
    rng = np.random.default_rng(0)
    t = np.cumsum(0.02 + rng.uniform(-0.004, 0.004, 500))
    p = np.column_stack([0.5 * t, np.sin(t)])  # a smooth drive, sampled at jittered ticks
    grid = on_control_grid(t, p, 0.02)
    want = np.arange(t[0], t[-1] + 1e-9, 0.02)
    assert len(grid) == len(want)
    assert np.allclose(grid, np.column_stack([0.5 * want, np.sin(want)]), atol=1e-4)


def test_eval_refuses_a_map_method_or_a_missing_comparison_before_any_vehicle_starts(
        cli, stepnav_in_process, tmp_path):
    cases = [(["--methods", "expert,stepnav-mapfield"],
              "--methods stepnav-mapfield plans on the simulator's map"),
             (["--methods", "nosuch"], "nosuch"),
             (["--against", str(tmp_path / "none")], "holds no episodes.jsonl"),
             (["--episodes", "0"], "--episodes must be a whole number >= 1, got 0"),
             (["--steps", "5,x"], "--steps must list positive integers or 'published'"),
             (["--tasks", "weather"], "tasks must be among"),
             (["--out", str(tmp_path / "file.txt" / "x")], "--out")]
    (tmp_path / "file.txt").write_text("x")
    for i, (args, message) in enumerate(cases):  # the first in a real process, then in this one
        run = cli if i == 0 else stepnav_in_process
        r = run("hil", "eval", "--out", str(tmp_path / "o"), *args, timeout=60)  # a later --out wins
        assert r.returncode == 2 and message in r.stderr, (args, r.stderr)
        assert "Traceback" not in r.stderr and len(r.stderr.strip().splitlines()) == 1, r.stderr
    assert not (tmp_path / "o" / "episodes.jsonl").exists()


def test_the_agents_stream_gives_the_expert_the_circles_moved_on_by_their_age():
    server = MjpegServer()
    # a waiting walker, and a car's rear circle 1 m behind its centre, driving
    moving = np.array([[1.0, 2.0, 0.3, 0.0, 0.0, 0.0, 0.0], [-3.0, 0.5, 0.25, 1.2, -0.4, -0.9, 0.3]])
    captured = time.time() - 0.5  # half a second old when read
    server.publish_agents(moving, captured)
    agents = StreamedAgents(server.agents_url)
    try:
        got = agents(1.0)
        now = time.time()
    finally:
        agents.close()
        server.close()
    assert agents.source.count == 1 and got.shape == (2, 3)
    assert np.allclose(got[0], [1.0, 2.0, 0.3])  # a waiting walker stays put
    # moved on by dt and by its age when read, which lies between 0.5 s and its age now
    ahead = (got[1, 0] - moving[1, 0] - moving[1, 5]) / moving[1, 3]
    assert 1.5 - 1e-4 <= ahead <= 1.0 + (now - captured) + 1e-4
    assert np.allclose(got[1], circles_ahead(moving, ahead)[1], atol=1e-4)


@pytest.mark.wallclock
def test_a_vehicle_started_on_arm_stands_still_until_armed(vehicle):
    """``--start-on-arm``: no physics, walkers waiting and the first view repeated (fresh, at
    the camera's rate) until the first arm in GUIDED; then the episode's clock runs."""
    from hil.bridge import BridgeConfig, MavlinkBase
    from hil.camera import CameraConfig
    from hil.link import MODE_GUIDED

    veh = vehicle("--scene", "indoor", "--seed", "32", "--start-on-arm")
    agents = StreamedAgents(veh.agents)
    try:
        with MavlinkBase(BridgeConfig(veh.connect), CameraConfig(veh.camera)) as base:
            base.reset()
            before = agents.source.latest()[0][0].copy()
            time.sleep(1.5)
            still = base.observe()
            assert not [r for r in base.reasons if "camera" in r]  # the still view stays fresh
            assert np.array_equal(agents.source.latest()[0][0], before)  # the walkers wait
            base.set_mode(MODE_GUIDED)
            armed = time.monotonic()
            base.arm()
            time.sleep(2.0)
            moved = agents.source.latest()[0][0]
            running = time.monotonic() - armed
            base.disarm()
        s = veh.finish()
    finally:
        agents.close()
    assert still.image is not None
    assert np.abs(moved[:, :2] - before[:, :2]).max() > 0.1  # walking since the arm
    assert running - 0.5 < s["sim_time"] < running + 1.0  # the clock ran from the arm, not the start
    assert any("the simulation starts" in e for _, e in s["events"])
