"""The current frame's encoder map read out onto the field grid.

The field decoder sees the frames through one fused vector of ``cond_dim`` numbers a plan; the
encoder's last map of a frame holds 6 x 6 x 128 = 4,608, which its projection reduces to the
frame's 128 (``stepnav.nets.encoders.CNNEncoder``). A linear readout of the current frame's
whole map, fitted to a trained StepNav's frozen field on its training samples, held 60% of the
walkers' island cells blocked where the field held 38% and a lift through the floor plane 47%
(``bench.field_probe``, docs/walkers.md): the walkers are in the map and lost on the way to the
decoder. Here the readout is part of the model: a linear layer from the map to a coarse grid of
channels, upsampled through convs that see the cells' coordinates, added to the field's
logits. No camera geometry: the layer learns where each part of the map lands on the grid. Its
last layer starts at zero, so a model warm-started with it begins where it was. At the
default sizes it holds 4.7 M parameters (the linear layer, 4,608 x 1,024) and costs 37 MFLOP a
plan, 18 of them the current frame's map, computed again from the frame.
"""

from __future__ import annotations

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

from stepnav.nets.ground import cell_coords, correction_head
from stepnav.planning.field_grid import FieldGrid


class FrameReadout(nn.Module):
    """encoder map (B, C, h, w) of the current frame -> field logit correction (B, rows, cols).

    ``seed`` cells a side and ``width`` channels for the readout's grid, upsampled to
    ``grid / coarse`` for the convs, then to the grid."""

    def __init__(self, grid: FieldGrid, map_shape: tuple[int, int, int], width: int = 16,
                 seed: int = 8, coarse: int = 2):
        super().__init__()
        if grid.rows % coarse or grid.cols % coarse:
            raise ValueError(f"the field grid {grid.shape} must be divisible by coarse={coarse}")
        self.seed, self.width = seed, width
        self.readout = nn.Linear(int(np.prod(map_shape)), width * seed * seed)
        # computed from the configuration, not stored in checkpoints
        self.register_buffer("coords", cell_coords(grid.rows // coarse, grid.cols // coarse),
                             persistent=False)
        self.head = correction_head(width + 2, width)
        self.shape = grid.shape

    def forward(self, feature_map: torch.Tensor) -> torch.Tensor:
        b = feature_map.shape[0]
        x = self.readout(feature_map.flatten(1)).view(b, self.width, self.seed, self.seed)
        x = F.interpolate(x, size=self.coords.shape[-2:], mode="bilinear", align_corners=False)
        out = self.head(torch.cat([x, self.coords.expand(b, -1, -1, -1).to(x.dtype)], dim=1))
        return F.interpolate(out, size=self.shape, mode="bilinear", align_corners=False)[:, 0]
