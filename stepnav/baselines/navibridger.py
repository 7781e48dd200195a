"""NaviBridger-style baseline: a denoising diffusion bridge from a learned unimodal prior to the
action.

Priors (network units), both trained alongside the bridge, either chosen at run time:

* ``cvae``: a conditional VAE over plans; ``q(z | tau, c)`` and ``p(tau | z, c)`` are MLPs,
  trained with reconstruction plus ``kl_weight`` KL; at inference ``z ~ N(0, I)``.
* ``angles``: the hand-crafted prior: ``angle_classes`` straight lines at bearings evenly
  spread over +-``max_angle_deg``, at the plan's spacing; a head on the conditioning picks
  one (trained by cross-entropy against the class of the expert's end bearing).

The bridge is a Brownian bridge between the prior ``x_0`` and the action ``x_1``:
``x_t = (1 - t) x_0 + t x_1 + sigma sqrt(t (1 - t)) eps``, exact at both ends. A denoiser
``D(x_t, t, c) = x_t + net(x_t, t, c)`` predicts ``x_1`` (MSE). Sampling walks N steps of the
bridge's own posterior ``x_t' | x_t, x_1 = D``:
``x_t' = x_t + (t' - t)/(1 - t) (D - x_t) + sigma sqrt((t' - t)(1 - t')/(1 - t)) z``; the last
step lands on D exactly. This is one network call per step, where the public method uses a VE
bridge with Karras sigmas and Heun steps (about two calls per step); the structure, a learned
unimodal prior bridged to the action, is the same.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field as _default

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

from stepnav.baselines.common import BaselineConfig, BaselineModel
from stepnav.nets.cfm import CFMConfig, VelocityNet
from stepnav.nets.normalisation import Normalisation

PRIORS = ("cvae", "angles")


@dataclass(frozen=True)
class BridgeConfig:
    sigma: float = 0.5  # network units, the bridge's noise scale at its middle is sigma / 2
    steps: int = 10  # default sampling steps
    prior: str = "cvae"  # "cvae" or "angles": which prior sampling starts from by default
    latent: int = 8  # CVAE latent size
    hidden: int = 256  # CVAE MLP width
    kl_weight: float = 1e-2
    angle_classes: int = 5
    max_angle_deg: float = 60.0

    def __post_init__(self):
        if self.prior not in PRIORS:
            raise ValueError(f"BridgeConfig.prior must be one of {PRIORS}, got {self.prior!r}")
        if self.sigma < 0:
            raise ValueError(f"BridgeConfig.sigma must be >= 0, got {self.sigma}")
        if self.steps < 1 or self.angle_classes < 1 or self.latent < 1:
            raise ValueError("BridgeConfig.steps, angle_classes and latent must be >= 1")


@dataclass(frozen=True)
class NaviBridgerConfig(BaselineConfig):
    unet: CFMConfig = _default(default_factory=CFMConfig)  # only width and time_dim are read
    bridge: BridgeConfig = _default(default_factory=BridgeConfig)


def bridge_point(x0, x1, t, sigma: float, eps=None):
    """The bridge at times t (B,): exact endpoints, Brownian in between."""
    t = t[:, None, None]
    x = (1 - t) * x0 + t * x1
    if eps is not None and sigma > 0:
        x = x + sigma * torch.sqrt(t * (1 - t)) * eps
    return x


class NaviBridgerModel(BaselineModel):
    # its CVAE prior (q, p) and angle head plan outside the exported graphs (stepnav.export)
    exported_in_full = False

    def __init__(self, cfg: NaviBridgerConfig = NaviBridgerConfig(),
                 norm: Normalisation = Normalisation()):
        super().__init__(cfg, norm)
        bc, k, c = cfg.bridge, cfg.plan.waypoints, cfg.cond_dim
        self.default_steps = bc.steps
        self.denoiser = VelocityNet(c, cfg.unet)
        self.q = nn.Sequential(nn.Linear(k * 2 + c, bc.hidden), nn.SiLU(),
                               nn.Linear(bc.hidden, 2 * bc.latent))
        self.p = nn.Sequential(nn.Linear(bc.latent + c, bc.hidden), nn.SiLU(),
                               nn.Linear(bc.hidden, k * 2))
        self.angle_head = nn.Linear(c, bc.angle_classes)
        ang = np.radians(np.linspace(-bc.max_angle_deg, bc.max_angle_deg, bc.angle_classes)) \
            if bc.angle_classes > 1 else np.zeros(1)
        along = cfg.plan.spacing * np.arange(1, k + 1)
        lines = np.stack([along[None, :] * np.cos(ang)[:, None],
                          along[None, :] * np.sin(ang)[:, None]], axis=-1)  # metres
        self.register_buffer("angles", torch.as_tensor(ang, dtype=torch.float32))
        self.register_buffer("templates", norm.to_net(torch.as_tensor(lines, dtype=torch.float32)))

    # -- priors -------------------------------------------------------------------------------
    def decode(self, z, cond):
        return self.p(torch.cat([z, cond], dim=1)).view(cond.shape[0], self.cfg.plan.waypoints, 2)

    def prior(self, cond, kind: str, generator=None):
        if kind == "cvae":
            z = torch.randn((cond.shape[0], self.cfg.bridge.latent), generator=generator,
                            device=cond.device).to(cond.dtype)
            return self.decode(z, cond)
        return self.templates[self.angle_head(cond).argmax(dim=1)]

    def angle_class(self, tau1_net):
        end = self.norm.to_metres(tau1_net[:, -1])
        bearing = torch.atan2(end[:, 1], end[:, 0])
        bearing = torch.where(end.norm(dim=1) > 1e-3, bearing, torch.zeros_like(bearing))
        return (bearing[:, None] - self.angles[None, :]).abs().argmin(dim=1)

    # -- training -------------------------------------------------------------------------------
    def loss(self, batch, generator: torch.Generator | None = None) -> dict:
        bc = self.cfg.bridge
        batch, tau1 = self.training_batch(batch, generator)
        cond = self.condition(batch)
        b, dev = tau1.shape[0], tau1.device
        stats = self.q(torch.cat([tau1.flatten(1), cond], dim=1))
        mu, logvar = stats.chunk(2, dim=1)
        z = mu + torch.exp(0.5 * logvar) * torch.randn(mu.shape, generator=generator, device=dev)
        l_rec = F.mse_loss(self.decode(z, cond), tau1)
        l_kl = (-0.5 * (1 + logvar - mu ** 2 - logvar.exp()).sum(1)).mean()
        l_cls = F.cross_entropy(self.angle_head(cond), self.angle_class(tau1))
        # the bridge learns from both priors as they are at inference (not through them), so
        # either can be chosen at run time
        with torch.no_grad():
            use_cvae = torch.rand(b, generator=generator, device=dev) < 0.5
            x0 = torch.where(use_cvae[:, None, None], self.prior(cond, "cvae", generator),
                             self.prior(cond, "angles"))
        t = torch.rand(b, generator=generator, device=dev)
        eps = torch.randn(tau1.shape, generator=generator, device=dev)
        xt = bridge_point(x0, tau1, t, bc.sigma, eps)
        l_bridge = F.mse_loss(xt + self.denoiser(xt, t, cond), tau1)
        total = l_bridge + l_rec + bc.kl_weight * l_kl + 0.1 * l_cls
        return {"loss": total, "bridge": l_bridge.detach(), "cvae": l_rec.detach(),
                "kl": l_kl.detach(), "angle": l_cls.detach()}

    # -- inference -------------------------------------------------------------------------------
    def runtime_options(self):
        return ("prior",)

    def bridge(self, x0, cond, steps: int, generator=None):
        sigma = self.cfg.bridge.sigma
        x = x0
        ts = torch.linspace(0.0, 1.0, steps + 1).tolist()
        for t, t_next in zip(ts[:-1], ts[1:]):
            tt = torch.full((x.shape[0],), t, dtype=x.dtype, device=x.device)
            d = x + self.denoiser(x, tt, cond)
            if t_next >= 1.0:
                x = d
                break
            x = x + (t_next - t) / (1 - t) * (d - x)
            if sigma > 0:
                std = sigma * math.sqrt((t_next - t) * (1 - t_next) / (1 - t))
                x = x + std * torch.randn(x.shape, generator=generator, device=x.device,
                                          dtype=x.dtype)
        return x

    def sample(self, batch, steps, generator=None, cond=None, prior: str | None = None) -> dict:
        kind = prior or self.cfg.bridge.prior
        if kind not in PRIORS:
            raise ValueError(f"prior must be one of {PRIORS}, got {kind!r}")
        cond = self.condition(batch) if cond is None else cond
        x0 = self.prior(cond, kind, generator)
        return {"waypoints": self.bridge(x0, cond, steps, generator), "priors": x0[:, None]}
