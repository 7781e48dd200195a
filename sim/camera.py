"""The Jackal's front camera: its configuration and an offscreen renderer (EGL or OSMesa,
as ``MUJOCO_GL`` says)."""

from __future__ import annotations

import threading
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


def _gl_context(width: int, height: int):
    """The offscreen GL context that every camera of this thread renders in, made current.

    The first MuJoCo render context made in a fresh GL context costs 110 to 150 ms on the CPU
    rasteriser (llvmpipe), a later one about 4 ms: one context for all cameras of a process
    takes that cost off every episode but the first. It lives until the process exits.
    """
    key = (threading.get_ident(), width, height)
    context = _CONTEXTS.get(key)
    if context is None:
        context = _CONTEXTS[key] = mujoco.GLContext(width, height)
    context.make_current()
    return context


_CONTEXTS: dict = {}


class Camera:
    """One offscreen render context per camera in the process's shared GL context; frames are
    written into preallocated buffers."""

    def __init__(self, model: mujoco.MjModel, name: str, config: CameraConfig):
        camera_id = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_CAMERA, name)
        if camera_id < 0:
            known = [model.camera(i).name for i in range(model.ncam)]
            raise ValueError(f"camera {name!r} is not in the model; known cameras: {known}")
        buffer = (model.vis.global_.offwidth, model.vis.global_.offheight)
        if config.width > buffer[0] or config.height > buffer[1]:
            raise ValueError(f"a {config.width}x{config.height} image does not fit the model's "
                             f"{buffer[0]}x{buffer[1]} offscreen buffer (visual/global "
                             f"offwidth, offheight)")
        self.name, self.config, self.model = name, config, model
        self._camera = mujoco.MjvCamera()
        self._camera.type = mujoco.mjtCamera.mjCAMERA_FIXED
        self._camera.fixedcamid = camera_id
        self._option = mujoco.MjvOption()
        # Room for every geom and site twice over (mujoco.Renderer allocates 10,000, which
        # costs 10 to 20 ms an episode); a scene that fills up is regrown (_update).
        self._scene = mujoco.MjvScene(model, maxgeom=2 * (model.ngeom + model.nsite) + 256)
        self._rect = mujoco.MjrRect(0, 0, config.width, config.height)
        self._gl = _gl_context(config.width, config.height)
        self._context = mujoco.MjrContext(model, mujoco.mjtFontScale.mjFONTSCALE_50)
        self._context.readDepthMap = mujoco.mjtDepthMap.mjDEPTH_ZEROFAR
        self._rgb = np.empty((config.height, config.width, 3), np.uint8)
        self._depth = np.empty((config.height, config.width), np.float32)

    @property
    def scene(self) -> mujoco.MjvScene:
        """The renderer's scene, whose flags (fog, ...) persist across frames."""
        return self._scene

    def render(self, data: mujoco.MjData) -> dict[str, np.ndarray]:
        """RGB always; depth (m) and segmentation (geom ids) when configured. Returns copies.

        The same calls as ``mujoco.Renderer`` (update the scene once, render, read back, flip
        rows), in this camera's render context: the same pixels.
        """
        if self._context is None:
            raise RuntimeError("render cannot be called after close")
        self._gl.make_current()
        self._update(data)
        scene, context = self._scene, self._context
        mujoco.mjr_setBuffer(mujoco.mjtFramebuffer.mjFB_OFFSCREEN, context)
        mujoco.mjr_render(self._rect, scene, context)
        mujoco.mjr_readPixels(self._rgb, None, self._rect, context)
        out = {"rgb": self._rgb[::-1].copy()}
        if self.config.depth or self.config.segmentation:
            flags = scene.flags.copy()
            # Flat colours that encode the geom, as mujoco.Renderer draws depth and ids.
            scene.flags[mujoco.mjtRndFlag.mjRND_SEGMENT] = True
            scene.flags[mujoco.mjtRndFlag.mjRND_IDCOLOR] = True
            try:
                mujoco.mjr_render(self._rect, scene, context)
                if self.config.depth:
                    mujoco.mjr_readPixels(None, self._depth, self._rect, context)
                    out["depth"] = self._metric_depth(self._depth)[::-1].copy()
                if self.config.segmentation:
                    out["segmentation"] = self._geom_ids()[::-1].copy()
            finally:
                np.copyto(scene.flags, flags)
        return out

    def _update(self, data: mujoco.MjData) -> None:
        """The scene from ``data``; one that came out full may have lost geoms, and is made
        again in a scene four times the size (with the same flags)."""
        while True:
            mujoco.mjv_updateScene(self.model, data, self._option, None, self._camera,
                                   mujoco.mjtCatBit.mjCAT_ALL, self._scene)
            if self._scene.ngeom < self._scene.maxgeom:
                return
            bigger = mujoco.MjvScene(self.model, maxgeom=4 * self._scene.maxgeom)
            np.copyto(bigger.flags, self._scene.flags)
            self._scene = bigger

    def _metric_depth(self, z: np.ndarray) -> np.ndarray:
        """Metres along the view axis from the depth buffer (as mujoco.Renderer converts it)."""
        extent = self.model.stat.extent
        far = np.float32(self.model.vis.map.zfar * extent)
        near = np.float32(self.model.vis.map.znear * extent)
        z = z.astype(np.float64)
        if self._scene.camera[0].orthographic:
            return (far - z * (far - near)).astype(np.float32)
        c = -(far + near) / (far - near)
        d = -(np.float32(2) * far * near) / (far - near)
        c = np.float32(-0.5) * c - np.float32(0.5)
        d = np.float32(-0.5) * d
        return (d / (z + c)).astype(np.float32)

    def _geom_ids(self) -> np.ndarray:
        """The geom id of each pixel, -1 where none (the id colours of the segment pass)."""
        rgb = np.empty_like(self._rgb)
        mujoco.mjr_readPixels(rgb, None, self._rect, self._context)
        rgb = rgb.astype(np.uint32)
        segid = rgb[..., 0] + rgb[..., 1] * 2 ** 8 + rgb[..., 2] * 2 ** 16
        scene = self._scene
        ids = np.full(scene.ngeom + 1, -1, np.int32)
        for g in scene.geoms[:scene.ngeom]:
            if g.segid != -1:
                ids[g.segid + 1] = g.objid
        return ids[segid]

    def close(self) -> None:
        if self._context is not None:
            self._gl.make_current()
            self._context.free()
            self._context = None
