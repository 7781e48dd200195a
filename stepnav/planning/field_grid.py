"""The robot-centric bird's-eye-view grid: the one place that converts metres <-> cells.

Robot frame (REP 103): x forward, y left, metres. A field on this grid is an array of shape
``(rows, cols)``; row ``i`` runs along x (row 0 at ``x_min``), column ``j`` along y (column 0 at
``y_min``). Cell ``(i, j)`` covers ``[x_min + i*dx, x_min + (i+1)*dx) x [y_min + j*dy, ...)`` and
its centre is half a cell further on. "Fractional" indices put cell centres on integers, which
is what bilinear sampling wants.

Every function takes numpy arrays of points ``(..., 2)``; ``sample_torch`` is the differentiable
counterpart for fields held as tensors.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class FieldGrid:
    """A BEV grid. Defaults: 64 x 64 cells over x in [-1, 7] m, y in [-4, 4] m (0.125 m cells)."""

    x_min: float = -1.0  # m, rear edge
    x_max: float = 7.0  # m, front edge
    y_min: float = -4.0  # m, right edge
    y_max: float = 4.0  # m, left edge
    rows: int = 64  # cells along x
    cols: int = 64  # cells along y

    def __post_init__(self):
        for name in ("x_min", "x_max", "y_min", "y_max"):
            if not np.isfinite(getattr(self, name)):
                raise ValueError(f"FieldGrid.{name} must be finite, got {getattr(self, name)}")
        if not self.x_max > self.x_min:
            raise ValueError(f"FieldGrid.x_max ({self.x_max}) must exceed x_min ({self.x_min})")
        if not self.y_max > self.y_min:
            raise ValueError(f"FieldGrid.y_max ({self.y_max}) must exceed y_min ({self.y_min})")
        for name in ("rows", "cols"):
            v = getattr(self, name)
            if not isinstance(v, (int, np.integer)) or v < 2:
                raise ValueError(f"FieldGrid.{name} must be an integer >= 2, got {v!r}")

    # -- sizes -------------------------------------------------------------------------------
    @property
    def shape(self) -> tuple[int, int]:
        return (int(self.rows), int(self.cols))

    @property
    def dx(self) -> float:
        return (self.x_max - self.x_min) / self.rows

    @property
    def dy(self) -> float:
        return (self.y_max - self.y_min) / self.cols

    # -- metres <-> cells ----------------------------------------------------------------------
    def fractional(self, points) -> np.ndarray:
        """(..., 2) metres -> (..., 2) fractional (row, col); cell centres are integers."""
        p = np.asarray(points, dtype=np.float64)
        return np.stack([(p[..., 0] - self.x_min) / self.dx - 0.5,
                         (p[..., 1] - self.y_min) / self.dy - 0.5], axis=-1)

    def to_cell(self, points) -> np.ndarray:
        """(..., 2) metres -> (..., 2) int (row, col) of the cell containing each point.

        Points outside the grid get indices outside ``[0, rows) x [0, cols)``; see ``contains``.
        """
        return np.floor(self.fractional(points) + 0.5).astype(np.int64)

    def cell_centre(self, cells) -> np.ndarray:
        """(..., 2) (row, col) -> (..., 2) metres of the cell centres."""
        c = np.asarray(cells, dtype=np.float64)
        return np.stack([self.x_min + (c[..., 0] + 0.5) * self.dx,
                         self.y_min + (c[..., 1] + 0.5) * self.dy], axis=-1)

    def centres(self) -> np.ndarray:
        """(rows, cols, 2) metres of every cell centre."""
        i, j = np.meshgrid(np.arange(self.rows), np.arange(self.cols), indexing="ij")
        return self.cell_centre(np.stack([i, j], axis=-1))

    def flat_index(self, cells) -> np.ndarray:
        c = np.asarray(cells, dtype=np.int64)
        return c[..., 0] * self.cols + c[..., 1]

    def unflat_index(self, flat) -> np.ndarray:
        f = np.asarray(flat, dtype=np.int64)
        return np.stack([f // self.cols, f % self.cols], axis=-1)

    def contains(self, points) -> np.ndarray:
        p = np.asarray(points, dtype=np.float64)
        return ((p[..., 0] >= self.x_min) & (p[..., 0] < self.x_max)
                & (p[..., 1] >= self.y_min) & (p[..., 1] < self.y_max))

    def robot_cell(self) -> np.ndarray:
        return self.to_cell(np.zeros(2))

    def project_to_border(self, points, origin=(0.0, 0.0)) -> np.ndarray:
        """Points outside the grid moved along the ray from ``origin`` onto the grid's border.

        Points inside are returned unchanged. ``origin`` must lie inside the grid. The result is
        pulled in by a thousandth of a cell so that ``to_cell`` lands on a border cell.
        """
        p = np.array(points, dtype=np.float64)
        o = np.asarray(origin, dtype=np.float64)
        if not self.contains(o):
            raise ValueError(f"origin must lie inside the grid, got {o.tolist()}")
        d = p - o
        eps_x, eps_y = 1e-3 * self.dx, 1e-3 * self.dy
        lo = np.array([self.x_min + eps_x, self.y_min + eps_y])
        hi = np.array([self.x_max - eps_x, self.y_max - eps_y])
        with np.errstate(divide="ignore", invalid="ignore"):
            # Largest s in [0, 1] keeping o + s d inside the box, per axis, then the tighter one.
            s_hi = np.where(d > 0, (hi - o) / d, np.inf)
            s_lo = np.where(d < 0, (lo - o) / d, np.inf)
        s = np.clip(np.minimum(s_hi, s_lo).min(axis=-1), 0.0, 1.0)
        return o + s[..., None] * d

    def splat(self, points, value: float = 1.0, out: np.ndarray | None = None) -> np.ndarray:
        """Mark the cells that the polyline through ``points`` (N, 2) crosses; cells off the grid
        are dropped. Segments are sampled at a quarter cell so that no cell along them is missed."""
        field = np.zeros(self.shape, dtype=np.float32) if out is None else out
        p = np.asarray(points, dtype=np.float64).reshape(-1, 2)
        if len(p) == 0:
            return field
        if len(p) > 1:
            seg = np.diff(p, axis=0)
            n = np.maximum(1, np.ceil(np.linalg.norm(seg, axis=1) / (0.25 * min(self.dx, self.dy))))
            n = n.astype(np.int64)
            start = np.repeat(p[:-1], n, axis=0)
            frac = np.concatenate([np.arange(k) / k for k in n])[:, None]
            p = np.concatenate([start + frac * np.repeat(seg, n, axis=0), p[-1:]], axis=0)
        p = p[self.contains(p)]
        c = self.to_cell(p)
        field[c[:, 0], c[:, 1]] = value
        return field

    def sample(self, field: np.ndarray, points) -> np.ndarray:
        """Bilinear value of ``field`` (rows, cols) at ``points`` (..., 2) metres; clamped at
        the border (outside the grid a point reads the nearest border value). A stack of
        layers (rows, cols, C) gives (..., C), each layer exactly as sampled alone."""
        # np.minimum/np.maximum for np.clip and flat indices: the same numbers, a fraction of
        # the numpy overhead (the prior samples its candidates on every plan)
        p = np.asarray(points, dtype=np.float64)
        r = np.minimum(np.maximum((p[..., 0] - self.x_min) / self.dx - 0.5, 0), self.rows - 1)
        c = np.minimum(np.maximum((p[..., 1] - self.y_min) / self.dy - 0.5, 0), self.cols - 1)
        r0 = np.minimum(np.maximum(np.floor(r).astype(np.int64), 0), self.rows - 2)
        c0 = np.minimum(np.maximum(np.floor(c).astype(np.int64), 0), self.cols - 2)
        ar, ac = r - r0, c - c0
        v = np.asarray(field)
        if v.shape[:2] != self.shape:
            raise ValueError(f"field must have the grid's shape {self.shape}, got {v.shape}")
        i = r0 * self.cols + c0
        if v.ndim == 3:  # the same weights for every layer
            ar, ac = ar[..., None], ac[..., None]
            v = v.reshape(self.rows * self.cols, v.shape[2])
        else:
            v = v.ravel()
        return ((1 - ar) * (1 - ac) * v[i] + (1 - ar) * ac * v[i + 1]
                + ar * (1 - ac) * v[i + self.cols] + ar * ac * v[i + self.cols + 1])

    def sample_torch(self, field, points):
        """Differentiable bilinear sampling: ``field`` (B, rows, cols) tensor, ``points``
        (B, N, 2) tensor in metres -> (B, N). Same convention and clamping as ``sample``."""
        import torch
        import torch.nn.functional as F

        # grid_sample's normalised coordinates with align_corners=True put -1 and +1 on the
        # first and last cell centres, i.e. fractional index 0 and rows-1.
        fr = (points[..., 0] - self.x_min) / self.dx - 0.5
        fc = (points[..., 1] - self.y_min) / self.dy - 0.5
        gx = 2 * fc / (self.cols - 1) - 1  # grid_sample's x indexes the last (column) axis
        gy = 2 * fr / (self.rows - 1) - 1
        grid = torch.stack([gx, gy], dim=-1).unsqueeze(1)  # (B, 1, N, 2)
        out = F.grid_sample(field.unsqueeze(1), grid.to(field.dtype), mode="bilinear",
                            padding_mode="border", align_corners=True)
        return out[:, 0, 0]

    def heatmap(self, point, sigma: float = 0.5) -> np.ndarray:
        """(rows, cols) float32 Gaussian bump (peak 1, ``sigma`` metres) at ``point`` (2,),
        projected onto the border first when it lies outside the grid."""
        g = self.project_to_border(np.asarray(point, dtype=np.float64).reshape(2))
        # ((centres() - g) ** 2).sum(axis=-1) by axis: the same sums, a third of the time
        # (every plan towards a goal position builds one)
        x = self.x_min + (np.arange(self.rows, dtype=np.float64) + 0.5) * self.dx
        y = self.y_min + (np.arange(self.cols, dtype=np.float64) + 0.5) * self.dy
        d2 = ((x - g[0]) ** 2)[:, None] + (y - g[1]) ** 2
        return np.exp(-0.5 * d2 / sigma ** 2).astype(np.float32)

    def as_dict(self) -> dict:
        return {"x_min": self.x_min, "x_max": self.x_max, "y_min": self.y_min,
                "y_max": self.y_max, "rows": int(self.rows), "cols": int(self.cols)}
