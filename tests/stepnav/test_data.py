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
    ds = TrajectoryDataset(tmp_path, "train", CFG)
    assert len(ds.trajs) == 2 and len(ds) == 2 * (20 - 1) and not ds.skipped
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


def test_missing_inputs_are_named(tmp_path):
    with pytest.raises(FileNotFoundError, match="data directory"):
        TrajectoryDataset(tmp_path / "nope")
    with pytest.raises(FileNotFoundError, match="data_splits"):
        TrajectoryDataset(tmp_path)
    write_dataset(tmp_path, n_traj=2, frames=8, test_names=1)
    (tmp_path / "dataset.json").unlink()
    with pytest.raises(ValueError, match="metric_waypoint_spacing"):
        TrajectoryDataset(tmp_path)
