"""The policy's input stage: ``FieldGrid.heatmap`` by axis gives the bits of its former form
over the (rows, cols, 2) cell centres, and ``observation_batch`` the same network inputs."""

import numpy as np
import pytest
import torch

from stepnav.nets.model import StepNavConfig
from stepnav.plan import PolicyObservation
from stepnav.planning.field_grid import FieldGrid
from stepnav.policy import observation_batch

GRID = FieldGrid()
WIDE = FieldGrid(x_min=-0.5, x_max=3.0, y_min=-2.0, y_max=2.5, rows=12, cols=20)  # rows != cols


def heatmap_reference(grid, point, sigma=0.5):
    """The heatmap as it was computed before: over ``centres()``, summed along the last axis."""
    g = grid.project_to_border(np.asarray(point, dtype=np.float64).reshape(2))
    d2 = ((grid.centres() - g) ** 2).sum(axis=-1)
    return np.exp(-0.5 * d2 / sigma ** 2).astype(np.float32)


def goal_points(grid, seed):
    """Inside, on cell centres and edges, within the border's thousandth of a cell, and outside."""
    rng = np.random.default_rng(seed)
    inside = rng.uniform([grid.x_min, grid.y_min], [grid.x_max, grid.y_max], size=(20, 2))
    outside = rng.uniform(-20, 20, size=(20, 2))
    special = [grid.cell_centre([3, 5]), [grid.x_min, grid.y_min], [grid.x_max, grid.y_max],
               [grid.x_max - 1e-4 * grid.dx, 0.0], [0.0, 0.0], [-0.0, 0.0], [1e-300, -1e-300]]
    return np.concatenate([inside, outside, np.asarray(special, np.float64)])


@pytest.mark.parametrize("grid", [GRID, WIDE], ids=["64x64", "12x20"])
@pytest.mark.parametrize("sigma", [0.1, 0.5, 2.0])
def test_the_heatmap_by_axis_is_the_heatmap_over_the_centres_to_the_last_bit(grid, sigma):
    for seed in range(3):
        for point in goal_points(grid, seed):
            out = grid.heatmap(point, sigma)
            assert out.dtype == np.float32 and out.shape == grid.shape
            assert np.array_equal(out, heatmap_reference(grid, point, sigma)), point


def observations(seed):
    rng = np.random.default_rng(seed)
    ctx = rng.integers(0, 255, (4, 60, 80, 3), dtype=np.uint8)
    image = rng.integers(0, 255, (60, 80, 3), dtype=np.uint8)
    goals = [rng.uniform(-1, 7, 2), rng.uniform(-20, 20, 2), [3.0, 0.5]]
    return [PolicyObservation(ctx, goal_image=image, goal_position=goals[0], speed=0.3),
            PolicyObservation(ctx, goal_image=image, speed=0.1),  # no goal position
            PolicyObservation(ctx, goal_position=goals[1], speed=0.0),  # no goal image
            PolicyObservation(ctx, goal_image=image, goal_position=goals[2], speed=1.2)]


def batch_reference(obs, cfg):
    heat = [heatmap_reference(cfg.grid, ob.goal_position, cfg.goal_sigma)
            if ob.goal_position is not None else np.zeros(cfg.grid.shape, np.float32) for ob in obs]
    goal = [np.zeros(2) if ob.goal_position is None else ob.goal_position for ob in obs]
    return {"has_image": torch.tensor([ob.goal_image is not None for ob in obs]),
            "has_position": torch.tensor([ob.goal_position is not None for ob in obs]),
            "goal_position": torch.as_tensor(np.asarray(goal, np.float32)),
            "goal_heatmap": torch.as_tensor(np.stack(heat)),
            "speed": torch.as_tensor(np.asarray([ob.speed for ob in obs], np.float32))}


@pytest.mark.parametrize("seed", [0, 1])
def test_observation_batch_gives_the_inputs_it_gave_one_by_one_and_together(seed):
    cfg = StepNavConfig(context=4)
    obs = observations(seed)
    for chosen in [[ob] for ob in obs] + [obs]:
        batch = observation_batch(chosen, cfg, torch.device("cpu"), images=False)
        expected = batch_reference(chosen, cfg)
        assert batch.keys() == expected.keys()
        for key, value in expected.items():
            assert batch[key].dtype == value.dtype and torch.equal(batch[key], value), key
    with_images = observation_batch(obs, cfg, torch.device("cpu"), images=True)
    assert torch.equal(with_images["goal_heatmap"], batch_reference(obs, cfg)["goal_heatmap"])
