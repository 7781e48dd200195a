"""The GNM-format loader: samples, frames, labels, the sidecar and bad trajectories."""

import pickle

import numpy as np
import pytest

from stepnav.training.data import DataConfig, TrajectoryDataset
from stepnav.planning.field_grid import FieldGrid

from fixture_data import write_dataset

CFG = DataConfig(image_size=32)


def test_samples_have_the_documented_shapes_and_frames(tmp_path):
    write_dataset(tmp_path, n_traj=3, frames=20, test_names=1)
    with pytest.warns(UserWarning, match="2 of 2 train trajectories .* no sidecar.npz"):
        ds = TrajectoryDataset(tmp_path, "train", CFG)
    assert len(ds.trajs) == 2 and not ds.skipped and ds.path_labels == 2
    assert "inflated by 0.3 m (no sidecar) for 2 of 2" in ds.label_source()
    # without a sidecar a frame is a sample while the path ahead covers the plan's 2 m horizon
    ahead = [np.linalg.norm(np.diff(tr["position"], axis=0), axis=1)[::-1].cumsum()[::-1]
             for tr in ds.trajs]
    assert len(ds) == sum(int((a >= 2.0 - 1e-9).sum()) for a in ahead) < 2 * (20 - 1)
    last = ds.waypoints(len(ds) - 1)
    assert np.linalg.norm(np.diff(np.vstack([[0, 0], last]), axis=0), axis=1).sum() > 1.9
    s = ds[0]
    assert s["context"].shape == (4, 32, 32, 3) and s["context"].dtype == np.uint8
    assert s["goal_image"].shape == (32, 32, 3)
    assert s["waypoints"].shape == (8, 2) and s["prior"].shape == (5, 8, 2)
    assert s["field_label"].shape == (2, 64, 64) and s["clearance"].shape == (64, 64)
    assert np.isclose(s["prior_weights"].sum(), 1)
    # the first frames' context repeats the first frame, as the Navigator pads it
    frames = ds.trajs[0]["frames"]
    assert (s["context"] == frames[0]).all() and (ds[2]["context"][1:] == frames[:3]).all()
    # waypoints: robot frame, metres, 0.25 m of arc apart, starting ahead of the robot
    steps = np.linalg.norm(np.diff(np.vstack([[0, 0], s["waypoints"]]), axis=0), axis=1)
    assert np.allclose(steps, 0.25, atol=0.02) and s["waypoints"][0, 0] > 0.2
    # the speed is the spacing at 4 Hz
    assert np.isclose(ds[5]["speed"], 1.0, atol=1e-3)
    # labels without a sidecar: path through the robot's cell, inflated free space around it
    lab = s["field_label"]
    r, c = FieldGrid().robot_cell()
    assert lab[1, r, c] == 1 and lab[0, r, c] == 1 and lab[0].sum() > 3 * lab[1].sum()
    assert (lab[0] >= lab[1]).all()
    # the goal is in the robot frame: the goal's frame lies at goal_position from the robot
    ti, t, g = ds._index[0]
    assert 0.5 <= np.linalg.norm(s["goal_position"]) <= 8.01
    assert (s["goal_image"] == ds.trajs[ti]["frames"][g]).all()
    assert ds.fingerprint == TrajectoryDataset(tmp_path, "train", CFG).fingerprint


def test_bad_trajectories_are_skipped_named_and_counted(tmp_path):
    names = write_dataset(tmp_path, n_traj=7, frames=12, test_names=1)
    (tmp_path / names[0] / "traj_data.pkl").unlink()
    (tmp_path / names[1] / "3.jpg").write_bytes(b"not a jpeg at all")
    with open(tmp_path / names[2] / "traj_data.pkl", "wb") as f:
        pickle.dump({"position": np.zeros((12, 2)), "yaw": np.zeros(11)}, f)
    with open(tmp_path / names[3] / "traj_data.pkl", "wb") as f:
        pickle.dump({"position": np.full((12, 2), np.nan), "yaw": np.zeros(12)}, f)
    (tmp_path / names[4] / "11.jpg").unlink()
    with pytest.warns(UserWarning) as record:
        ds = TrajectoryDataset(tmp_path, "train", CFG)
    text = " ".join(str(w.message) for w in record)
    for n in names[:5]:
        assert n in text
    reasons = dict(ds.skipped)
    assert len(ds.skipped) == 5 and len(ds.trajs) == 1
    assert "missing traj_data.pkl" in reasons[names[0]] and "corrupt JPEG 3.jpg" in reasons[names[1]]
    assert "mismatched lengths" in reasons[names[2]] and "NaN" in reasons[names[3]]
    assert "mismatched lengths" in reasons[names[4]]
    assert "5 skipped" in ds.report()
    for i in range(len(ds)):  # nothing fails mid-epoch
        ds[i]


def test_sidecar_labels_are_used_and_checked(tmp_path):
    names = write_dataset(tmp_path, n_traj=3, frames=10, test_names=1)
    g = FieldGrid()
    labels = np.zeros((10, 2) + g.shape, np.uint8)
    labels[:, 0, 5:20, 10:50] = 1
    grid = np.array([g.x_min, g.x_max, g.y_min, g.y_max, g.rows, g.cols], np.float64)
    np.savez(tmp_path / names[0] / "sidecar.npz", field_labels=labels, grid=grid,
             goal_poses=np.zeros((10, 3)), scene_seed=np.int64(7))
    np.savez(tmp_path / names[1] / "sidecar.npz", field_labels=labels[:, :, :32], grid=grid,
             goal_poses=np.zeros((10, 3)), scene_seed=np.int64(8))
    with pytest.warns(UserWarning, match=names[1]):
        ds = TrajectoryDataset(tmp_path, "train", CFG)
    assert [t["name"] for t in ds.trajs] == [names[0]] and ds.trajs[0]["sidecar"]["scene_seed"] == 7
    assert (ds[0]["field_label"] == labels[3]).all()


def test_visible_cells_come_from_the_context_poses_and_the_occupancy(tmp_path):
    """With ``visibility`` each sample says which cells its context frames saw: a wall 2 m
    ahead hides what lies behind it; without an occupancy, or without the option, all count."""
    names = write_dataset(tmp_path, n_traj=2, frames=10, test_names=1)
    g = FieldGrid()
    c = g.centres()
    occ = np.zeros((10,) + g.shape, np.uint8)
    occ[:, (np.abs(c[..., 0] - 2.0) < 0.2) & (np.abs(c[..., 1]) < 3.0)] = 1
    grid = np.array([g.x_min, g.x_max, g.y_min, g.y_max, g.rows, g.cols], np.float64)
    np.savez(tmp_path / names[0] / "sidecar.npz", field_labels=np.zeros((10, 2) + g.shape,
             np.uint8), grid=grid, goal_poses=np.zeros((10, 3)), scene_seed=np.int64(7),
             occupancy=occ)
    ds = TrajectoryDataset(tmp_path, "train", DataConfig(image_size=32, visibility=True))
    seen = ds[3]["visible"]
    behind = (c[..., 0] > 2.5) & (np.abs(c[..., 1]) < 1.0)
    ahead = (c[..., 0] > 0.5) & (c[..., 0] < 1.5) & (np.abs(c[..., 1]) < 0.3)
    assert seen[ahead].all() and not seen[behind].any() and seen.dtype == np.uint8
    assert TrajectoryDataset(tmp_path, "train", CFG)[3]["visible"].all()


def test_islands_come_with_the_option_from_the_label_and_the_occupancy(tmp_path):
    """With ``islands`` each sample carries the blocked islands of its free-space label: a
    walker's disc in the open, not the margin of the static wall."""
    from stepnav.planning.islands import blocked_islands

    names = write_dataset(tmp_path, n_traj=2, frames=10, test_names=1)
    g = FieldGrid()
    c = g.centres()
    occ = np.zeros((10,) + g.shape, np.uint8)
    occ[:, (np.abs(c[..., 0] - 5.0) < 0.2)] = 1  # a wall across, 5 m ahead
    labels = np.zeros((10, 2) + g.shape, np.uint8)
    labels[:, 0] = (c[..., 0] < 4.4)
    walker = np.hypot(c[..., 0] - 2.0, c[..., 1] - 0.5) < 0.6
    labels[:, 0][:, walker] = 0
    grid = np.array([g.x_min, g.x_max, g.y_min, g.y_max, g.rows, g.cols], np.float64)
    np.savez(tmp_path / names[0] / "sidecar.npz", field_labels=labels, grid=grid,
             goal_poses=np.zeros((10, 3)), scene_seed=np.int64(7), occupancy=occ)
    sample = TrajectoryDataset(tmp_path, "train", DataConfig(image_size=32, islands=True))[3]
    assert sample["islands"].dtype == np.uint8 and (sample["islands"] > 0).sum() == walker.sum()
    assert ((sample["islands"] > 0) == blocked_islands(labels[3, 0], occ[3], g)).all()
    assert "islands" not in TrajectoryDataset(tmp_path, "train", CFG)[3]


def test_missing_inputs_are_named(tmp_path):
    with pytest.raises(FileNotFoundError, match="data directory"):
        TrajectoryDataset(tmp_path / "nope")
    with pytest.raises(FileNotFoundError, match="data_splits"):
        TrajectoryDataset(tmp_path)
    write_dataset(tmp_path, n_traj=2, frames=8, test_names=1)
    (tmp_path / "dataset.json").unlink()
    with pytest.raises(ValueError, match="metric_waypoint_spacing"):
        TrajectoryDataset(tmp_path)


def _public_tree(root, datasets: dict[str, float], frames: int = 40) -> None:
    """Datasets in visualnav-transformer's layout: ROOT/<name>/<traj>/, ROOT/data_splits/<name>/,
    no dataset.json."""
    import shutil

    for k, (name, spacing) in enumerate(datasets.items()):
        write_dataset(root / name, n_traj=3, frames=frames, seed=k, name=name, spacing=spacing,
                      test_names=1)
        (root / "data_splits").mkdir(exist_ok=True)
        shutil.move(root / name / "data_splits" / name, root / "data_splits" / name)
        (root / name / "data_splits").rmdir()
        (root / name / "dataset.json").unlink()


def test_the_public_layout_reads_one_dataset_or_several_each_at_its_spacing(tmp_path):
    _public_tree(tmp_path, {"recon": 0.25, "mine": 0.5})
    with pytest.raises(ValueError, match=r"holds \['mine', 'recon'\]: name the dataset .*--dataset"):
        TrajectoryDataset(tmp_path, "train", CFG)
    with pytest.warns(UserWarning, match="no sidecar"):
        recon = TrajectoryDataset(tmp_path, "train", CFG, name="recon")
    # recon's spacing is the public data config's; the trajectories lie under recon/
    assert recon.metric_waypoint_spacing == 0.25 and len(recon.trajs) == 2 and len(recon) > 0
    with pytest.raises(ValueError, match="metric_waypoint_spacing of dataset 'mine' is not given"):
        TrajectoryDataset(tmp_path, "train", CFG, name="recon,mine")
    with pytest.raises(ValueError, match="one per dataset"):
        TrajectoryDataset(tmp_path, "train", CFG, name="recon,mine", metric_waypoint_spacing=0.3)
    with pytest.warns(UserWarning, match="4 of 4 train trajectories of recon\\+mine"):
        mixed = TrajectoryDataset(tmp_path, "train", CFG, name=["recon", "mine"],
                                  metric_waypoint_spacing={"mine": 0.5})
    assert mixed.metric_waypoint_spacing == {"recon": 0.25, "mine": 0.5}
    assert len(mixed.trajs) == 4 and len(mixed) > len(recon)
    # each dataset's goal range (0.5-8 m) in its own frames: up to 32 at 0.25 m, 16 at 0.5 m
    reach = {0.25: 0, 0.5: 0}
    for ti, t, g in mixed._index:
        spacing = mixed.trajs[ti]["spacing"]
        reach[spacing] = max(reach[spacing], g - t)
    assert reach[0.5] <= 16 < reach[0.25] <= 32
    assert mixed.fingerprint != recon.fingerprint


def test_the_train_command_takes_the_dataset_and_a_spacing_each(tmp_path):
    import subprocess
    import sys

    _public_tree(tmp_path / "data", {"recon": 0.25, "mine": 0.5}, frames=24)
    def train(*extra):
        return subprocess.run([sys.executable, "-m", "stepnav.cli", "train", "--method", "vint",
                               "--data", str(tmp_path / "data"), "--out",
                               str(tmp_path / "m.pt"), "--epochs", "1", "--max-samples", "16",
                               "--no-progress", *extra], capture_output=True, text=True,
                              timeout=600)
    bad = train("--dataset", "recon,mine", "--metric-waypoint-spacing", "mine=half")
    assert bad.returncode == 2 and "Traceback" not in bad.stderr
    assert "--metric-waypoint-spacing must be metres (0.25) or NAME=M pairs" in bad.stderr
    ok = train("--dataset", "recon,mine", "--metric-waypoint-spacing", "mine=0.5")
    assert ok.returncode == 0, ok.stderr
    assert "recon+mine: 4 trajectories" in ok.stdout + ok.stderr
    from stepnav import checkpoint

    ck = checkpoint.load(tmp_path / "m.pt")
    assert ck["dataset"] == "recon+mine" and "no sidecar" in ck["field_labels"]
    # the fallback is said once for both splits, and on the model card of what trained on it
    said = (ok.stdout + ok.stderr).count("have no sidecar.npz: their field labels are the path inflated")
    assert said == 1 and "train and" in ok.stdout + ok.stderr, ok.stdout + ok.stderr
    checkpoint.ship(tmp_path / "m.pt", tmp_path / "shipped.pt")
    card = (tmp_path / "shipped.md").read_text()
    assert "| field labels | the path inflated by" in card and "(no sidecar)" in card
