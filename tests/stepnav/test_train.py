"""End to end: train a tiny StepNav, resume, reload, and plan identically; the policy API."""

import dataclasses

import numpy as np
import pytest
import torch

from stepnav import methods
from stepnav.nets.cfm import CFMConfig
from stepnav.nets.encoders import EncoderConfig
from stepnav.nets.model import StepNavConfig, StepNavModel
from stepnav.plan import PolicyObservation
from stepnav.policy import StepNavPolicy
from stepnav.methods import load_policy
from stepnav.training.train import TrainConfig, train

from fixture_data import write_dataset

TINY = StepNavConfig(encoder=EncoderConfig(dim=16, image_size=32, channels=(8, 16, 16, 16)),
                     cond_dim=32, cfm=CFMConfig(width=16, time_dim=16))


def _obs(rng, goal=(3.0, 0.5), t=4, image=True):
    ctx = rng.integers(0, 255, (t, 120, 160, 3), dtype=np.uint8)
    gi = rng.integers(0, 255, (120, 160, 3), dtype=np.uint8) if image else None
    return PolicyObservation(ctx, goal_image=gi, goal_position=None if goal is None else np.array(goal),
                             speed=0.4)


@pytest.fixture(scope="module")
def trained(tmp_path_factory):
    root = tmp_path_factory.mktemp("data")
    write_dataset(root, n_traj=8, frames=40, test_names=2)
    out = root / "ck.pt"
    cfg = TrainConfig(epochs=3, batch_size=32, lr=3e-3, threads=2)
    logs = []
    summary = train("stepnav", root, out, cfg, model_config=TINY, progress=False, log=logs.append)
    return root, out, cfg, summary, logs


def test_training_lowers_the_loss_and_records_what_it_needs(trained):
    root, out, cfg, summary, logs = trained
    h = summary["history"]
    assert summary["train_samples"] == 6 * (40 - 8) and len(h) == 3  # 2 m ahead of each sample
    assert h[-1]["train_loss"] < h[0]["train_loss"] and h[-1]["val_loss"] < h[0]["val_loss"]
    ck = torch.load(out, weights_only=True)
    assert ck["method"] == "stepnav" and ck["epoch"] == 3 and len(ck["git_commit"]) >= 7
    assert ck["data_fingerprint"] and ck["normalisation"]["scale"][0] > 0.5
    assert ck["threads"] == 2 and any("6 trajectories" in line for line in logs)


def test_resume_continues_and_mismatches_are_refused(trained, tmp_path):
    import shutil

    root, trained_out, cfg, summary, _ = trained
    # resume a copy: the module's checkpoint stays the 3-epoch run every other test reads
    out = tmp_path / "ck.pt"
    shutil.copy(trained_out, out)
    more = train("stepnav", root, out, dataclasses.replace(cfg, epochs=4), model_config=TINY,
                 progress=False, log=lambda *_: None)
    assert len(more["history"]) == 4 and more["history"][:3] == summary["history"]
    other = dataclasses.replace(TINY, cond_dim=16)
    with pytest.raises(ValueError, match="cond_dim: stored 32, given 16"):
        train("stepnav", root, out, cfg, model_config=other, progress=False, log=lambda *_: None)
    with pytest.raises(ValueError, match="cond_dim"):
        load_policy(checkpoint=out, config=other)


def test_reloaded_policy_plans_identically(trained):
    root, out, *_ = trained
    a = load_policy(checkpoint=out, device="cpu", seed=3)  # the method the file holds
    b = load_policy("stepnav", out, device="cpu", seed=3)
    assert isinstance(a, StepNavPolicy) and a.prior_kind == b.prior_kind
    rng = np.random.default_rng(0)
    obs = [_obs(rng), _obs(rng, goal=None), _obs(rng, image=False, goal=(20.0, -3.0))]
    for ob in obs:
        pa, pb = a.plan(ob), b.plan(ob)
        assert np.array_equal(pa.waypoints, pb.waypoints) and np.array_equal(pa.field, pb.field)
        assert pa.waypoints.shape == (8, 2) and pa.priors.shape == (5, 8, 2)
        assert np.isfinite(pa.waypoints).all() and 0 <= pa.chosen < 5
        assert set(pa.timings) >= {"encoder_ms", "difp_ms", "field_ms", "prior_ms", "refine_ms"}


def test_batches_match_single_plans_and_seeds_are_deterministic():
    torch.manual_seed(0)
    model = StepNavModel(dataclasses.replace(TINY, prior_selection="sample"))
    rng = np.random.default_rng(1)
    obs = [_obs(rng) for _ in range(3)]
    p1 = StepNavPolicy(model, device="cpu", seed=5).plan_batch(obs, steps=2)
    p2 = StepNavPolicy(model, device="cpu", seed=5).plan_batch(obs, steps=2)
    single = StepNavPolicy(model, device="cpu", seed=5)
    for a, b in zip(p1, p2):
        assert np.array_equal(a.waypoints, b.waypoints) and a.chosen == b.chosen
    for ob, a in zip(obs, p1):
        s = single.plan(ob, steps=2)
        assert np.allclose(s.field, a.field, atol=1e-5)
    g = StepNavPolicy(model, device="cpu", seed=1, prior_kind="gaussian")
    assert np.array_equal(g.plan(obs[0]).waypoints,
                          StepNavPolicy(model, device="cpu", seed=1, prior_kind="gaussian").plan(obs[0]).waypoints)


def test_policy_refuses_bad_input_and_devices():
    model = StepNavModel(TINY)
    pol = StepNavPolicy(model, device="cpu")
    rng = np.random.default_rng(2)
    with pytest.raises(ValueError, match="context"):
        pol.plan(_obs(rng, t=3))
    with pytest.raises(ValueError, match="steps"):
        pol.plan(_obs(rng), steps=0)
    with pytest.raises(ValueError, match="device"):
        StepNavPolicy(model, device="tpu")
    if not torch.cuda.is_available():
        with pytest.raises(ValueError, match="CUDA"):
            StepNavPolicy(model, device="cuda:0")


def test_registry_variants_are_config_switches():
    assert {"stepnav", "stepnav-nodifp", "stepnav-gaussian", "stepnav-cfm"} <= set(methods.names())
    assert methods.get("stepnav-nodifp").default_config().difp is False
    assert methods.get("stepnav-cfm").default_config().cfm.rho == 0.0
    with pytest.raises(ValueError, match="method must be one of"):
        methods.get("nonsense")


def test_shipping_drops_the_optimiser_and_writes_a_model_card(trained, tmp_path):
    from stepnav.checkpoint import load, ship

    _, out, _, summary, _ = trained
    epochs = load(out)["epoch"]
    assert epochs == len(summary["history"]) == 3  # no other test changes the module's run
    info = ship(out, tmp_path / "stepnav-sim.pt", notes="\n## Offline figures\n\nnone yet\n")
    shipped = load(tmp_path / "stepnav-sim.pt")
    assert "optimizer" not in shipped and shipped["epoch"] == epochs
    assert info["bytes"] < out.stat().st_size  # the optimiser's moments are gone
    card = (tmp_path / "stepnav-sim.md").read_text()
    assert "`stepnav`" in card and "## Offline figures" in card
    assert card.count(f"\n| {epochs} |") == 1  # one row per epoch, the last one included
    rng = np.random.default_rng(0)
    obs = _obs(rng)
    a = methods.load_policy("stepnav", tmp_path / "stepnav-sim.pt", device="cpu", seed=1).plan(obs)
    b = load_policy(checkpoint=out, device="cpu", seed=1).plan(obs)
    np.testing.assert_array_equal(a.waypoints, b.waypoints)


def test_fine_tuning_starts_from_the_initial_weights(trained, tmp_path):
    root, out, cfg, summary, _ = trained
    tuned = tmp_path / "tuned.pt"
    # A vanishing learning rate: one epoch leaves the initial weights as they were (batch
    # norm's running statistics move all the same).
    train("stepnav", root, tuned, TrainConfig(epochs=1, batch_size=32, lr=1e-12, threads=2,
                                              init=str(out)),
          model_config=TINY, progress=False, log=lambda *_: None)
    a, b = (torch.load(p, weights_only=True) for p in (out, tuned))
    assert a["normalisation"] == b["normalisation"] and b["epoch"] == 1
    weights = [k for k in a["model"] if not k.endswith(("running_mean", "running_var",
                                                          "num_batches_tracked"))]
    assert len(weights) > 20
    for k in weights:
        torch.testing.assert_close(b["model"][k], a["model"][k], rtol=0, atol=1e-8)
    assert b["lineage"][-1]["checkpoint"] == str(out)
    assert b["lineage"][-1]["history"] == a["history"]
    from stepnav.checkpoint import ship

    ship(tuned, tmp_path / "shipped.pt")
    card = (tmp_path / "shipped.md").read_text()
    assert f"{a['history'][0]['val_loss']:.4f}" in card and "then this run" in card
    fresh = train("stepnav", root, tmp_path / "fresh.pt", TrainConfig(epochs=1, batch_size=32,
                                                                       lr=1e-12, threads=2),
                  model_config=TINY, progress=False, log=lambda *_: None)
    assert fresh["history"][0]["val_loss"] > 1.2 * summary["history"][-1]["val_loss"]
    with pytest.raises(ValueError, match="cond_dim"):
        train("stepnav", root, tmp_path / "x.pt", TrainConfig(epochs=1, init=str(out)),
              model_config=dataclasses.replace(TINY, cond_dim=16), progress=False,
              log=lambda *_: None)
    with pytest.raises(ValueError, match="lr_schedule"):
        TrainConfig(lr_schedule="step")


def test_a_frozen_encoder_stays_as_loaded_and_its_cached_features_are_its_own(trained, tmp_path):
    """--freeze-encoder: the encoder (weights and batch-norm statistics) leaves training as it
    came, every other part learns, and the loader's features are the encoder's in eval mode."""
    from stepnav.training.data import TrajectoryDataset
    from stepnav.training.train import _frozen_encode, data_config_for

    root, out, *_ = trained
    frozen = tmp_path / "frozen.pt"
    logs = []
    run = train("stepnav", root, frozen, TrainConfig(epochs=1, batch_size=32, lr=3e-3, threads=2,
                                                     init=str(out), freeze_encoder=True),
                model_config=TINY, progress=False, log=logs.append)
    a, b = (torch.load(p, weights_only=True) for p in (out, frozen))
    enc = [k for k in a["model"] if k.startswith("encoder.")]
    heads = [k for k in a["model"] if k.startswith(("fuse.", "velocity.", "field."))
             and a["model"][k].is_floating_point()]
    assert len(enc) > 10 and len(heads) > 10
    assert all(torch.equal(a["model"][k], b["model"][k]) for k in enc)
    assert sum(not torch.equal(a["model"][k], b["model"][k]) for k in heads) > 0.9 * len(heads)
    assert np.isfinite(run["history"][0]["val_loss"])
    assert any("frozen encoder:" in line and "not augmented" in line for line in logs)
    from stepnav.config import from_dict
    from stepnav.nets.normalisation import Normalisation

    model = StepNavModel(TINY, from_dict(Normalisation, a["normalisation"]))
    model.load_state_dict(a["model"])
    ds = TrajectoryDataset(root, "train", data_config_for(TINY), warn_labels=False)
    ds.cache_features(_frozen_encode(model.frame_encoder, torch.device("cpu")))
    s = ds[5]
    ti, t, g = ds._index[5]
    frames = torch.from_numpy(np.stack([*_context_frames(ds, 5), ds.trajs[ti]["frames"][g]]))
    model.eval()
    with torch.no_grad():
        want = model.frame_encoder(frames.movedim(-1, -3).float().div(255)[:, None])[:, 0]
    assert s["features"].shape == (5, 16) and "context" not in s
    np.testing.assert_allclose(s["features"], want.numpy(), atol=1e-5)
    with pytest.raises(ValueError, match="freeze_encoder keeps a trained encoder"):
        TrainConfig(freeze_encoder=True)
    # a field that lifts the current frame cannot train on cached features: refused first,
    # before the (here missing) data is read
    lifted = dataclasses.replace(TINY, field_lift=True)
    with pytest.raises(ValueError, match="field_readout reads the current frame itself"):
        train("stepnav", tmp_path / "no-data", tmp_path / "never.pt",
              TrainConfig(init=str(out), freeze_encoder=True), model_config=lifted)
    assert not (tmp_path / "never.pt").exists()


def _context_frames(ds, i):
    """The context frames of sample ``i``, oldest first (as the loader picks them)."""
    ti, t, _ = ds._index[i]
    idx = np.maximum(t - ds.cfg.context_spacing * np.arange(ds.cfg.context - 1, -1, -1), 0)
    return ds.trajs[ti]["frames"][idx]


def test_cosine_schedule_is_a_function_of_the_step():
    cfg = TrainConfig(lr=2e-3, lr_schedule="cosine")
    assert cfg.lr_at(0, 100) == pytest.approx(2e-3)
    assert cfg.lr_at(50, 100) == pytest.approx(1e-3)
    assert cfg.lr_at(100, 100) == pytest.approx(0.0, abs=1e-12)
    lrs = [cfg.lr_at(s, 100) for s in range(101)]
    assert all(x >= y for x, y in zip(lrs, lrs[1:]))
    assert TrainConfig(lr=2e-3).lr_at(70, 100) == 2e-3


def _weights(state: dict, prefix: str = "") -> dict:
    return {k[len(prefix):]: v for k, v in state.items() if k.startswith(prefix)
            and not k.endswith(("running_mean", "running_var", "num_batches_tracked"))}


def test_warm_start_carries_the_frame_encoder_across_methods(trained, tmp_path):
    from stepnav.checkpoint import ship
    from tiny_methods import tiny_config

    root, out, _, _, _ = trained
    source = torch.load(out, weights_only=True)
    quiet = dict(progress=False, log=lambda *_: None)
    still = TrainConfig(epochs=1, batch_size=32, lr=1e-12, threads=2, warm_start=str(out))
    # another method: the frame encoder is the source's, the rest starts afresh
    train("vint", root, tmp_path / "vint.pt", still, model_config=tiny_config("vint"), **quiet)
    vint = torch.load(tmp_path / "vint.pt", weights_only=True)
    theirs, mine = _weights(source["model"], "encoder."), _weights(vint["model"], "context_encoder.encoder.")
    assert mine.keys() == theirs.keys() and len(mine) >= 8
    for k in mine:
        torch.testing.assert_close(mine[k], theirs[k], rtol=0, atol=1e-8)
    assert vint["normalisation"] == source["normalisation"]
    assert vint["lineage"][-1]["start"] == "warm start" and vint["lineage"][-1]["method"] == "stepnav"
    ship(tmp_path / "vint.pt", tmp_path / "vint-sim.pt")
    card = (tmp_path / "vint-sim.md").read_text()
    assert "`stepnav` run " in card and "(the warm start)" in card and "then this run" in card
    # an ablation of the same model class: every tensor carries over
    ablation = dataclasses.replace(TINY, cfm=dataclasses.replace(TINY.cfm, rho=0.0, kappa=0.0))
    train("stepnav-cfm", root, tmp_path / "cfm.pt", still, model_config=ablation, **quiet)
    cfm = _weights(torch.load(tmp_path / "cfm.pt", weights_only=True)["model"])
    assert cfm.keys() == _weights(source["model"]).keys()
    for k in cfm:
        torch.testing.assert_close(cfm[k], source["model"][k], rtol=0, atol=1e-8)
    # a frame encoder of another shape cannot be carried over; init and warm start exclude
    other = dataclasses.replace(tiny_config("vint"),
                                encoder=EncoderConfig(dim=8, image_size=32, channels=(8, 8, 8, 8)))
    with pytest.raises(ValueError, match="frame encoders differ"):
        train("vint", root, tmp_path / "v2.pt", still, model_config=other, **quiet)
    with pytest.raises(ValueError, match="init and warm_start are exclusive"):
        TrainConfig(init=str(out), warm_start=str(out))


def test_half_precision_shipping_halves_the_file_and_keeps_the_plans(trained, tmp_path):
    from stepnav.checkpoint import load, ship

    _, out, _, _, _ = trained
    full = ship(out, tmp_path / "full.pt")
    half = ship(out, tmp_path / "half.pt", dtype="float16")
    assert half["bytes"] < 0.6 * full["bytes"] and load(tmp_path / "half.pt")["stored_dtype"] == "float16"
    assert "stored as float16" in (tmp_path / "half.md").read_text()
    obs = _obs(np.random.default_rng(3))
    a, b = (methods.load_policy("stepnav", tmp_path / f"{n}.pt", device="cpu", seed=1).plan(obs)
            for n in ("full", "half"))
    assert np.abs(a.waypoints - b.waypoints).max() < 0.02  # m
    with pytest.raises(ValueError, match="dtype must be one of"):
        ship(out, tmp_path / "x.pt", dtype="int8")


def test_training_priors_come_from_the_models_own_field_where_asked(trained):
    """With ``own_priors`` the velocity net trains on priors extracted from the model's own
    (detached) field, as at inference: given a field that bends left where the label runs
    straight, the chosen samples' priors bend left, the others keep the label's, and no
    gradient reaches the field through them."""
    from torch.utils.data import DataLoader

    from stepnav.planning.field_grid import FieldGrid
    from stepnav.training.data import TrajectoryDataset
    from stepnav.training.train import data_config_for

    root, out, *_ = trained
    ds = TrajectoryDataset(root, "train", data_config_for(TINY))
    batch = next(iter(DataLoader(ds, batch_size=8)))
    model = StepNavModel(TINY)
    grid = FieldGrid()
    c = grid.centres()
    left = np.full(grid.shape, 0.02, np.float32)  # ahead for 1 m, then a corridor to the left
    left[(np.abs(c[..., 1]) < 0.4) & (c[..., 0] > -0.3) & (c[..., 0] < 1.4)] = 0.98
    left[(np.abs(c[..., 0] - 1.0) < 0.4) & (c[..., 1] > 0.0)] = 0.98
    logits = torch.logit(torch.from_numpy(left)).expand(8, *grid.shape).clone().requires_grad_()
    batch["goal_position"] = torch.tensor([[1.0, 3.0]]).expand(8, 2).clone()
    gen = torch.Generator().manual_seed(0)
    prior, weights = model.own_priors(logits, batch, 1.0, gen)
    assert not prior.requires_grad and torch.allclose(weights.sum(1), torch.ones(8))
    best = prior[torch.arange(8), weights.argmax(1)]
    assert (best[:, -1, 1] > 0.5).all() and (best[:, -1, 0] < 1.5).all()
    assert not (batch["prior"][:, :, -1, 1] > 0.5).all()  # the labels' priors differ
    kept, _ = model.own_priors(logits, batch, 0.0, gen)
    assert torch.equal(kept, batch["prior"])
    half, _ = model.own_priors(logits, batch, 0.5, torch.Generator().manual_seed(1))
    changed = (half != batch["prior"]).flatten(1).any(1)
    assert 0 < int(changed.sum()) < 8
    # and the loss draws its tau_0 from what own_priors returns
    model.eval()  # no goal dropout, batch norm fixed: only the priors differ
    model.own_prior_share = 1.0
    seen = []

    def shifted(by):
        def own(logits, batch, share, generator):
            seen.append(share)
            return batch["prior"] + by, batch["prior_weights"]
        return own

    fm = []
    for by in (0.0, 0.5):
        model.own_priors = shifted(by)
        fm.append(model.loss(batch, torch.Generator().manual_seed(2))["fm"])
    assert seen == [1.0, 1.0] and not torch.isclose(fm[0], fm[1])
    with pytest.raises(ValueError, match="own_priors"):
        TrainConfig(own_priors=1.5)


def test_a_checkpoint_from_before_a_new_config_field_still_fine_tunes(trained, tmp_path):
    """A field added since a checkpoint was trained, with a default that keeps the behaviour it
    was trained with, is no config difference: the shipped models fine-tune after
    PriorConfig.selection was added. A field that does differ is still refused."""
    from stepnav.checkpoint import load, save

    root, out, *_ = trained
    old = load(out)
    for key in ("selection", "mode_separation", "mode_temperature"):
        old["config"]["prior"].pop(key)
    old.pop("format")
    before = tmp_path / "before.pt"
    save(before, old)
    cfg = TrainConfig(epochs=1, batch_size=32, lr=1e-12, threads=2, init=str(before))
    train("stepnav", root, tmp_path / "tuned.pt", cfg, model_config=TINY, progress=False,
          log=lambda *_: None)
    other = dataclasses.replace(TINY, prior=dataclasses.replace(TINY.prior, selection="horizon"))
    with pytest.raises(ValueError, match="prior.selection"):
        train("stepnav", root, tmp_path / "other.pt", cfg, model_config=other, progress=False,
              log=lambda *_: None)



_KILLABLE_RUN = """
import sys, time
sys.path[:0] = {paths!r}
from stepnav import checkpoint
from stepnav.training.train import TrainConfig, train
from test_train import TINY
save = checkpoint.save
def slow_save(path, payload):  # a window to be killed in after each checkpoint
    save(path, payload)
    time.sleep(0.3)
checkpoint.save = slow_save
train("stepnav", {root!r}, {out!r}, TrainConfig(epochs=2, batch_size=32, lr=3e-3, threads=1,
      checkpoint_s=0.0), model_config=TINY, progress=False, log=lambda *_: None)
"""


def test_a_run_killed_inside_an_epoch_resumes_to_the_weights_of_an_unbroken_run(trained, tmp_path):
    """SIGKILL a training process two steps into its second epoch; the resumed run loads none of
    the batches it had taken and ends on the very weights and losses of a run never stopped.
    The half-way checkpoint cannot be shipped nor fine-tuned from."""
    import os
    import signal
    import subprocess
    import sys
    import time
    from pathlib import Path

    from stepnav import checkpoint

    root = trained[0]
    cfg = TrainConfig(epochs=2, batch_size=32, lr=3e-3, threads=1, checkpoint_s=0.0)
    whole = train("stepnav", root, tmp_path / "whole.pt", cfg, model_config=TINY, progress=False,
                  log=lambda *_: None)
    out = tmp_path / "killed.pt"
    here = str(Path(__file__).parent)
    # test_train's folder, tests/ (its fixture_data) and the repository
    script = _KILLABLE_RUN.format(paths=[here, str(Path(here).parent), str(Path(here).parents[1])],
                                  root=str(root), out=str(out))
    child = subprocess.Popen([sys.executable, "-c", script], env=os.environ | {
        "OMP_NUM_THREADS": "1"})
    deadline, seen = time.monotonic() + 120, None
    while time.monotonic() < deadline and child.poll() is None:
        if out.exists():
            seen = torch.load(out, weights_only=True)
            if seen["epoch"] == 1 and seen.get("epoch_step") == 2:
                child.send_signal(signal.SIGKILL)
                break
        time.sleep(0.02)
    assert child.wait(30) == -signal.SIGKILL, "the run ended before it could be killed"
    ck = torch.load(out, weights_only=True)
    assert ck["epoch"] == 1 and ck["epoch_step"] in (2, 3) and len(ck["epoch_losses"]) == \
        ck["epoch_step"] and [h["train_loss"] for h in ck["history"]] == \
        [whole["history"][0]["train_loss"]]
    with pytest.raises(ValueError, match=r"stopped [23] steps into epoch 2: resume its training"):
        checkpoint.ship(out, tmp_path / "shipped.pt")
    with pytest.raises(ValueError, match="steps into epoch 2"):
        train("stepnav", root, tmp_path / "tuned.pt", dataclasses.replace(cfg, init=str(out)),
              model_config=TINY, progress=False, log=lambda *_: None)
    logs = []
    resumed = train("stepnav", root, out, cfg, model_config=TINY, progress=False, log=logs.append)
    assert any(f"and {ck['epoch_step']} steps of epoch 2" in line for line in logs)
    key = ("epoch", "train_loss", "val_loss")
    assert [[h[k] for k in key] for h in resumed["history"]] == \
        [[h[k] for k in key] for h in whole["history"]]
    a, b = torch.load(out, weights_only=True), torch.load(tmp_path / "whole.pt", weights_only=True)
    assert "epoch_step" not in a and a["epoch"] == 2
    assert all(torch.equal(a["model"][k], b["model"][k]) for k in b["model"])
    with pytest.raises(ValueError, match=r"checkpoint_s \(--checkpoint-every\) must be seconds"):
        TrainConfig(checkpoint_s=-1.0)
