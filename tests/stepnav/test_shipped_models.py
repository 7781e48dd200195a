"""The shipped checkpoints, like a model zoo's model tests: one per trained method, each with its
card, loadable by every method that runs from it, planning the common format, seeded."""

from pathlib import Path

import numpy as np
import pytest

from stepnav import checkpoint, methods
from stepnav.field_grid import FieldGrid
from stepnav.plan import PolicyObservation

ROOT = Path(__file__).resolve().parents[2] / "checkpoints"
BUDGET_BYTES = 60e6  # all shipped checkpoints together


def observation(seed=0):
    rng = np.random.default_rng(seed)
    return PolicyObservation(rng.integers(0, 255, (4, 96, 96, 3), dtype=np.uint8),
                             goal_image=rng.integers(0, 255, (96, 96, 3), dtype=np.uint8),
                             goal_position=np.array([3.0, -0.5]), speed=0.5,
                             depth=np.full((24, 32), 4.0, np.float32),
                             field=np.ones(FieldGrid().shape, np.float32))


def test_every_trained_method_ships_one_checkpoint_with_a_card_within_the_budget():
    files = sorted(ROOT.glob("*-sim.pt"))
    assert {f.name[:-len("-sim.pt")] for f in files} == set(methods.shipped())
    assert sum(f.stat().st_size for f in files) < BUDGET_BYTES
    for f in files:
        ck = checkpoint.load(f)
        card = f.with_suffix(".md").read_text()
        assert ck["method"] == f.name[:-len("-sim.pt")] and "optimizer" not in ck
        assert f"`{ck['method']}`" in card
        assert f"{sum(t.numel() for t in ck['model'].values()):,}" in card
        assert all(np.isfinite(h["val_loss"]) for h in ck["history"])


@pytest.mark.parametrize("name", methods.names())
def test_every_method_plans_from_the_shipped_checkpoint_and_is_seeded(name):
    path = methods.checkpoint_path(name, ROOT)
    ob = observation()
    a, b = (methods.load_policy(name, path, device="cpu", seed=3).plan(ob) for _ in range(2))
    assert a.waypoints.shape == (8, 2) and np.isfinite(a.waypoints).all()
    np.testing.assert_array_equal(a.waypoints, b.waypoints)
    # a plan goes somewhere, and not beyond what the robot covers in one plan horizon
    reach = np.linalg.norm(a.waypoints, axis=1).max()
    assert 0.3 < reach < 4.0
