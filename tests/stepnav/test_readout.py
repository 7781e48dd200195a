"""The field's readout of the current frame's encoder map: it reads the current frame alone,
shares the encoder's weights, starts where the model was, and is refused where it cannot act."""

import dataclasses

import numpy as np
import pytest
import torch

from stepnav.nets.model import StepNavConfig
from stepnav.policy import StepNavPolicy
from test_runtime import _model, _observations


def test_the_readout_moves_the_field_with_the_current_frame_alone():
    model = _model(frame_mlp=True, field_readout=True)  # every weight perturbed, the head's too
    obs = _observations()
    policy = StepNavPolicy(model, device="cpu")
    plain = np.stack([p.field for p in policy.plan_batch(obs, 2)])
    with torch.no_grad():
        correction = model.ground(model.encoder.feature_map(torch.rand(2, 3, 32, 32)))
    assert correction.shape == (2,) + model.cfg.grid.shape
    # another current frame, the same earlier ones: the readout moves the field...
    other = [dataclasses.replace(o, context=np.concatenate([o.context[:-1], o.context[:1]]))
             for o in obs]
    moved = np.stack([p.field for p in policy.plan_batch(other, 2)])
    assert (np.abs(moved - plain).max(axis=0) > 1e-4).mean() > 0.2
    # ...and without it the field reads the current frame only through the fused vector
    model.ground = None
    cut = np.stack([p.field for p in StepNavPolicy(model, device="cpu").plan_batch(obs, 2)])
    assert np.abs(cut - plain).max() > 1e-3


def test_the_readout_shares_the_encoders_weights_and_starts_at_zero():
    plain = _model(frame_mlp=True)
    read = _model(frame_mlp=True, field_readout=True)
    missing = read.load_state_dict(plain.state_dict(), strict=False)
    assert missing.unexpected_keys == [] and all(k.startswith("ground.") for k in missing.missing_keys)
    assert not any(k.startswith("ground.") and ".body." in k for k in read.state_dict())
    with torch.no_grad():  # its last layer starts at zero: the warm-started field is unchanged
        read.ground.head[-1].weight.zero_()
        read.ground.head[-1].bias.zero_()
    obs = _observations()
    for x, y in zip(StepNavPolicy(plain, device="cpu").plan_batch(obs, 2),
                    StepNavPolicy(read, device="cpu").plan_batch(obs, 2)):
        np.testing.assert_array_equal(x.field, y.field)
        np.testing.assert_array_equal(x.waypoints, y.waypoints)


def test_a_trained_step_reaches_the_encoder_through_the_readout():
    model = _model(frame_mlp=True, field_readout=True).train()
    model.ground.head[-1].weight.data.normal_()  # a live path from the loss to the map
    x = torch.rand(2, 3, 32, 32)
    model.ground(model.encoder.feature_map(x)).sum().backward()
    assert model.encoder.body[0].weight.grad.abs().sum() > 0


def test_the_readout_is_refused_where_it_cannot_act():
    with pytest.raises(ValueError, match="choose one"):
        StepNavConfig(field_lift=True, field_readout=True)
    with pytest.raises(ValueError, match="field_readout reads the CNN encoder's map"):
        StepNavConfig(field_readout=True, encoder=dataclasses.replace(StepNavConfig().encoder,
                                                                      kind="vjepa2"))
    with pytest.raises(ValueError, match="field_readout corrects a learned field"):
        _model(field_readout=True, field_kind="regress")
    with pytest.raises(ValueError, match="field_readout reads the current frame"):
        _model(frame_mlp=True, field_readout=True).features({"features": torch.zeros(2, 5, 16)})
    assert StepNavConfig(field_readout=True).reads_current_frame
    assert not StepNavConfig().reads_current_frame
