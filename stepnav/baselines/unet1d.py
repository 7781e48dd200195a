"""NoMaD's noise predictor at its public size: a 1-D conv U-Net over the K waypoints.

The public NoMaD configuration: ``down_dims`` 64, 128, 256, kernel 5, GroupNorm with 8 groups,
Mish, a 256-d sinusoidal step embedding through a 4x MLP, and FiLM by an additive bias from
(step embedding, conditioning) in every residual block (``cond_predict_scale`` off). Each level
has two residual blocks; every level but the deepest halves the length (stride-2 conv), the
middle has two blocks at the deepest width, and the way up has two blocks per level below the
deepest, each after concatenating the skip from the same length, then doubles the length
(transposed conv). So with 3 levels the way up has 2 levels, and the top skip is not used.
``(B, K, 2)`` in, ``(B, K, 2)`` out, the signature of ``stepnav.nets.cfm.VelocityNet``.

Written here from that description, at this project's conditioning width (``cond_dim``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch
import torch.nn.functional as F
from torch import nn


@dataclass(frozen=True)
class UNet1DConfig:
    down_dims: tuple = (64, 128, 256)  # public NoMaD
    kernel: int = 5
    groups: int = 8  # GroupNorm groups; every width must be divisible by it
    time_dim: int = 256  # step embedding (the MLP inside is 4x as wide)

    def __post_init__(self):
        if len(self.down_dims) < 1 or any(int(d) < 1 for d in self.down_dims):
            raise ValueError(f"UNet1DConfig.down_dims must be positive widths, got {self.down_dims}")
        if any(int(d) % self.groups for d in self.down_dims):
            raise ValueError(f"UNet1DConfig.down_dims {self.down_dims} must be divisible by "
                             f"groups={self.groups}")
        if self.kernel < 1 or self.kernel % 2 == 0:
            raise ValueError(f"UNet1DConfig.kernel must be odd, got {self.kernel}")
        if self.time_dim < 2 or self.time_dim % 2:
            raise ValueError(f"UNet1DConfig.time_dim must be even, got {self.time_dim}")


def step_embedding(t: torch.Tensor, dim: int) -> torch.Tensor:
    """Sinusoidal embedding of the diffusion step (``t`` in [0, 1], scaled to 0..100)."""
    half = dim // 2
    freqs = torch.exp(-math.log(10000.0) * torch.arange(half, device=t.device) / max(half - 1, 1))
    a = (100.0 * t)[:, None] * freqs[None, :]
    return torch.cat([a.sin(), a.cos()], dim=-1)


class _ConvNorm(nn.Sequential):
    def __init__(self, c_in: int, c_out: int, kernel: int, groups: int):
        super().__init__(nn.Conv1d(c_in, c_out, kernel, padding=kernel // 2),
                         nn.GroupNorm(groups, c_out), nn.Mish())


class _Residual(nn.Module):
    def __init__(self, c_in: int, c_out: int, cond: int, cfg: UNet1DConfig):
        super().__init__()
        self.a = _ConvNorm(c_in, c_out, cfg.kernel, cfg.groups)
        self.b = _ConvNorm(c_out, c_out, cfg.kernel, cfg.groups)
        self.film = nn.Sequential(nn.Mish(), nn.Linear(cond, c_out))
        self.skip = nn.Conv1d(c_in, c_out, 1) if c_in != c_out else nn.Identity()

    def forward(self, x, cond):
        h = self.a(x) + self.film(cond)[:, :, None]
        return self.b(h) + self.skip(x)


class UNet1D(nn.Module):
    """(B, K, 2) waypoints, t (B,) in [0, 1], cond (B, C) -> (B, K, 2)."""

    def __init__(self, cond_dim: int, cfg: UNet1DConfig = UNet1DConfig()):
        super().__init__()
        dims = [2] + [int(d) for d in cfg.down_dims]
        td = cfg.time_dim
        self.time_dim = td
        self.time = nn.Sequential(nn.Linear(td, 4 * td), nn.Mish(), nn.Linear(4 * td, td))
        c = td + cond_dim
        levels = list(zip(dims[:-1], dims[1:]))
        self.down = nn.ModuleList()
        for i, (a, b) in enumerate(levels):
            last = i == len(levels) - 1
            self.down.append(nn.ModuleList([
                _Residual(a, b, c, cfg), _Residual(b, b, c, cfg),
                nn.Conv1d(b, b, 3, stride=2, padding=1) if not last else nn.Identity()]))
        deep = dims[-1]
        self.mid = nn.ModuleList([_Residual(deep, deep, c, cfg), _Residual(deep, deep, c, cfg)])
        self.up = nn.ModuleList()
        for a, b in reversed(levels[1:]):
            self.up.append(nn.ModuleList([
                _Residual(2 * b, a, c, cfg), _Residual(a, a, c, cfg),
                nn.ConvTranspose1d(a, a, 4, stride=2, padding=1)]))
        self.out = nn.Sequential(_ConvNorm(dims[1], dims[1], cfg.kernel, cfg.groups),
                                 nn.Conv1d(dims[1], 2, 1))

    def forward(self, tau, t, cond):
        c = torch.cat([self.time(step_embedding(t, self.time_dim)), cond], dim=-1)
        x = tau.transpose(1, 2)  # (B, 2, K)
        k = x.shape[-1]
        skips = []
        for res1, res2, down in self.down:
            x = res2(res1(x, c), c)
            skips.append(x)
            x = down(x)
        for res in self.mid:
            x = res(x, c)
        for res1, res2, up in self.up:
            skip = skips.pop()
            if x.shape[-1] != skip.shape[-1]:  # odd lengths on the way down
                x = F.interpolate(x, size=skip.shape[-1], mode="nearest")
            x = torch.cat([x, skip], dim=1)
            x = up(res2(res1(x, c), c))
        x = self.out(x)
        if x.shape[-1] != k:  # K not a multiple of 2^(levels-1): back to K waypoints
            x = F.interpolate(x, size=k, mode="nearest")
        return x.transpose(1, 2)
