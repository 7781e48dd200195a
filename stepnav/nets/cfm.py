"""Regularised conditional flow matching (Reg-CFM) over the plan's K waypoints.

``v_theta(tau_t, t, c)`` is a small 1-D conv U-Net over the waypoints with FiLM on the time
embedding and the context ``c`` (which carries ``z_c``). Training: ``tau_t = (1-t) tau_0 + t tau_1``
with ``tau_0`` a prior sample and ``tau_1`` the expert's future, target ``u = tau_1 - tau_0``;
the loss is ``|v - u|^2 + rho L_smooth + kappa L_safe`` with both regularisers on the predicted
endpoint ``tau_1_hat = tau_t + (1 - t) v`` in metres.

``L_smooth`` sums squared third differences (jerk) of the waypoints, the robot's position
prepended so that the first waypoints count too.

``L_safe`` is the barrier ``-log(d - eps)`` on a clearance ``d``. Below ``d - eps = floor`` it
continues along its tangent line, so it stays finite with a gradient that still points out of
the obstacle (a flat floor would stop pushing exactly where it matters). ``barrier_input``
says what ``d`` is:

- ``"field"`` (the shipped models'): the label's free space, box-filtered over 3 x 3 cells
  (``stepnav.planning.prior.label_field``). It is flat, so the barrier has no gradient in free
  space and none 0.1 m or more inside an obstacle: it pushes only within a cell of an edge.
- ``"distance"``: the label's signed distance to the nearest obstacle cell in metres (negative
  inside), the paper's clearance, with ``distance_eps`` and ``distance_floor`` in metres: a
  gradient everywhere, out of obstacles and away from their edges.

Inference: N Euler steps ``tau <- tau + v / N`` from the prior; N is chosen per call.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch
import torch.nn.functional as F
from torch import nn


@dataclass(frozen=True)
class CFMConfig:
    width: int = 64  # channels of the U-Net's top level
    time_dim: int = 32
    rho: float = 0.1  # weight of L_smooth (per m^2 of jerk)
    kappa: float = 0.02  # weight of L_safe
    barrier_eps: float = 0.1  # clearance (in F) below which the barrier would be infinite
    barrier_floor: float = 0.05  # where the log turns into its tangent line
    barrier_input: str = "field"  # or "distance": what the barrier reads (module docstring)
    distance_eps: float = 0.05  # m, with barrier_input "distance"
    distance_floor: float = 0.05  # m
    prior_noise: float = 0.05  # m, std of noise added to training prior samples
    steps: int = 5  # default Euler steps at inference

    def __post_init__(self):
        if self.steps < 1:
            raise ValueError(f"CFMConfig.steps must be >= 1, got {self.steps}")
        for name in ("barrier_floor", "distance_floor"):
            if not getattr(self, name) > 0:
                raise ValueError(f"CFMConfig.{name} must be positive, got {getattr(self, name)}")
        if self.barrier_input not in ("field", "distance"):
            raise ValueError(f"CFMConfig.barrier_input must be 'field' or 'distance', got "
                             f"{self.barrier_input!r}")


def time_embedding(t: torch.Tensor, dim: int) -> torch.Tensor:
    half = dim // 2
    freqs = torch.exp(-math.log(1000.0) * torch.arange(half, device=t.device) / half)
    a = t[:, None] * freqs[None, :] * 100.0
    return torch.cat([a.sin(), a.cos()], dim=-1)


class _Block(nn.Module):
    def __init__(self, c_in: int, c_out: int, film_dim: int):
        super().__init__()
        self.conv1 = nn.Conv1d(c_in, c_out, 3, padding=1)
        self.conv2 = nn.Conv1d(c_out, c_out, 3, padding=1)
        self.film = nn.Linear(film_dim, 2 * c_out)
        self.skip = nn.Conv1d(c_in, c_out, 1) if c_in != c_out else nn.Identity()

    def forward(self, x, film):
        return self.modulated(x, *self.modulation(film))

    def modulation(self, film):
        """The FiLM scale (1 + g) and shift b, (B, c_out, 1) each."""
        g, b = self.film(film).unsqueeze(-1).chunk(2, dim=1)
        return 1 + g, b

    def modulated(self, x, scale, shift):
        h = F.silu(self.conv1(x))
        h = F.silu(self.conv2(h * scale + shift))
        return h + self.skip(x)


class VelocityNet(nn.Module):
    """(B, K, 2) normalised waypoints, t (B,), cond (B, C) -> velocity (B, K, 2)."""

    def __init__(self, cond_dim: int, cfg: CFMConfig = CFMConfig()):
        super().__init__()
        w, film = cfg.width, cfg.width
        self.time_dim = cfg.time_dim
        self.film = nn.Sequential(nn.Linear(cfg.time_dim + cond_dim, film), nn.SiLU(),
                                  nn.Linear(film, film))
        self.down = _Block(2, w, film)
        self.mid = _Block(w, 2 * w, film)
        self.up = _Block(3 * w, w, film)
        self.out = nn.Conv1d(w, 2, 1)
        nn.init.zeros_(self.out.weight)
        nn.init.zeros_(self.out.bias)

    def forward(self, tau, t, cond):
        return self.modulated(tau, self.modulations(t, cond))

    def modulations(self, t, cond) -> list:
        """The FiLM terms of the three blocks for times t (B,) and conditioning (B, C)."""
        film = self.film(torch.cat([time_embedding(t, self.time_dim), cond], dim=-1))
        return [blk.modulation(film) for blk in (self.down, self.mid, self.up)]

    def modulated(self, tau, mods):
        x = tau.transpose(1, 2)  # (B, 2, K)
        h1 = self.down.modulated(x, *mods[0])
        h2 = self.mid.modulated(F.avg_pool1d(h1, 2, ceil_mode=True), *mods[1])
        h2 = F.interpolate(h2, size=h1.shape[-1], mode="nearest")
        h = self.up.modulated(torch.cat([h1, h2], dim=1), *mods[2])
        return self.out(h).transpose(1, 2)


def jerk_penalty(waypoints: torch.Tensor) -> torch.Tensor:
    """L_smooth per sample for (B, K, 2) metres, the robot's origin prepended."""
    p = torch.cat([torch.zeros_like(waypoints[:, :1]), waypoints], dim=1)
    if p.shape[1] < 4:
        return p.new_zeros(p.shape[0])
    j = p[:, 3:] - 3 * p[:, 2:-1] + 3 * p[:, 1:-2] - p[:, :-3]
    return j.pow(2).sum((1, 2))


def barrier(clearance: torch.Tensor, eps: float, floor: float) -> torch.Tensor:
    """-log(d - eps), continued below d - eps = floor by its tangent line; elementwise."""
    z = clearance - eps
    safe = torch.clamp(z, min=floor)
    return torch.where(z >= floor, -torch.log(safe), -math.log(floor) + (floor - z) / floor)


def integrate(net: VelocityNet, tau0: torch.Tensor, cond: torch.Tensor, steps: int) -> torch.Tensor:
    """N Euler steps of the learned flow from t = 0 to t = 1.

    The FiLM terms depend on t and the conditioning only, never on tau, so a ``VelocityNet``'s
    are computed for all N steps in one batch before the loop, which then runs the convolutions
    alone (the same function; the last bits may differ from per-step calls). A net with an
    ``integrate`` method (the onnx runtime's, ``stepnav.runtime``) runs the loop itself; other
    nets are called as they are.
    """
    if steps < 1:
        raise ValueError(f"steps must be >= 1, got {steps}")
    if hasattr(net, "integrate"):  # a runtime that runs the whole loop as one graph
        return net.integrate(tau0, cond, steps)
    tau = tau0
    dt = 1.0 / steps
    b = tau.shape[0]
    ts = torch.arange(steps, dtype=tau.dtype, device=tau.device) * dt
    if isinstance(net, VelocityNet):
        mods = net.modulations(ts.repeat_interleave(b), cond.repeat(steps, 1))
        for n in range(steps):
            step = [(scale[n * b:(n + 1) * b], shift[n * b:(n + 1) * b]) for scale, shift in mods]
            tau = tau + dt * net.modulated(tau, step)
        return tau
    for n in range(steps):
        tau = tau + dt * net(tau, ts[n].expand(b), cond)
    return tau
