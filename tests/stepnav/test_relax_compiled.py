"""The compiled relaxation (``_gridpaths.relax``, stepnav/planning/_gridpaths.c) against the
Python loop it replaces: the same float64 waypoints to the last bit, and the same plans."""

import numpy as np
import pytest
from scipy.ndimage import gaussian_filter

import stepnav.planning._gridpaths as gridpaths  # a broken build fails here: CI builds it
from stepnav.planning import prior
from stepnav.planning.field_grid import FieldGrid
from stepnav.planning.relax import (RelaxConfig, relax_iterations, relax_iterations_reference,
                                    relax_plan)

GRID = FieldGrid()
WIDE = FieldGrid(x_min=-0.5, x_max=3.0, y_min=-2.0, y_max=2.5, rows=12, cols=20)  # rows != cols


def random_field(grid, seed):
    return np.random.default_rng(seed).random(grid.shape)


def plateau_field(grid, seed):
    """Flat free space and a flat blocked block: gradients of exactly 0 beside steep edges."""
    f = np.ones(grid.shape)
    r, c = np.random.default_rng(seed).integers(1, [grid.rows - 4, grid.cols - 4])
    f[r:r + 4, c:c + 4] = 0.0
    f[:, :2] = 0.3  # a plateau below the threshold along the right border
    return f


def edge_field(grid, seed):
    """Blocked at the grid's border, a random mix of free and blocked within."""
    f = (np.random.default_rng(seed).random(grid.shape) > 0.3).astype(np.float64)
    f[[0, -1], :] = 0.0
    f[:, [0, -1]] = 0.0
    return f


FIELDS = {"random": random_field, "plateaus": plateau_field, "edges": edge_field}


def layers_of(field, grid, sigma=1.0):
    f = gaussian_filter(field, sigma)
    return (f, *np.gradient(f, grid.dx, grid.dy))


def waypoints(grid, seed, k=8):
    """Inside, on the border and on cell centres (integer fractional indices, the last one
    clamping to weight 1), and outside the grid on every side."""
    rng = np.random.default_rng(seed)
    inside = rng.uniform([grid.x_min, grid.y_min], [grid.x_max, grid.y_max], size=(k, 2))
    border = np.array([[grid.x_min, grid.y_min], [grid.x_max, grid.y_max], [grid.x_min, 0.0],
                       [0.5 * (grid.x_min + grid.x_max), grid.y_max]])
    centres = grid.cell_centre(np.array([[0, 0], [grid.rows - 1, grid.cols - 1], [3, 5]]))
    outside = rng.uniform([grid.x_min - 3, grid.y_min - 3], [grid.x_max + 3, grid.y_max + 3],
                          size=(k, 2))
    outside = outside[~grid.contains(outside)]
    return {"inside": inside, "border": border, "centres": centres, "outside": outside,
            "mixed": np.concatenate([inside[:3], border[:2], outside[:3]])}


def both(full, config, layers, grid):
    kernel = relax_iterations(full.copy(), config, layers, grid)
    reference = relax_iterations_reference(full.copy(), config, layers, grid)
    return kernel, reference


@pytest.mark.parametrize("grid", [GRID, WIDE], ids=["64x64", "12x20"])
@pytest.mark.parametrize("kind", sorted(FIELDS))
@pytest.mark.parametrize("iterations", [0, 1, 10])
@pytest.mark.parametrize("push", [0.0, 0.01, 0.3])
def test_the_kernel_gives_the_python_loop_s_waypoints_to_the_last_bit(grid, kind, iterations, push):
    for seed in range(3):
        layers = layers_of(FIELDS[kind](grid, seed), grid)
        for name, w in waypoints(grid, seed).items():
            full = np.vstack([[0.0, 0.0], w])
            for threshold in (0.8, 1.0):
                config = RelaxConfig(iterations=iterations, push=push, threshold=threshold)
                kernel, reference = both(full, config, layers, grid)
                assert np.array_equal(kernel, reference), (kind, seed, name, threshold)
                # the smoothing alone, as without a field
                kernel, reference = both(full, config, None, grid)
                assert np.array_equal(kernel, reference), (kind, seed, name, threshold)


@pytest.mark.parametrize("smoothing", [0.0, 0.5])
def test_the_extremes_of_smoothing_and_threshold_and_a_lone_waypoint_agree_too(smoothing):
    layers = layers_of(random_field(GRID, 7), GRID)
    for w in (waypoints(GRID, 7)["mixed"], np.array([[1.0, 0.3]])):
        full = np.vstack([[0.0, 0.0], w])
        for threshold in (0.0, 1.0):
            config = RelaxConfig(smoothing=smoothing, push=0.05, threshold=threshold)
            kernel, reference = both(full, config, layers, GRID)
            assert np.array_equal(kernel, reference)


def test_a_field_with_nan_spreads_it_as_the_python_loop_does():
    field = random_field(GRID, 3)
    field[20:23, 30:33] = np.nan
    full = np.vstack([[0.0, 0.0], np.c_[0.25 * np.arange(1, 9) + 2.5, np.zeros(8)]])
    with np.errstate(invalid="ignore"):  # numpy warns when it casts NaN to an index
        kernel, reference = both(full, RelaxConfig(push=0.5), layers_of(field, GRID), GRID)
    assert np.isnan(reference).any()
    assert np.array_equal(kernel, reference, equal_nan=True)


@pytest.mark.parametrize("kind", sorted(FIELDS))
def test_relax_plan_returns_the_same_plans_with_the_kernel_and_without(kind, monkeypatch):
    assert prior.compiled()
    configs = [RelaxConfig(), RelaxConfig(iterations=1), RelaxConfig(push=0.0),
               RelaxConfig(push=0.2, threshold=1.0, field_sigma=0.0), RelaxConfig(field_sigma=2.0)]
    cases = []
    for seed in range(4):
        field = FIELDS[kind](GRID, seed)
        fields = [None, field.astype(np.float32), np.asfortranarray(field)]  # any dtype, any order
        for w in waypoints(GRID, seed).values():
            cases += [(w, config, f) for config in configs for f in fields]
    with_kernel = [relax_plan(w, config, f) for w, config, f in cases]
    monkeypatch.setattr(prior, "use_compiled", False)
    assert not prior.compiled()
    for (w, config, f), out in zip(cases, with_kernel):
        assert out.dtype == np.float32
        assert np.array_equal(out, relax_plan(w, config, f))


def test_the_kernel_refuses_bad_arguments_by_name():
    f = np.zeros(GRID.shape)
    full = np.zeros((9, 2))
    constants = (GRID.x_min, GRID.y_min, GRID.dx, GRID.dy, GRID.rows, GRID.cols)
    with pytest.raises(ValueError, match="points must have shape"):
        gridpaths.relax(np.zeros(9), 10, 0.25, f, f, f, constants, 0.01, 0.8)
    with pytest.raises(ValueError, match="points must be a float64 array"):
        gridpaths.relax(np.zeros((9, 2), np.float32), 10, 0.25, f, f, f, constants, 0.01, 0.8)
    frozen = np.zeros((9, 2))
    frozen.flags.writeable = False
    with pytest.raises(ValueError, match="points must be a C-contiguous writable float64"):
        gridpaths.relax(frozen, 10, 0.25, f, f, f, constants, 0.01, 0.8)
    with pytest.raises(ValueError, match="grad_y must hold 4096 items"):
        gridpaths.relax(full, 10, 0.25, f, f, np.zeros((5, 5)), constants, 0.01, 0.8)
    with pytest.raises(ValueError, match="field, grad_x and grad_y must all be arrays or all None"):
        gridpaths.relax(full, 10, 0.25, f, None, f, constants, 0.01, 0.8)
    with pytest.raises(ValueError, match="iterations must be >= 0"):
        gridpaths.relax(full, -1, 0.25, f, f, f, constants, 0.01, 0.8)
    with pytest.raises(ValueError, match="grid must have rows, cols >= 2"):
        gridpaths.relax(full, 10, 0.25, f, f, f, constants[:4] + (1, 64), 0.01, 0.8)
