"""The inference wrapper every baseline uses: observation -> context encoder -> sampler -> Plan.

``runtime`` "onnx" runs the encoder, the context network and the step network in onnxruntime
(``stepnav.runtime``), the sampler's loop and noise the same code.

Deterministic for a given seed (the sampler's noise comes from a generator seeded at
construction or by ``reseed``). ``steps`` is the number of sampler steps, per call or as a
default; methods without steps (ViNT) accept and ignore it. Runtime options (NoMaD's ``eta``,
NaviBridger's ``prior``) are fixed at construction. ``relax`` smooths every plan as StepNav
relaxes its own (``stepnav.planning.relax``, with no field to push it up); the ``<name>-smoothed``
variants turn it on, the baselines themselves run as published, without it. ``relax_depth``
and ``stop_depth`` keep the plan clear of and short of what the depth image sees, as StepNav's
(``stepnav.planning.depth_guard``, on StepNav's grid); the ``<name>-depthsafe`` variants turn on all three.
"""

from __future__ import annotations

import time
from typing import Sequence

import numpy as np
import torch

from stepnav.frame_cache import FrameEncoder
from stepnav.plan import Plan, PolicyObservation
from stepnav.planning.depth_guard import PlanFinish
from stepnav.planning.field_grid import FieldGrid
from stepnav.planning.relax import RelaxConfig
from stepnav.policy import _check_steps, observation_batch, resolve_device
from stepnav.graphs import step_network_name
from stepnav.runtime import networks_for


class BaselinePolicy:
    def __init__(self, model, device: str = "auto", seed: int = 0, steps: int | None = None,
                 frame_cache: bool = True, relax: RelaxConfig | None = None,
                 relax_depth: bool = False, stop_depth: bool = False, runtime: str = "torch",
                 **options):
        self.device = resolve_device(device)
        self.model = model.to(self.device).eval()
        self.cfg = model.cfg
        self.runtime = runtime
        self.onnx = networks_for(runtime, self.model, self.device)
        if self.onnx is not None:  # the sampler calls the exported step network
            setattr(self.model, step_network_name(self.model), self.onnx.step)
        # the shared frame encoder, per frame and cached across replans as in StepNavPolicy
        self.frames = FrameEncoder(self.onnx.encoder if self.onnx else model.context_encoder.encoder,
                                   self.cfg.encoder.image_size, self.device, cache=frame_cache)
        allowed = set(model.runtime_options())
        unknown = sorted(set(options) - allowed)
        if unknown:
            raise ValueError(f"{type(model).__name__} takes no runtime options {unknown}; "
                             f"it takes {sorted(allowed) or 'none'}")
        self.options = {k: v for k, v in options.items() if v is not None}
        self.finish = PlanFinish(relax, relax_depth, stop_depth)
        self.grid = FieldGrid()  # the depth obstacles' grid, StepNav's
        default = model.default_steps or 1
        self.steps = default if steps is None else _check_steps(steps)
        self.reseed(seed)

    @property
    def relax(self) -> RelaxConfig | None:
        return self.finish.relax

    @property
    def needs_depth(self) -> bool:
        """Whether ``plan`` needs ``PolicyObservation.depth``."""
        return self.finish.needs_depth

    def reseed(self, seed: int) -> None:
        self.torch_gen = torch.Generator(device=self.device).manual_seed(int(seed))

    def _sync(self):
        if self.device.type == "cuda":
            torch.cuda.synchronize(self.device)

    def plan(self, observation: PolicyObservation, steps: int | None = None) -> Plan:
        return self.plan_batch([observation], steps)[0]

    def plan_batch(self, observations: Sequence[PolicyObservation],
                   steps: int | None = None) -> list[Plan]:
        steps = self.steps if steps is None else _check_steps(steps)
        model, norm, clock = self.model, self.model.norm, time.perf_counter
        t0 = clock()
        with torch.inference_mode():
            batch = observation_batch(observations, self.cfg, self.device, images=False)
            t1 = clock()
            feats = self.frames.features(observations)
            cond = (self.onnx.context(feats, batch)[0] if self.onnx is not None
                    else model.condition(batch, feats))
            self._sync()
            t2 = clock()
            out = model.sample(batch, steps, self.torch_gen, cond=cond, **self.options)
            plans = norm.to_metres(out["waypoints"]).float().cpu().numpy()
            priors = out.get("priors")
            priors = None if priors is None else norm.to_metres(priors).float().cpu().numpy()
            t3 = clock()
        plans = self.finish(plans, [None] * len(plans), observations, self.grid)
        t4 = clock()
        timings = {"input_ms": (t1 - t0) * 1e3, "encoder_ms": (t2 - t1) * 1e3,
                   "refine_ms": (t3 - t2) * 1e3, "relax_ms": (t4 - t3) * 1e3,
                   "total_ms": (t4 - t0) * 1e3,
                   "batch": len(observations), "steps": steps if model.default_steps else 0}
        result = []
        for i in range(len(observations)):
            kw = {}
            if priors is not None:
                kw = {"priors": priors[i], "weights": np.ones(len(priors[i]), np.float32),
                      "chosen": 0}
            result.append(Plan(waypoints=plans[i], timings=dict(timings), **kw))
        return result
