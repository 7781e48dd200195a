"""Every registered method: same observation in, same Plan format out, seeded determinism,
training through the one training function, and checkpoint reuse by the inference variants."""

import numpy as np
import pytest
import torch
from fixture_data import write_dataset
from tiny_methods import GRID, tiny_config

from stepnav import methods
from stepnav.nets.normalisation import Normalisation
from stepnav.plan import PolicyObservation
from stepnav.training.train import TrainConfig, train

NAMES = methods.names()


def observation(seed=0, depth=True, field=True):
    rng = np.random.default_rng(seed)
    return PolicyObservation(rng.integers(0, 255, (4, 60, 80, 3), dtype=np.uint8),
                             goal_image=rng.integers(0, 255, (60, 80, 3), dtype=np.uint8),
                             goal_position=np.array([3.0, 0.5]), speed=0.3,
                             depth=np.full((24, 32), 4.0, np.float32) if depth else None,
                             field=np.ones(GRID.shape, np.float32) if field else None)


def policy(name, seed=0, **kw):
    torch.manual_seed(0)
    return methods.untrained_policy(name, device="cpu", config=tiny_config(name), seed=seed, **kw)


def test_the_registry_holds_the_baselines_and_the_ablations():
    assert set(NAMES) >= {"stepnav", "vint", "nomad", "navibridger", "flownav", "stepnav-peaks",
                          "stepnav-regress", "stepnav-depthfield", "stepnav-depthrelax",
                          "stepnav-depthsafe", "stepnav-mapfield", "stepnav-mapfield-static",
                          "stepnav-ddim",
                          "stepnav-gaussian", "stepnav-nodifp", "stepnav-difp-off", "stepnav-cfm",
                          "stepnav-cfm-smooth", "stepnav-cfm-safe"}
    assert methods.get("stepnav-regress").default_config().field_kind == "regress"
    assert methods.get("stepnav-ddim").default_config().refinement == "ddim"


def test_a_method_registered_at_run_time_can_be_removed_again():
    import dataclasses

    before = methods.names()
    methods.register(dataclasses.replace(methods.get("vint"), name="vint-copy"))
    with pytest.raises(ValueError, match="already registered"):
        methods.register(dataclasses.replace(methods.get("vint"), name="vint-copy"))
    assert methods.get("vint-copy").base == "vint-copy"
    methods.unregister("vint-copy")
    assert methods.names() == before
    with pytest.raises(ValueError, match="'vint-copy' is not registered"):
        methods.unregister("vint-copy")


@pytest.mark.parametrize("name", NAMES)
def test_every_method_plans_the_same_format_at_every_step_count_and_seeded(name):
    pol = policy(name, seed=4)
    ob = observation()
    for n in (1, 2, 5, 10):
        p = pol.plan(ob, steps=n)
        assert p.waypoints.shape == (8, 2) and p.waypoints.dtype == np.float32
        assert np.isfinite(p.waypoints).all()
        assert p.priors.ndim == 3 and p.priors.shape[1:] == (8, 2) or p.priors.shape == (0, 0, 2)
        assert p.timings["total_ms"] > 0
    again = policy(name, seed=4)
    batch = again.plan_batch([ob, observation(1)], steps=1)
    assert len(batch) == 2 and all(b.waypoints.shape == (8, 2) for b in batch)
    fresh = policy(name, seed=4)
    again_batch = fresh.plan_batch([ob, observation(1)], steps=1)  # same seed, same draws
    assert all(np.array_equal(a.waypoints, b.waypoints) for a, b in zip(batch, again_batch))


def test_stochastic_methods_depend_on_the_seed():
    ob = observation()
    for name in ("nomad", "flownav", "navibridger", "stepnav-gaussian"):
        runtime = {"eta": 1.0} if name == "nomad" else {}
        a = policy(name, seed=1, **runtime).plan(ob, steps=3).waypoints
        b = policy(name, seed=2, **runtime).plan(ob, steps=3).waypoints
        assert not np.array_equal(a, b), name


def test_vint_ignores_steps_and_runtime_options_are_checked():
    pol = policy("vint")
    ob = observation()
    assert np.array_equal(pol.plan(ob, steps=1).waypoints, pol.plan(ob, steps=10).waypoints)
    with pytest.raises(ValueError, match="runtime options"):
        policy("vint", eta=0.5)
    with pytest.raises(ValueError, match="prior must be one of"):
        policy("navibridger", prior="nonsense").plan(ob)
    a = policy("navibridger", prior="angles").plan(ob, steps=1)
    assert a.priors.shape == (1, 8, 2)
    # the angle prior is a straight line at the plan's spacing
    assert np.allclose(np.linalg.norm(a.priors[0, -1]), 8 * 0.25, atol=1e-4)


def test_depth_variant_needs_depth_and_the_difp_off_variant_turns_difp_off():
    with pytest.raises(ValueError, match="depth"):
        policy("stepnav-depthfield").plan(observation(depth=False))
    assert policy("stepnav-difp-off").model.difp.enabled is False
    with pytest.raises(ValueError, match="field_kind='regress'"):
        policy("stepnav-regress", field_source="depth")


def test_map_field_variant_plans_on_the_field_it_is_given():
    import dataclasses

    pol = policy("stepnav-mapfield")
    assert pol.needs_map_field and pol.map_agents and not policy("stepnav").needs_map_field
    static = policy("stepnav-mapfield-static")
    assert static.needs_map_field and not static.map_agents
    with pytest.raises(ValueError, match="PolicyObservation.field"):
        pol.plan(observation(field=False))
    grid = pol.cfg.grid
    with pytest.raises(ValueError, match="PolicyObservation.field"):
        pol.plan(dataclasses.replace(observation(), field=np.ones((5, 5), np.float32)))
    # free only in a corridor that leaves the robot to the left and then runs ahead
    centres = grid.centres()
    x, y = centres[..., 0], centres[..., 1]
    corridor = ((np.abs(x) < 0.4) & (y > -0.4) & (y < 1.6)) | ((np.abs(y - 1.2) < 0.4) & (x > -0.4))
    field = corridor.astype(np.float32)
    ob = dataclasses.replace(observation(), goal_position=np.array([3.0, 1.2]), field=field)
    plan = pol.plan(ob)
    assert np.array_equal(plan.field, field)  # planned on the given field, not the learned one
    # the chosen prior goes left before it goes ahead: every waypoint lies in the corridor
    assert (grid.sample(field, plan.chosen_prior) > 0.5).all()
    assert plan.chosen_prior[1, 1] > 0.3 and plan.chosen_prior[-1, 0] > 1.0
    with pytest.raises(ValueError, match="other than 'learned'"):
        policy("stepnav-regress", field_source="map")


def _losses_on_one_batch(name, batch, steps=6):
    torch.manual_seed(0)
    spec = methods.get(name)
    model = spec.build_model(tiny_config(name), Normalisation.fit(batch["waypoints"].numpy()))
    model.train()
    opt = torch.optim.Adam(model.parameters(), lr=3e-3)
    out = []
    for _ in range(steps):
        loss = model.loss(batch, torch.Generator().manual_seed(0))["loss"]  # same draws each step
        opt.zero_grad()
        loss.backward()
        opt.step()
        out.append(float(loss.detach()))
    return out


@pytest.fixture(scope="module")
def data(tmp_path_factory):
    root = tmp_path_factory.mktemp("data")
    write_dataset(root, n_traj=4, frames=16, test_names=1)
    return root


@pytest.fixture(scope="module")
def one_batch(data):
    from torch.utils.data import DataLoader

    from stepnav.training.data import TrajectoryDataset
    from stepnav.training.train import data_config_for

    ds = TrajectoryDataset(data, "train", data_config_for(tiny_config("stepnav")), max_samples=8)
    return next(iter(DataLoader(ds, batch_size=8)))


TRAINABLE = [n for n in NAMES if methods.get(n).trainable]


@pytest.mark.parametrize("name", TRAINABLE)
def test_the_loss_falls_on_a_fixed_batch(name, one_batch):
    losses = _losses_on_one_batch(name, one_batch)
    assert np.isfinite(losses).all() and losses[-1] < losses[0], losses


@pytest.fixture(scope="module")
def checkpoints(data, tmp_path_factory):
    out = tmp_path_factory.mktemp("ck")
    cfg = TrainConfig(epochs=1, batch_size=16, threads=2, max_samples=16)
    paths = {}
    for name in methods.shipped():
        paths[name] = out / f"{name}-sim.pt"
        summary = train(name, data, paths[name], cfg, model_config=tiny_config(name),
                        progress=False, log=lambda *_: None)
        assert np.isfinite(summary["history"][-1]["train_loss"])
    return paths


def test_every_shipped_method_trains_through_the_one_training_function(checkpoints):
    assert set(checkpoints) == set(methods.shipped())
    assert {"stepnav", "vint", "nomad", "navibridger", "flownav", "stepnav-regress",
            "stepnav-ddim"} <= set(checkpoints)
    for name, path in checkpoints.items():
        ck = torch.load(path, weights_only=True)
        assert ck["method"] == name and ck["epoch"] == 1


def test_inference_variants_run_from_their_base_checkpoint(checkpoints, data):
    ob = observation()
    for name in NAMES:
        spec = methods.get(name)
        assert methods.checkpoint_path(name).name == f"{spec.base}-sim.pt"
        path = checkpoints[spec.base]
        a = methods.load_policy(name, path, device="cpu", seed=2).plan(ob, steps=2)
        b = methods.load_policy(name, path, device="cpu", seed=2).plan(ob, steps=2)
        assert a.waypoints.shape == (8, 2) and np.array_equal(a.waypoints, b.waypoints)
    assert methods.get("stepnav-peaks").base == "stepnav"
    gauss = methods.load_policy("stepnav-gaussian", checkpoints["stepnav"], device="cpu")
    assert gauss.prior_kind == "gaussian"
    with pytest.raises(ValueError, match="runs from a checkpoint of 'stepnav'"):
        methods.load_policy("stepnav-peaks", checkpoints["nomad"], device="cpu")
    with pytest.raises(ValueError, match="train 'stepnav' instead"):
        train("stepnav-peaks", data, data / "x.pt", TrainConfig(epochs=1), progress=False,
              log=lambda *_: None)


def test_the_harness_loader_applies_the_variant_switches(checkpoints, tmp_path):
    from stepnav.methods import checkpoint_path, load_policy

    (tmp_path / "stepnav-sim.pt").write_bytes(checkpoints["stepnav"].read_bytes())
    assert checkpoint_path("stepnav-peaks", tmp_path) == tmp_path / "stepnav-sim.pt"
    load = lambda name: load_policy(name, checkpoints=tmp_path, device="cpu")  # noqa: E731
    assert load("stepnav-gaussian").prior_kind == "gaussian"
    assert load("stepnav-difp-off").model.difp.enabled is False
    assert load("stepnav-depthfield").field_source == "depth"
    with pytest.raises(ValueError, match="a method name, a checkpoint file, or both"):
        load_policy()
    with pytest.raises(FileNotFoundError, match="stepnav train --method stepnav"):
        load_policy("stepnav-peaks", checkpoints=tmp_path / "none")
