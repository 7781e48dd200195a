"""The occupancy grid agrees with the compiled world: mj_ray from random free cells."""

import mujoco
import numpy as np
import pytest

import scenarios
from sim import scene

RAY_Z = 0.08  # below the lowest kerb (0.12 m), above the floor
MAX_RANGE = 8.0
RAYS = 40
SCENES = 50


def _agreement(layout, rng):
    w = scene.world(layout, randomize=False)
    g = layout.grid
    free = np.argwhere(~g.occupied)
    cells = free[rng.integers(len(free), size=RAYS)]
    origins = g.center_of(cells[:, 0], cells[:, 1])
    angles = rng.uniform(-np.pi, np.pi, RAYS)
    grid_d = g.ray_distances(origins, angles, MAX_RANGE)
    static_only = np.array([1, 0, 0, 0, 0, 0], np.uint8)  # group 0: obstacles and floor
    geom = np.zeros(1, np.int32)
    world_d = np.empty(RAYS)
    for i, (o, a) in enumerate(zip(origins, angles)):
        d = mujoco.mj_ray(w.model, w.data, np.array([o[0], o[1], RAY_Z]),
                          np.array([np.cos(a), np.sin(a), 0.0]), static_only, 1, -1, geom)
        world_d[i] = d if 0 <= d <= MAX_RANGE else np.inf
    grid_d = np.where(grid_d <= MAX_RANGE, grid_d, np.inf)
    both = np.isfinite(grid_d) & np.isfinite(world_d)
    close = np.abs(np.where(both, grid_d, 0.0) - np.where(both, world_d, 0.0)) <= g.resolution
    return (both & close) | (np.isinf(grid_d) & np.isinf(world_d))


@pytest.mark.parametrize("kind", ["indoor", "urban"])
def test_grid_and_world_agree_on_first_hits(kind):
    rng = np.random.default_rng(123)
    ok = np.concatenate([_agreement(scenarios.generate(kind, seed), rng) for seed in range(SCENES)])
    assert ok.size == SCENES * RAYS
    assert ok.mean() >= 0.99, f"{kind}: {ok.mean():.4f} of rays agree within one cell"
