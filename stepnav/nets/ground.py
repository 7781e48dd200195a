"""The current frame lifted onto the field grid through the camera's ground plane.

The field decoder sees the frames only through a fused vector, which places a wall but not a
walker's 0.4 m body: the field reads 0.9 at walkers in the way (docs/walkers.md). Here the
current frame's own feature map is sampled where each BEV cell's floor point appears in the
image (``stepnav.planning.depth_field.project_ground``, the camera model of the depth field),
so whatever stands on a cell's floor is read at that cell's pixels, and a small conv head turns
the lifted map into a correction of the field's logits. A standing body also covers the floor
behind it in the image, so the lift marks the cells behind an obstacle as well; the head sees
the cells' coordinates and learns how far that shadow reaches. The head's last layer starts at
zero: a model warm-started with the lift begins with the predictions it had without it.
"""

from __future__ import annotations

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

from stepnav.planning.depth_field import DepthFieldConfig, project_ground
from stepnav.planning.field_grid import FieldGrid


def cell_coords(rows: int, cols: int) -> torch.Tensor:
    """(1, 2, rows, cols): each cell's row and column index scaled to [-1, 1], for a conv head
    that must know where on the grid it is."""
    ii, jj = np.meshgrid(np.linspace(-1, 1, rows), np.linspace(-1, 1, cols), indexing="ij")
    return torch.as_tensor(np.stack([ii, jj]), dtype=torch.float32)[None]


def correction_head(c_in: int, width: int) -> nn.Sequential:
    """Two 3x3 convs and a 1x1 to one logit a cell, the last layer zero: a head added to a
    field begins by changing nothing."""
    head = nn.Sequential(nn.Conv2d(c_in, width, 3, padding=1), nn.ReLU(inplace=True),
                         nn.Conv2d(width, width, 3, padding=1), nn.ReLU(inplace=True),
                         nn.Conv2d(width, 1, 1))
    nn.init.zeros_(head[-1].weight)
    nn.init.zeros_(head[-1].bias)
    return head


class GroundLift(nn.Module):
    """frame (B, 3, H, W) in [0, 1] -> field logit correction (B, rows, cols).

    ``coarse`` cells a side per BEV cell of the lift (2: a 32 x 32 lift of the 64 x 64 grid),
    upsampled to the grid at the end."""

    def __init__(self, grid: FieldGrid, image_size: int, camera: DepthFieldConfig = DepthFieldConfig(),
                 channels: tuple = (16, 32), width: int = 16, coarse: int = 2):
        super().__init__()
        if grid.rows % coarse or grid.cols % coarse:
            raise ValueError(f"the field grid {grid.shape} must be divisible by coarse={coarse}")
        layers, c_in = [], 3
        for c in channels:
            layers += [nn.Conv2d(c_in, c, 3, stride=2, padding=1), nn.ReLU(inplace=True)]
            c_in = c
        self.body = nn.Sequential(*layers)
        lift = FieldGrid(grid.x_min, grid.x_max, grid.y_min, grid.y_max,
                         grid.rows // coarse, grid.cols // coarse)
        uv, inside = project_ground(lift.centres(), image_size, image_size, camera)
        # computed from the configuration, not stored in checkpoints
        self.register_buffer("where", torch.as_tensor(uv, dtype=torch.float32)[None],
                             persistent=False)
        self.register_buffer("inside", torch.as_tensor(inside, dtype=torch.float32)[None, None],
                             persistent=False)
        self.register_buffer("coords", cell_coords(lift.rows, lift.cols), persistent=False)
        self.head = correction_head(c_in + 3, width)
        self.shape = grid.shape

    def lifted(self, frame: torch.Tensor) -> torch.Tensor:
        """(B, C, rows / coarse, cols / coarse): the frame's feature map at each cell's floor
        point, zero where the camera does not see the floor."""
        return self.at_floor_points(self.body((frame - 0.5) * 2.0))

    def at_floor_points(self, x: torch.Tensor) -> torch.Tensor:
        """An image-space map (B, C, h, w) sampled at each lift cell's floor point (any h, w:
        the points are in [-1, 1] image coordinates), zero where the floor is out of view."""
        where = self.where.expand(x.shape[0], -1, -1, -1).to(x.dtype)
        return F.grid_sample(x, where, mode="bilinear", padding_mode="zeros",
                             align_corners=False) * self.inside.to(x.dtype)

    def forward(self, frame: torch.Tensor) -> torch.Tensor:
        b = frame.shape[0]
        h = torch.cat([self.lifted(frame), self.inside.expand(b, -1, -1, -1).to(frame.dtype),
                       self.coords.expand(b, -1, -1, -1).to(frame.dtype)], dim=1)
        out = self.head(h)
        return F.interpolate(out, size=self.shape, mode="bilinear", align_corners=False)[:, 0]
