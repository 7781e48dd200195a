"""The applying half of domain randomisation: what ``scenarios.randomize`` samples for a layout
(``layout.params`` and ``layout.appearance``), put into the simulator.

- On the compiled model: tyre friction, chassis mass, motor gain and the camera's position
  (``apply_dynamics``), the camera's field of view and pitch (``camera_config``, applied when
  the world is composed), and fog, a flag of each renderer (``apply_render_flags``).
- On the stream between the navigator and the base, as dm_control's wrappers wrap an
  environment: command latency and the image sensor (``PerturbedBase`` with ``degrade``);
  the tracker is told the latency (``tracker_config``), as it would be on the robot.

Textures, palettes and lights are part of the scene description itself (sim/scene.py builds
them); this module holds every shift that acts on a world once it exists.
"""

from __future__ import annotations

from collections import deque
from dataclasses import replace

import mujoco
import numpy as np

from controllers.tracker import TrackerConfig
from scenarios.layout import SceneLayout
from scenarios.randomize import Dynamics
from sim.base import SimBase
from sim.camera import CameraConfig
from stepnav.robot_base import Observation

TYRES = ("front_left_tyre", "front_right_tyre", "rear_left_tyre", "rear_right_tyre")


def camera_config(layout: SceneLayout, base: CameraConfig = CameraConfig(),
                  randomize: bool = True) -> CameraConfig:
    """``base`` with the layout's field of view and pitch jitter."""
    if not randomize:
        return base
    s = layout.params.sensor
    pitch = float(np.clip(base.pitch_deg + s.pitch_offset_deg, -90.0, 90.0))
    return replace(base, fov_deg=s.fov_deg, pitch_deg=pitch)


def apply_dynamics(w, layout: SceneLayout) -> None:
    """The layout's dynamics and camera position on the compiled model of ``w``."""
    shift_dynamics(w, layout.params.dynamics, layout.params.sensor.position_offset)


def shift_dynamics(w, dyn: Dynamics, camera_offset=(0.0, 0.0, 0.0)) -> None:
    """Tyre friction, chassis mass and inertia, motor gain (``dyn``) and the front camera's
    position (``camera_offset``, m) on the compiled model of ``w``."""
    m = w.model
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
    m.cam_pos[cam] += np.asarray(camera_offset)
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


class PerturbedBase:
    """Commands reach ``base`` ``latency`` seconds late; frames pass through ``image_filter``.

    The filter runs once per camera frame (frames are held between camera ticks), with its own
    generator so that the noise is a function of the seed alone.
    """

    def __init__(self, base: SimBase, latency: float = 0.0, image_filter=None, seed: int = 0):
        if not np.isfinite(latency) or latency < 0:
            raise ValueError(f"latency must be a non-negative number of seconds, got {latency!r}")
        self.base, self.latency, self.image_filter = base, float(latency), image_filter
        self._rng = np.random.default_rng(seed)
        self._queue: deque[tuple[float, float, float]] = deque()
        self._frame: tuple[float, np.ndarray] | None = None

    def __getattr__(self, name):  # world, time, pose(), contacts, ... of the wrapped base
        return getattr(self.base, name)

    def reset(self, pose=None) -> Observation:
        self._queue.clear()
        self._frame = None
        self.base.reset(pose)
        return self.observe()

    def command(self, v: float, omega: float) -> None:
        if self.latency == 0.0:
            self.base.command(v, omega)
        else:
            self._queue.append((self.base.time + self.latency, float(v), float(omega)))

    def stop(self) -> None:
        self._queue.clear()  # a stop is not delayed: it is the failsafe
        self.base.stop()

    def step(self) -> None:
        """One control period, through the latency queue (not the wrapped base's own step)."""
        self.advance(self.base.control_period)

    def advance(self, seconds: float) -> None:
        end = self.base.time + seconds
        while self._queue and self._queue[0][0] < end - 1e-9:
            due, v, omega = self._queue.popleft()
            self.base.advance(max(due - self.base.time, 0.0))
            self.base.command(v, omega)
        self.base.advance(max(end - self.base.time, 0.0))

    def then(self, stage) -> None:
        """``stage(rgb)`` after the sensor model on every frame from now, the frame held
        included (a codec between the camera and the navigator)."""
        sensor = self.image_filter
        self.image_filter = lambda rgb, rng: stage(sensor(rgb, rng) if sensor else rgb)
        if self._frame is not None:
            self._frame = (self._frame[0], stage(self._frame[1]))

    def observe(self) -> Observation:
        obs = self.base.observe()
        if self.image_filter is None:
            return obs
        if self._frame is None or self._frame[0] != obs.image_stamp:
            self._frame = (obs.image_stamp, self.image_filter(obs.image, self._rng))
        return replace(obs, image=self._frame[1])


def tracker_config(layout: SceneLayout, base: TrackerConfig = TrackerConfig()) -> TrackerConfig:
    """``base`` told the command latency that ``layout`` applies, as a robot's integrator is told
    its own (and the HIL bridge measures its link's): the tracker compensates for it."""
    return replace(base, command_latency=layout.params.dynamics.latency_s)


def perturbed(sim: SimBase, layout: SceneLayout, seed: int) -> PerturbedBase:
    """``sim`` as the navigator meets it under ``layout``'s shift: fog on its camera, its
    commands late by the layout's latency, its frames through the layout's sensor model. The
    sensor noise has its own stream, derived from ``seed`` alone."""
    apply_render_flags(sim.camera.scene, layout)
    return PerturbedBase(sim, latency=layout.params.dynamics.latency_s,
                         image_filter=lambda rgb, rng: degrade(rgb, layout, rng), seed=seed)
