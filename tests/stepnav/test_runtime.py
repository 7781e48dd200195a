"""The onnxruntime runtime plans what PyTorch plans (to 1e-4 m), and refuses what it cannot run."""

import dataclasses

import numpy as np
import pytest
import torch

from stepnav import methods
from stepnav.nets.normalisation import Normalisation
from stepnav.plan import PolicyObservation
from stepnav.policy import StepNavPolicy
from tiny_methods import tiny_config


def _model(name="stepnav", **changes):
    cfg = dataclasses.replace(tiny_config(name), **changes)
    torch.manual_seed(0)
    model = methods.get(name).build_model(cfg, Normalisation((1.3, 0.6)))
    with torch.no_grad():
        for p in model.parameters():  # zero-initialised output layers would hide mistakes
            p.add_(0.05 * torch.randn_like(p))
    return model.eval()


def _observations(n=3):
    rng = np.random.default_rng(3)
    return [PolicyObservation(rng.integers(0, 255, (4, 48, 64, 3), dtype=np.uint8),
                              goal_image=None if i == 1 else rng.integers(0, 255, (48, 64, 3),
                                                                           dtype=np.uint8),
                              goal_position=None if i == 2 else np.array([2.5, 0.4 * i]),
                              speed=0.3 * i) for i in range(n)]


@pytest.mark.parametrize("reads", ["field_lift", "field_readout"])
def test_onnx_plans_as_torch_plans(reads):
    """The recipe's model (DIFP before the per-frame MLP), with the field's ground lift or its
    readout of the current frame (the context graph's one more input), in both runtimes."""
    torch_policy = StepNavPolicy(_model(frame_mlp=True, **{reads: True}), device="cpu")
    onnx_policy = StepNavPolicy(_model(frame_mlp=True, **{reads: True}), device="cpu",
                                runtime="onnx")
    obs = _observations()
    for steps in (1, 5):
        for a, b in zip(torch_policy.plan_batch(obs, steps), onnx_policy.plan_batch(obs, steps)):
            np.testing.assert_allclose(b.field, a.field, atol=1e-5)
            np.testing.assert_allclose(b.priors, a.priors, atol=1e-4)
            np.testing.assert_allclose(b.waypoints, a.waypoints, atol=1e-4)
            assert a.chosen == b.chosen and np.abs(a.waypoints).max() > 0.1
    # one plan at a time, through the frame cache, is the same plan again
    single = onnx_policy.plan(obs[0], steps=5)
    np.testing.assert_allclose(single.waypoints, torch_policy.plan(obs[0], steps=5).waypoints,
                               atol=1e-4)
    assert onnx_policy.frames.hits > 0
    assert sorted(onnx_policy.onnx.step.flows.sessions) == [1, 5]  # one graph per N, as asked


def test_a_flow_runs_its_euler_loop_as_one_graph_with_the_step_networks_numbers():
    from stepnav.nets.cfm import integrate
    from stepnav.runtime import OnnxNetworks, _Step

    networks = OnnxNetworks(_model(frame_mlp=True))
    one_by_one = _Step(networks.step.session)  # the step network alone: integrate loops in Python
    assert not hasattr(one_by_one, "integrate") and hasattr(networks.step, "integrate")
    tau0, cond = torch.randn(3, 8, 2), torch.randn(3, networks.step.flows.cond_dim)
    for steps in (1, 3):
        np.testing.assert_allclose(integrate(networks.step, tau0, cond, steps).numpy(),
                                   integrate(one_by_one, tau0, cond, steps).numpy(), atol=1e-5)


@pytest.mark.parametrize("name", ["flownav", "nomad"])
def test_a_baselines_onnx_sampler_plans_as_its_torch_sampler(name):
    """The sampler's loop and noise are the policy's own; the encoder, context and step
    network run in onnxruntime: the same seed gives the same plans."""
    from stepnav.baselines.policy import BaselinePolicy

    torch_policy = BaselinePolicy(_model(name), device="cpu", seed=4)
    onnx_policy = BaselinePolicy(_model(name), device="cpu", seed=4, runtime="onnx")
    obs = _observations()
    for steps in (2, 5):
        for a, b in zip(torch_policy.plan_batch(obs, steps), onnx_policy.plan_batch(obs, steps)):
            np.testing.assert_allclose(b.waypoints, a.waypoints, atol=1e-4)
            assert np.abs(a.waypoints).max() > 0.05
    if name == "flownav":  # a flow: its Euler loop ran as one graph per N
        assert sorted(onnx_policy.onnx.step.flows.sessions) == [2, 5]


def test_runtimes_it_cannot_run_are_refused_by_name():
    with pytest.raises(ValueError, match="runtime must be one of"):
        StepNavPolicy(_model(), device="cpu", runtime="tensorrt")
    with pytest.raises(ValueError, match="refinement 'ddim'"):
        StepNavPolicy(_model("stepnav-ddim"), device="cpu", runtime="onnx")
    with pytest.raises(ValueError, match="field_kind 'regress'"):
        StepNavPolicy(_model("stepnav-regress"), device="cpu", runtime="onnx")
    from stepnav.baselines.policy import BaselinePolicy
    from stepnav.methods import check_runtime

    for name in ("vint", "navibridger"):
        with pytest.raises(ValueError, match="outside the exported graphs"):
            BaselinePolicy(_model(name), device="cpu", runtime="onnx")
    with pytest.raises(ValueError, match="navibridger run on 'torch' only"):
        check_runtime("onnx", ["stepnav-depthsafe", "flownav", "expert", "navibridger"])
    assert check_runtime("onnx", ["stepnav-nodifp", "nomad-smoothed"]) == "onnx"
