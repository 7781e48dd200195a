"""The scene description: what `sim/scene.py` builds, and the ground truth that comes with it.

Everything here is plain data (frozen dataclasses, read-only arrays) so that a layout can be
hashed, compared bit for bit and handed to worker processes. World frame ENU, metres, radians.
"""

from __future__ import annotations

import hashlib
from dataclasses import dataclass, fields, is_dataclass

import numpy as np

SHAPES = ("box", "cylinder", "sphere", "capsule")
BUILTINS = ("none", "flat", "checker", "gradient")
MARKS = ("none", "edge", "cross", "random")


@dataclass(frozen=True)
class Pose:
    x: float
    y: float
    yaw: float

    def as_tuple(self) -> tuple[float, float, float]:
        return (self.x, self.y, self.yaw)


@dataclass(frozen=True)
class Material:
    """A MuJoCo material with an optional builtin procedural 2D texture.

    ``texrepeat`` is in repetitions per metre when ``texuniform`` is set (MuJoCo's meaning), so a
    wall and a box of the same material show the same pattern scale.
    """

    name: str
    rgba: tuple[float, float, float, float] = (1.0, 1.0, 1.0, 1.0)
    builtin: str = "none"
    mark: str = "none"
    rgb1: tuple[float, float, float] = (0.8, 0.8, 0.8)
    rgb2: tuple[float, float, float] = (0.5, 0.5, 0.5)
    markrgb: tuple[float, float, float] = (0.0, 0.0, 0.0)
    random: float = 0.0  # fraction of random marks (mark="random")
    texsize: int = 64
    texrepeat: tuple[float, float] = (1.0, 1.0)
    texuniform: bool = True
    specular: float = 0.2
    shininess: float = 0.2
    reflectance: float = 0.0

    def __post_init__(self) -> None:
        if self.builtin not in BUILTINS:
            raise ValueError(f"builtin must be one of {BUILTINS}, got {self.builtin!r}")
        if self.mark not in MARKS:
            raise ValueError(f"mark must be one of {MARKS}, got {self.mark!r}")


@dataclass(frozen=True)
class Primitive:
    """One static geom. ``size`` follows MuJoCo: box half extents; cylinder and capsule
    (radius, half length, 0); sphere (radius, 0, 0). ``pos`` is the centre.

    ``collides`` puts the geom in the obstacle collision class; visual-only geoms (sidewalk
    surfaces, road markings, ceilings) neither collide nor enter the occupancy grid.
    """

    name: str
    shape: str
    pos: tuple[float, float, float]
    size: tuple[float, float, float]
    material: str
    yaw: float = 0.0
    collides: bool = True
    category: str = ""

    def __post_init__(self) -> None:
        if self.shape not in SHAPES:
            raise ValueError(f"shape must be one of {SHAPES}, got {self.shape!r}")

    @property
    def z_range(self) -> tuple[float, float]:
        half = self.size[0] if self.shape == "sphere" else self.size[2] if self.shape == "box" \
            else self.size[1] + (self.size[0] if self.shape == "capsule" else 0.0)
        return (self.pos[2] - half, self.pos[2] + half)


@dataclass(frozen=True)
class Agent:
    """A kinematic body moving along a polyline ``path`` at ``speed``.

    ``mode``: "pingpong" walks to the end and back, "loop" closes the polyline, "wrap" jumps from
    the end back to the start (cars leaving the map and coming back in). ``phase`` is the arc
    length at t = 0. ``parts`` are geoms in the agent's frame (x along its heading).
    """

    name: str
    kind: str  # "pedestrian" | "car"
    path: tuple[tuple[float, float], ...]
    speed: float
    mode: str
    phase: float
    parts: tuple[Primitive, ...]

    def __post_init__(self) -> None:
        if self.mode not in ("pingpong", "loop", "wrap"):
            raise ValueError(f"mode must be pingpong, loop or wrap, got {self.mode!r}")
        if len(self.path) < 2:
            raise ValueError("path needs at least two points")

    def pose_at(self, t: float) -> Pose:
        x, y, yaw = AgentTracks((self,)).poses(t)[0]
        return Pose(float(x), float(y), float(yaw))


class AgentTracks:
    """Poses of many agents at once: one vectorised evaluation per physics step."""

    def __init__(self, agents: tuple[Agent, ...]):
        self.count = len(agents)
        n = max((len(a.path) + (a.mode == "loop") for a in agents), default=2)
        self._pts = np.zeros((self.count, n, 2))
        self._cum = np.full((self.count, n), np.inf)
        self._length = np.ones(self.count)
        self._speed = np.array([a.speed for a in agents], float)
        self._phase = np.array([a.phase for a in agents], float)
        self._pingpong = np.array([a.mode == "pingpong" for a in agents], bool)
        self._last = np.zeros(self.count, int)  # index of each agent's last segment
        for i, a in enumerate(agents):
            pts = np.asarray(a.path, float)
            if a.mode == "loop":
                pts = np.vstack([pts, pts[:1]])
            seg = np.linalg.norm(np.diff(pts, axis=0), axis=1)
            self._pts[i, :len(pts)] = pts
            self._pts[i, len(pts):] = pts[-1]
            self._cum[i, :len(pts)] = np.concatenate([[0.0], np.cumsum(seg)])
            self._length[i] = max(float(seg.sum()), 1e-9)
            self._last[i] = len(pts) - 2
        self._period = np.where(self._pingpong, 2 * self._length, self._length)
        self._rows = np.arange(self.count)

    def poses(self, t) -> np.ndarray:
        """(count, 3) array of x, y, yaw at time ``t``: one time for all, or one per agent."""
        if self.count == 0:
            return np.zeros((0, 3))
        # np.minimum/np.maximum rather than np.clip and a preallocated result: the same
        # numbers with fewer Python-level calls (this runs at the agents' rate in the sim).
        travelled = self._phase + self._speed * t
        period = self._period
        s = np.mod(travelled, period)
        back = self._pingpong & (s > self._length)
        s = np.where(back, period - s, s)
        k = np.maximum(np.minimum((self._cum <= s[:, None]).sum(axis=1) - 1, self._last), 0)
        rows = self._rows
        p0, p1 = self._pts[rows, k], self._pts[rows, k + 1]
        c0, c1 = self._cum[rows, k], self._cum[rows, k + 1]
        span = np.where(c1 > c0, c1 - c0, 1.0)
        u = np.maximum(np.minimum((s - c0) / span, 1.0), 0.0)[:, None]
        d = p1 - p0
        out = np.empty((self.count, 3))
        out[:, :2] = p0 + u * d
        d[back] *= -1.0
        out[:, 2] = np.arctan2(d[:, 1], d[:, 0])
        return out


@dataclass(frozen=True)
class Light:
    pos: tuple[float, float, float]
    dir: tuple[float, float, float]
    diffuse: tuple[float, float, float]
    directional: bool = True


@dataclass(frozen=True)
class Fog:
    """Linear fog from ``start`` to ``end`` metres from the camera; ``enabled`` False = clear."""

    enabled: bool = False
    start: float = 30.0
    end: float = 100.0
    rgb: tuple[float, float, float] = (0.7, 0.7, 0.7)


@dataclass(frozen=True)
class Appearance:
    floor: str  # material name
    lights: tuple[Light, ...]
    ambient: float  # headlight ambient, grey level
    headlight: float  # headlight diffuse, grey level
    fog: Fog
    sky: tuple[tuple[float, float, float], tuple[float, float, float]]  # zenith, horizon


@dataclass(frozen=True, eq=False)
class SceneLayout:
    """One scene: geometry, appearance, episode and ground truth.

    ``grid`` is the occupancy at ``grid.resolution`` derived from ``primitives``; ``path`` is the
    shortest collision-free path in the inflated map from start to goal and
    ``shortest_path_length`` its length (SPL's L_i). ``walkable`` lists the rectangles
    (x0, y0, x1, y1) that the robot is meant to use when that is narrower than free space
    (sidewalks and crossings); ``crossings`` are the street crossings of urban scenes.
    """

    kind: str
    seed: int
    randomization: str
    bounds: tuple[float, float, float, float]  # x0, y0, x1, y1 of the map
    primitives: tuple[Primitive, ...]
    agents: tuple[Agent, ...]
    materials: tuple[Material, ...]
    appearance: Appearance
    start: Pose
    goal: Pose
    route: tuple[Pose, ...]
    path: np.ndarray  # (N, 2) polyline from start to goal
    shortest_path_length: float
    grid: "OccupancyGrid"  # noqa: F821 (scenarios.occupancy)
    params: "DomainParams"  # noqa: F821 (scenarios.randomize)
    walkable: tuple[tuple[float, float, float, float], ...] = ()
    crossings: tuple[tuple[float, float, float, float], ...] = ()

    def digest(self) -> str:
        """SHA-256 over every field, arrays included: equal digests mean identical layouts."""
        h = hashlib.sha256()
        _feed(h, self)
        return h.hexdigest()

    @property
    def geom_count(self) -> int:
        return len(self.primitives) + sum(len(a.parts) for a in self.agents)


def _feed(h, value) -> None:
    if isinstance(value, np.ndarray):
        h.update(str((value.dtype.str, value.shape)).encode())
        h.update(np.ascontiguousarray(value).tobytes())
    elif is_dataclass(value):
        h.update(type(value).__name__.encode())
        for f in fields(value):
            h.update(f.name.encode())
            _feed(h, getattr(value, f.name))
    elif isinstance(value, (tuple, list)):
        h.update(b"(%d" % len(value))
        for v in value:
            _feed(h, v)
        h.update(b")")
    elif isinstance(value, float):
        h.update(np.float64(value).tobytes())
    else:
        h.update(repr(value).encode())


def frozen_array(a: np.ndarray) -> np.ndarray:
    a = np.ascontiguousarray(a)
    a.setflags(write=False)
    return a
