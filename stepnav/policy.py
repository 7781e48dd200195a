"""StepNav at inference: observation -> encoder -> DIFP -> field -> structured prior -> Reg-CFM.

Inference-time switches (the ablations that reuse a trained StepNav checkpoint):
``prior_kind`` "structured" (default), "gaussian" (N(0, I) in network units) or "peaks" (one
plan through the field's peaks, ``stepnav.planning.peaks``); ``field_source`` "learned" (the decoder) or
"depth" (``stepnav.planning.depth_field`` from ``PolicyObservation.depth``); ``difp=False`` passes the
frame features unrefined (the policy owns its model and sets this on it). Models trained with
``field_kind="regress"`` start from their regressed plan, those with ``refinement="ddim"``
denoise by DDIM from the prior noised to ``diffusion.strength``. Every plan is then relaxed on
the field it was planned on (``relax=None`` leaves it as refined) and, with ``relax_depth`` and
``stop_depth``, kept clear of and stopped short of what the depth image sees
(``stepnav.planning.depth_guard``); the prior and the refinement stay on the policy's own field.

``runtime`` "onnx" runs the encoder, the context network and the velocity net in onnxruntime
(``stepnav.runtime``) instead of PyTorch; everything between them is the same code.

Deterministic for a given seed: the only random choices (sampling a prior by its weights, the
Gaussian prior's noise) come from generators seeded at construction or by ``reseed``. The
device is chosen at run time: ``auto`` takes CUDA when there is one.
"""

from __future__ import annotations

import time
from typing import Sequence

import numpy as np
import torch

from stepnav.frame_cache import FrameEncoder
from stepnav.nets.cfm import integrate
from stepnav.nets.images import resize_frames, to_tensor
from stepnav.nets.model import StepNavConfig, StepNavModel
from stepnav.plan import Plan, PolicyObservation
from stepnav.planning.depth_field import DepthFieldConfig, depth_field
from stepnav.planning.depth_guard import PlanFinish
from stepnav.planning.peaks import PeaksConfig, peaks_prior
from stepnav.planning.prior import PriorExtractor
from stepnav.planning.relax import RelaxConfig
from stepnav.runtime import networks_for

PRIOR_KINDS = ("structured", "gaussian", "peaks")
FIELD_SOURCES = ("learned", "depth", "map", "static-map")
MAP_SOURCES = ("map", "static-map")  # the privileged map field, with and without the agents


def resolve_device(device: str | torch.device = "auto") -> torch.device:
    name = str(device)
    if name == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    if name.startswith("cuda") and not torch.cuda.is_available():
        raise ValueError(f"device {name!r} was asked for but CUDA is not available here; "
                         "use --device cpu or auto")
    if not (name == "cpu" or name.startswith("cuda")):
        raise ValueError(f"device must be auto, cpu or cuda[:N], got {name!r}")
    return torch.device(name)


def observation_batch(observations: Sequence[PolicyObservation], cfg: StepNavConfig,
                      device: torch.device, images: bool = True) -> dict:
    """The network's input dict (see ``stepnav.nets.model``) for a list of observations.

    ``images=False`` leaves out ``context`` and ``goal_image`` (a ``FrameEncoder`` encodes
    those frame by frame)."""
    if len(observations) == 0:
        raise ValueError("observations is empty")
    size, grid = cfg.encoder.image_size, cfg.grid
    ctx, goal_img, has_img, goal_pos, has_pos, heat, speed = [], [], [], [], [], [], []
    for i, ob in enumerate(observations):
        if not isinstance(ob, PolicyObservation):
            raise ValueError(f"observations[{i}] must be a PolicyObservation, got {type(ob).__name__}")
        if ob.context.shape[0] != cfg.context:
            raise ValueError(f"context must hold {cfg.context} frames, got {ob.context.shape[0]}")
        if images:
            ctx.append(resize_frames(ob.context, size))
            goal_img.append(resize_frames(ob.goal_image, size) if ob.goal_image is not None
                            else np.zeros((size, size, 3), np.uint8))
        has_img.append(ob.goal_image is not None)
        gp = np.zeros(2) if ob.goal_position is None else np.asarray(ob.goal_position, np.float64)
        goal_pos.append(gp)
        has_pos.append(ob.goal_position is not None)
        heat.append(grid.heatmap(gp, cfg.goal_sigma) if ob.goal_position is not None
                    else np.zeros(grid.shape, np.float32))
        speed.append(float(ob.speed))
    t = lambda a, dt=None: torch.as_tensor(np.stack(a) if dt is None else np.asarray(a, dt),
                                           device=device)
    batch = {"has_image": t(has_img, bool), "has_position": t(has_pos, bool),
             "goal_position": t(goal_pos, np.float32), "goal_heatmap": t(heat),
             "speed": t(speed, np.float32)}
    if images:
        batch["context"], batch["goal_image"] = t(ctx), t(goal_img)
    if getattr(cfg, "reads_current_frame", False):  # stepnav.nets.ground or .readout
        batch["current_frame"] = to_tensor(
            np.stack([resize_frames(ob.context[-1], size) for ob in observations]), device)
    return batch


class StepNavPolicy:
    """``plan(observation) -> Plan``; ``plan_batch`` for several at once."""

    def __init__(self, model: StepNavModel, device: str = "auto", seed: int = 0,
                 steps: int | None = None, prior_kind: str | None = None,
                 field_source: str | None = None, difp: bool | None = None,
                 depth_config: DepthFieldConfig | None = None,
                 peaks_config: PeaksConfig | None = None, frame_cache: bool = True,
                 relax: RelaxConfig | None = RelaxConfig(), relax_depth: bool = False,
                 stop_depth: bool = False, runtime: str = "torch"):
        self.device = resolve_device(device)
        self.model = model.to(self.device).eval()
        self.cfg: StepNavConfig = model.cfg
        self.runtime = runtime
        if difp is not None:
            self.model.difp.enabled = bool(difp)
        self.onnx = networks_for(runtime, self.model, self.device)
        # per-frame features, kept across replans (exact: see stepnav.frame_cache)
        self.frames = FrameEncoder(self.onnx.encoder if self.onnx else self.model.encoder,
                                   self.cfg.encoder.image_size, self.device, cache=frame_cache)
        default_steps = (self.cfg.diffusion.steps if self.cfg.refinement == "ddim"
                         else self.cfg.cfm.steps)
        self.steps = default_steps if steps is None else _check_steps(steps)
        self.prior_kind = prior_kind or self.cfg.prior_kind
        if self.prior_kind not in PRIOR_KINDS:
            raise ValueError(f"prior_kind must be one of {PRIOR_KINDS}, got {self.prior_kind!r}")
        self.field_source = field_source or "learned"
        if self.field_source not in FIELD_SOURCES:
            raise ValueError(f"field_source must be one of {FIELD_SOURCES}, got "
                             f"{self.field_source!r}")
        if self.cfg.field_kind == "regress" and (self.field_source != "learned"
                                                 or self.prior_kind == "peaks"):
            raise ValueError("a model with field_kind='regress' has no field: a field_source "
                             "other than 'learned' and prior_kind 'peaks' need one")
        self.depth_config = depth_config or DepthFieldConfig()
        self.peaks_config = peaks_config or PeaksConfig()
        self.finish = PlanFinish(relax, relax_depth, stop_depth, self.depth_config)
        self.extractor = PriorExtractor(self.cfg.grid, self.cfg.plan, self.cfg.prior)
        self.reseed(seed)

    @property
    def relax(self) -> RelaxConfig | None:
        return self.finish.relax

    @property
    def needs_depth(self) -> bool:
        """Whether ``plan`` needs ``PolicyObservation.depth``."""
        return self.field_source == "depth" or self.finish.needs_depth

    def reseed(self, seed: int) -> None:
        self.rng = np.random.default_rng(seed)
        self.torch_gen = torch.Generator(device=self.device).manual_seed(int(seed))

    def plan(self, observation: PolicyObservation, steps: int | None = None) -> Plan:
        return self.plan_batch([observation], steps)[0]

    @property
    def needs_map_field(self) -> bool:
        """Whether ``plan`` needs ``PolicyObservation.field`` (sim.privileged.map_field provides it)."""
        return self.field_source in MAP_SOURCES

    @property
    def map_agents(self) -> bool:
        """Whether the map field it plans on holds the moving agents ('map') or the static map
        only ('static-map')."""
        return self.field_source == "map"

    def _map_field(self, ob: PolicyObservation) -> np.ndarray:
        if ob.field is None or ob.field.shape != self.cfg.grid.shape:
            raise ValueError(f"field_source {self.field_source!r} needs PolicyObservation.field, "
                             f"a {self.cfg.grid.shape} field on the policy's FieldGrid (a "
                             f"simulated base gives it through sim.privileged.map_field.MapFieldBase); this "
                             f"observation has {None if ob.field is None else ob.field.shape}")
        return ob.field.astype(np.float32)

    def _depth_field(self, ob: PolicyObservation) -> np.ndarray:
        if ob.depth is None:
            raise ValueError("field_source 'depth' needs PolicyObservation.depth, an (H, W) depth "
                             "image in metres (render it with the camera's depth=True); this "
                             "observation has none")
        return depth_field(ob.depth, self.cfg.grid, self.depth_config)

    def _ddim(self, tau0, cond, steps):
        diff = self.model.diffusion
        if self.prior_kind == "gaussian":  # already pure noise: the whole schedule
            return diff.ddim(self.model.velocity, tau0, cond, steps, generator=self.torch_gen)
        start = diff.start_step(self.cfg.diffusion.strength)
        xt = diff.noise_to(tau0, start, generator=self.torch_gen)
        return diff.ddim(self.model.velocity, xt, cond, min(steps, start), start=start,
                         generator=self.torch_gen)

    def _sync(self):
        if self.device.type == "cuda":
            torch.cuda.synchronize(self.device)

    def plan_batch(self, observations: Sequence[PolicyObservation],
                   steps: int | None = None) -> list[Plan]:
        steps = self.steps if steps is None else _check_steps(steps)
        cfg, model, norm = self.cfg, self.model, self.model.norm
        clock = time.perf_counter
        t0 = clock()
        with torch.inference_mode():
            batch = observation_batch(observations, cfg, self.device, images=False)
            t1 = clock()
            feats = self.frames.features(observations)
            self._sync()
            t2 = clock()
            if self.onnx is not None:
                cond, onnx_fields = self.onnx.context(feats, batch)
            else:
                cond, _ = model.condition(feats, batch)
            self._sync()
            t3 = clock()
            b, k = len(observations), cfg.plan.waypoints
            if self.field_source == "depth":
                fields = np.stack([self._depth_field(ob) for ob in observations])
            elif self.field_source in MAP_SOURCES:
                fields = np.stack([self._map_field(ob) for ob in observations])
            elif self.onnx is not None:
                fields = onnx_fields
            elif cfg.field_kind == "learned":
                fields = torch.sigmoid(model.field_logits(cond, batch)).float().cpu().numpy()
            else:
                fields = np.zeros((b, 0, 0), np.float32)
            t4 = clock()
            chosen = np.zeros(b, dtype=np.int64)
            weights = np.ones((b, 1), np.float32)
            if self.prior_kind == "gaussian":
                tau0 = torch.randn((b, k, 2), generator=self.torch_gen, device=self.device)
                priors = norm.to_metres(tau0).cpu().numpy()[:, None]
            elif cfg.field_kind == "regress":
                tau0 = model.regressed(cond)
                priors = norm.to_metres(tau0).float().cpu().numpy()[:, None]
            elif self.prior_kind == "peaks":
                priors = np.stack([peaks_prior(fields[i], observations[i].goal_position, cfg.grid,
                                               cfg.plan, self.peaks_config) for i in range(b)])[:, None]
                tau0 = norm.to_net(torch.as_tensor(priors[:, 0], device=self.device))
            else:
                results = [self.extractor.extract(fields[i], observations[i].goal_position)
                           for i in range(b)]
                priors = np.stack([r.priors for r in results])
                weights = np.stack([r.weights for r in results])
                if cfg.prior_selection == "best":
                    chosen = weights.argmax(axis=1)
                else:
                    chosen = np.array([self.rng.choice(len(w), p=w / w.sum()) for w in weights])
                tau0 = norm.to_net(torch.as_tensor(priors[np.arange(b), chosen], device=self.device))
            t5 = clock()
            tau0 = tau0.to(cond.dtype)
            if cfg.refinement == "ddim":
                tau = self._ddim(tau0, cond, steps)
            else:
                tau = integrate(self.onnx.step if self.onnx else model.velocity, tau0, cond, steps)
            plans = norm.to_metres(tau).float().cpu().numpy()
            t6 = clock()
        # a regressing model has no field: the relaxation smooths only
        planned_on = list(fields) if fields.shape[1:] == cfg.grid.shape else [None] * b
        plans = self.finish(plans, planned_on, observations, cfg.grid)
        t7 = clock()
        timings = {"input_ms": (t1 - t0) * 1e3, "encoder_ms": (t2 - t1) * 1e3,
                   "difp_ms": (t3 - t2) * 1e3, "field_ms": (t4 - t3) * 1e3,
                   "prior_ms": (t5 - t4) * 1e3, "refine_ms": (t6 - t5) * 1e3,
                   "relax_ms": (t7 - t6) * 1e3, "total_ms": (t7 - t0) * 1e3, "batch": b,
                   "steps": steps}
        return [Plan(waypoints=plans[i], priors=np.asarray(priors[i], np.float32),
                     weights=np.asarray(weights[i], np.float32), chosen=int(chosen[i]),
                     field=fields[i], timings=dict(timings)) for i in range(b)]


def _check_steps(steps) -> int:
    if not isinstance(steps, (int, np.integer)) or steps < 1:
        raise ValueError(f"steps must be a positive integer, got {steps!r}")
    return int(steps)
