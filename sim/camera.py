"""The Jackal's front camera: its configuration and an offscreen EGL renderer."""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np

from controllers.limits import finite


@dataclass(frozen=True)
class CameraConfig:
    """Front camera settings.

    Defaults: 96x96 (the input size of the GNM/ViNT/NoMaD family), a 90 degree horizontal field
    of view (square image, so the vertical one is 90 too) to see both sides of a doorway at 1 m,
    and a 10 degree downward pitch so that the floor from about 0.6 m ahead is in view.
    """

    width: int = 96
    height: int = 96
    fov_deg: float = 90.0  # horizontal
    pitch_deg: float = 10.0  # positive looks down
    rate_hz: float = 4.0
    depth: bool = False
    segmentation: bool = False

    def __post_init__(self) -> None:
        for name in ("width", "height"):
            value = getattr(self, name)
            if not isinstance(value, (int, np.integer)) or not 8 <= value <= 4096:
                raise ValueError(f"{name} must be an integer pixel count in [8, 4096], got {value!r}")
        if not 10.0 <= finite("fov_deg", self.fov_deg) <= 170.0:
            raise ValueError(f"fov_deg must be in [10, 170] degrees, got {self.fov_deg!r}")
        if not -90.0 <= finite("pitch_deg", self.pitch_deg) <= 90.0:
            raise ValueError(f"pitch_deg must be in [-90, 90] degrees, got {self.pitch_deg!r}")
        if finite("rate_hz", self.rate_hz) <= 0:
            raise ValueError(f"rate_hz must be positive, got {self.rate_hz!r}")

    @property
    def fovy_deg(self) -> float:
        """MuJoCo's camera field of view is vertical."""
        half = np.tan(np.radians(self.fov_deg) / 2) * self.height / self.width
        return float(np.degrees(2 * np.arctan(half)))

    def apply(self, camera: mujoco.MjsCamera) -> None:
        """Set the field of view and pitch on the camera of a spec (x forward, z up body)."""
        pitch = np.radians(self.pitch_deg)
        # MuJoCo cameras look along their -z with +y up; here x_cam = -y body (right) and the
        # view direction is (cos p, 0, -sin p) in the body frame.
        x_cam = np.array([0.0, -1.0, 0.0])
        y_cam = np.array([np.sin(pitch), 0.0, np.cos(pitch)])
        rotation = np.column_stack([x_cam, y_cam, np.cross(x_cam, y_cam)])
        quat = np.empty(4)
        mujoco.mju_mat2Quat(quat, rotation.ravel())
        camera.alt.type = mujoco.mjtOrientation.mjORIENTATION_QUAT  # the MJCF's xyaxes yields
        camera.quat = quat
        camera.fovy = self.fovy_deg


class Camera:
    """One offscreen renderer per process, reused; frames are written into preallocated buffers."""

    def __init__(self, model: mujoco.MjModel, name: str, config: CameraConfig):
        if mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_CAMERA, name) < 0:
            known = [model.camera(i).name for i in range(model.ncam)]
            raise ValueError(f"camera {name!r} is not in the model; known cameras: {known}")
        self.name, self.config = name, config
        self._renderer = mujoco.Renderer(model, config.height, config.width)
        self._rgb = np.empty((config.height, config.width, 3), np.uint8)

    @property
    def scene(self) -> mujoco.MjvScene:
        """The renderer's scene, whose flags (fog, ...) persist across frames."""
        return self._renderer.scene

    def render(self, data: mujoco.MjData) -> dict[str, np.ndarray]:
        """RGB always; depth (m) and segmentation (geom ids) when configured. Returns copies."""
        r = self._renderer
        r.update_scene(data, self.name)
        out = {"rgb": r.render(out=self._rgb).copy()}
        if self.config.depth:
            r.enable_depth_rendering()
            out["depth"] = r.render().copy()
            r.disable_depth_rendering()
        if self.config.segmentation:
            r.enable_segmentation_rendering()
            out["segmentation"] = r.render()[..., 0].copy()
            r.disable_segmentation_rendering()
        return out

    def close(self) -> None:
        self._renderer.close()
