"""Geometric fields from a metric depth image: the traversability field of the "depth field"
ablation (``depth_field``) and the obstacle costmap of depth safety (``obstacle_field``, used by
``stepnav.planning.depth_guard``).

Source: the simulator's depth camera (``sim.camera.CameraConfig(depth=True)``; MuJoCo's depth
rendering gives metres along the optical axis), passed as ``PolicyObservation.depth``. A learned
monocular depth estimate (the paper uses Depth Anything) would plug in the same way, but no such
model can be loaded here without a network, so the simulator's depth is the source and the field
is therefore an upper bound on what an estimate would give.

Each pixel is back-projected with a pinhole model (square pixels, horizontal field of view
``fov_deg``, pitched down by ``pitch_deg``, mounted at ``camera_x``, ``camera_z`` in the robot
frame; defaults from ``robots/jackal/jackal.xml`` and ``sim.camera.CameraConfig``). Points within
``floor_tolerance`` of the ground are floor, points up to ``max_height`` above it are
obstacles. Per bearing bin from the camera, space is free up to the nearest obstacle (or, when
there is none, up to the farthest floor seen): free cells get F = 1, falling to 0 over
``margin`` before the obstacle ("more distant open space scores higher", as in the paper).
Cells out of view keep ``unknown``; the robot's own footprint is free.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.ndimage import distance_transform_edt

from stepnav.planning.field_grid import FieldGrid


@dataclass(frozen=True)
class DepthFieldConfig:
    fov_deg: float = 90.0  # horizontal field of view of the depth image
    pitch_deg: float = 10.0  # positive looks down
    camera_x: float = 0.252  # m ahead of the robot origin
    camera_z: float = 0.2665  # m above the ground (base_link 0.0635 + camera 0.203)
    floor_tolerance: float = 0.05  # m
    max_height: float = 1.0  # m; returns above this pass over the robot
    max_range: float = 10.0  # m; farther returns (and no return) count as nothing seen
    bins: int = 96  # bearing bins over the field of view (at most one per pixel column)
    margin: float = 0.5  # m over which F falls to 0 before an obstacle
    unknown: float = 0.2  # F of cells never seen
    footprint: float = 0.35  # m, radius of the robot's own free disc
    thickness: float = 0.25  # m behind the nearest return that count as the obstacle itself
    clearance: float = 0.31  # m from a return within which obstacle_field is 0 (the base's radius)

    def __post_init__(self):
        if not 10 <= self.fov_deg <= 170:
            raise ValueError(f"DepthFieldConfig.fov_deg must be in [10, 170], got {self.fov_deg}")
        if not 0 <= self.unknown <= 1:
            raise ValueError(f"DepthFieldConfig.unknown must be in [0, 1], got {self.unknown}")
        if self.bins < 1 or not self.margin > 0:
            raise ValueError("DepthFieldConfig.bins must be >= 1 and margin positive")
        if not self.clearance >= 0:
            raise ValueError(f"DepthFieldConfig.clearance must be >= 0, got {self.clearance}")


def _camera_axes(cfg: DepthFieldConfig) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The camera's view direction, image right and image down in the robot frame."""
    p = np.radians(cfg.pitch_deg)
    return (np.array([np.cos(p), 0.0, -np.sin(p)]), np.array([0.0, -1.0, 0.0]),
            np.array([-np.sin(p), 0.0, -np.cos(p)]))


def back_project(depth: np.ndarray, cfg: DepthFieldConfig = DepthFieldConfig()) -> np.ndarray:
    """(H, W) metres along the optical axis -> (H, W, 3) points in the robot frame (NaN where
    there is no usable return)."""
    d = np.asarray(depth, dtype=np.float64)
    h, w = d.shape
    fx = (w / 2) / np.tan(np.radians(cfg.fov_deg) / 2)
    u = (np.arange(w) + 0.5 - w / 2) / fx  # right, per metre of depth
    v = (np.arange(h) + 0.5 - h / 2) / fx  # down
    fwd, right, down = _camera_axes(cfg)
    ray = fwd + u[None, :, None] * right + v[:, None, None] * down  # (H, W, 3)
    good = np.isfinite(d) & (d > 0) & (d < cfg.max_range)
    pts = np.array([cfg.camera_x, 0.0, cfg.camera_z]) + np.where(good, d, np.nan)[..., None] * ray
    return pts


def project_ground(points: np.ndarray, width: int, height: int,
                   cfg: DepthFieldConfig = DepthFieldConfig()) -> tuple[np.ndarray, np.ndarray]:
    """(..., 2) ground points x, y in the robot frame -> (..., 2) their image positions, as
    ``torch.nn.functional.grid_sample`` reads them (x right, y down, -1 and 1 at the image's
    outer edges), and (...) whether each is in front of the camera and inside the image.

    The inverse of ``back_project`` for points on the floor (z = 0): the same pinhole, pitch
    and mounting."""
    p = np.asarray(points, dtype=np.float64)
    d = np.stack([p[..., 0] - cfg.camera_x, p[..., 1], np.full(p.shape[:-1], -cfg.camera_z)], -1)
    fwd, right, down = _camera_axes(cfg)
    depth = d @ fwd
    ahead = depth > 1e-3
    z = np.where(ahead, depth, 1.0)
    # back_project's pinhole: square pixels, the focal length from the horizontal view
    half = np.tan(np.radians(cfg.fov_deg) / 2)
    u = (d @ right) / (z * half)
    v = (d @ down) / (z * half) * (width / height)
    uv = np.stack([u, v], axis=-1)
    inside = ahead & (np.abs(u) <= 1) & (np.abs(v) <= 1)
    return np.where(inside[..., None], uv, 0.0), inside


def _check_depth(depth) -> np.ndarray:
    d = np.asarray(depth)
    if d.ndim != 2 or min(d.shape) < 2:
        raise ValueError(f"depth must be an (H, W) image in metres, got shape {d.shape}")
    return d


def _is_obstacle(z: np.ndarray, cfg: DepthFieldConfig) -> np.ndarray:
    return (z > cfg.floor_tolerance) & (z <= cfg.max_height)


def _returns(depth: np.ndarray, cfg: DepthFieldConfig) -> np.ndarray:
    """(N, 3) the usable returns of ``depth`` in the robot frame."""
    pts = back_project(depth, cfg).reshape(-1, 3)
    return pts[np.isfinite(pts).all(axis=1)]


def _obstacle_points(depth: np.ndarray, cfg: DepthFieldConfig) -> np.ndarray:
    """(N, 2) x, y in the robot frame of the returns that are obstacles."""
    pts = _returns(_check_depth(depth), cfg)
    return pts[_is_obstacle(pts[:, 2], cfg), :2]


def _ranges(depth: np.ndarray, cfg: DepthFieldConfig) -> tuple[np.ndarray, np.ndarray]:
    """Per bearing bin: the range of the nearest obstacle return (inf where none) and of the
    farthest floor return (0 where none), both from the camera."""
    d = _check_depth(depth)
    bins = min(cfg.bins, d.shape[1])  # more bins than pixel columns would leave empty bins
    pts = _returns(d, cfg)
    rel_x, rel_y, z = pts[:, 0] - cfg.camera_x, pts[:, 1], pts[:, 2]
    rng = np.hypot(rel_x, rel_y)
    b = _bearing_bin(rel_x, rel_y, bins, cfg)
    inside = (b >= 0) & (b < bins)
    floor = inside & (np.abs(z) <= cfg.floor_tolerance)
    obstacle = inside & _is_obstacle(z, cfg)
    obst_range = np.full(bins, np.inf)
    np.minimum.at(obst_range, b[obstacle], rng[obstacle])
    floor_range = np.zeros(bins)
    np.maximum.at(floor_range, b[floor], rng[floor])
    return obst_range, floor_range


def _bearing_bin(rel_x: np.ndarray, rel_y: np.ndarray, bins: int,
                 cfg: DepthFieldConfig) -> np.ndarray:
    half = np.radians(cfg.fov_deg) / 2
    return np.floor((np.arctan2(rel_y, rel_x) + half) / (2 * half) * bins).astype(np.int64)


def _footprint(grid: FieldGrid, cfg: DepthFieldConfig) -> np.ndarray:
    """The cells of the robot's own disc, which the camera does not see and which are free."""
    return np.linalg.norm(grid.centres(), axis=-1) <= cfg.footprint


class _Cells:
    """Each grid cell's range and bearing bin from the camera."""

    def __init__(self, grid: FieldGrid, cfg: DepthFieldConfig, bins: int):
        c = grid.centres()
        cx, cy = c[..., 0] - cfg.camera_x, c[..., 1]
        self.range = np.hypot(cx, cy)
        b = _bearing_bin(cx, cy, bins, cfg)
        self.in_view = (b >= 0) & (b < bins)
        self.bin = np.clip(b, 0, bins - 1)
        self.footprint = _footprint(grid, cfg)


def depth_field(depth: np.ndarray, grid: FieldGrid = FieldGrid(),
                cfg: DepthFieldConfig = DepthFieldConfig()) -> np.ndarray:
    """(rows, cols) float32 traversability in [0, 1] from one depth image."""
    obst_range, floor_range = _ranges(depth, cfg)
    cells = _Cells(grid, cfg, len(obst_range))
    obst, cr = obst_range[cells.bin], cells.range
    blocked = np.isfinite(obst)
    near_obstacle = np.clip((obst - cr) / cfg.margin, 0.0, 1.0)
    seen_floor = np.where(cr <= floor_range[cells.bin], 1.0, cfg.unknown)
    # behind an obstacle's own thickness nothing is known
    f = np.where(blocked, np.where(cr <= obst + cfg.thickness, near_obstacle, cfg.unknown),
                 seen_floor)
    f = np.where(cells.in_view, f, cfg.unknown)
    f = np.where(cells.footprint, 1.0, f)
    return f.astype(np.float32)


def obstacle_field(depth: np.ndarray, grid: FieldGrid = FieldGrid(),
                   cfg: DepthFieldConfig = DepthFieldConfig()) -> np.ndarray:
    """(rows, cols) float32: 0 within ``clearance`` of any obstacle return, rising to 1 over
    ``margin`` beyond it, and 1 everywhere else (open floor, behind obstacles, out of view).

    An inflated costmap of what depth sees (walls in view, walkers, cars): its minimum with a
    learned field adds those obstacles and leaves the rest to the learned field. The distance is
    measured in the grid's plane from cell centres, so a return beside a plan counts as much as
    one ahead of it."""
    pts = _obstacle_points(depth, cfg)
    hit = np.zeros(grid.shape, bool)
    cells = grid.to_cell(pts[grid.contains(pts)])
    hit[cells[:, 0], cells[:, 1]] = True
    if not hit.any():
        return np.ones(grid.shape, np.float32)
    dist = distance_transform_edt(~hit, sampling=(grid.dx, grid.dy))
    f = np.clip((dist - cfg.clearance) / cfg.margin, 0.0, 1.0)
    f[_footprint(grid, cfg)] = 1.0
    return f.astype(np.float32)
