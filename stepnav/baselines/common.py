"""What every baseline shares: its config fields and the context encoder.

The context encoder is ViNT's design at this project's scale: the shared frame encoder
(``stepnav.nets.encoders``) embeds the T context frames and the goal image; with a goal-position
token these form T + 2 tokens, with learned position embeddings, through a small transformer
encoder; the mean of the unmasked tokens is the conditioning vector. A missing goal image or
position is masked out of the attention (NoMaD's goal masking), so one network serves image
goals, position goals and both, as StepNav does.
"""

from __future__ import annotations

from dataclasses import dataclass, field as _default

import torch
from torch import nn

from stepnav.nets.encoders import EncoderConfig, build_encoder
from stepnav.nets.images import AugmentConfig, batch_frames
from stepnav.nets.model import drop_goals
from stepnav.nets.normalisation import Normalisation
from stepnav.plan import PlanSpec
from stepnav.planning.field_grid import FieldGrid
from stepnav.planning.prior import PriorConfig


@dataclass(frozen=True)
class BaselineConfig:
    """Fields every baseline has. ``grid``, ``prior`` and ``goal_sigma`` only shape the training
    samples (the loader is the same for every method); the baselines do not read them."""

    grid: FieldGrid = _default(default_factory=FieldGrid)
    plan: PlanSpec = _default(default_factory=PlanSpec)
    encoder: EncoderConfig = _default(default_factory=EncoderConfig)
    prior: PriorConfig = _default(default_factory=PriorConfig)
    context: int = 4  # frames, oldest first
    goal_sigma: float = 0.5
    cond_dim: int = 128  # width of the tokens and of the conditioning vector
    layers: int = 2  # transformer encoder layers (ViNT: 4 at 256-d; halved for a CPU)
    heads: int = 4
    goal_dropout: float = 0.25  # training: chance to hide the goal image, and the position
    augment: AugmentConfig = _default(default_factory=AugmentConfig)  # training frames only

    def __post_init__(self):
        if self.context < 1:
            raise ValueError(f"context must be >= 1 frame, got {self.context}")
        if self.cond_dim % self.heads:
            raise ValueError(f"cond_dim ({self.cond_dim}) must be divisible by heads ({self.heads})")
        if self.layers < 1:
            raise ValueError(f"layers must be >= 1, got {self.layers}")


class ContextEncoder(nn.Module):
    """batch -> conditioning (B, cond_dim)."""

    def __init__(self, cfg: BaselineConfig, norm: Normalisation):
        super().__init__()
        self.cfg, self.norm = cfg, norm
        d = cfg.cond_dim
        self.encoder = build_encoder(cfg.encoder)
        self.proj = nn.Linear(cfg.encoder.dim, d)
        self.goal_pos = nn.Sequential(nn.Linear(3, d), nn.SiLU(), nn.Linear(d, d))
        self.pos_emb = nn.Parameter(torch.zeros(1, cfg.context + 2, d))
        nn.init.normal_(self.pos_emb, std=0.02)
        layer = nn.TransformerEncoderLayer(d, cfg.heads, dim_feedforward=2 * d, dropout=0.0,
                                           batch_first=True, norm_first=True)
        self.transformer = nn.TransformerEncoder(layer, cfg.layers, enable_nested_tensor=False)
        self.speed = nn.Linear(1, d)

    def forward(self, batch, feats: torch.Tensor | None = None) -> torch.Tensor:
        """``feats`` (B, T+1, D): frame features already encoded (a policy's FrameEncoder)."""
        if feats is None and "features" in batch:  # a frozen encoder's, cached by the loader
            feats = batch["features"]
        if feats is None:
            feats = self.encoder(batch_frames(batch))
        tok = self.proj(feats)  # (B, T+1, d)
        pos = batch["has_position"].to(tok.dtype)[:, None]
        gp = self.norm.to_net(batch["goal_position"].to(tok.dtype)) * pos
        tok = torch.cat([tok, self.goal_pos(torch.cat([gp, pos], dim=1))[:, None]], dim=1)
        tok = tok + self.pos_emb
        b, t = tok.shape[:2]
        keep = torch.ones(b, t, dtype=torch.bool, device=tok.device)
        keep[:, -2] = batch["has_image"]
        keep[:, -1] = batch["has_position"]
        h = self.transformer(tok, src_key_padding_mask=~keep)
        w = keep.to(h.dtype)[..., None]
        pooled = (h * w).sum(1) / w.sum(1).clamp(min=1.0)
        return pooled + self.speed(batch["speed"].to(h.dtype)[:, None])


class BaselineModel(nn.Module):
    """Base of the baselines: ``condition(batch)``, ``loss(batch, generator)`` and
    ``sample(batch, steps, generator, **options) -> dict`` with ``waypoints`` (B, K, 2) in
    network units and optionally ``priors`` (B, M, K, 2) in network units."""

    default_steps: int | None = None  # None: the method takes no steps (deterministic)

    def __init__(self, cfg: BaselineConfig, norm: Normalisation):
        super().__init__()
        self.cfg, self.norm = cfg, norm
        self.context_encoder = ContextEncoder(cfg, norm)

    @property
    def frame_encoder(self) -> nn.Module:
        return self.context_encoder.encoder

    def condition(self, batch, feats: torch.Tensor | None = None) -> torch.Tensor:
        return self.context_encoder(batch, feats)

    def training_batch(self, batch, generator):
        if self.training and self.cfg.goal_dropout > 0:
            batch = drop_goals(batch, self.cfg.goal_dropout, generator)
        if self.training and self.cfg.augment.active and "features" not in batch:
            frames = batch_frames(batch, self.cfg.augment, generator)  # as StepNav's are
            batch = {**batch, "context": frames[:, :-1], "goal_image": frames[:, -1]}
        return batch, self.norm.to_net(batch["waypoints"].float())

    def runtime_options(self) -> tuple[str, ...]:
        """Names of the keyword options ``sample`` accepts (a policy refuses others)."""
        return ()
