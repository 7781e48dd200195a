"""Expert demonstrations in the GNM format: layout, labels, resumption, worker independence,
and the loader reading them back."""

import hashlib
import json
import os
import pickle
from pathlib import Path

import cv2
import numpy as np
import pytest

from sim.pipelines.collect import collect, field_labels
from stepnav.planning.field_grid import FieldGrid

# Train seeds 8 and 41 of the indoor kind: short expert episodes (about 15 s of robot time).
SEEDS = dict(kinds=["indoor"], split="train", episodes=1, start=8)


def _digest(folder):
    h = hashlib.sha256()
    for f in sorted(folder.rglob("*")):
        if f.is_file():
            h.update(f.name.encode() + f.read_bytes())
    return h.hexdigest()


@pytest.fixture(scope="module")
def dataset(tmp_path_factory):
    out = tmp_path_factory.mktemp("sim")
    summary = collect(out=out, workers=1, progress=False, **SEEDS)
    return out, summary


def test_trajectory_layout(dataset):
    out, summary = dataset
    assert summary == {"episodes": 1, "trajectories": 1, "failed": {}}
    traj = out / "indoor_000008"
    data = pickle.loads((traj / "traj_data.pkl").read_bytes())
    n = len(data["position"])
    assert data["position"].shape == (n, 2) and data["yaw"].shape == (n,) and n > 40
    frames = sorted(traj.glob("*.jpg"), key=lambda p: int(p.stem))
    assert [int(p.stem) for p in frames] == list(range(n))
    image = cv2.imread(str(frames[n // 2]))
    assert image.shape == (96, 96, 3) and image.std() > 5
    # Frames at 4 Hz of a robot driving at up to 1 m/s.
    step = np.linalg.norm(np.diff(data["position"], axis=0), axis=1)
    assert step.max() < 0.35 and 0.1 < step.mean() < 0.3
    names = (out / "data_splits/sim/train/traj_names.txt").read_text().split()
    assert names == ["indoor_000008"]
    info = json.loads((out / "dataset.json").read_text())
    assert info["metric_waypoint_spacing"] == pytest.approx(step.mean(), rel=1e-3)


def test_sidecar_labels(dataset):
    out, _ = dataset
    side = np.load(out / "indoor_000008" / "sidecar.npz")
    n = len(pickle.loads((out / "indoor_000008" / "traj_data.pkl").read_bytes())["position"])
    grid = FieldGrid()
    labels, occupancy = side["field_labels"], side["occupancy"]
    assert labels.shape == (n, 2) + grid.shape and labels.dtype == np.uint8
    assert occupancy.shape == (n,) + grid.shape
    r, c = grid.robot_cell()
    assert labels[:, 1, r, c].all()  # the drive's path starts in the robot's cell
    # the robot's cell is free but where the drive grazes the inflation (the robot's radius plus
    # the turn margin, 0.43 m from an obstacle): one frame in 55 here
    assert labels[:, 0, r, c].mean() >= 0.95
    assert not (labels[:, 0] & occupancy).any()  # free space never covers an obstacle
    assert not (labels[:, 1] & ~labels[:, 0] & occupancy).any()
    assert labels[-1, 1].sum() <= 2  # at the goal there is no future left
    assert int(side["scene_seed"]) == 8 and side["goal_poses"].shape == (n, 3)


def test_sidecar_labels_leave_the_agents_out(dataset):
    import scenarios

    out, _ = dataset
    side = np.load(out / "indoor_000008" / "sidecar.npz")
    traj = pickle.loads((out / "indoor_000008" / "traj_data.pkl").read_bytes())
    poses = np.c_[traj["position"], traj["yaw"]]
    static, _ = field_labels(scenarios.generate("indoor", 8), poses)
    free, static = side["field_labels"][:, 0].astype(bool), static[:, 0].astype(bool)
    assert not (free & ~static).any()  # the agents only take cells away
    taken = (static & ~free).sum(axis=(1, 2))
    assert (taken > 0).sum() >= 5  # the scene's walkers come within the grid on several frames


def test_labels_follow_the_connected_free_space():
    import scenarios

    layout = scenarios.generate("indoor", 8)
    pose = np.array([[*layout.start.as_tuple()]])
    labels, occupancy = field_labels(layout, pose)
    from scipy import ndimage

    comps, count = ndimage.label(labels[0, 0], structure=np.ones((3, 3)))
    assert count == 1  # one component: the robot's


def test_resume_and_worker_independence(dataset, tmp_path):
    out, _ = dataset
    before = _digest(out / "indoor_000008")
    again = collect(out=out, workers=1, progress=False, **SEEDS)
    assert again["trajectories"] == 1 and _digest(out / "indoor_000008") == before
    two = collect(out=tmp_path, workers=2, progress=False, kinds=["indoor"], split="train",
                  episodes=2, start=8)
    assert two["trajectories"] == 2
    assert _digest(tmp_path / "indoor_000008") == before
    assert not list(tmp_path.glob(".*tmp*"))  # no temporary folder is left behind


def test_noisy_replicas_are_extra_trajectories_beside_the_clean_one(dataset, tmp_path):
    out, _ = dataset
    summary = collect(out=tmp_path, workers=1, progress=False, replicas=1, noise=0.3, **SEEDS)
    assert summary["episodes"] == 2 and summary["trajectories"] == 2
    assert _digest(tmp_path / "indoor_000008") == _digest(out / "indoor_000008")
    names = (tmp_path / "data_splits/sim/train/traj_names.txt").read_text().split()
    assert names == ["indoor_000008", "indoor_000008_n1"]
    clean, noisy = (pickle.loads((tmp_path / n / "traj_data.pkl").read_bytes())["position"]
                    for n in names)
    gap = np.min(np.linalg.norm(noisy[:, None] - clean[None], axis=2), axis=1)
    assert 0.01 < np.median(gap) < 0.3  # a different drive along the same route


def test_the_loader_reads_the_collection(dataset):
    from stepnav.training.data import TrajectoryDataset

    out, _ = dataset
    ds = TrajectoryDataset(out, "train")
    assert len(ds) > 10 and not ds.skipped
    sample = ds[0]
    assert sample["field_label"].shape == (2, 64, 64) and sample["waypoints"].shape == (8, 2)


def test_bad_requests(tmp_path):
    with pytest.raises(ValueError, match="test seeds are for evaluation only"):
        collect(["indoor"], "test", 1, tmp_path, progress=False)
    with pytest.raises(ValueError, match="kind"):
        collect(["forest"], "train", 1, tmp_path, progress=False)
    with pytest.raises(ValueError, match="workers"):
        collect(["indoor"], "train", 1, tmp_path, workers=0, progress=False)
    with pytest.raises(ValueError, match="replicas"):
        collect(["indoor"], "train", 1, tmp_path, replicas=-1, progress=False)
    with pytest.raises(ValueError, match="noise"):
        collect(["indoor"], "train", 1, tmp_path, replicas=1, noise=0.0, progress=False)


def test_driven_by_the_expert_itself_is_the_expert_drive(dataset, tmp_path):
    """With beta 1 and plans as they come every executed plan is the expert's: the on-policy
    drive must be the expert's own, frame for frame, and its labels the expert's plans from those
    poses."""
    out, _ = dataset
    summary = collect(out=tmp_path, workers=1, progress=False, driver="stepnav", beta=1.0,
                      replicas=1, plan_weight=1.0, **SEEDS)
    assert summary == {"episodes": 1, "trajectories": 1, "failed": {}}
    clean = pickle.loads((out / "indoor_000008" / "traj_data.pkl").read_bytes())["position"]
    driven = pickle.loads((tmp_path / "indoor_000008_d1" / "traj_data.pkl").read_bytes())
    n = min(len(clean), len(driven["position"]))
    assert abs(len(clean) - len(driven["position"])) <= 1 and n > 40
    np.testing.assert_allclose(driven["position"][:n], clean[:n], atol=1e-9)
    side = np.load(tmp_path / "indoor_000008_d1" / "sidecar.npz")
    wp = side["expert_waypoints"]
    assert wp.shape == (len(driven["position"]), 8, 2)
    step = np.linalg.norm(np.diff(wp, axis=1), axis=2)
    # Points at the plan's arc-length spacing: chords of 0.25 m, shorter on a bend.
    assert step.max() < 0.25 + 1e-5 and np.median(step) == pytest.approx(0.25, abs=1e-4)
    index = side["goal_index"]
    assert index[0] == 0 and (np.diff(index) >= 0).all() and index[-1] == len(side["goal_images"]) - 1


def test_driven_plans_are_averaged_as_in_closed_loop(dataset, tmp_path):
    """By default a driven collection averages plans like an evaluation of a learned method
    (LEARNED_PLAN_WEIGHT): even the expert's own plans, averaged, leave its clean drive, and the
    log says with which weight the states were reached."""
    from stepnav.navigator import LEARNED_PLAN_WEIGHT

    out, _ = dataset
    collect(out=tmp_path, workers=1, progress=False, driver="stepnav", beta=1.0, replicas=1,
            **SEEDS)
    rec = json.loads((tmp_path / "collect_log.jsonl").read_text().splitlines()[0])
    assert rec["plan_weight"] == LEARNED_PLAN_WEIGHT < 1
    clean = pickle.loads((out / "indoor_000008" / "traj_data.pkl").read_bytes())["position"]
    driven = pickle.loads((tmp_path / "indoor_000008_d1" / "traj_data.pkl").read_bytes())
    n = min(len(clean), len(driven["position"]))
    assert np.linalg.norm(driven["position"][:n] - clean[:n], axis=1).max() > 0.05


def test_a_learned_drive_is_labelled_by_the_expert(tmp_path):
    from stepnav.training.data import TrajectoryDataset
    from stepnav.planning.field_grid import FieldGrid

    summary = collect(out=tmp_path, workers=1, progress=False, driver="stepnav", beta=0.0,
                      replicas=1, **SEEDS)
    rec = json.loads((tmp_path / "collect_log.jsonl").read_text().splitlines()[0])
    assert rec["driver"] == "stepnav" and summary["trajectories"] == 1
    ds = TrajectoryDataset(tmp_path, "train")
    side = np.load(tmp_path / "indoor_000008_d1" / "sidecar.npz")
    assert len(ds) == rec["frames"] == len(side["expert_waypoints"])  # one sample a frame
    for i in (0, len(ds) // 2, len(ds) - 1):
        sample = ds[i]
        np.testing.assert_array_equal(sample["waypoints"], side["expert_waypoints"][i])
        np.testing.assert_array_equal(sample["goal_position"], side["goal_position"][i])
        np.testing.assert_array_equal(sample["goal_image"],
                                      side["goal_images"][side["goal_index"][i]])
        # channel 1 is the expert's plan on the grid (one cell once the plan is at the goal)
        plan = FieldGrid().splat(side["expert_waypoints"][i]) > 0
        np.testing.assert_array_equal(sample["field_label"][1], plan)
        assert plan.sum() >= 1


def test_a_learned_driver_keeps_its_collisions(tmp_path):
    """The shipped model hits a wall on train seed 42 within three seconds: that drive is kept
    as a trajectory, every frame up to the collision, since those states are what the
    demonstrations lack."""
    from stepnav.training.data import TrajectoryDataset

    summary = collect(["indoor"], "train", 1, tmp_path, workers=1, progress=False,
                      driver="stepnav", beta=0.0, replicas=1, start=42)
    rec = json.loads((tmp_path / "collect_log.jsonl").read_text().splitlines()[0])
    assert rec["name"] == "indoor_000042_d1" and rec["outcome"] == "collision"
    assert summary == {"episodes": 1, "trajectories": 1, "failed": {}}
    assert len(TrajectoryDataset(tmp_path, "train")) == rec["frames"] >= 5


def test_on_policy_sidecars_are_checked(tmp_path):
    from stepnav.training.data import TrajectoryDataset

    collect(out=tmp_path, workers=1, progress=False, driver="stepnav", beta=0.0, replicas=1,
            **SEEDS)
    path = tmp_path / "indoor_000008_d1" / "sidecar.npz"
    good = dict(np.load(path))
    bad = dict(good, goal_index=good["goal_index"] + 99)
    np.savez_compressed(path, **bad)
    with pytest.warns(UserWarning, match="goal_index must lie in"):
        assert len(TrajectoryDataset(tmp_path, "train")) == 0
    np.savez_compressed(path, **{k: v for k, v in good.items() if k != "speed"})
    with pytest.warns(UserWarning, match="lacks speed"):
        assert len(TrajectoryDataset(tmp_path, "train")) == 0


def test_bad_driven_requests(tmp_path):
    with pytest.raises(ValueError, match="replicas must be at least 1"):
        collect(["indoor"], "train", 1, tmp_path, driver="stepnav", progress=False)
    with pytest.raises(ValueError, match="beta"):
        collect(["indoor"], "train", 1, tmp_path, driver="stepnav", replicas=1, beta=1.5,
                progress=False)
    with pytest.raises(ValueError, match="method"):
        collect(["indoor"], "train", 1, tmp_path, driver="nosuch", replicas=1, progress=False)
    with pytest.raises(ValueError, match="plan_weight"):
        collect(["indoor"], "train", 1, tmp_path, driver="stepnav", replicas=1, plan_weight=0.0,
                progress=False)


def test_the_folders_are_the_truth_after_a_killed_run(tmp_path):
    """What a SIGKILLed collection leaves: a trajectory a surviving worker renamed into place
    without a log line, and a dead worker's half-written folder. The rerun counts the first,
    takes the spacing from its traj_data.pkl (0.176 m, not the 0.25 m default), and removes the
    second; a live process's folder is left alone."""
    import os

    from scenarios.splits import seeds

    name = f"indoor_{seeds('train', 1, 8)[0]:06d}"
    folder = tmp_path / name
    folder.mkdir()
    track = np.c_[np.arange(30) * 0.176, np.zeros(30)]
    with open(folder / "traj_data.pkl", "wb") as f:
        pickle.dump({"position": track, "yaw": np.zeros(30)}, f)
    dead = tmp_path / ".indoor_000099.tmp-999999999"
    live = tmp_path / f".indoor_000098.tmp-{os.getpid()}"
    dead.mkdir()
    live.mkdir()
    summary = collect(**SEEDS, out=tmp_path, progress=False)
    assert summary == {"episodes": 1, "trajectories": 1, "failed": {}}
    info = json.loads((tmp_path / "dataset.json").read_text())
    assert info["metric_waypoint_spacing"] == pytest.approx(0.176, abs=1e-4)
    assert not dead.exists() and live.exists()


def test_a_collection_killed_at_its_first_trajectory_resumes_to_exact_bookkeeping(tmp_path):
    """``stepnav collect`` on two workers, SIGKILLed the moment its first trajectory folder (or
    a worker's temporary one) appears; its workers stop with it. The rerun leaves the three
    trajectories, no temporary folder, no episode logged twice or cut short, and the spacing
    and split file of all the folders (a folder renamed just before the kill has no log line:
    the folders are the truth)."""
    import signal
    import subprocess
    import sys
    import time

    from test_job_backends import _children, _running

    out = tmp_path / "data"
    args = [sys.executable, "-m", "stepnav.cli", "collect", "--kinds", "indoor", "--split", "train",
            "--episodes", "3", "--start", "8", "--workers", "2", "--out", str(out), "--no-progress"]
    first = subprocess.Popen(args, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    deadline, workers = time.monotonic() + 240, set()
    while time.monotonic() < deadline and first.poll() is None:
        workers |= set(_children(first.pid))
        if out.is_dir() and any(p.name.startswith(("indoor_", ".indoor_")) for p in out.iterdir()):
            break
        time.sleep(0.02)
    assert first.poll() is None, "the collection ended before it could be killed"
    first.send_signal(signal.SIGKILL)
    first.wait()
    deadline = time.monotonic() + 10
    while time.monotonic() < deadline and any(_running(p) for p in workers):
        time.sleep(0.2)
    assert workers and not any(_running(p) for p in workers)  # none finishes an episode orphaned
    done = subprocess.run(args, capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stderr[-2000:]
    folders = sorted(p.name for p in out.iterdir() if p.is_dir() and p.name.startswith("indoor_"))
    assert len(folders) == 3 and not list(out.glob(".*.tmp-*"))
    logged = [json.loads(line) for line in (out / "collect_log.jsonl").read_text().splitlines()]
    names = [r["name"] for r in logged]  # every line whole, and no episode twice
    assert len(names) == len(set(names)) and set(names) | set(folders) == set(folders), logged
    spacing = np.mean([np.linalg.norm(np.diff(pickle.load(open(out / n / "traj_data.pkl", "rb"))
                                              ["position"], axis=0), axis=1).mean() for n in folders])
    info = json.loads((out / "dataset.json").read_text())
    assert info["metric_waypoint_spacing"] == pytest.approx(spacing, abs=1e-4)
    split = (out / "data_splits" / "sim" / "train" / "traj_names.txt").read_text().split()
    assert split == folders


def test_a_zombie_worker_counts_as_gone_so_its_half_written_folder_is_removed(tmp_path):
    """A worker SIGKILLed with its parent is a zombie until someone reaps it: its temporary
    folder is an orphan all the same."""
    import subprocess
    import sys
    import time

    from sim.pipelines.collect import _alive, _remove_orphaned_tmp

    child = subprocess.Popen([sys.executable, "-c", "pass"])
    deadline = time.monotonic() + 10
    while time.monotonic() < deadline:  # exited, not yet waited for: a zombie
        state = Path(f"/proc/{child.pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
        if state == "Z":
            break
        time.sleep(0.01)
    assert state == "Z" and not _alive(child.pid)
    orphan = tmp_path / f".indoor_000008.tmp-{child.pid}"
    mine = tmp_path / f".indoor_000009.tmp-{os.getpid()}"
    orphan.mkdir()
    mine.mkdir()
    _remove_orphaned_tmp(tmp_path)
    assert not orphan.exists() and mine.exists() and _alive(os.getpid())
    child.wait()
