"""Waypoint normalisation: the one place where metres become network units and back.

Networks see waypoints divided by a per-axis scale (the root mean square of the training
targets, so that a unit Gaussian has the size of real plans). Priors, targets, plans and
losses in metres all pass through this object; it is stored in every checkpoint.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Normalisation:
    scale: tuple = (1.0, 0.5)  # m per network unit along x and y

    def __post_init__(self):
        if len(self.scale) != 2 or not all(np.isfinite(s) and s > 0 for s in self.scale):
            raise ValueError(f"Normalisation.scale must be two positive numbers, got {self.scale}")

    @classmethod
    def fit(cls, waypoints: np.ndarray, floor: float = 0.05) -> "Normalisation":
        """From training targets (N, K, 2) metres."""
        w = np.asarray(waypoints, dtype=np.float64).reshape(-1, 2)
        rms = np.sqrt((w ** 2).mean(axis=0)) if len(w) else np.array([1.0, 0.5])
        return cls(tuple(float(max(v, floor)) for v in rms))

    def to_net(self, metres):
        return metres / _scale_like(self.scale, metres)

    def to_metres(self, net):
        return net * _scale_like(self.scale, net)


def _scale_like(scale, x):
    if isinstance(x, np.ndarray):
        return np.asarray(scale, dtype=x.dtype)
    import torch

    return torch.as_tensor(scale, dtype=x.dtype, device=x.device)
