"""The success field's label: near-shortest drives to the goal through free space, and the
demonstration's own cells; and the loader's samples that train on it."""

import numpy as np
import pytest

from stepnav.planning.field_grid import FieldGrid
from stepnav.planning.prior import label_distance
from stepnav.planning.success_field import SuccessField, SuccessFieldConfig
from stepnav.training.data import DataConfig, TrajectoryDataset

from fixture_data import write_dataset

GRID = FieldGrid()
C = GRID.centres()


def _cells(mask):
    return int(np.count_nonzero(mask))


def test_both_ways_round_a_pillar_succeed_and_a_branch_away_from_the_goal_does_not():
    free = np.hypot(C[..., 0] - 3.0, C[..., 1]) > 0.6
    lab = SuccessField(GRID).label(free, (6.0, 0.0)).astype(bool)
    left = (np.abs(C[..., 0] - 3.0) < 0.2) & (C[..., 1] > 0.6) & (C[..., 1] < 1.2)
    right = (np.abs(C[..., 0] - 3.0) < 0.2) & (C[..., 1] < -0.6) & (C[..., 1] > -1.2)
    assert lab[left].all() and lab[right].all() and not lab[~free].any()
    # nothing far behind the robot or far to the side: D = 6 m, bound 1.1 D + 0.4 = 7 m
    assert not lab[C[..., 0] < -0.6].any() and not lab[np.abs(C[..., 1]) > 2.0].any()
    # the goal cell, and the straight line towards it, are in
    assert lab[GRID.to_cell((5.9, 0.0))[0], GRID.to_cell((5.9, 0.0))[1]]
    assert lab[(np.abs(C[..., 1]) < 0.1) & (C[..., 0] > 0.0) & (C[..., 0] < 2.2)].all()


def _t_junction():
    """A 1.5 m corridor ahead to x = 4 m, then one across it, 1.5 m wide, from y = -4 to 4."""
    stem = (np.abs(C[..., 1]) < 0.75) & (C[..., 0] < 4.0)
    cross = (C[..., 0] >= 4.0) & (C[..., 0] < 5.5)
    return stem | cross


def test_at_a_t_junction_only_the_goals_branch_is_labelled():
    free = _t_junction()
    lab = SuccessField(GRID).label(free, (4.75, 3.5)).astype(bool)
    goal_branch = (C[..., 0] >= 4.0) & (C[..., 0] < 5.5) & (C[..., 1] > 1.5)
    other_branch = (C[..., 0] >= 4.0) & (C[..., 0] < 5.5) & (C[..., 1] < -1.5)
    assert _cells(lab & goal_branch) > 0.9 * _cells(goal_branch)
    assert not (lab & other_branch).any()
    assert (lab & (np.abs(C[..., 1]) < 0.2) & (C[..., 0] > 0.3) & (C[..., 0] < 3.8)).sum() >= 20


def test_a_goal_off_the_grid_and_behind_a_wall_targets_the_nearest_reachable_cell():
    free = _t_junction()
    # 12 m ahead: through the wall at x = 5.5 m; the drive ends at the far side of the
    # crossing, straight ahead, the reachable cell nearest the border point
    lab = SuccessField(GRID).label(free, (12.0, 0.0)).astype(bool)
    end = GRID.to_cell((5.4, 0.0))
    assert lab[end[0], end[1]] and not lab[~free].any()
    assert not lab[(C[..., 0] >= 4.0) & (np.abs(C[..., 1]) > 2.5)].any()


def test_unreachable_free_space_is_not_success_but_the_demonstrations_cells_are():
    free = _t_junction()
    pocket = (C[..., 0] > 6.0) & (np.abs(C[..., 1]) < 1.0)  # free, behind the crossing's wall
    demo = np.array([[1.0, 0.0], [2.0, 0.6], [3.0, 1.2]])  # grazes the stem's wall
    lab = SuccessField(GRID).label(free | pocket, (4.75, 0.0), demo).astype(bool)
    assert not lab[pocket].any()
    on_demo = GRID.splat(np.vstack([[0.0, 0.0], demo])) > 0
    assert lab[on_demo].all() and (on_demo & ~free).any()


def test_with_demo_free_only_a_walkers_disc_is_never_success_though_the_drive_crossed_it():
    walker = np.hypot(C[..., 0] - 2.5, C[..., 1]) < 0.6  # its disc, inflated, at the frame's time
    free = ~walker
    demo = np.column_stack([np.linspace(0.2, 5.0, 25), np.zeros(25)])  # straight through it, later
    on_demo = GRID.splat(np.vstack([[0.0, 0.0], demo])) > 0
    old = SuccessField(GRID).label(free, (5.0, 0.0), demo).astype(bool)
    new = SuccessField(GRID, SuccessFieldConfig(demo_free_only=True)).label(
        free, (5.0, 0.0), demo).astype(bool)
    assert old[walker & on_demo].all() and (walker & on_demo).sum() >= 8
    assert not new[walker].any()
    # elsewhere the two labels agree: the demonstration's free cells and the corridors round it
    assert np.array_equal(new, old & free)
    assert new[on_demo & free].all() and new[np.abs(C[..., 1] - 0.9) < 0.1].any()
    try:
        SuccessFieldConfig(demo_free_only=1)
    except ValueError as e:
        assert "demo_free_only must be True or False" in str(e)
    else:
        raise AssertionError("a non-bool demo_free_only was accepted")


def test_the_bounds_widen_the_field():
    free = np.ones(GRID.shape, bool)
    tight = SuccessField(GRID, SuccessFieldConfig(slack=0.0, margin=0.2)).label(free, (5.0, 0.0))
    wide = SuccessField(GRID, SuccessFieldConfig(slack=0.3, margin=0.5)).label(free, (5.0, 0.0))
    assert (wide >= tight).all() and wide.sum() > 3 * tight.sum() > 0


def test_samples_train_on_the_success_field_and_the_barrier_keeps_the_free_space(tmp_path):
    names = write_dataset(tmp_path, n_traj=2, frames=12, test_names=1)
    g = GRID
    labels = np.zeros((12, 2) + g.shape, np.uint8)
    labels[:, 0] = _t_junction()
    grid = np.array([g.x_min, g.x_max, g.y_min, g.y_max, g.rows, g.cols], np.float64)
    np.savez(tmp_path / names[0] / "sidecar.npz", field_labels=labels, grid=grid,
             goal_poses=np.zeros((12, 3)), scene_seed=np.int64(7))
    free_ds = TrajectoryDataset(tmp_path, "train", DataConfig(image_size=32))
    ds = TrajectoryDataset(tmp_path, "train", DataConfig(image_size=32, field_target="success"))
    assert "success field" in ds.label_source() and "success" not in free_ds.label_source()
    for i in (0, 3, 7):
        s, f = ds[i], free_ds[i]
        ti, t, gi = ds._index[i]
        tr = ds.trajs[ti]
        from stepnav.planning.geometry import to_robot_frame
        demo = to_robot_frame((*tr["position"][t], tr["yaw"][t]), tr["position"][t + 1:gi + 1])
        want = SuccessField(g).label(labels[t, 0], s["goal_position"], demo)
        np.testing.assert_array_equal(s["field_label"][0], want)
        np.testing.assert_array_equal(s["field_label"][1], f["field_label"][1])
        assert s["field_label"][0].sum() < f["field_label"][0].sum()
        np.testing.assert_array_equal(s["signed_distance"], label_distance(labels[t, 0], g))
        np.testing.assert_array_equal(s["signed_distance"], f["signed_distance"])


def test_the_compiled_search_gives_the_references_labels_to_the_last_bit(monkeypatch):
    from scipy.ndimage import binary_dilation

    from stepnav.planning import prior

    if not prior.compiled():
        pytest.skip("the kernel is not built here")
    field, rng = SuccessField(FieldGrid()), np.random.default_rng(1)
    for _ in range(40):
        # blobs of obstacles, some free space cut off from the robot, goals on and off the grid
        free = ~binary_dilation(rng.random(field.grid.shape) < 0.02, iterations=2)
        goal = rng.uniform([-3.0, -6.0], [10.0, 6.0])
        demo = np.cumsum(rng.normal(0.2, 0.1, (20, 2)), axis=0)
        monkeypatch.setattr(prior, "use_compiled", True)
        fast, d_fast = field.label(free, goal, demo), field.distances(free, field.source)
        monkeypatch.setattr(prior, "use_compiled", False)
        slow, d_slow = field.label(free, goal, demo), field.distances(free, field.source)
        assert np.array_equal(fast, slow) and np.array_equal(d_fast, d_slow)
