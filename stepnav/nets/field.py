"""The success field: a conv decoder to F on the FieldGrid, and its variational loss.

The paper defines F as the minimiser of

    E[F] = sum over cells of (F - y)^2 + mu |grad F|^2 + nu |Hess F|^2

Discretised here with differences per cell (so mu and nu do not depend on the grid's metres):
forward differences for the gradient, second central differences for F_xx and F_yy, the
forward mixed difference for F_xy, and ``|Hess F|^2 = F_xx^2 + F_yy^2 + 2 F_xy^2``, each summed
over the cells where its stencil fits. Its stationarity condition is the linear system
``(I + mu D^T D + nu H^T H) F = y`` (D, H the difference operators), the discrete form of the
Euler-Lagrange equation ``F - y - mu Lap F + nu Lap^2 F = 0``. (The paper prints the two
derivative terms with the opposite signs; with a positive mu the sign must be as here for the
gradient term to smooth.) Training replaces the squared error by BCE on the decoder's logits,
for a probabilistic output; the regulariser is the same.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn


def derivative_penalties(f: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Per-sample sums of |grad f|^2 and |Hess f|^2 for fields f (B, H, W), per-cell units."""
    gx = f[:, 1:, :] - f[:, :-1, :]
    gy = f[:, :, 1:] - f[:, :, :-1]
    fxx = f[:, 2:, :] - 2 * f[:, 1:-1, :] + f[:, :-2, :]
    fyy = f[:, :, 2:] - 2 * f[:, :, 1:-1] + f[:, :, :-2]
    fxy = f[:, 1:, 1:] - f[:, 1:, :-1] - f[:, :-1, 1:] + f[:, :-1, :-1]
    grad = gx.pow(2).sum((1, 2)) + gy.pow(2).sum((1, 2))
    hess = fxx.pow(2).sum((1, 2)) + fyy.pow(2).sum((1, 2)) + 2 * fxy.pow(2).sum((1, 2))
    return grad, hess


def field_energy(f: torch.Tensor, y: torch.Tensor, mu: float, nu: float) -> torch.Tensor:
    """The discrete variational energy per sample (B,)."""
    grad, hess = derivative_penalties(f)
    return (f - y).pow(2).sum((1, 2)) + mu * grad + nu * hess


def field_loss(logits: torch.Tensor, label: torch.Tensor, mu: float, nu: float,
               weight: torch.Tensor | None = None) -> torch.Tensor:
    """BCE(F, y) + (mu |grad F|^2 + nu |Hess F|^2), all per cell, averaged over the batch;
    ``weight`` (same shape) weighs each cell's BCE."""
    bce = F.binary_cross_entropy_with_logits(logits, label, weight=weight)
    grad, hess = derivative_penalties(torch.sigmoid(logits))
    cells = logits.shape[-1] * logits.shape[-2]
    return bce + (mu * grad + nu * hess).mean() / cells


class FieldDecoder(nn.Module):
    """cond (B, C) + goal heatmap (B, H, W) -> field logits (B, H, W).

    Each upsampling stage sees the robot-frame coordinates and the goal heatmap at its
    resolution, so that the field can place corridors in metres and toward the goal.
    """

    def __init__(self, cond_dim: int, shape: tuple[int, int], widths=(64, 32, 16, 8)):
        super().__init__()
        h, w = shape
        self.stages = len(widths) - 1
        self.h0, self.w0 = h // 2 ** self.stages, w // 2 ** self.stages
        if self.h0 * 2 ** self.stages != h or self.w0 * 2 ** self.stages != w:
            raise ValueError(f"field shape {shape} must be divisible by {2 ** self.stages}")
        self.shape = (h, w)
        self.stem = nn.Linear(cond_dim, widths[0] * self.h0 * self.w0)
        self.blocks = nn.ModuleList(
            nn.Conv2d(widths[i] + 3, widths[i + 1], 3, padding=1) for i in range(self.stages))
        self.out = nn.Conv2d(widths[-1], 1, 1)
        ii, jj = torch.meshgrid(torch.linspace(-1, 1, h), torch.linspace(-1, 1, w), indexing="ij")
        self.register_buffer("coords", torch.stack([ii, jj])[None])
        # The coordinates at each stage's resolution never change: pooled once, not per call
        # (pooling is per channel, so the numbers are those of pooling them with the heatmap).
        # Not persistent: checkpoints hold the same tensors as before.
        for i in range(self.stages):
            k = 2 ** (self.stages - 1 - i)
            self.register_buffer(f"coords_{i}", F.avg_pool2d(self.coords, k) if k > 1
                                 else self.coords.clone(), persistent=False)
        self.widths = widths

    def forward(self, cond: torch.Tensor, goal_heatmap: torch.Tensor) -> torch.Tensor:
        b = cond.shape[0]
        x = F.relu(self.stem(cond)).view(b, self.widths[0], self.h0, self.w0)
        heat = goal_heatmap[:, None]
        for i, conv in enumerate(self.blocks):
            x = F.interpolate(x, scale_factor=2, mode="nearest")
            k = 2 ** (self.stages - 1 - i)
            coords = getattr(self, f"coords_{i}").expand(b, -1, -1, -1)
            x = F.relu(conv(torch.cat([x, coords, F.avg_pool2d(heat, k) if k > 1 else heat],
                                      dim=1)))
        return self.out(x)[:, 0]
