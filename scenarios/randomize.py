"""Domain randomisation: the one place where scene parameters are drawn from the seed.

Named distributions, in the style of robosuite's and MuJoCo Playground's randomisers (ranges in
one table, one function that samples them all). Each shift is its own task, disjoint from
``basic`` in the parameters it shifts and equal to ``basic`` in the rest, so that a failure
under it says which kind of shift caused it:

- ``basic``: the training distribution;
- ``adaptation``: the paper's Adaptation Task, appearance only (``APPEARANCE``): unseen texture
  families and palettes, extreme lights and ambient, fog, image noise, blur and exposure;
- ``dynamics``: the sim-to-real control shift (``DYNAMICS``): lower tyre friction, a heavier or
  lighter body, a weaker motor, command latency, camera pose and field-of-view jitter;
- ``crowd``: more walkers and cars, denser clutter, the narrow and wide tails of corridor and
  sidewalk widths (``CROWD``);
- ``stress``: all of them at once, as one table; it is what ``adaptation`` was before the
  shifts were told apart, kept so that earlier figures stay comparable.

A value range is a tuple of (low, high) intervals; sampling picks an interval with probability
proportional to its width and then a uniform value inside it, so a union of intervals on both
sides of ``basic`` shifts the distribution away from it in both directions.
"""

from __future__ import annotations

import colorsys
from dataclasses import dataclass, replace

import numpy as np

from scenarios.layout import Appearance, Fog, Light, Material

Span = tuple[tuple[float, float], ...]


@dataclass(frozen=True)
class Distribution:
    name: str
    texture_families: tuple[tuple[str, str], ...]  # (builtin, mark) pairs
    saturation: Span
    value: Span
    contrast: Span  # value difference between a texture's two colours
    light_count: tuple[int, int]  # inclusive
    light_diffuse: Span
    light_elevation_deg: Span
    light_tint: Span  # saturation of the light colour
    ambient: Span
    fog_probability: float
    fog_start_m: Span
    fog_end_m: Span
    clutter_density: Span  # indoor: items per m^2 of room floor; urban: items per m of sidewalk
    corridor_width: Span
    door_width: Span
    sidewalk_width: Span
    lane_width: Span
    kerb_height: Span
    pedestrians: tuple[int, int]
    cars: tuple[int, int]
    tyre_friction: Span
    mass_scale: Span
    motor_gain: Span
    latency_s: Span
    camera_offset_m: float  # max abs jitter of each camera position coordinate
    camera_pitch_jitter_deg: float
    fov_deg: Span
    noise_std: Span  # image noise, in 0..255 grey levels
    blur_sigma: Span  # px
    exposure: Span  # image gain


DISTRIBUTIONS: dict[str, Distribution] = {
    "basic": Distribution(
        name="basic",
        texture_families=(("checker", "none"), ("flat", "random"), ("gradient", "none")),
        saturation=((0.05, 0.4),), value=((0.35, 0.8),), contrast=((0.08, 0.25),),
        light_count=(1, 2), light_diffuse=((0.45, 0.8),), light_elevation_deg=((55.0, 90.0),),
        light_tint=((0.0, 0.08),), ambient=((0.25, 0.4),),
        fog_probability=0.0, fog_start_m=((30.0, 40.0),), fog_end_m=((80.0, 120.0),),
        clutter_density=((0.04, 0.12),), corridor_width=((1.6, 2.4),), door_width=((0.9, 1.0),),
        sidewalk_width=((2.5, 3.5),), lane_width=((3.0, 3.5),), kerb_height=((0.12, 0.15),),
        pedestrians=(2, 6), cars=(1, 3),
        tyre_friction=((0.55, 0.75),), mass_scale=((0.95, 1.05),), motor_gain=((0.95, 1.05),),
        latency_s=((0.0, 0.02),), camera_offset_m=0.005, camera_pitch_jitter_deg=0.5,
        fov_deg=((88.0, 92.0),), noise_std=((0.0, 2.0),), blur_sigma=((0.0, 0.3),),
        exposure=((0.9, 1.1),),
    ),
    "stress": Distribution(
        name="stress",
        texture_families=(("checker", "edge"), ("checker", "cross"), ("flat", "cross"),
                          ("gradient", "random"), ("flat", "edge")),
        saturation=((0.55, 0.95),), value=((0.12, 0.3), (0.85, 1.0)), contrast=((0.3, 0.6),),
        light_count=(3, 4), light_diffuse=((0.1, 0.3), (1.0, 1.4)),
        light_elevation_deg=((10.0, 35.0),), light_tint=((0.2, 0.5),),
        ambient=((0.03, 0.15), (0.5, 0.65)),
        fog_probability=1.0, fog_start_m=((1.0, 4.0),), fog_end_m=((10.0, 25.0),),
        clutter_density=((0.12, 0.2),), corridor_width=((1.4, 1.6), (2.4, 2.8)),
        door_width=((0.9, 1.0),), sidewalk_width=((2.5, 2.8), (3.5, 4.0)),
        lane_width=((3.0, 3.5),), kerb_height=((0.12, 0.15),),
        pedestrians=(6, 10), cars=(3, 5),
        tyre_friction=((0.3, 0.45),), mass_scale=((0.85, 0.93), (1.07, 1.25)),
        motor_gain=((0.7, 0.9),), latency_s=((0.06, 0.15),), camera_offset_m=0.03,
        camera_pitch_jitter_deg=4.0, fov_deg=((78.0, 85.0), (95.0, 102.0)),
        noise_std=((5.0, 12.0),), blur_sigma=((0.8, 1.6),), exposure=((0.55, 0.75), (1.3, 1.6)),
    ),
}

# Which parameters each kind of shift moves (the geometry left out of CROWD, door, lane and kerb,
# is shifted by none).
APPEARANCE = ("texture_families", "saturation", "value", "contrast", "light_count",
              "light_diffuse", "light_elevation_deg", "light_tint", "ambient", "fog_probability",
              "fog_start_m", "fog_end_m", "noise_std", "blur_sigma", "exposure")
DYNAMICS = ("tyre_friction", "mass_scale", "motor_gain", "latency_s", "camera_offset_m",
            "camera_pitch_jitter_deg", "fov_deg")
CROWD = ("clutter_density", "corridor_width", "sidewalk_width", "pedestrians", "cars")
SHIFTS = {"adaptation": APPEARANCE, "dynamics": DYNAMICS, "crowd": CROWD}


def _shifted(name: str, fields: tuple[str, ...], **own) -> Distribution:
    """``basic`` with ``fields`` taken from ``stress`` (or ``own``): one kind of shift alone."""
    values = {f: own.get(f, getattr(DISTRIBUTIONS["stress"], f)) for f in fields}
    return replace(DISTRIBUTIONS["basic"], name=name, **values)


DISTRIBUTIONS["adaptation"] = _shifted("adaptation", APPEARANCE)
DISTRIBUTIONS["dynamics"] = _shifted("dynamics", DYNAMICS)
# Counts: stress's share their lower ends with basic's upper ones, crowd's start above them.
# Sidewalks: stress's narrow interval lies inside basic's, crowd's below it.
DISTRIBUTIONS["crowd"] = _shifted("crowd", CROWD, pedestrians=(7, 10), cars=(4, 5),
                                  sidewalk_width=((2.2, 2.5), (3.5, 4.0)))


# Each distribution's own index in the scene seed's streams (scenarios.generate), fixed so that
# adding a distribution never changes another's scenes: 0 and 1 are the indices that stress
# (then named adaptation) and basic had when they were the only two.
STREAM = {"stress": 0, "basic": 1, "adaptation": 2, "dynamics": 3, "crowd": 4}


def distribution(name: str) -> Distribution:
    if name not in DISTRIBUTIONS:
        raise ValueError(f"randomization must be one of {sorted(DISTRIBUTIONS)}, got {name!r}")
    return DISTRIBUTIONS[name]


def draw(rng: np.random.Generator, span: Span) -> float:
    widths = np.array([hi - lo for lo, hi in span], float)
    k = int(rng.choice(len(span), p=widths / widths.sum())) if len(span) > 1 else 0
    lo, hi = span[k]
    return float(rng.uniform(lo, hi))


@dataclass(frozen=True)
class Geometry:
    clutter_density: float
    corridor_width: float
    door_width: float
    sidewalk_width: float
    lane_width: float
    kerb_height: float
    pedestrians: int
    cars: int


@dataclass(frozen=True)
class Dynamics:
    tyre_friction: float  # sliding friction of the four tyres (jackal.xml: 0.6)
    mass_scale: float  # chassis mass and inertia factor
    motor_gain: float  # wheel velocity servo gain factor
    latency_s: float  # command latency, applied by the environment


@dataclass(frozen=True)
class Sensor:
    fov_deg: float
    pitch_offset_deg: float  # added to the camera's nominal pitch
    position_offset: tuple[float, float, float]  # m, robot body frame
    noise_std: float
    blur_sigma: float
    exposure: float


@dataclass(frozen=True)
class DomainParams:
    distribution: str
    geometry: Geometry
    dynamics: Dynamics
    sensor: Sensor
    palette: tuple[tuple[float, float, float], ...]  # base colours for the scene's materials


PALETTE_SIZE = 12


def sample(rng: np.random.Generator, name: str) -> DomainParams:
    """Every non-geometric parameter and every geometric knob of one scene, from ``rng``."""
    dist = distribution(name)
    palette = tuple(_colour(rng, dist) for _ in range(PALETTE_SIZE))
    geometry = Geometry(
        clutter_density=draw(rng, dist.clutter_density),
        corridor_width=draw(rng, dist.corridor_width),
        door_width=draw(rng, dist.door_width),
        sidewalk_width=draw(rng, dist.sidewalk_width),
        lane_width=draw(rng, dist.lane_width),
        kerb_height=draw(rng, dist.kerb_height),
        pedestrians=int(rng.integers(dist.pedestrians[0], dist.pedestrians[1] + 1)),
        cars=int(rng.integers(dist.cars[0], dist.cars[1] + 1)),
    )
    dynamics = Dynamics(tyre_friction=draw(rng, dist.tyre_friction),
                        mass_scale=draw(rng, dist.mass_scale),
                        motor_gain=draw(rng, dist.motor_gain),
                        latency_s=draw(rng, dist.latency_s))
    off = dist.camera_offset_m
    sensor = Sensor(fov_deg=draw(rng, dist.fov_deg),
                    pitch_offset_deg=float(rng.uniform(-1, 1) * dist.camera_pitch_jitter_deg),
                    position_offset=tuple(float(v) for v in rng.uniform(-off, off, 3)),
                    noise_std=draw(rng, dist.noise_std), blur_sigma=draw(rng, dist.blur_sigma),
                    exposure=draw(rng, dist.exposure))
    return DomainParams(dist.name, geometry, dynamics, sensor, palette)


def _colour(rng: np.random.Generator, dist: Distribution) -> tuple[float, float, float]:
    h = float(rng.uniform(0, 1))
    r, g, b = colorsys.hsv_to_rgb(h, draw(rng, dist.saturation), draw(rng, dist.value))
    return (round(r, 4), round(g, 4), round(b, 4))


def material(rng: np.random.Generator, name: str, base, randomization: str,
             texrepeat: float = 1.0, builtin: str | None = None) -> Material:
    """A material of one of the distribution's texture families around the colour ``base``."""
    dist = distribution(randomization)
    fam = dist.texture_families[int(rng.integers(len(dist.texture_families)))]
    tex, mark = (builtin, "none") if builtin is not None else fam
    delta = draw(rng, dist.contrast)
    base = np.asarray(base, float)
    # The second colour moves away from the nearer end of the value scale so that it stays visible.
    sign = -1.0 if base.mean() > 0.5 else 1.0
    other = np.clip(base + sign * delta, 0.0, 1.0)
    mark_rgb = np.clip(base - sign * 2 * delta, 0.0, 1.0)
    return Material(name=name, rgba=(1.0, 1.0, 1.0, 1.0), builtin=tex, mark=mark,
                    rgb1=tuple(float(v) for v in np.round(base, 4)),
                    rgb2=tuple(float(v) for v in np.round(other, 4)),
                    markrgb=tuple(float(v) for v in np.round(mark_rgb, 4)),
                    random=0.05 if mark == "random" else 0.0, texsize=64,
                    texrepeat=(texrepeat, texrepeat), texuniform=True,
                    specular=float(rng.uniform(0.05, 0.3)), shininess=float(rng.uniform(0.1, 0.5)))


def appearance(rng: np.random.Generator, randomization: str, floor: str,
               extent: tuple[float, float, float, float], outdoor: bool) -> Appearance:
    """Lights, headlight, fog and sky for a map of ``extent`` (x0, y0, x1, y1)."""
    dist = distribution(randomization)
    cx, cy = (extent[0] + extent[2]) / 2, (extent[1] + extent[3]) / 2
    count = int(rng.integers(dist.light_count[0], dist.light_count[1] + 1))
    lights = []
    for _ in range(count):
        elev = np.radians(draw(rng, dist.light_elevation_deg))
        azim = float(rng.uniform(-np.pi, np.pi))
        d = (-np.cos(elev) * np.cos(azim), -np.cos(elev) * np.sin(azim), -np.sin(elev))
        level = draw(rng, dist.light_diffuse) / np.sqrt(count)
        tint = colorsys.hsv_to_rgb(float(rng.uniform(0, 1)), draw(rng, dist.light_tint), 1.0)
        lights.append(Light(pos=(cx, cy, 30.0), dir=tuple(float(v) for v in np.round(d, 5)),
                            diffuse=tuple(float(round(level * t, 4)) for t in tint)))
    fog = Fog(enabled=bool(rng.uniform() < dist.fog_probability),
              start=draw(rng, dist.fog_start_m), end=draw(rng, dist.fog_end_m),
              rgb=tuple(float(v) for v in np.round(rng.uniform(0.45, 0.85) * np.ones(3), 4)))
    zenith = _colour(rng, dist) if not outdoor else tuple(
        float(v) for v in np.round(colorsys.hsv_to_rgb(float(rng.uniform(0.55, 0.65)),
                                                       draw(rng, dist.saturation),
                                                       draw(rng, dist.value)), 4))
    horizon = tuple(float(v) for v in np.round(np.clip(np.asarray(zenith) + 0.25, 0, 1), 4))
    return Appearance(floor=floor, lights=tuple(lights), ambient=draw(rng, dist.ambient),
                      headlight=float(rng.uniform(0.15, 0.3)), fog=fog, sky=(zenith, horizon))
