"""Warm starts: a new model begins from another trained model's weights where they fit.

Every method embeds frames with the same ``stepnav.nets.encoders`` network, so the frame encoder is
always carried over: the baselines then start from the same visual features as the model they
are compared with, and what they learn on top is what differs. Between models of one class
(StepNav and its training-time ablations) every other tensor of the same name and shape is
carried over too, so an ablation changes only what its switch changes (a regularised loss
removed, a head replaced) and the rest starts trained.
"""

from __future__ import annotations

from torch import nn


def frame_encoder_prefix(model: nn.Module) -> str:
    """The state-dict prefix of ``model``'s frame encoder (``model.frame_encoder``)."""
    target = getattr(model, "frame_encoder", None)
    for name, module in model.named_modules():
        if module is target and name:
            return name + "."
    raise ValueError(f"{type(model).__name__} has no frame_encoder submodule to warm-start")


def warm_start(model: nn.Module, source: nn.Module) -> dict:
    """Copy ``source``'s fitting weights into ``model`` in place.

    Returns the names copied and those left at their initialisation (``kept``)."""
    theirs = source.state_dict()
    same_class = type(model) is type(source)
    mine, src_prefix = frame_encoder_prefix(model), frame_encoder_prefix(source)
    update, kept = {}, []
    for name, tensor in model.state_dict().items():
        if name.startswith(mine):
            other = src_prefix + name[len(mine):]
        elif same_class:
            other = name
        else:
            kept.append(name)
            continue
        if other in theirs and theirs[other].shape == tensor.shape:
            update[name] = theirs[other]
        else:
            kept.append(name)
    if any(name.startswith(mine) for name in kept):  # half an encoder is no warm start
        raise ValueError("the frame encoders differ in shape: a warm start needs the source "
                         "model's EncoderConfig")
    model.load_state_dict(update, strict=False)
    return {"copied": sorted(update), "kept": kept}
