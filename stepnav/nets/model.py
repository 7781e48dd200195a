"""The StepNav network: encoder -> DIFP -> context -> success field, and the Reg-CFM velocity
net; with the training loss. Inference around it lives in ``stepnav.policy``.

Batches are dicts of tensors with the keys that ``stepnav.training.data`` yields and that
``stepnav.policy.observation_batch`` builds from observations, so training and deployment
feed the network identically:

    context (B, T, S, S, 3) uint8, goal_image (B, S, S, 3) uint8, has_image (B,) bool,
    goal_position (B, 2) m, has_position (B,) bool, goal_heatmap (B, H, W), speed (B,) m/s
    and for training: waypoints (B, K, 2) m, field_label (B, 2, H, W), prior (B, M, K, 2) m,
    prior_weights (B, M), clearance (B, H, W)

Two ablations are switches of this one model rather than copies of it:

* ``field_kind="regress"``: no field; a head regresses the K waypoints from the conditioning
  (MSE in network units) and that single regressed plan is the prior the refinement starts
  from, in training (detached, plus ``prior_noise``) as at inference.
* ``refinement="ddim"``: the U-Net is trained as a DDPM noise predictor on the expert plan
  (``stepnav.nets.diffusion``, no regularisers: vanilla diffusion) and sampled by DDIM from the
  prior noised to ``diffusion.strength`` of the schedule, so that it starts from the same
  structured prior as Reg-CFM. A CFM velocity cannot be sampled "by DDIM" without retraining:
  deterministic DDIM on the linear path is exactly the Euler step already used.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field as _default

import torch
import torch.nn.functional as F
from torch import nn

from stepnav.nets.cfm import CFMConfig, VelocityNet, barrier, jerk_penalty
from stepnav.nets.diffusion import Diffusion, DiffusionConfig
from stepnav.nets.difp import DIFP
from stepnav.nets.encoders import EncoderConfig, build_encoder
from stepnav.nets.field import FieldDecoder, field_loss
from stepnav.nets.images import AugmentConfig, batch_frames
from stepnav.nets.ground import GroundLift
from stepnav.nets.normalisation import Normalisation
from stepnav.nets.readout import FrameReadout
from stepnav.plan import PlanSpec
from stepnav.planning.field_grid import FieldGrid
from stepnav.planning.prior import PriorConfig, PriorExtractor
from stepnav.planning.success_field import FIELD_TARGETS, SuccessFieldConfig


@dataclass(frozen=True)
class StepNavConfig:
    grid: FieldGrid = _default(default_factory=FieldGrid)
    plan: PlanSpec = _default(default_factory=PlanSpec)
    encoder: EncoderConfig = _default(default_factory=EncoderConfig)
    context: int = 4  # frames, oldest first, the current one last (at 4 Hz: the last 0.75 s)
    difp: bool = True  # False: features pass unrefined (the no-DIFP ablation)
    # A per-frame Linear + SiLU, shared by the frames, between DIFP and the fusion. Without it
    # DIFP (a fixed linear map across frames) is followed only by fuse's first Linear, which
    # absorbs it: with or without DIFP the model spans the same functions. With it DIFP acts
    # before a nonlinearity, as the paper's figure places it, and the ablation can differ.
    frame_mlp: bool = False
    cond_dim: int = 128
    goal_sigma: float = 0.5  # m, width of the goal heatmap the field decoder sees
    field_mu: float = 0.01
    field_nu: float = 0.001
    field_weight: float = 1.0
    # BCE weight of the cells no context frame sees (1: every cell alike, the shipped models):
    # below 1 the field is not pushed to recall what the camera could not have shown, yet
    # still guesses on past corners where plans go
    field_unseen_weight: float = 1.0
    # BCE weight of the label's blocked islands (stepnav.planning.islands: the moving agents'
    # discs, mostly) against 1 for every other cell (1: none singled out, the shipped models)
    field_island_weight: float = 1.0
    # the field's label: "free" (reachable free space, the shipped models) or "success" (the
    # goal's success field, stepnav.planning.success_field, with ``success``'s bounds)
    field_target: str = "free"
    # The current frame lifted onto the grid through the ground plane
    # (stepnav.nets.ground.GroundLift), its head's output added to the field's logits: where
    # things stand is read at their cells' pixels, not only through the fused vector. Off: the
    # shipped models.
    field_lift: bool = False
    # The current frame's whole encoder map read out onto the grid by a linear layer
    # (stepnav.nets.readout.FrameReadout), added to the field's logits: the walkers the fused
    # vector loses (docs/walkers.md). CNN encoder only; off: the shipped models.
    field_readout: bool = False
    # The field decoder's channels: its seed grid's (grid / 2^(n-1) a side), then each
    # upsampling stage's. The shipped models' (64, 32, 16, 8) leave 8 channels at the full grid.
    field_widths: tuple[int, ...] = (64, 32, 16, 8)
    success: SuccessFieldConfig = _default(default_factory=SuccessFieldConfig)
    prior: PriorConfig = _default(default_factory=PriorConfig)
    prior_kind: str = "structured"  # or "gaussian": Reg-CFM from N(0, I) in network units
    prior_selection: str = "best"  # "best" (highest weight) or "sample" (by the weights)
    cfm: CFMConfig = _default(default_factory=CFMConfig)
    goal_dropout: float = 0.25  # training: chance to hide the goal image, and the position
    field_kind: str = "learned"  # or "regress": direct waypoint regression instead of a field
    refinement: str = "cfm"  # or "ddim": diffusion refinement (DDPM training, DDIM sampling)
    diffusion: DiffusionConfig = _default(default_factory=DiffusionConfig)  # read by "ddim" only
    regress_hidden: int = 256  # width of the regression head (field_kind="regress")
    augment: AugmentConfig = _default(default_factory=AugmentConfig)  # training frames only

    def __post_init__(self):
        if not 0.0 <= self.field_unseen_weight <= 1.0:
            raise ValueError(f"field_unseen_weight must be in [0, 1], got {self.field_unseen_weight!r}")
        if not (math.isfinite(self.field_island_weight) and self.field_island_weight >= 1.0):
            raise ValueError(f"field_island_weight must be a number >= 1, got "
                             f"{self.field_island_weight!r}")
        if self.field_target not in FIELD_TARGETS:
            raise ValueError(f"field_target must be one of {FIELD_TARGETS}, got {self.field_target!r}")
        if self.field_kind not in ("learned", "regress"):
            raise ValueError(f"field_kind must be 'learned' or 'regress', got {self.field_kind!r}")
        if self.refinement not in ("cfm", "ddim"):
            raise ValueError(f"refinement must be 'cfm' or 'ddim', got {self.refinement!r}")
        if self.prior_kind not in ("structured", "gaussian"):
            raise ValueError(f"prior_kind must be 'structured' or 'gaussian', got {self.prior_kind!r}")
        if self.prior_selection not in ("best", "sample"):
            raise ValueError(f"prior_selection must be 'best' or 'sample', got {self.prior_selection!r}")
        if self.context < 1:
            raise ValueError(f"context must be >= 1 frame, got {self.context}")
        if self.field_lift and self.field_readout:
            raise ValueError("field_lift and field_readout each correct the field from the "
                             "current frame: choose one")
        if self.field_readout and self.encoder.kind != "cnn":
            raise ValueError(f"field_readout reads the CNN encoder's map, got encoder.kind "
                             f"{self.encoder.kind!r}")
        widths = tuple(self.field_widths)
        if len(widths) < 2 or not all(isinstance(w, int) and w >= 1 for w in widths):
            raise ValueError(f"field_widths must be 2 or more positive channel counts, got "
                             f"{self.field_widths!r}")

    @property
    def reads_current_frame(self) -> bool:
        """The field reads the current frame itself (``field_lift`` or ``field_readout``)."""
        return self.field_lift or self.field_readout

    @property
    def frame_reader(self) -> str:
        """Which option reads the current frame, for errors: ``field_lift`` or ``field_readout``."""
        return "field_lift" if self.field_lift else "field_readout"


class StepNavModel(nn.Module):
    def __init__(self, cfg: StepNavConfig = StepNavConfig(), norm: Normalisation = Normalisation()):
        super().__init__()
        self.cfg, self.norm = cfg, norm
        d = cfg.encoder.dim
        self.encoder = build_encoder(cfg.encoder)
        self.difp = DIFP(d, cfg.context, enabled=cfg.difp)
        self.frame_mlp = nn.Sequential(nn.Linear(d, d), nn.SiLU()) if cfg.frame_mlp else None
        self.goal_pos = nn.Sequential(nn.Linear(3, 32), nn.SiLU(), nn.Linear(32, 32))
        fused = cfg.context * d + d + (d + 1) + 32 + 1
        self.fuse = nn.Sequential(nn.Linear(fused, 2 * cfg.cond_dim), nn.SiLU(),
                                  nn.Linear(2 * cfg.cond_dim, cfg.cond_dim))
        if cfg.reads_current_frame and cfg.field_kind != "learned":
            raise ValueError(f"{cfg.frame_reader} corrects a learned field: it needs field_kind='learned'")
        # the correction of the field from the current frame (``self.ground``, either kind)
        self.ground = None
        if cfg.field_lift:
            self.ground = GroundLift(cfg.grid, cfg.encoder.image_size)
        elif cfg.field_readout:
            s = cfg.encoder.image_size
            with torch.no_grad():
                shape = self.encoder.feature_map(torch.zeros(1, 3, s, s)).shape[1:]
            self.ground = FrameReadout(cfg.grid, tuple(shape))
        if cfg.field_kind == "learned":
            self.field = FieldDecoder(cfg.cond_dim, cfg.grid.shape, tuple(cfg.field_widths))
        else:
            k = cfg.plan.waypoints
            self.regress = nn.Sequential(nn.Linear(cfg.cond_dim, cfg.regress_hidden), nn.SiLU(),
                                         nn.Linear(cfg.regress_hidden, 2 * k))
        self.velocity = VelocityNet(cfg.cond_dim, cfg.cfm)  # the noise predictor under "ddim"
        self.diffusion = Diffusion(cfg.diffusion) if cfg.refinement == "ddim" else None
        # Share of training samples whose prior comes from the model's own field (set by the
        # training loop, stepnav.training.train.TrainConfig.own_priors), the rest from the label's.
        self.own_prior_share = 0.0
        self._extractor: PriorExtractor | None = None

    @property
    def frame_encoder(self) -> nn.Module:
        return self.encoder

    # -- stages ----------------------------------------------------------------------------
    def features(self, batch, generator: torch.Generator | None = None) -> torch.Tensor:
        """Encoder over context and goal image in one pass -> (B, T+1, D); in training the
        frames are augmented first (``StepNavConfig.augment``). A batch with ``features``
        (a frozen encoder's, cached by the loader) is already encoded."""
        return self._encoded(batch, generator)[0]

    def _encoded(self, batch, generator=None) -> tuple[torch.Tensor, dict]:
        """(features, batch), the batch with ``current_frame`` (B, 3, H, W) added, the
        current frame as the encoder saw it, when the field reads it (lift or readout)."""
        if "features" in batch:
            if self.ground is not None:
                raise ValueError(f"{self.cfg.frame_reader} reads the current frame, and a frozen encoder's "
                                 "cached features hold no frames: train it without "
                                 "--freeze-encoder")
            return batch["features"], batch
        frames = batch_frames(batch, self.cfg.augment if self.training else None, generator)
        if self.ground is not None:
            batch = dict(batch, current_frame=frames[:, self.cfg.context - 1])
        return self.encoder(frames, sequence=frames.shape[1] - 1), batch  # context, then goal

    def condition(self, feats, batch):
        """DIFP on the context features (then the per-frame MLP), then fusion with goal and
        speed -> (cond, z_c)."""
        z, zc = self.difp(feats[:, :-1])
        if self.frame_mlp is not None:
            z = self.frame_mlp(z)
        img = batch["has_image"].to(z.dtype)[:, None]
        pos = batch["has_position"].to(z.dtype)[:, None]
        gp = self.norm.to_net(batch["goal_position"].to(z.dtype)) * pos
        h = torch.cat([z.flatten(1), zc, feats[:, -1] * img, img,
                       self.goal_pos(torch.cat([gp, pos], dim=1)),
                       batch["speed"].to(z.dtype)[:, None]], dim=1)
        return self.fuse(h), zc

    def field_logits(self, cond, batch):
        heat = batch["goal_heatmap"].to(cond.dtype) * batch["has_position"].to(cond.dtype)[:, None, None]
        logits = self.field(cond, heat)
        if self.ground is not None:
            frame = batch["current_frame"].to(cond.dtype)
            if self.cfg.field_readout:
                frame = self.encoder.feature_map(frame)
            logits = logits + self.ground(frame)
        return logits

    def regressed(self, cond) -> torch.Tensor:
        """(B, K, 2) network units, the regression head's plan (field_kind="regress")."""
        return self.regress(cond).view(cond.shape[0], self.cfg.plan.waypoints, 2)

    # -- training ---------------------------------------------------------------------------
    def loss(self, batch, generator: torch.Generator | None = None) -> dict:
        cfg = self.cfg
        if self.training and cfg.goal_dropout > 0:
            batch = drop_goals(batch, cfg.goal_dropout, generator)
        feats, batch = self._encoded(batch, generator)
        cond, _ = self.condition(feats, batch)
        tau1 = self.norm.to_net(batch["waypoints"].to(cond.dtype))
        b = tau1.shape[0]
        dev = tau1.device
        if cfg.field_kind == "learned":
            logits = self.field_logits(cond, batch)
            weight = None
            if cfg.field_unseen_weight < 1.0 and "visible" in batch:
                seen = batch["visible"].to(logits.dtype)
                weight = seen + cfg.field_unseen_weight * (1 - seen)
            if cfg.field_island_weight != 1.0 and "islands" in batch:
                more = 1 + (cfg.field_island_weight - 1) * batch["islands"].to(logits.dtype)
                weight = more if weight is None else weight * more
            l_field = field_loss(logits, batch["field_label"][:, 0].to(logits.dtype), cfg.field_mu,
                                 cfg.field_nu, weight)
        else:
            reg = self.regressed(cond)
            l_field = F.mse_loss(reg, tau1)
        if cfg.prior_kind == "gaussian":
            tau0 = torch.randn(tau1.shape, generator=generator, device=dev)
        else:
            if cfg.field_kind == "regress":
                tau0_m = self.norm.to_metres(reg.detach())
            else:
                prior, weights = batch["prior"], batch["prior_weights"]
                if self.own_prior_share > 0:
                    prior, weights = self.own_priors(logits, batch, self.own_prior_share,
                                                     generator)
                idx = torch.multinomial(weights.to(cond.dtype) + 1e-12, 1,
                                        generator=generator)[:, 0]
                tau0_m = prior[torch.arange(b, device=dev), idx].to(cond.dtype)
            tau0_m = tau0_m + cfg.cfm.prior_noise * torch.randn(tau0_m.shape, generator=generator,
                                                                device=dev)
            tau0 = self.norm.to_net(tau0_m)
        if cfg.refinement == "ddim":
            l_eps = self.diffusion.loss(self.velocity, tau1, cond, generator)
            zero = l_eps.new_zeros(())
            return {"loss": cfg.field_weight * l_field + l_eps, "field": l_field.detach(),
                    "eps": l_eps.detach(), "smooth": zero, "safe": zero}
        t = torch.rand(b, generator=generator, device=dev)
        tau_t = (1 - t)[:, None, None] * tau0 + t[:, None, None] * tau1
        v = self.velocity(tau_t, t, cond)
        l_fm = F.mse_loss(v, tau1 - tau0)
        end = self.norm.to_metres(tau_t + (1 - t)[:, None, None] * v)
        l_smooth = jerk_penalty(end).mean()
        if cfg.cfm.barrier_input == "distance":
            clearance = cfg.grid.sample_torch(batch["signed_distance"].to(end.dtype), end)
            eps, floor = cfg.cfm.distance_eps, cfg.cfm.distance_floor
        else:
            clearance = cfg.grid.sample_torch(batch["clearance"].to(end.dtype), end)
            eps, floor = cfg.cfm.barrier_eps, cfg.cfm.barrier_floor
        l_safe = barrier(clearance, eps, floor).sum(1).mean()
        total = (cfg.field_weight * l_field + l_fm + cfg.cfm.rho * l_smooth
                 + cfg.cfm.kappa * l_safe)
        return {"loss": total, "field": l_field.detach(), "fm": l_fm.detach(),
                "smooth": l_smooth.detach(), "safe": l_safe.detach()}


    def own_priors(self, logits: torch.Tensor, batch: dict, share: float,
                   generator: torch.Generator | None = None) -> tuple[torch.Tensor, torch.Tensor]:
        """The batch's priors and weights with those of a random ``share`` of its samples
        extracted from the model's own field (``logits``, detached), as at inference, and the
        goal position where the sample has one: the velocity net then learns to correct the
        priors it will start from, not only the label's."""
        prior, weights = batch["prior"].clone(), batch["prior_weights"].clone()
        pick = torch.rand(logits.shape[0], generator=generator, device=logits.device) < share
        if not bool(pick.any()):
            return prior, weights
        if self._extractor is None:
            self._extractor = PriorExtractor(self.cfg.grid, self.cfg.plan, self.cfg.prior)
        fields = torch.sigmoid(logits.detach().float()).cpu().numpy()
        goals = batch["goal_position"].detach().float().cpu().numpy()
        has_goal = batch["has_position"].cpu().numpy()
        for j in torch.nonzero(pick).flatten().tolist():
            res = self._extractor.extract(fields[j], goals[j] if has_goal[j] else None)
            prior[j] = torch.from_numpy(res.priors).to(prior)
            weights[j] = torch.from_numpy(res.weights).to(weights)
        return prior, weights


def drop_goals(batch: dict, p: float, generator: torch.Generator | None = None) -> dict:
    """Hide the goal image or the goal position, each with chance ``p``, never both, so that
    one network serves image goals, position goals and both."""
    has_img, has_pos = batch["has_image"], batch["has_position"]
    b = has_img.shape[0]
    r = torch.rand(b, generator=generator, device=has_img.device)
    drop_img = (r < p) & has_pos
    drop_pos = (r >= 1 - p) & has_img & ~drop_img
    out = dict(batch)
    out["has_image"] = has_img & ~drop_img
    out["has_position"] = has_pos & ~drop_pos
    return out
