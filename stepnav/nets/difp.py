"""Dynamics-inspired feature projection (DIFP).

For per-frame features Z (T x D) and the context ``z_c = sum_t w_t z_t``, ``w = softmax(v)``
with learned per-frame scores ``v``, the refined features minimise

    ||Z' - Z||^2 + ||L Z'||^2 + ||Z' - 1 z_c^T||^2

with L the (T-2) x T second-difference operator (rows ``[1, -2, 1]``). Setting the gradient
``2(Z' - Z) + 2 L^T L Z' + 2(Z' - 1 z_c^T)`` to zero gives ``Z~ = (2I + L^T L)^-1 (Z + 1 z_c^T)``;
``z_c`` is held fixed in the minimisation, as in the paper. The inverse depends only on T and is
computed once. With ``enabled=False`` the features pass through unchanged (``z_c`` is still
formed, since later stages condition on it).
"""

from __future__ import annotations

import torch
from torch import nn


def second_difference(t: int, dtype=torch.float64) -> torch.Tensor:
    """(max(T-2, 0), T) second-difference matrix."""
    m = torch.zeros(max(t - 2, 0), t, dtype=dtype)
    for r in range(t - 2):
        m[r, r:r + 3] = torch.tensor([1.0, -2.0, 1.0], dtype=dtype)
    return m


def difp_operator(t: int) -> torch.Tensor:
    lap = second_difference(t)
    return torch.linalg.inv(2 * torch.eye(t, dtype=torch.float64) + lap.T @ lap)


def difp_objective(z_ref: torch.Tensor, z: torch.Tensor, zc: torch.Tensor) -> torch.Tensor:
    """The paper's objective at candidate ``z_ref`` (T, D) for features ``z`` and context ``zc``."""
    lap = second_difference(z.shape[0], z.dtype)
    return (((z_ref - z) ** 2).sum() + ((lap @ z_ref) ** 2).sum()
            + ((z_ref - zc[None, :]) ** 2).sum())


class DIFP(nn.Module):
    def __init__(self, dim: int, context: int, enabled: bool = True):
        super().__init__()
        self.score = nn.Linear(dim, 1)
        self.enabled = enabled
        self.register_buffer("op", difp_operator(context).float())

    def forward(self, z: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """z (B, T, D) -> (refined (B, T, D), z_c (B, D))."""
        w = torch.softmax(self.score(z).squeeze(-1), dim=-1)
        zc = torch.einsum("bt,btd->bd", w, z)
        if not self.enabled:
            return z, zc
        op = self.op if self.op.shape[0] == z.shape[1] else difp_operator(z.shape[1]).to(z)
        return torch.einsum("st,btd->bsd", op.to(z.dtype), z + zc[:, None, :]), zc
