"""A `SceneLayout` as a MuJoCo world: arena spec, dynamics and sensor randomisation, agents.

Static obstacles are world geoms in group 0 with the obstacle collision bits; visual-only plates
(sidewalks, crossings, markings, ceilings) are group 1 and collide with nothing; agents are mocap
bodies whose geoms are group 1 (so that ground-truth rays, which look at group 0, skip them) and
in the obstacle class (so that SimBase counts touching one as a collision).
"""

from __future__ import annotations

import dataclasses

import mujoco
import numpy as np

from scenarios.layout import AgentTracks, Material, Primitive, SceneLayout
from sim.camera import CameraConfig
from sim.world import GROUND_BIT, OBSTACLE_BIT, World, compose

STATIC_GROUP, VISUAL_GROUP = 0, 1
NEAR_M, FAR_M = 0.05, 200.0  # camera clip planes
TYRES = ("front_left_tyre", "front_right_tyre", "rear_left_tyre", "rear_right_tyre")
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
    # third size is the coarse render grid (DESIGN.md).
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


def camera_config(layout: SceneLayout, base: CameraConfig = CameraConfig(),
                  randomize: bool = True) -> CameraConfig:
    """``base`` with the layout's field of view and pitch jitter."""
    if not randomize:
        return base
    s = layout.params.sensor
    pitch = float(np.clip(base.pitch_deg + s.pitch_offset_deg, -90.0, 90.0))
    return dataclasses.replace(base, fov_deg=s.fov_deg, pitch_deg=pitch)


def world(layout: SceneLayout, camera: CameraConfig = CameraConfig(),
          randomize: bool = True) -> World:
    """Compile ``layout`` with the Jackal at its start pose.

    With ``randomize`` the layout's dynamics (tyre friction, chassis mass, motor gain) and sensor
    pose are applied to the compiled model; command latency and image effects belong to whoever
    runs the loop (see ``degrade``).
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


def apply_dynamics(w: World, layout: SceneLayout) -> None:
    m, dyn, sensor = w.model, layout.params.dynamics, layout.params.sensor
    for tyre in TYRES:
        m.geom_friction[m.geom(w.name(tyre)).id, 0] = dyn.tyre_friction
    root = w.root_body
    m.body_mass[root] *= dyn.mass_scale
    m.body_inertia[root] *= dyn.mass_scale
    for a in range(m.nu):
        if m.actuator(a).name.startswith(w.prefix):
            # Velocity servo: force = kv (ctrl - qvel), kv in gainprm[0] and -kv in biasprm[2].
            m.actuator_gainprm[a, 0] *= dyn.motor_gain
            m.actuator_biasprm[a, 2] *= dyn.motor_gain
    cam = m.camera(w.name("front")).id
    m.cam_pos[cam] += np.asarray(sensor.position_offset)
    mujoco.mj_setConst(m, w.data)


def apply_render_flags(scene: mujoco.MjvScene, layout: SceneLayout) -> None:
    """Fog is a flag of the renderer's scene, not of the model: set it on each renderer."""
    scene.flags[mujoco.mjtRndFlag.mjRND_FOG] = bool(layout.appearance.fog.enabled)


def degrade(rgb: np.ndarray, layout: SceneLayout, rng: np.random.Generator) -> np.ndarray:
    """The sensor model of ``layout``: exposure gain, Gaussian blur, then additive noise."""
    from scipy.ndimage import gaussian_filter

    s = layout.params.sensor
    img = rgb.astype(np.float32) * s.exposure
    if s.blur_sigma > 0.05:
        img = gaussian_filter(img, sigma=(s.blur_sigma, s.blur_sigma, 0), mode="nearest")
    if s.noise_std > 0:
        img = img + rng.normal(0.0, s.noise_std, img.shape).astype(np.float32)
    return np.clip(np.rint(img), 0, 255).astype(np.uint8)


class AgentDriver:
    """Moves the layout's mocap agents to their poses at sim time ``t``.

    Pass ``driver.update`` as SimBase's ``on_step`` to move them every physics step.
    """

    def __init__(self, w: World, layout: SceneLayout):
        self.data = w.data
        self.tracks = AgentTracks(layout.agents)
        self.mocap = np.array([w.model.body_mocapid[w.model.body(a.name).id]
                               for a in layout.agents], int)

    def update(self, t: float) -> None:
        if self.tracks.count == 0:
            return
        pose = self.tracks.poses(t)
        self.data.mocap_pos[self.mocap, :2] = pose[:, :2]
        half = pose[:, 2] / 2
        q = np.zeros((len(pose), 4))
        q[:, 0], q[:, 3] = np.cos(half), np.sin(half)
        self.data.mocap_quat[self.mocap] = q

    __call__ = update
