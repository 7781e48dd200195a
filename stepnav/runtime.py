"""Where a policy's networks run: PyTorch (``torch``) or onnxruntime (``onnx``).

``onnx`` exports the model's graphs as ``stepnav export`` does (``stepnav.export.graphs``:
the per-frame encoder, the context network with the field, the velocity net), loads them into
onnxruntime sessions on the CPU, one intra-op thread per torch thread, and deletes the files;
everything between the graphs (the frame cache, the structured prior, the Euler steps, the
relaxation) is the policy's own code either way. It is what the robot's TensorRT engines
would run, measured here on the CPU. Models the exported graphs do not cover (a clip encoder,
the regression head, DDIM refinement) are refused by name.
"""

from __future__ import annotations

import tempfile
from pathlib import Path

import numpy as np
import torch

RUNTIMES = ("torch", "onnx")


def check_runtime(runtime: str, names=()) -> str:
    """``runtime``, or ValueError unless it is one and every learned method of ``names``
    (registered names; "expert" plans on the map) can run on it."""
    if runtime not in RUNTIMES:
        raise ValueError(f"runtime must be one of {RUNTIMES}, got {runtime!r}")
    if runtime != "torch":
        from stepnav import methods
        from stepnav.policy import StepNavPolicy

        other = [m for m in names if m != "expert"
                 and methods.get(m).build_policy is not StepNavPolicy]
        if other:
            raise ValueError(f"runtime {runtime!r} runs StepNav's networks; "
                             f"{', '.join(other)} run on 'torch' only")
    return runtime


class OnnxNetworks:
    """A StepNav model's encoder, context and velocity graphs in onnxruntime."""

    def __init__(self, model, threads: int | None = None):
        cfg = model.cfg
        if getattr(model.encoder, "clip", 1) != 1:
            raise ValueError("runtime 'onnx' exports a per-frame encoder; this model's encoder "
                             "sees clips of frames (V-JEPA 2): use runtime 'torch'")
        if cfg.field_kind != "learned" or cfg.refinement != "cfm":
            raise ValueError("runtime 'onnx' covers the learned field and Reg-CFM refinement; "
                             f"this model has field_kind {cfg.field_kind!r} and refinement "
                             f"{cfg.refinement!r}: use runtime 'torch'")
        import onnxruntime as ort

        from stepnav.export import _onnx, graphs

        opts = ort.SessionOptions()
        opts.intra_op_num_threads = int(threads or torch.get_num_threads())
        opts.inter_op_num_threads = 1
        opts.log_severity_level = 3
        self.sessions = {}
        fast = torch.backends.mha.get_fastpath_enabled()
        torch.backends.mha.set_fastpath_enabled(False)
        try:
            with tempfile.TemporaryDirectory(prefix="stepnav-onnx-") as folder, torch.no_grad():
                for name, (module, example, inputs, outputs) in graphs(model).items():
                    path = Path(folder) / f"{name}.onnx"
                    _onnx(module.eval(), example, inputs, outputs, path)
                    self.sessions[name] = ort.InferenceSession(
                        str(path), opts, providers=["CPUExecutionProvider"])
        finally:
            torch.backends.mha.set_fastpath_enabled(fast)
        self.encoder = _Encoder(self.sessions["encoder"], model.encoder.dim)

    def context(self, feats: torch.Tensor, batch: dict) -> tuple[torch.Tensor, np.ndarray]:
        """(cond (B, C) tensor, field (B, H, W) float32 in [0, 1]), one sample at a time (the
        graphs are exported at batch 1)."""
        conds, fields = [], []

        def f(x, j):
            return x[j:j + 1].float().cpu().numpy()

        for j in range(feats.shape[0]):
            cond, field = self.sessions["context"].run(None, {
                "features": f(feats, j), "has_image": f(batch["has_image"], j),
                "has_position": f(batch["has_position"], j),
                "goal_position": f(batch["goal_position"], j), "speed": f(batch["speed"], j),
                "goal_heatmap": f(batch["goal_heatmap"], j)})
            conds.append(cond)
            fields.append(field)
        return torch.from_numpy(np.concatenate(conds)), np.concatenate(fields)

    def velocity(self, tau: torch.Tensor, t: torch.Tensor, cond: torch.Tensor) -> torch.Tensor:
        out = [self.sessions["velocity"].run(None, {
            "tau": tau[j:j + 1].float().numpy(), "t": t[j:j + 1].float().numpy(),
            "cond": cond[j:j + 1].float().numpy()})[0] for j in range(tau.shape[0])]
        return torch.from_numpy(np.concatenate(out))


class _Encoder:
    """The exported per-frame encoder behind the ``Encoder`` interface the frame cache calls:
    frames (B, T, 3, S, S) in [0, 1] -> (B, T, D)."""

    clip = 1

    def __init__(self, session, dim: int):
        self.session, self.dim = session, dim

    def __call__(self, frames: torch.Tensor, sequence: int | None = None) -> torch.Tensor:
        b, t = frames.shape[:2]
        # the graph takes the uint8 image as float 0..255 (stepnav.export.EncoderGraph)
        x = (frames.flatten(0, 1).movedim(1, -1) * 255.0).float().numpy()
        out = [self.session.run(None, {"frame": x[j:j + 1]})[0] for j in range(len(x))]
        return torch.from_numpy(np.concatenate(out)).view(b, t, self.dim)
