"""NoMaD-style baseline: DDPM with a 1-D conv U-Net noise predictor, squared-cosine schedule,
10 denoising steps by default, DDIM sampling with any N <= T (``stepnav.nets.diffusion``).

The noise predictor has NoMaD's public U-Net size (``stepnav.baselines.unet1d``: down_dims 64,
128, 256, kernel 5, a 256-d step embedding; 5.04M parameters at cond_dim 128, 5.27M at the
public 256-d conditioning), so that a latency comparison with NoMaD is one with NoMaD's
network. The time input is ``t / T``. It is conditioned on the shared context transformer.
Sampling starts from N(0, I) in network units. ``eta`` (0: deterministic DDIM) can be changed
at run time.
"""

from __future__ import annotations

from dataclasses import dataclass, field as _default

import torch

from stepnav.baselines.common import BaselineConfig, BaselineModel
from stepnav.baselines.unet1d import UNet1D, UNet1DConfig
from stepnav.nets.diffusion import Diffusion, DiffusionConfig
from stepnav.nets.normalisation import Normalisation


@dataclass(frozen=True)
class NoMaDConfig(BaselineConfig):
    unet: UNet1DConfig = _default(default_factory=UNet1DConfig)
    diffusion: DiffusionConfig = _default(default_factory=DiffusionConfig)


class NoMaDModel(BaselineModel):
    def __init__(self, cfg: NoMaDConfig = NoMaDConfig(), norm: Normalisation = Normalisation()):
        super().__init__(cfg, norm)
        self.noise = UNet1D(cfg.cond_dim, cfg.unet)
        self.diffusion = Diffusion(cfg.diffusion)
        self.default_steps = cfg.diffusion.steps

    def loss(self, batch, generator: torch.Generator | None = None) -> dict:
        batch, tau1 = self.training_batch(batch, generator)
        l = self.diffusion.loss(self.noise, tau1, self.condition(batch), generator)
        return {"loss": l, "eps": l.detach()}

    def runtime_options(self):
        return ("eta",)

    def sample(self, batch, steps, generator=None, cond=None, eta: float | None = None) -> dict:
        cond = self.condition(batch) if cond is None else cond
        b, k = cond.shape[0], self.cfg.plan.waypoints
        xt = torch.randn((b, k, 2), generator=generator, device=cond.device).to(cond.dtype)
        tau = self.diffusion.ddim(self.noise, xt, cond, steps, eta=eta, generator=generator)
        return {"waypoints": tau, "priors": xt[:, None]}
