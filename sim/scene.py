"""A `SceneLayout` as a MuJoCo world: arena spec, the layout's randomisation applied, agents.

Static obstacles are world geoms in group 0 with the obstacle collision bits; visual-only plates
(sidewalks, crossings, markings, ceilings) are group 1 and collide with nothing; agents are mocap
bodies whose geoms are group 1 (so that ground-truth rays, which look at group 0, skip them) and
in the obstacle class (so that SimBase counts touching one as a collision).
"""

from __future__ import annotations

import mujoco
import numpy as np

from scenarios.layout import AgentTracks, Material, Primitive, SceneLayout
from scenarios.occupancy import FOOTPRINT_HALF_LENGTH, FOOTPRINT_HALF_WIDTH
from sim.camera import CameraConfig
from sim.randomize import apply_dynamics, camera_config
from sim.world import GROUND_BIT, OBSTACLE_BIT, World, compose

STATIC_GROUP, VISUAL_GROUP = 0, 1
NEAR_M, FAR_M = 0.05, 200.0  # camera clip planes
_GEOM = {"box": mujoco.mjtGeom.mjGEOM_BOX, "cylinder": mujoco.mjtGeom.mjGEOM_CYLINDER,
         "sphere": mujoco.mjtGeom.mjGEOM_SPHERE, "capsule": mujoco.mjtGeom.mjGEOM_CAPSULE}
_BUILTIN = {"none": mujoco.mjtBuiltin.mjBUILTIN_NONE, "flat": mujoco.mjtBuiltin.mjBUILTIN_FLAT,
            "checker": mujoco.mjtBuiltin.mjBUILTIN_CHECKER,
            "gradient": mujoco.mjtBuiltin.mjBUILTIN_GRADIENT}
_MARK = {"none": mujoco.mjtMark.mjMARK_NONE, "edge": mujoco.mjtMark.mjMARK_EDGE,
         "cross": mujoco.mjtMark.mjMARK_CROSS, "random": mujoco.mjtMark.mjMARK_RANDOM}


def _quat(yaw: float) -> list[float]:
    return [float(np.cos(yaw / 2)), 0.0, 0.0, float(np.sin(yaw / 2))]


def _material(spec: mujoco.MjSpec, m: Material) -> None:
    mat = spec.add_material(name=m.name, rgba=list(m.rgba), texrepeat=list(m.texrepeat),
                            texuniform=m.texuniform, specular=m.specular, shininess=m.shininess,
                            reflectance=m.reflectance)
    if m.builtin == "none":
        mat.rgba = [*m.rgb1, m.rgba[3]]
        return
    spec.add_texture(name=m.name, type=mujoco.mjtTexture.mjTEXTURE_2D, builtin=_BUILTIN[m.builtin],
                     mark=_MARK[m.mark], random=m.random, width=m.texsize, height=m.texsize,
                     rgb1=list(m.rgb1), rgb2=list(m.rgb2), markrgb=list(m.markrgb))
    mat.textures[mujoco.mjtTextureRole.mjTEXROLE_RGB] = m.name


def _geom(parent, p: Primitive, collision: tuple[int, int], group: int, name: str | None = None):
    parent.add_geom(name=name if name is not None else p.name, type=_GEOM[p.shape],
                    size=list(p.size), pos=list(p.pos), quat=_quat(p.yaw), material=p.material,
                    contype=collision[0], conaffinity=collision[1], group=group)


def arena_spec(layout: SceneLayout) -> mujoco.MjSpec:
    """The arena of ``layout`` without the robot (``world`` attaches it)."""
    spec = mujoco.MjSpec()
    spec.modelname = f"{layout.kind}_{layout.seed}"
    app = layout.appearance
    for m in layout.materials:
        _material(spec, m)
    zenith, horizon = app.sky
    spec.add_texture(name="sky", type=mujoco.mjtTexture.mjTEXTURE_SKYBOX,
                     builtin=mujoco.mjtBuiltin.mjBUILTIN_GRADIENT, width=64, height=64,
                     rgb1=list(zenith), rgb2=list(horizon))
    hl = spec.visual.headlight
    hl.ambient = [app.ambient] * 3
    hl.diffuse = [app.headlight] * 3
    hl.specular = [0.05] * 3
    spec.visual.rgba.fog = [*app.fog.rgb, 1.0]
    spec.visual.rgba.haze = [*horizon, 1.0]
    for i, light in enumerate(app.lights):
        spec.worldbody.add_light(name=f"light{i}", pos=list(light.pos), dir=list(light.dir),
                                 diffuse=list(light.diffuse), specular=[0.1, 0.1, 0.1],
                                 type=mujoco.mjtLightType.mjLIGHT_DIRECTIONAL
                                 if light.directional else mujoco.mjtLightType.mjLIGHT_SPOT,
                                 castshadow=False)
    x0, y0, x1, y1 = layout.bounds
    # The floor reaches past the map so that cars leaving it still drive on something; the
    # third size is the coarse render grid (docs/DESIGN.md, Rendering).
    half = [(x1 - x0) / 2 + 20.0, (y1 - y0) / 2 + 20.0, 5.0]
    spec.worldbody.add_geom(name="floor", type=mujoco.mjtGeom.mjGEOM_PLANE, size=half,
                            pos=[(x0 + x1) / 2, (y0 + y1) / 2, 0.0], material=app.floor,
                            contype=GROUND_BIT, conaffinity=GROUND_BIT, group=STATIC_GROUP)
    for p in layout.primitives:
        if p.collides:
            _geom(spec.worldbody, p, (OBSTACLE_BIT, OBSTACLE_BIT), STATIC_GROUP)
        else:
            _geom(spec.worldbody, p, (0, 0), VISUAL_GROUP)
    tracks = AgentTracks(layout.agents).poses(0.0)
    for a, (x, y, yaw) in zip(layout.agents, tracks):
        body = spec.worldbody.add_body(name=a.name, mocap=True, pos=[x, y, 0.0], quat=_quat(yaw))
        for p in a.parts:
            _geom(body, p, (OBSTACLE_BIT, OBSTACLE_BIT), VISUAL_GROUP, name=f"{a.name}/{p.name}")
    return spec


def world(layout: SceneLayout, camera: CameraConfig = CameraConfig(),
          randomize: bool = True) -> World:
    """Compile ``layout`` with the Jackal at its start pose.

    With ``randomize`` the layout's dynamics (tyre friction, chassis mass, motor gain) and sensor
    pose are applied to the compiled model (sim/randomize.py); the world's ``camera`` is the
    configuration it was compiled with. Command latency and image effects belong to whoever runs
    the loop (``sim.randomize.perturbed``).
    """
    w = compose(arena_spec(layout), camera_config(layout, camera, randomize),
                pose=layout.start.as_tuple())
    m = w.model
    extent = float(m.stat.extent)  # MuJoCo's clip and fog distances are in units of it
    # The default near plane (1 % of a 60 m extent) would clip the floor in front of the robot.
    m.vis.map.znear = NEAR_M / extent
    m.vis.map.zfar = FAR_M / extent
    m.vis.map.fogstart = layout.appearance.fog.start / extent
    m.vis.map.fogend = layout.appearance.fog.end / extent
    if randomize:
        apply_dynamics(w, layout)
    mujoco.mj_forward(m, w.data)
    return w


# How far ahead of itself, and how far to each side, an agent looks for the robot before it
# waits: a walker keeps 1.2 m, a car (up to 4.8 m long) 3.5 m from its centre. A walker waits
# for a robot that its own body would pass within PEDESTRIAN_STOP_MARGIN of, the robot's hull
# at its heading (a base waiting at a corridor wall is passed, as people pass it); a car for
# anything within its half width.
PEDESTRIAN_STOP_REACH, PEDESTRIAN_STOP_MARGIN = 1.2, 0.05
CAR_STOP_REACH, CAR_STOP_HALF_WIDTH = 3.5, 1.3
# A walker kept waiting this long turns back (pedestrians walk back and forth): in a corridor
# too narrow to pass, someone has to give way.
GIVE_WAY_S = 3.0
# Agent bodies as circles for planners: a walker one circle, a car three along its length.
PEDESTRIAN_RADIUS = 0.3
CAR_CIRCLES = ((-1.6, 1.05), (0.0, 1.05), (1.6, 1.05))  # (offset along heading, radius)


# The agents move at the control rate: between two of their ticks they hold their poses.
AGENT_RATE_HZ = 50.0


def _body_radius(parts) -> float:
    """The radius about its centre that covers an agent's parts in plan view."""
    def reach(p: Primitive) -> float:
        extent = np.hypot(p.size[0], p.size[1]) if p.shape == "box" else p.size[0]
        return float(np.hypot(p.pos[0], p.pos[1]) + extent)
    return max((reach(p) for p in parts), default=0.0)


def circles_ahead(moving: np.ndarray, dt: float) -> np.ndarray:
    """(M, 3) x, y, radius of ``moving`` circles (``AgentDriver.moving_circles``) ``dt``
    seconds on, each at its agent's velocity: the agent's centre moved on, then the circle's
    offset from it (in that order, the arithmetic the expert has always planned on)."""
    m = np.asarray(moving, float).reshape(-1, 7)
    return np.column_stack([m[:, :2] + dt * m[:, 3:5] + m[:, 5:7], m[:, 2]])


class AgentDriver:
    """Moves the layout's mocap agents to their poses at sim time ``t``.

    Pass ``driver.update`` as SimBase's ``on_step``; it is called before every physics step,
    but the agents move only on their own ticks, one every ``period`` (``rate_hz``, 50 Hz by
    default: the control rate, a whole number of physics steps). A tick advances each agent's
    clock by the time since the last tick (not while it waits for the robot), puts the mocap
    bodies at the tracks' poses for those clocks and decides who waits; the poses then hold
    until the next tick (a zero-order hold). Contacts are still checked after every physics
    step, so touching an agent is seen as soon as it happens; an agent only covers at most
    ``speed * period`` per tick (14 cm for a car at 7 m/s, 3 cm for a walker). Ticks fall every
    ``period`` from the first update after a reset, so the motion is a function of the
    physics steps alone; a call between ticks returns at once, and one at the time of the
    last tick (a reset, then the first step) ticks again without moving anyone.
    """

    def __init__(self, w: World, layout: SceneLayout, rate_hz: float = AGENT_RATE_HZ):
        if not np.isfinite(rate_hz) or rate_hz <= 0:
            raise ValueError(f"rate_hz must be positive, got {rate_hz!r}")
        timestep = float(w.model.opt.timestep)
        self.period = max(1, round(1.0 / (rate_hz * timestep))) * timestep
        self.data = w.data
        self.tracks = AgentTracks(layout.agents)
        self.mocap = np.array([w.model.body_mocapid[w.model.body(a.name).id]
                               for a in layout.agents], int)
        self.robot = w.root_body
        cars = np.array([a.kind == "car" for a in layout.agents], bool)
        self._reach = np.where(cars, CAR_STOP_REACH, PEDESTRIAN_STOP_REACH)
        self._speed = np.array([a.speed for a in layout.agents], float)
        self._cars = cars
        self._body = np.array([_body_radius(a.parts) for a in layout.agents], float)
        self._pingpong = np.array([a.mode == "pingpong" for a in layout.agents], bool)
        self._length = np.array([np.linalg.norm(np.diff(np.asarray(a.path, float), axis=0),
                                                axis=1).sum() for a in layout.agents])
        self._phase = np.array([a.phase for a in layout.agents], float)
        self.reset()

    def reset(self) -> None:
        self.clock = np.zeros(self.tracks.count)  # each agent's own time along its track
        self.waiting = np.zeros(self.tracks.count, bool)
        self.waited = np.zeros(self.tracks.count)
        self.pose = self.tracks.poses(self.clock)
        self._last = 0.0  # time of the last tick
        self._due = 0.0  # time (less a margin for float sums) from which the next tick is due
        self._quat = np.zeros((self.tracks.count, 4))

    def update(self, t: float) -> None:
        if self._last < t < self._due or self.tracks.count == 0:
            return  # between ticks: the agents hold their poses
        if t < self._last:  # the simulation was reset
            self.reset()
        # Agents yield: one whose way ahead holds the robot waits, so that a collision is
        # always the robot's doing (people and cars stop for a robot in front of them).
        dt = t - self._last
        self.waiting = self._robot_ahead()
        self.waited = np.where(self.waiting, self.waited + dt, 0.0)
        self._turn_back(self.waiting & self._pingpong & (self.waited > GIVE_WAY_S))
        self.clock += dt * ~self.waiting
        self._last = t
        self._due = t + self.period - 1e-9
        pose = self.pose = self.tracks.poses(self.clock)
        self.data.mocap_pos[self.mocap, :2] = pose[:, :2]
        half = pose[:, 2] / 2
        q = self._quat
        q[:, 0], q[:, 3] = np.cos(half), np.sin(half)
        self.data.mocap_quat[self.mocap] = q

    def _robot_ahead(self) -> np.ndarray:
        rel = self.data.xpos[self.robot, :2] - self.pose[:, :2]
        c, s = np.cos(self.pose[:, 2]), np.sin(self.pose[:, 2])
        ahead = rel[:, 0] * c + rel[:, 1] * s
        side = -rel[:, 0] * s + rel[:, 1] * c
        xmat = self.data.xmat[self.robot]
        turn = np.arctan2(xmat[3], xmat[0]) - self.pose[:, 2]  # robot yaw off each agent's
        # the hull's half extent across the agent's way, plus the walker's body and margin
        across = (FOOTPRINT_HALF_LENGTH * np.abs(np.sin(turn))
                  + FOOTPRINT_HALF_WIDTH * np.abs(np.cos(turn)))
        half_width = np.where(self._cars, CAR_STOP_HALF_WIDTH,
                              self._body + PEDESTRIAN_STOP_MARGIN + across)
        return (ahead > 0) & (ahead < self._reach) & (np.abs(side) < half_width)

    def _turn_back(self, agents: np.ndarray) -> None:
        """Mirror a back-and-forth walker's arc length: same place, opposite direction."""
        if not agents.any():
            return
        i = np.flatnonzero(agents)
        period = 2 * self._length[i]
        s = np.mod(self._phase[i] + self._speed[i] * self.clock[i], period)
        self.clock[i] = (np.mod(period - s, period) - self._phase[i]) / self._speed[i]
        self.waited[i] = 0.0
        self.waiting[i] = False
        self.pose = self.tracks.poses(self.clock)

    def circles(self, dt: float = 0.0) -> np.ndarray:
        """(M, 3) x, y, radius covering every agent body ``dt`` seconds from now, each moving
        on as it moves now."""
        return circles_ahead(self.moving_circles(), dt)

    def moving_circles(self) -> np.ndarray:
        """(M, 7) of the circles covering every agent body now: its agent's centre x, y, the
        circle's radius, the agent's velocity vx, vy, and the circle's offset from the centre
        (a car's three along its heading); ``circles_ahead`` moves them on."""
        out = []
        for k, (x, y, vx, vy) in enumerate(self.states()):
            heading = self.pose[k, 2]
            if self._cars[k]:
                d = np.array([np.cos(heading), np.sin(heading)])
                out += [(x, y, r, vx, vy, *(off * d)) for off, r in CAR_CIRCLES]
            else:
                out.append((x, y, PEDESTRIAN_RADIUS, vx, vy, 0.0, 0.0))
        return np.array(out, float).reshape(-1, 7)

    def states(self) -> np.ndarray:
        """(count, 4): x, y and the velocity (vx, vy) of each agent now (zero while waiting)."""
        moving = self._speed * ~self.waiting
        v = np.c_[np.cos(self.pose[:, 2]), np.sin(self.pose[:, 2])] * moving[:, None]
        return np.c_[self.pose[:, :2], v]

    __call__ = update
