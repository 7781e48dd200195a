"""Compose MuJoCo worlds from the Jackal and an arena (MjSpec), with the rendering settings.

Two sources give the same kind of `World`: a complete MJCF file that already includes the robot
(`robots/jackal/scene.xml`), or an arena spec (a procedural scene) that the robot is attached to.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import mujoco
import numpy as np

from robots import JACKAL_SCENE_XML, JACKAL_XML
from sim.camera import CameraConfig

ROBOT_PREFIX = "jackal/"
CAMERA = "front"
WHEELS = ("front_left_wheel", "front_right_wheel", "rear_left_wheel", "rear_right_wheel")
# The body origin (base_link) sits at wheel radius minus the axle offset above the floor.
BASE_HEIGHT = 0.098 - 0.0345
# Collision bits (contype/conaffinity): bit 0 ground, bit 1 obstacles and the robot's hull.
GROUND_BIT, OBSTACLE_BIT = 1, 2


@dataclass
class World:
    model: mujoco.MjModel
    data: mujoco.MjData
    prefix: str  # names of robot elements in this model are prefix + the name in jackal.xml
    camera: CameraConfig = CameraConfig()  # the front camera as compiled into the model

    def name(self, element: str) -> str:
        return self.prefix + element

    @property
    def root_body(self) -> int:
        return self.model.body(self.name("base_link")).id

    def robot_geoms(self) -> np.ndarray:
        """Boolean mask over geoms: True for geoms of the robot's body tree."""
        root = self.root_body
        body_root = self.model.body_rootid[self.model.geom_bodyid]
        return body_root == root

    def ground_geoms(self) -> np.ndarray:
        """Geoms that the robot may touch without colliding: those outside the obstacle bit."""
        m = self.model
        return ((m.geom_contype | m.geom_conaffinity) & OBSTACLE_BIT) == 0


def _load(path: Path) -> mujoco.MjSpec:
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"model path {str(path)!r} does not exist or is not a file")
    try:
        return mujoco.MjSpec.from_file(str(path))
    except Exception as exc:  # MuJoCo raises a bare ValueError with a parser message
        raise ValueError(f"model path {str(path)!r} is not a valid MJCF model: {exc}") from exc


def _configure(spec: mujoco.MjSpec, camera: CameraConfig, prefix: str) -> None:
    cam = spec.camera(prefix + CAMERA)
    if cam is None:
        raise ValueError(f"the model has no camera {prefix + CAMERA!r}")
    camera.apply(cam)
    # docs/DESIGN.md's CPU rendering settings: buffer = camera size, no MSAA, no shadows.
    spec.visual.global_.offwidth = max(camera.width, 64)
    spec.visual.global_.offheight = max(camera.height, 64)
    spec.visual.quality.offsamples = 0
    spec.visual.quality.shadowsize = 0


def _finish(spec: mujoco.MjSpec, prefix: str, camera: CameraConfig) -> World:
    model = spec.compile()
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    return World(model, data, prefix, camera)


def from_xml(path: Path | str = JACKAL_SCENE_XML, camera: CameraConfig = CameraConfig()) -> World:
    """A world from an MJCF file that includes jackal.xml unprefixed (like scene.xml)."""
    spec = _load(Path(path))
    _configure(spec, camera, "")
    return _finish(spec, "", camera)


def jackal_spec() -> mujoco.MjSpec:
    return _load(JACKAL_XML)


def compose(arena: mujoco.MjSpec, camera: CameraConfig = CameraConfig(),
            pose: tuple[float, float, float] = (0.0, 0.0, 0.0)) -> World:
    """Attach the Jackal to ``arena`` at ``pose`` (x, y, yaw) and compile.

    The arena's own option block is replaced by the robot's: the integrator, cone and timestep
    are what make skid-steer work and are not the arena's to choose.
    """
    robot = jackal_spec()
    for field in ("timestep", "integrator", "cone", "impratio", "noslip_iterations"):
        setattr(arena.option, field, getattr(robot.option, field))
    x, y, yaw = (float(v) for v in pose)
    frame = arena.worldbody.add_frame(pos=[x, y, 0.0],  # jackal.xml lifts base_link itself
                                      quat=[np.cos(yaw / 2), 0, 0, np.sin(yaw / 2)])
    arena.attach(robot, frame=frame, prefix=ROBOT_PREFIX)
    _configure(arena, camera, ROBOT_PREFIX)
    return _finish(arena, ROBOT_PREFIX, camera)


def flat_arena(size: float = 20.0) -> mujoco.MjSpec:
    """A floor and a sun: the arena of the model tests and the benchmarks."""
    spec = mujoco.MjSpec()
    spec.modelname = "flat"
    tex = spec.add_texture(name="grid", type=mujoco.mjtTexture.mjTEXTURE_2D,
                           builtin=mujoco.mjtBuiltin.mjBUILTIN_CHECKER, width=256, height=256,
                           rgb1=[0.45, 0.47, 0.5], rgb2=[0.3, 0.32, 0.35])
    mat = spec.add_material(name="grid", texrepeat=[1, 1], texuniform=True)
    mat.textures[mujoco.mjtTextureRole.mjTEXROLE_RGB] = tex.name
    spec.worldbody.add_light(name="sun", pos=[0, 0, 6], dir=[0.2, 0.1, -1],
                             type=mujoco.mjtLightType.mjLIGHT_DIRECTIONAL, castshadow=False)
    # Third size: a coarse 5 m render grid keeps the plane cheap to draw on the CPU.
    spec.worldbody.add_geom(name="floor", type=mujoco.mjtGeom.mjGEOM_PLANE, size=[size, size, 5],
                            material="grid", contype=GROUND_BIT, conaffinity=GROUND_BIT)
    return spec
