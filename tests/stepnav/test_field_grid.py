"""FieldGrid: metres <-> cells round trips, border projection, splatting and sampling."""

import numpy as np
import pytest
import torch

from stepnav.planning.field_grid import FieldGrid


def test_default_grid_geometry():
    g = FieldGrid()
    assert g.shape == (64, 64) and g.dx == g.dy == 0.125
    # the robot sits in row 8 (x in [0, 0.125)) and column 32 (y in [0, 0.125))
    assert g.robot_cell().tolist() == [8, 32]
    assert np.allclose(g.cell_centre([0, 0]), [-1 + 0.0625, -4 + 0.0625])
    assert g.to_cell([[6.99, -3.99]]).tolist() == [[63, 0]]


def test_round_trip_cells_and_metres():
    g = FieldGrid()
    cells = np.stack(np.meshgrid(np.arange(64), np.arange(64), indexing="ij"), -1).reshape(-1, 2)
    assert (g.to_cell(g.cell_centre(cells)) == cells).all()
    assert (g.unflat_index(g.flat_index(cells)) == cells).all()
    rng = np.random.default_rng(0)
    p = rng.uniform([-1, -4], [7, 4], size=(1000, 2))
    assert np.abs(g.cell_centre(g.to_cell(p)) - p).max() <= 0.0625 + 1e-12


def test_projection_onto_border_follows_the_ray():
    g = FieldGrid()
    q = g.project_to_border([[20.0, 0.0], [3.0, 1.0], [0.0, -10.0], [14.0, 8.0]])
    assert q[1].tolist() == [3.0, 1.0]
    assert np.isclose(q[0, 0], 7.0, atol=1e-3) and q[0, 1] == 0.0
    assert np.isclose(q[2, 1], -4.0, atol=1e-3) and q[2, 0] == 0.0
    assert np.isclose(q[3, 0], 7.0, atol=1e-3) and np.isclose(q[3, 1], 4.0, atol=1e-3)
    assert g.contains(q).all()
    assert g.to_cell(q[0]).tolist() == [63, 32]
    with pytest.raises(ValueError, match="origin"):
        g.project_to_border([1, 1], origin=(50, 0))


def test_splat_marks_a_connected_line():
    g = FieldGrid()
    f = g.splat([[0.0, 0.0], [5.0, 0.0], [5.0, 2.0]])
    assert f[8:49, 32].all() and f[48, 32:49].all()
    assert f.sum() == (48 - 8 + 1) + (48 - 32)


def test_sampling_numpy_and_torch_agree_and_hit_centres():
    g = FieldGrid(rows=8, cols=6)
    rng = np.random.default_rng(1)
    field = rng.random(g.shape)
    cells = np.array([[0, 0], [3, 2], [7, 5]])
    assert np.allclose(g.sample(field, g.cell_centre(cells)), field[cells[:, 0], cells[:, 1]])
    p = rng.uniform([-2, -5], [8, 5], size=(50, 2))
    ref = g.sample(field, p)
    out = g.sample_torch(torch.tensor(field)[None], torch.tensor(p)[None])[0].numpy()
    assert np.allclose(ref, out, atol=1e-10)


def test_a_stack_of_layers_samples_each_layer_exactly_as_alone():
    g = FieldGrid()
    rng = np.random.default_rng(3)
    layers = rng.random((64, 64, 3))
    pts = rng.uniform([-2, -5], [8, 5], (40, 2))  # some outside the grid: clamped alike
    stacked = g.sample(layers, pts)
    assert stacked.shape == (40, 3)
    for k in range(3):
        assert np.array_equal(stacked[:, k], g.sample(layers[..., k], pts))


def test_bad_grids_are_refused():
    with pytest.raises(ValueError, match="x_max"):
        FieldGrid(x_min=1, x_max=0)
    with pytest.raises(ValueError, match="rows"):
        FieldGrid(rows=1)
