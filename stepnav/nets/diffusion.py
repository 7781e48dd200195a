"""DDPM training and DDPM/DDIM sampling over plans in network units, shared by NoMaD and the
StepNav DDIM ablation.

Schedule: the squared cosine of Nichol and Dhariwal,
``alpha_bar(t) = f(t) / f(0)``, ``f(t) = cos^2(((t / T) + s) / (1 + s) * pi / 2)``, with each
``beta_t = 1 - alpha_bar(t) / alpha_bar(t - 1)`` clipped at ``max_beta`` so that the last
step stays invertible. Timesteps run 1..T; ``alpha_bar[0] = 1`` is clean data.

The network predicts the noise ``eps`` of ``x_t = sqrt(ab_t) x_0 + sqrt(1 - ab_t) eps``.
``ddim`` takes any N <= T steps on an evenly spaced subset of timesteps; with ``eta = 1`` and
N = T it is DDPM's ancestral sampler draw for draw (tested), with ``eta = 0`` it is
deterministic given its start. ``start`` < T begins from a partly noised given plan (SDEdit),
which is how a diffusion refinement is "initialised by a prior".
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch


@dataclass(frozen=True)
class DiffusionConfig:
    train_steps: int = 100  # T; NoMaD's public default is 10, more lets DDIM take any N <= T
    steps: int = 10  # default denoising steps at inference
    s: float = 0.008  # cosine schedule offset
    max_beta: float = 0.999
    eta: float = 0.0  # DDIM stochasticity: 0 deterministic, 1 DDPM-like
    strength: float = 0.5  # refinement from a prior: the fraction of the schedule it is noised to
    clip: float = 5.0  # network units; predicted clean plans are clamped to +-clip

    def __post_init__(self):
        if self.train_steps < 1:
            raise ValueError(f"DiffusionConfig.train_steps must be >= 1, got {self.train_steps}")
        if not 1 <= self.steps <= self.train_steps:
            raise ValueError(f"DiffusionConfig.steps must be in [1, train_steps={self.train_steps}], "
                             f"got {self.steps}")
        if not 0 < self.strength <= 1:
            raise ValueError(f"DiffusionConfig.strength must be in (0, 1], got {self.strength}")
        if not 0 <= self.eta <= 1:
            raise ValueError(f"DiffusionConfig.eta must be in [0, 1], got {self.eta}")


def cosine_alpha_bar(train_steps: int, s: float = 0.008, max_beta: float = 0.999) -> torch.Tensor:
    """(T + 1,) float64: alpha_bar[0] = 1 (clean) .. alpha_bar[T] ~ 0 (pure noise)."""
    t = torch.arange(train_steps + 1, dtype=torch.float64) / train_steps
    f = torch.cos((t + s) / (1 + s) * math.pi / 2) ** 2
    ab = f / f[0]
    beta = torch.clamp(1 - ab[1:] / ab[:-1], max=max_beta)
    return torch.cat([ab.new_ones(1), torch.cumprod(1 - beta, 0)])


class Diffusion:
    """The schedule and the samplers; the noise network is passed in: ``eps(x, t01, cond)``
    with ``t01 = t / T`` in [0, 1] (so that the velocity net's time embedding fits)."""

    def __init__(self, cfg: DiffusionConfig = DiffusionConfig()):
        self.cfg = cfg
        self.T = cfg.train_steps
        self.alpha_bar = cosine_alpha_bar(cfg.train_steps, cfg.s, cfg.max_beta)

    def _ab(self, t: torch.Tensor, like: torch.Tensor) -> torch.Tensor:
        return self.alpha_bar.to(like.device)[t].to(like.dtype)

    def loss(self, net, x0: torch.Tensor, cond: torch.Tensor,
             generator: torch.Generator | None = None) -> torch.Tensor:
        b = x0.shape[0]
        t = torch.randint(1, self.T + 1, (b,), generator=generator, device=x0.device)
        eps = torch.randn(x0.shape, generator=generator, device=x0.device, dtype=x0.dtype)
        ab = self._ab(t, x0)[:, None, None]
        xt = ab.sqrt() * x0 + (1 - ab).sqrt() * eps
        return torch.mean((net(xt, t.to(x0.dtype) / self.T, cond) - eps) ** 2)

    def timesteps(self, steps: int, start: int | None = None) -> list[int]:
        """N evenly spaced timesteps from ``start`` (default T) down, then 0."""
        start = self.T if start is None else start
        if not 1 <= steps <= start:
            raise ValueError(f"steps must be in [1, {start}] for this schedule, got {steps}")
        ts = torch.linspace(start, 0, steps + 1).round().long().tolist()
        return ts

    def start_step(self, strength: float) -> int:
        return max(1, int(round(strength * self.T)))

    def noise_to(self, x0: torch.Tensor, t: int, generator=None) -> torch.Tensor:
        ab = float(self.alpha_bar[t])
        eps = torch.randn(x0.shape, generator=generator, device=x0.device, dtype=x0.dtype)
        return math.sqrt(ab) * x0 + math.sqrt(1 - ab) * eps

    def ddim(self, net, xt: torch.Tensor, cond: torch.Tensor, steps: int, start: int | None = None,
             eta: float | None = None, generator=None) -> torch.Tensor:
        """Denoise ``xt`` (at timestep ``start``, default T) to a clean plan in ``steps`` calls."""
        eta = self.cfg.eta if eta is None else eta
        ts = self.timesteps(steps, start)
        x = xt
        for t, t_next in zip(ts[:-1], ts[1:]):
            ab, ab_next = float(self.alpha_bar[t]), float(self.alpha_bar[t_next])
            tt = torch.full((x.shape[0],), t / self.T, dtype=x.dtype, device=x.device)
            eps = net(x, tt, cond)
            x0 = ((x - math.sqrt(1 - ab) * eps) / math.sqrt(ab)).clamp(-self.cfg.clip, self.cfg.clip)
            eps = (x - math.sqrt(ab) * x0) / math.sqrt(1 - ab)  # consistent with the clamp
            sigma = eta * math.sqrt((1 - ab_next) / (1 - ab) * (1 - ab / ab_next))
            x = math.sqrt(ab_next) * x0 + math.sqrt(max(1 - ab_next - sigma ** 2, 0.0)) * eps
            if sigma > 0:
                x = x + sigma * torch.randn(x.shape, generator=generator, device=x.device,
                                            dtype=x.dtype)
        return x

    def ddpm(self, net, xt: torch.Tensor, cond: torch.Tensor, generator=None) -> torch.Tensor:
        """DDPM's ancestral sampler over all T steps, posterior mean plus posterior noise."""
        x = xt
        for t in range(self.T, 0, -1):
            ab, ab_prev = float(self.alpha_bar[t]), float(self.alpha_bar[t - 1])
            beta = 1 - ab / ab_prev
            tt = torch.full((x.shape[0],), t / self.T, dtype=x.dtype, device=x.device)
            eps = net(x, tt, cond)
            x0 = ((x - math.sqrt(1 - ab) * eps) / math.sqrt(ab)).clamp(-self.cfg.clip, self.cfg.clip)
            mean = (math.sqrt(ab_prev) * beta / (1 - ab) * x0
                    + math.sqrt(1 - beta) * (1 - ab_prev) / (1 - ab) * x)
            var = beta * (1 - ab_prev) / (1 - ab)
            x = mean
            if t > 1:
                x = x + math.sqrt(var) * torch.randn(x.shape, generator=generator, device=x.device,
                                                     dtype=x.dtype)
        return x
