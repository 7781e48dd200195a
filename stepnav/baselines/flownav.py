"""FlowNav-style baseline: conditional flow matching from Gaussian noise (sigma 0), N Euler steps.

``tau_0 ~ N(0, I)`` in network units, ``tau_t = (1 - t) tau_0 + t tau_1`` exactly (sigma 0, no
noise around the straight path), target ``tau_1 - tau_0``; the velocity net is StepNav's 1-D
conv U-Net with FiLM, conditioned on the context transformer. The public method also feeds a
frozen monocular-depth token; there is no depth model here (no network, no hub), so this is
FlowNav's generative core on the shared encoder.
"""

from __future__ import annotations

from dataclasses import dataclass, field as _default

import torch

from stepnav.baselines.common import BaselineConfig, BaselineModel
from stepnav.nets.cfm import CFMConfig, VelocityNet, integrate
from stepnav.nets.normalisation import Normalisation


@dataclass(frozen=True)
class FlowNavConfig(BaselineConfig):
    # rho, kappa, barrier and prior_noise of CFMConfig are not used: plain CFM
    cfm: CFMConfig = _default(default_factory=lambda: CFMConfig(steps=10))


class FlowNavModel(BaselineModel):
    def __init__(self, cfg: FlowNavConfig = FlowNavConfig(), norm: Normalisation = Normalisation()):
        super().__init__(cfg, norm)
        self.velocity = VelocityNet(cfg.cond_dim, cfg.cfm)
        self.default_steps = cfg.cfm.steps

    def loss(self, batch, generator: torch.Generator | None = None) -> dict:
        batch, tau1 = self.training_batch(batch, generator)
        cond = self.condition(batch)
        tau0 = torch.randn(tau1.shape, generator=generator, device=tau1.device)
        t = torch.rand(tau1.shape[0], generator=generator, device=tau1.device)
        tau_t = (1 - t)[:, None, None] * tau0 + t[:, None, None] * tau1
        l = torch.mean((self.velocity(tau_t, t, cond) - (tau1 - tau0)) ** 2)
        return {"loss": l, "fm": l.detach()}

    def sample(self, batch, steps, generator=None, cond=None) -> dict:
        cond = self.condition(batch) if cond is None else cond
        b, k = cond.shape[0], self.cfg.plan.waypoints
        tau0 = torch.randn((b, k, 2), generator=generator, device=cond.device).to(cond.dtype)
        return {"waypoints": integrate(self.velocity, tau0, cond, steps), "priors": tau0[:, None]}
