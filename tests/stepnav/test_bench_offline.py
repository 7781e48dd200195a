"""bench.offline: the table runs with untrained models and its collision metric is right."""

import json

import numpy as np
import pytest

from bench import offline
from stepnav.planning.field_grid import FieldGrid

from fixture_data import write_dataset


def test_collision_fraction_counts_waypoints_in_occupied_cells():
    grid = FieldGrid()
    occ = np.zeros(grid.shape, np.uint8)
    cell = grid.to_cell(np.array([[2.0, 0.0]]))[0]
    occ[cell[0], cell[1]] = 1
    wp = np.array([[2.0, 0.0], [1.0, 0.0], [50.0, 0.0], [0.5, 0.5]])
    assert offline.collision_fraction(wp, occ, grid) == 0.25


def test_offline_table_with_untrained_models(tmp_path, capsys):
    write_dataset(tmp_path, n_traj=3, frames=12, test_names=1)
    assert offline.main(["--data", str(tmp_path), "--methods",
                         "vint,stepnav-depthfield,stepnav-mapfield", "--max-samples", "2",
                         "--steps", "1,2", "--repeats", "1"]) == 0
    out = capsys.readouterr().out.strip().splitlines()
    assert out[2].startswith("| method |") and len([l for l in out if l.startswith("| vint")]) == 1
    rows = {r["method"]: r for r in json.loads(out[-1])["rows"]}
    assert rows["vint"]["ade_m"] > 0 and rows["vint"]["checkpoint"] == "untrained"
    assert rows["stepnav-depthfield"]["ade_m"] is None and rows["stepnav-depthfield"]["ms_2"] > 0
    # the map field is each sample's label, smoothed: nearly the free space itself
    assert rows["stepnav-mapfield"]["ade_m"] > 0 and rows["stepnav-mapfield"]["field_iou"] > 0.8


def test_field_iou():
    free = np.zeros((4, 4), bool)
    free[:, :2] = True
    field = np.zeros((4, 4), np.float32)
    field[:, 1:3] = 0.9  # half right, half wrong
    assert offline.field_iou(field, free) == pytest.approx(4 / 12)
    assert offline.field_iou(np.zeros((0, 0)), free) is None
    seen = np.zeros((4, 4), bool)
    seen[:2] = True  # the top half only: 2 right, 2 wrong, 2 missed
    assert offline.field_iou(field, free, cells=seen) == pytest.approx(2 / 6)


def test_prior_diversity_is_the_mean_hausdorff_of_the_weighted_priors():
    straight = np.stack([np.linspace(0.25, 2.0, 8), np.zeros(8)], axis=1)
    left, right = straight + [0.0, 1.0], straight - [0.0, 1.0]  # 1 m either side
    priors = np.stack([straight, left, right, straight])
    spread, two = offline.prior_diversity(priors, np.array([0.5, 0.3, 0.2, 0.0]))
    assert spread == pytest.approx((1.0 + 1.0 + 2.0) / 3) and two
    assert offline.prior_diversity(priors, np.array([0.95, 0.05, 0.0, 0.0]))[1] is False
    assert offline.prior_diversity(priors[:1], np.array([1.0])) == (0.0, False)
    assert offline.prior_diversity(np.zeros((0, 0, 2)), np.zeros(0)) is None


def test_quality_is_reported_at_every_step_count(tmp_path, capsys):
    write_dataset(tmp_path, n_traj=3, frames=12, test_names=1)
    assert offline.main(["--data", str(tmp_path), "--methods", "stepnav",
                         "--max-samples", "2", "--steps", "1,2", "--repeats", "1"]) == 0
    row = json.loads(capsys.readouterr().out.strip().splitlines()[-1])["rows"][0]
    assert row["ade_1"] > 0 and row["ade_2"] > 0 and row["ade_m"] == row["ade_2"]
    assert 0.0 <= row["field_iou"] <= 1.0 and 0.0 <= row["field_iou_seen"] <= 1.0
    assert row["prior_spread_m"] >= 0.0 and 0.0 <= row["two_modes"] <= 1.0


def test_the_islands_in_view_are_scored_on_the_field(tmp_path, capsys):
    """A walker's disc 2 m ahead, in every label: the map field (the label, smoothed) holds
    nearly all of it blocked; samples spread over the split with --every."""
    write_dataset(tmp_path, n_traj=3, frames=12, test_names=1)
    g = FieldGrid()
    c = g.centres()
    walker = np.hypot(c[..., 0] - 2.0, c[..., 1]) < 0.6
    labels = np.zeros((12, 2) + g.shape, np.uint8)
    labels[:, 0] = ~walker
    grid = np.array([g.x_min, g.x_max, g.y_min, g.y_max, g.rows, g.cols], np.float64)
    test = (tmp_path / "data_splits" / "fixture" / "test" / "traj_names.txt").read_text().split()
    for name in test:
        np.savez(tmp_path / name / "sidecar.npz", field_labels=labels, grid=grid,
                 goal_poses=np.zeros((12, 3)), scene_seed=np.int64(1),
                 occupancy=np.zeros((12,) + g.shape, np.uint8))
    assert offline.main(["--data", str(tmp_path), "--methods", "stepnav-mapfield",
                         "--max-samples", "2", "--every", "2", "--steps", "1",
                         "--repeats", "1"]) == 0
    row = json.loads(capsys.readouterr().out.strip().splitlines()[-1])["rows"][0]
    assert row["island_samples"] == 2 and row["islands_blocked"] > 0.6
    with pytest.raises(SystemExit):
        offline.main(["--data", str(tmp_path), "--every", "0"])
