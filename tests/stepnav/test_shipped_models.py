"""The shipped checkpoints, like a model zoo's model tests: one per trained method, each with its
card, loadable by every method that runs from it, planning the common format, seeded."""

from pathlib import Path

import numpy as np
import pytest

from stepnav import checkpoint, methods
from stepnav.planning.field_grid import FieldGrid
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


# What each method plans from the shipped checkpoints on ``observation()`` with ``seed=3``:
# (reach = the largest waypoint distance from the robot, (x, y) of the last waypoint), in metres,
# measured on CPU (identical with 1 and 2 torch threads). A plan covers about 8 waypoints x 0.25 m
# = 2 m; StepNav's Gaussian-prior variant plans a shorter (1.08 m) one backwards on these noise
# images. A goal-directed prior ends near the goal's bearing whatever the weights, so StepNav's
# own field is held too (``FIELD_MEAN``).
#
# Why a 5 cm band and the end point too: a broad bound (say 0.3-4 m) passes untrained weights,
# which also plan ~2 m (untrained stepnav-cfm reaches 1.99 m, ending at (1.99, 0.06) instead of
# (2.04, -0.38)), so it would not notice a checkpoint that failed to load, a mis-applied
# normalisation or a broken sampler. Trained and untrained end points differ by 0.4 m or more for
# every shipped checkpoint but StepNav's (from 0.04 m, for an initialisation whose prior ends where
# the goal's bearing does: hence its field), while numerical noise between machines is far below
# 1 mm. A change
# that is meant to alter these plans (retrained checkpoints, a new sampler) re-measures this table.
PLANS = {
    "flownav": (2.0775, (2.0771, -0.0411)),
    "flownav-depthsafe": (2.0775, (2.0771, -0.0411)),
    "flownav-smoothed": (2.0775, (2.0771, -0.0411)),
    "navibridger": (1.5403, (1.5385, 0.0738)),
    "navibridger-depthsafe": (1.5403, (1.5385, 0.0738)),
    "navibridger-smoothed": (1.5403, (1.5385, 0.0738)),
    "nomad": (1.9800, (1.9798, -0.0249)),
    "nomad-depthsafe": (1.9800, (1.9798, -0.0249)),
    "nomad-smoothed": (1.9800, (1.9798, -0.0249)),
    "stepnav": (1.9287, (1.8773, -0.4423)),
    "stepnav-cfm": (2.0715, (2.0368, -0.3777)),
    "stepnav-cfm-safe": (2.0079, (1.9725, -0.3754)),
    "stepnav-cfm-smooth": (2.0120, (1.9766, -0.3759)),
    "stepnav-ddim": (2.0152, (1.9560, -0.4849)),
    "stepnav-depthfield": (1.9239, (1.8559, -0.5072)),
    "stepnav-depthrelax": (1.9287, (1.8773, -0.4423)),
    "stepnav-depthsafe": (1.9287, (1.8773, -0.4423)),
    "stepnav-gaussian": (1.0784, (-1.0726, 0.1116)),
    "stepnav-mapfield": (1.9093, (1.8568, -0.4448)),
    "stepnav-mapfield-static": (1.9093, (1.8568, -0.4448)),
    "stepnav-difp-off": (1.9261, (1.8708, -0.4583)),
    "stepnav-nodifp": (1.9500, (1.9037, -0.4224)),
    "stepnav-peaks": (2.0027, (1.9457, -0.4742)),
    "stepnav-regress": (1.8954, (1.7999, -0.5939)),
    "stepnav-unrelaxed": (1.9287, (1.8773, -0.4423)),
    "vint": (1.8883, (1.8699, -0.2633)),
    "vint-depthsafe": (1.8883, (1.8699, -0.2633)),
    "vint-smoothed": (1.8883, (1.8699, -0.2633)),
}
BAND_M = 0.05
# The mean of the field StepNav's checkpoint predicts on ``observation()`` (untrained weights:
# 0.43 to 0.56 over four initialisations)
FIELD_MEAN = 0.0748


def test_every_method_has_a_measured_plan():
    assert set(PLANS) == set(methods.names())


@pytest.mark.parametrize("name", methods.names())
def test_every_method_plans_from_the_shipped_checkpoint_and_is_seeded(name):
    path = methods.checkpoint_path(name, ROOT)
    ob = observation()
    a, b = (methods.load_policy(name, path, device="cpu", seed=3).plan(ob) for _ in range(2))
    assert a.waypoints.shape == (8, 2) and np.isfinite(a.waypoints).all()
    np.testing.assert_array_equal(a.waypoints, b.waypoints)
    # the plan of the shipped weights, not merely a plan of plausible length
    reach, end = PLANS[name]
    assert np.linalg.norm(a.waypoints, axis=1).max() == pytest.approx(reach, abs=BAND_M)
    assert np.linalg.norm(a.waypoints[-1] - end) < BAND_M
    if name == "stepnav":
        assert float(a.field.mean()) == pytest.approx(FIELD_MEAN, abs=0.01)
