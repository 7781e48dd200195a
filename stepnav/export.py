"""Export a checkpoint's networks for the robot: ONNX (for TensorRT on the Orin) or TorchScript.

The graphs are split where the policy's own seams are, batch 1 and static shapes:

* ``encoder``: one camera frame ``frame`` (1, S, S, 3) RGB as float32 in 0..255 (the uint8
  image cast; float because not every TensorRT takes 8-bit inputs) -> ``feature`` (1, D). Run
  it once per frame as the frame arrives and keep the last T features (what ``FrameEncoder``'s
  cache does in PyTorch); the goal image is encoded once per goal.
* ``context``: ``features`` (1, T+1, D) (the T context frames oldest first, then the goal
  image; a missing goal image is a black frame), ``has_image``, ``has_position`` (1,) as 0/1
  floats, ``goal_position`` (1, 2) m in the robot frame, ``speed`` (1,) m/s and, for StepNav,
  ``goal_heatmap`` (1, H, W) (``FieldGrid.heatmap``, zeros without a goal position) and, for
  a model whose field lifts the current frame (``field_lift``), ``current_frame`` (1, S, S, 3)
  as the encoder's ``frame`` ->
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
from pathlib import Path

import torch

from stepnav.graphs import graphs, onnx_file

FORMATS = ("onnx", "torchscript")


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
                    onnx_file(module, example, inputs, outputs, tmp)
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
