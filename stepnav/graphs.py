"""The networks of a policy as export graphs, batch 1 and static shapes, split where the
policy's own seams are (``stepnav.export`` documents each graph's inputs and outputs): written
to files by ``stepnav export``, run in onnxruntime by ``stepnav.runtime``."""

from __future__ import annotations

import logging
import warnings
from pathlib import Path

import torch
from torch import nn


class EncoderGraph(nn.Module):
    def __init__(self, encoder: nn.Module):
        super().__init__()
        self.encoder = encoder

    def forward(self, frame):  # the same scaling as stepnav.nets.images.to_tensor
        x = frame.permute(0, 3, 1, 2).div(255.0)
        return self.encoder(x[:, None])[:, 0]


class StepNavContextGraph(nn.Module):
    def __init__(self, model):
        super().__init__()
        self.model = model

    def forward(self, features, has_image, has_position, goal_position, speed, goal_heatmap,
                current_frame=None):
        batch = {"has_image": has_image, "has_position": has_position,
                 "goal_position": goal_position, "speed": speed, "goal_heatmap": goal_heatmap}
        if current_frame is not None:  # the field's ground lift: the frame as the encoder's
            batch["current_frame"] = current_frame.permute(0, 3, 1, 2).div(255.0)
        cond, _ = self.model.condition(features, batch)
        if self.model.cfg.field_kind == "learned":
            return cond, torch.sigmoid(self.model.field_logits(cond, batch))
        return cond, self.model.regressed(cond)


class BaselineContextGraph(nn.Module):
    def __init__(self, model):
        super().__init__()
        self.model = model

    def forward(self, features, has_image, has_position, goal_position, speed):
        batch = {"has_image": has_image > 0.5, "has_position": has_position > 0.5,
                 "goal_position": goal_position, "speed": speed}
        return self.model.condition(batch, features)


class HeadGraph(nn.Module):
    def __init__(self, model):
        super().__init__()
        self.model = model

    def forward(self, cond):
        return self.model.sample({}, None, cond=cond)["waypoints"]


class FlowGraph(nn.Module):
    """``steps`` Euler steps of a velocity net in one graph (``stepnav.nets.cfm.integrate``):
    one runtime call a plan instead of one a step."""

    def __init__(self, net: nn.Module, steps: int):
        super().__init__()
        self.net, self.steps = net, steps

    def forward(self, tau0, cond):
        from stepnav.nets.cfm import integrate

        return integrate(self.net, tau0, cond, self.steps)


def flow_graph(net: nn.Module, steps: int, waypoints: int, cond_dim: int) -> tuple:
    """The ``FlowGraph`` of ``net`` at ``steps``, as ``graphs`` gives its graphs."""
    return (FlowGraph(net, steps), (torch.randn(1, waypoints, 2), torch.randn(1, cond_dim)),
            ["tau0", "cond"], ["tau"])


def step_network_name(model) -> str | None:
    """The attribute holding a sampler's step network: StepNav's and FlowNav's velocity net,
    NoMaD's noise net, NaviBridger's denoiser (None for ViNT)."""
    return next((name for name in ("velocity", "noise", "denoiser")
                 if isinstance(getattr(model, name, None), nn.Module)), None)


def step_network(model) -> nn.Module | None:
    name = step_network_name(model)
    return None if name is None else getattr(model, name)


def graphs(model) -> dict:
    """name -> (module, example inputs, input names, output names)."""
    cfg = model.cfg
    s, d, k = cfg.encoder.image_size, cfg.encoder.dim, cfg.plan.waypoints
    out = {"encoder": (EncoderGraph(model.encoder if hasattr(model, "encoder")
                                    else model.context_encoder.encoder),
                       (torch.randint(0, 256, (1, s, s, 3)).float(),),
                       ["frame"], ["feature"])}
    # distinct tensors: the exporter would take one tensor passed twice for one input
    ctx = (torch.randn(1, cfg.context + 1, d), torch.ones(1), torch.ones(1),
           torch.tensor([[3.0, 0.5]]), torch.tensor([0.3]))
    names = ["features", "has_image", "has_position", "goal_position", "speed"]
    if hasattr(model, "field_logits"):
        heat = torch.as_tensor(cfg.grid.heatmap([3.0, 0.5], cfg.goal_sigma))[None]
        second = "field" if cfg.field_kind == "learned" else "regressed"
        ctx, names = ctx + (heat,), names + ["goal_heatmap"]
        if getattr(model, "ground", None) is not None:
            ctx, names = ctx + (torch.randint(0, 256, (1, s, s, 3)).float(),), names + ["current_frame"]
        out["context"] = (StepNavContextGraph(model), ctx, names, ["cond", second])
        cond_dim = cfg.cond_dim
    else:
        out["context"] = (BaselineContextGraph(model), ctx, names, ["cond"])
        cond_dim = cfg.cond_dim
    net = step_network(model)
    cond = torch.randn(1, cond_dim)
    if net is not None:
        out["velocity"] = (net, (torch.randn(1, k, 2), torch.tensor([0.4]), cond),
                           ["tau", "t", "cond"], ["velocity"])
    else:
        out["head"] = (HeadGraph(model), (cond,), ["cond"], ["waypoints"])
    return out


def onnx_file(module, example, inputs, outputs, path: Path) -> None:
    """``module`` traced on ``example`` and written to ``path`` as an ONNX graph (opset 18)."""
    try:
        import onnx  # noqa: F401
        import onnxscript  # noqa: F401
    except ImportError as exc:
        raise ImportError("ONNX export needs the optional extra: pip install "
                          "'stepnav-stack[export]'") from exc
    logging.getLogger("torch.onnx").setLevel(logging.ERROR)  # "torchvision is not installed"
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # the exporter's deprecation chatter
        program = torch.onnx.export(module, example, dynamo=True, input_names=inputs,
                                    output_names=outputs, opset_version=18, verbose=False)
    program.save(str(path))
