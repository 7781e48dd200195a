"""Export a checkpoint's networks for the robot: ONNX (for TensorRT on the Orin) or TorchScript.

The graphs are split where the policy's own seams are, batch 1 and static shapes:

* ``encoder``: one camera frame ``frame`` (1, S, S, 3) RGB as float32 in 0..255 (the uint8
  image cast; float because not every TensorRT takes 8-bit inputs) -> ``feature`` (1, D). Run
  it once per frame as the frame arrives and keep the last T features (what ``FrameEncoder``'s
  cache does in PyTorch); the goal image is encoded once per goal.
* ``context``: ``features`` (1, T+1, D) (the T context frames oldest first, then the goal
  image; a missing goal image is a black frame), ``has_image``, ``has_position`` (1,) as 0/1
  floats, ``goal_position`` (1, 2) m in the robot frame, ``speed`` (1,) m/s and, for StepNav,
  ``goal_heatmap`` (1, H, W) (``FieldGrid.heatmap``, zeros without a goal position) ->
  ``cond`` (1, C) and, for StepNav, ``field`` (1, H, W) in [0, 1] (or ``regressed`` (1, K, 2)
  in network units for the regression variant).
* ``velocity``: ``tau`` (1, K, 2) network units, ``t`` (1,), ``cond`` (1, C) -> ``velocity``
  (1, K, 2): StepNav's Reg-CFM velocity net, or a baseline's step network (FlowNav's velocity
  net, NoMaD's noise net, NaviBridger's denoiser); ViNT has ``head``: ``cond`` -> ``waypoints``.

Between them, on the robot in numpy: the structured prior from the field
(``stepnav.planning.prior.PriorExtractor``), the conversion of the chosen prior to network units
(``Normalisation.to_net``), the N Euler steps ``tau <- tau + v / N`` at ``t = n / N``, and the
conversion back to metres. ``manifest.json`` beside the graphs holds all of that: method,
config, normalisation, and each graph's inputs and outputs with their shapes.
"""

from __future__ import annotations

import json
import logging
import warnings
from pathlib import Path

import torch
from torch import nn

FORMATS = ("onnx", "torchscript")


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

    def forward(self, features, has_image, has_position, goal_position, speed, goal_heatmap):
        batch = {"has_image": has_image, "has_position": has_position,
                 "goal_position": goal_position, "speed": speed, "goal_heatmap": goal_heatmap}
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


def _step_network(model) -> nn.Module | None:
    for name in ("velocity", "noise", "denoiser"):
        if isinstance(getattr(model, name, None), nn.Module):
            return getattr(model, name)
    return None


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
        out["context"] = (StepNavContextGraph(model), ctx + (heat,), names + ["goal_heatmap"],
                          ["cond", second])
        cond_dim = cfg.cond_dim
    else:
        out["context"] = (BaselineContextGraph(model), ctx, names, ["cond"])
        cond_dim = cfg.cond_dim
    net = _step_network(model)
    cond = torch.randn(1, cond_dim)
    if net is not None:
        out["velocity"] = (net, (torch.randn(1, k, 2), torch.tensor([0.4]), cond),
                           ["tau", "t", "cond"], ["velocity"])
    else:
        out["head"] = (HeadGraph(model), (cond,), ["cond"], ["waypoints"])
    return out


def load_model(checkpoint: Path | str):
    """The network of a checkpoint, in eval mode, with its method name."""
    from stepnav import checkpoint as ckpt
    from stepnav import methods
    from stepnav.config import from_dict
    from stepnav.nets.normalisation import Normalisation

    ck = ckpt.load(checkpoint)
    spec = methods.get(ck["method"])
    model = spec.build_model(from_dict(spec.config_cls, ck["config"]),
                             from_dict(Normalisation, ck["normalisation"]))
    model.load_state_dict(ck["model"])
    return model.eval(), ck


def export(checkpoint: Path | str, fmt: str, out: Path | str) -> dict:
    """Write the graphs of ``checkpoint`` into the folder ``out``; returns the manifest."""
    if fmt not in FORMATS:
        raise ValueError(f"format must be one of {FORMATS}, got {fmt!r}")
    if not Path(checkpoint).is_file():
        raise FileNotFoundError(f"checkpoint {str(checkpoint)!r} does not exist")
    model, ck = load_model(checkpoint)
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    manifest = {"method": ck["method"], "format": fmt, "config": ck["config"],
                "normalisation": ck["normalisation"], "graphs": {}}
    fast = torch.backends.mha.get_fastpath_enabled()
    torch.backends.mha.set_fastpath_enabled(False)  # the fused attention kernel does not export
    try:
        with torch.no_grad():
            for name, (module, example, inputs, outputs) in graphs(model).items():
                module = module.eval()
                path = out / f"{name}.{'onnx' if fmt == 'onnx' else 'pt'}"
                tmp = path.with_name(path.name + ".tmp")
                if fmt == "onnx":
                    _onnx(module, example, inputs, outputs, tmp)
                else:
                    torch.jit.save(torch.jit.trace(module, example, check_trace=False), str(tmp))
                tmp.replace(path)
                results = module(*example)
                results = results if isinstance(results, tuple) else (results,)
                manifest["graphs"][name] = {
                    "file": path.name,
                    "inputs": {n: [list(x.shape), str(x.dtype).replace("torch.", "")]
                               for n, x in zip(inputs, example)},
                    "outputs": {n: list(r.shape) for n, r in zip(outputs, results)}}
    finally:
        torch.backends.mha.set_fastpath_enabled(fast)
    (out / "manifest.json").write_text(json.dumps(manifest, indent=1))
    return manifest


def _onnx(module, example, inputs, outputs, path: Path) -> None:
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
