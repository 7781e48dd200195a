"""ViNT-style baseline: deterministic waypoint regression from the context transformer.

An MLP head on the pooled tokens regresses the K waypoints in network units (MSE); the
number of steps is meaningless here and is ignored.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from torch import nn

from stepnav.baselines.common import BaselineConfig, BaselineModel
from stepnav.nets.normalisation import Normalisation


@dataclass(frozen=True)
class ViNTConfig(BaselineConfig):
    hidden: int = 256  # width of the regression head


class ViNTModel(BaselineModel):
    def __init__(self, cfg: ViNTConfig = ViNTConfig(), norm: Normalisation = Normalisation()):
        super().__init__(cfg, norm)
        k = cfg.plan.waypoints
        self.head = nn.Sequential(nn.Linear(cfg.cond_dim, cfg.hidden), nn.SiLU(),
                                  nn.Linear(cfg.hidden, k * 2))

    def _predict(self, cond):
        return self.head(cond).view(cond.shape[0], self.cfg.plan.waypoints, 2)

    def loss(self, batch, generator: torch.Generator | None = None) -> dict:
        batch, tau1 = self.training_batch(batch, generator)
        l = torch.mean((self._predict(self.condition(batch)) - tau1) ** 2)
        return {"loss": l, "regress": l.detach()}

    def sample(self, batch, steps=None, generator=None, cond=None) -> dict:
        cond = self.condition(batch) if cond is None else cond
        return {"waypoints": self._predict(cond)}
