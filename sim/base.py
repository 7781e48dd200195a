"""SimBase: the simulated Jackal behind the RobotBase protocol."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import mujoco
import numpy as np

from controllers.limits import finite
from controllers.skid_steer import JACKAL, SkidSteer
from sim import world as worlds
from sim.camera import Camera, CameraConfig
from stepnav.robot_base import Observation


@dataclass(frozen=True)
class SimConfig:
    """Rates of the simulated base. Physics runs at the model's timestep (2 ms, 500 Hz)."""

    control_hz: float = 50.0
    camera: CameraConfig = field(default_factory=CameraConfig)
    drive: SkidSteer = JACKAL

    def __post_init__(self) -> None:
        if finite("control_hz", self.control_hz) <= 0:
            raise ValueError(f"control_hz must be positive, got {self.control_hz!r}")


def yaw_of(quat: np.ndarray) -> float:
    """Yaw about +z of a MuJoCo (w, x, y, z) quaternion."""
    w, x, y, z = quat
    return float(np.arctan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z)))


class SimBase:
    """Physics at the model's rate, commands held between calls, the camera at its own rate.

    Time passes only in ``advance``; a contact between the robot and any geom outside the
    ground class latches ``collided`` until the next ``reset``.
    """

    def __init__(self, world: worlds.World | None = None, config: SimConfig = SimConfig(),
                 on_step: Callable[[float], None] | None = None):
        """``on_step(t)`` runs before every physics step and at reset (e.g. moving agents)."""
        self.world = world if world is not None else worlds.from_xml(camera=config.camera)
        self.config = config
        self.on_step = on_step
        m = self.world.model
        self.timestep = float(m.opt.timestep)
        steps = self.timestep * config.control_hz
        if not 0 < steps <= 1:
            raise ValueError(f"control_hz {config.control_hz} exceeds the physics rate {1 / self.timestep:.0f} Hz")
        self.control_period = round(1.0 / (config.control_hz * self.timestep)) * self.timestep
        self._actuators = [m.actuator(self.world.name(n)).id for n in worlds.WHEELS]
        root = m.body(self.world.name("base_link"))
        self._qpos = int(m.jnt_qposadr[root.jntadr[0]])
        self._qvel = int(m.jnt_dofadr[root.jntadr[0]])
        self._robot = self.world.robot_geoms()
        self._hazard = ~self.world.ground_geoms() & ~self._robot
        # (geom, geom) -> True where a contact between the two is a collision: one lookup per
        # contact list, and none while the list is the one last found clear.
        pairs = self._robot[:, None] & self._hazard[None, :]
        self._collision_pair = pairs | pairs.T
        self._clear_contacts = b""
        self.camera = Camera(m, self.world.name(worlds.CAMERA), config.camera)
        self._frame_period = 1.0 / config.camera.rate_hz
        self.reset()

    @property
    def time(self) -> float:
        return float(self.world.data.time)

    def reset(self, pose: tuple[float, float, float] | None = None) -> Observation:
        m, d = self.world.model, self.world.data
        mujoco.mj_resetData(m, d)
        if pose is not None:
            self._place(pose)
        if self.on_step is not None:
            self.on_step(float(d.time))
        mujoco.mj_forward(m, d)
        self.collided = False
        self.contacts: list[tuple[str, str]] = []
        self._next_frame = 0.0
        self._render()
        return self.observe()

    def command(self, v: float, omega: float) -> None:
        left, right = self.config.drive.wheel_speeds(finite("v", v), finite("omega", omega))
        self.world.data.ctrl[self._actuators] = [left, right, left, right]

    def stop(self) -> None:
        self.world.data.ctrl[self._actuators] = 0.0

    def advance(self, seconds: float) -> None:
        seconds = finite("seconds", seconds)
        if seconds < 0:
            raise ValueError(f"seconds must be non-negative, got {seconds!r}")
        m, d = self.world.model, self.world.data
        # The per-step work is kept to a few attribute reads: this loop runs 500 times per
        # simulated second, and its Python overhead is of the order of mj_step itself.
        on_step, step, check = self.on_step, mujoco.mj_step, self._check_contacts
        due = self._next_frame - 1e-9
        for _ in range(int(round(seconds / self.timestep))):
            if on_step is not None:
                on_step(d.time)
            step(m, d)
            if d.ncon:
                check()
            if d.time >= due:
                self._render()
                due = self._next_frame - 1e-9

    def _render(self) -> None:
        # Frames fall on a fixed schedule (k / rate), so the camera rate does not drift.
        self._frame = self.camera.render(self.world.data)
        self._frame_stamp = float(self.world.data.time)
        self._next_frame += self._frame_period

    def step(self) -> None:
        """One control period."""
        self.advance(self.control_period)

    def _check_contacts(self) -> None:
        """Latch ``collided`` if any contact of the last step is robot against hazard.

        Runs after every physics step. Most steps find the same contacts as the one before
        (the wheels on the floor): a list equal, pair for pair, to the last one found clear is
        clear again without a lookup.
        """
        d = self.world.data
        if d.ncon == 0:
            return
        geom = d.contact.geom
        key = geom.tobytes()
        if key == self._clear_contacts:
            return
        hit = self._collision_pair[geom[:, 0], geom[:, 1]]
        if not hit.any():
            self._clear_contacts = key
            return
        self.collided = True
        m = self.world.model
        for i in np.flatnonzero(hit)[:4]:
            self.contacts.append((m.geom(geom[i, 0]).name, m.geom(geom[i, 1]).name))

    def _place(self, pose) -> None:
        """Put the base at (x, y, yaw) on the floor."""
        x, y, yaw = (finite(name, v) for name, v in zip(("x", "y", "yaw"), pose))
        self.world.data.qpos[self._qpos:self._qpos + 7] = [
            x, y, worlds.BASE_HEIGHT, np.cos(yaw / 2), 0.0, 0.0, np.sin(yaw / 2)]

    def view_from(self, pose: tuple[float, float, float]) -> np.ndarray:
        """The camera frame the robot would see at ``pose`` (a goal image), state untouched."""
        m, d = self.world.model, self.world.data
        saved = d.qpos[self._qpos:self._qpos + 7].copy()
        self._place(pose)
        mujoco.mj_kinematics(m, d)
        mujoco.mj_camlight(m, d)
        image = self.camera.render(d)["rgb"]
        d.qpos[self._qpos:self._qpos + 7] = saved
        mujoco.mj_kinematics(m, d)
        mujoco.mj_camlight(m, d)
        return image

    def pose(self) -> np.ndarray:
        q = self.world.data.qpos[self._qpos:self._qpos + 7]
        return np.array([q[0], q[1], yaw_of(q[3:7])])

    def body_velocity(self) -> np.ndarray:
        """(v forward, omega about world z) from the free joint: linear in world, angular in body."""
        d = self.world.data
        q = d.qpos[self._qpos + 3:self._qpos + 7]
        rot = np.empty(9)
        mujoco.mju_quat2Mat(rot, q)
        rot = rot.reshape(3, 3)
        lin = d.qvel[self._qvel:self._qvel + 3]
        ang_world = rot @ d.qvel[self._qvel + 3:self._qvel + 6]
        return np.array([float(lin @ rot[:, 0]), float(ang_world[2])])

    def observe(self) -> Observation:
        frame = self._frame
        extras = {k: v for k, v in frame.items() if k != "rgb"}
        return Observation(stamp=self.time, pose=self.pose(), velocity=self.body_velocity(),
                           image=frame["rgb"], image_stamp=self._frame_stamp,
                           collided=self.collided, extras=extras)

    def close(self) -> None:
        self.camera.close()
