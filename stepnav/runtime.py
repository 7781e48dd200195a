"""Where a policy's networks run: PyTorch (``torch``) or onnxruntime (``onnx``).

``onnx`` exports the model's graphs as ``stepnav export`` does (``stepnav.graphs``:
the per-frame encoder, the context network (with StepNav's field), the step network: StepNav's
and FlowNav's velocity net, NoMaD's noise net), loads them into
onnxruntime sessions on the CPU, one intra-op thread per torch thread, and deletes the files;
everything between the graphs (the frame cache, the structured prior, the sampler's loop and
its noise, the relaxation) is the policy's own code either way, but for a flow's Euler loop,
which runs as one graph per number of steps. It is what the robot's
TensorRT engines would run, measured here on the CPU. Models the exported graphs do not cover
(a clip encoder, StepNav's regression head or DDIM refinement, ViNT's head, NaviBridger's
CVAE prior) are refused by name.
"""

from __future__ import annotations

import tempfile
from pathlib import Path

import numpy as np
import torch
from torch import nn

RUNTIMES = ("torch", "onnx")
# the methods (checkpoints) whose networks the exported graphs hold in full
ONNX_METHODS = ("stepnav", "stepnav-nodifp", "flownav", "nomad")


def check_runtime(runtime: str) -> str:
    if runtime not in RUNTIMES:
        raise ValueError(f"runtime must be one of {RUNTIMES}, got {runtime!r}")
    return runtime


def networks_for(runtime: str, model, device: torch.device) -> "OnnxNetworks | None":
    """The onnxruntime networks of ``model`` for ``runtime`` "onnx" (None for "torch"), after
    checking the runtime and that the policy runs on the CPU."""
    if check_runtime(runtime) == "torch":
        return None
    if device.type != "cpu":
        raise ValueError("runtime 'onnx' runs on the CPU here: use device cpu")
    return OnnxNetworks(model)


class OnnxNetworks:
    """A model's encoder, context and step graphs in onnxruntime; ``step`` is the step network
    as a module (it replaces the PyTorch one in a baseline's sampler)."""

    def __init__(self, model, threads: int | None = None):
        from stepnav.graphs import graphs, onnx_file, step_network
        from stepnav.nets.cfm import VelocityNet

        cfg = model.cfg
        encoder = model.frame_encoder
        if getattr(encoder, "clip", 1) != 1:
            raise ValueError("runtime 'onnx' exports a per-frame encoder; this model's encoder "
                             "sees clips of frames (V-JEPA 2): use runtime 'torch'")
        self.stepnav = hasattr(model, "field_logits")
        if self.stepnav and (cfg.field_kind != "learned" or cfg.refinement != "cfm"):
            raise ValueError("runtime 'onnx' covers the learned field and Reg-CFM refinement; "
                             f"this model has field_kind {cfg.field_kind!r} and refinement "
                             f"{cfg.refinement!r}: use runtime 'torch'")
        if not self.stepnav and (step_network(model) is None
                                 or not getattr(model, "exported_in_full", True)):
            raise ValueError(f"runtime 'onnx' runs a sampler's step network; "
                             f"{type(model).__name__} plans with networks outside the exported "
                             "graphs: use runtime 'torch'")
        import onnxruntime as ort

        opts = ort.SessionOptions()
        opts.intra_op_num_threads = int(threads or torch.get_num_threads())
        opts.inter_op_num_threads = 1
        opts.log_severity_level = 3
        self.sessions = {}
        fast = torch.backends.mha.get_fastpath_enabled()
        torch.backends.mha.set_fastpath_enabled(False)  # the fused attention kernel does not export
        try:
            with tempfile.TemporaryDirectory(prefix="stepnav-onnx-") as folder, torch.no_grad():
                for name, (module, example, inputs, outputs) in graphs(model).items():
                    path = Path(folder) / f"{name}.onnx"
                    onnx_file(module.eval(), example, inputs, outputs, path)
                    self.sessions[name] = ort.InferenceSession(
                        str(path), opts, providers=["CPUExecutionProvider"])
        finally:
            torch.backends.mha.set_fastpath_enabled(fast)
        self.encoder = _Encoder(self.sessions["encoder"], encoder.dim)
        net = step_network(model)
        if isinstance(net, VelocityNet):  # a flow's Euler loop runs as one graph per N
            self.step = _FlowStep(self.sessions["velocity"],
                                  _Flows(net, cfg.plan.waypoints, cfg.cond_dim, opts))
        else:
            self.step = _Step(self.sessions["velocity"])

    def context(self, feats: torch.Tensor, batch: dict) -> tuple[torch.Tensor, np.ndarray | None]:
        """(cond (B, C) tensor, StepNav's field (B, H, W) float32 in [0, 1] or None), one sample
        at a time (the graphs are exported at batch 1)."""
        conds, fields = [], []

        def row(x, j):
            return x[j:j + 1].float().cpu().numpy()

        for j in range(feats.shape[0]):
            inputs = {"features": row(feats, j), "has_image": row(batch["has_image"], j),
                      "has_position": row(batch["has_position"], j),
                      "goal_position": row(batch["goal_position"], j),
                      "speed": row(batch["speed"], j)}
            if self.stepnav:
                inputs["goal_heatmap"] = row(batch["goal_heatmap"], j)
            if "current_frame" in batch:  # (B, 3, H, W) in [0, 1] -> the graph's HWC 0-255
                inputs["current_frame"] = row(batch["current_frame"].permute(0, 2, 3, 1) * 255.0, j)
            out = self.sessions["context"].run(None, inputs)
            conds.append(out[0])
            fields.extend(out[1:])
        cond = torch.from_numpy(np.concatenate(conds))
        return cond, (np.concatenate(fields) if fields else None)


class _Flows:
    """A velocity net's N-step Euler loops (``stepnav.graphs.FlowGraph``) in onnxruntime, each
    exported the first time a plan asks for its N: five calls of the step network cost more in
    the calls themselves than in the network (StepNav's refinement at N=5: 1.57 ms as five
    calls, 1.11 ms as one graph on a slower run, BENCHMARKS.md)."""

    def __init__(self, net: nn.Module, waypoints: int, cond_dim: int, options):
        self.net, self.waypoints, self.cond_dim, self.options = net, waypoints, cond_dim, options
        self.sessions: dict[int, object] = {}

    def session(self, steps: int):
        if steps not in self.sessions:
            import onnxruntime as ort

            from stepnav.graphs import flow_graph, onnx_file

            module, example, inputs, outputs = flow_graph(self.net, steps, self.waypoints,
                                                          self.cond_dim)
            with tempfile.TemporaryDirectory(prefix="stepnav-onnx-") as folder, torch.no_grad():
                path = Path(folder) / f"flow{steps}.onnx"
                onnx_file(module.eval(), example, inputs, outputs, path)
                self.sessions[steps] = ort.InferenceSession(str(path), self.options,
                                                            providers=["CPUExecutionProvider"])
        return self.sessions[steps]


class _Step(nn.Module):
    """The exported step network, ``(tau (B, K, 2), t (B,), cond (B, C)) -> (B, K, 2)``."""

    def __init__(self, session):
        super().__init__()
        self.session = session

    def forward(self, tau: torch.Tensor, t: torch.Tensor, cond: torch.Tensor) -> torch.Tensor:
        t = t.expand(tau.shape[0]) if t.ndim == 1 and t.shape[0] == 1 else t
        out = [self.session.run(None, {
            "tau": tau[j:j + 1].float().numpy(), "t": t[j:j + 1].float().reshape(1).numpy(),
            "cond": cond[j:j + 1].float().numpy()})[0] for j in range(tau.shape[0])]
        return torch.from_numpy(np.concatenate(out)).to(tau.dtype)


class _FlowStep(_Step):
    """A velocity net's step network whose ``integrate`` runs the whole Euler loop
    (``stepnav.nets.cfm.integrate``) as one graph."""

    def __init__(self, session, flows: _Flows):
        super().__init__(session)
        self.flows = flows

    def integrate(self, tau0: torch.Tensor, cond: torch.Tensor, steps: int) -> torch.Tensor:
        session = self.flows.session(steps)
        out = [session.run(None, {"tau0": tau0[j:j + 1].float().numpy(),
                                  "cond": cond[j:j + 1].float().numpy()})[0]
               for j in range(tau0.shape[0])]
        return torch.from_numpy(np.concatenate(out)).to(tau0.dtype)


class _Encoder:
    """The exported per-frame encoder behind the ``Encoder`` interface the frame cache calls:
    frames (B, T, 3, S, S) in [0, 1] -> (B, T, D)."""

    clip = 1

    def __init__(self, session, dim: int):
        self.session, self.dim = session, dim

    def __call__(self, frames: torch.Tensor, sequence: int | None = None) -> torch.Tensor:
        b, t = frames.shape[:2]
        # the graph takes the uint8 image as float 0..255 (stepnav.graphs.EncoderGraph)
        x = (frames.flatten(0, 1).movedim(1, -1) * 255.0).float().numpy()
        out = [self.session.run(None, {"frame": x[j:j + 1]})[0] for j in range(len(x))]
        return torch.from_numpy(np.concatenate(out)).view(b, t, self.dim)
