"""SimBase against the real Jackal world: frames, state, collisions, rates and bad input."""

import math

import mujoco
import numpy as np
import pytest

from sim import world as worlds
from sim.base import SimBase, SimConfig
from sim.camera import Camera, CameraConfig
from stepnav.robot_base import RobotBase


@pytest.fixture(scope="module")
def base():
    b = SimBase()
    yield b
    b.close()


def test_implements_the_protocol(base):
    assert isinstance(base, RobotBase)


def test_rates(base):
    assert base.timestep == pytest.approx(0.002)  # physics at 500 Hz
    assert base.control_period == pytest.approx(0.02)  # control at 50 Hz


def test_observation_and_camera_rate(base):
    obs = base.reset((0.0, 0.0, 0.0))
    assert obs.image.shape == (96, 96, 3) and obs.image.dtype == np.uint8
    assert obs.image.std() > 10  # a real view: sky, floor and landmarks, not a blank buffer
    np.testing.assert_allclose(obs.pose, [0, 0, 0], atol=1e-9)
    stamps = set()
    for _ in range(50):  # 1 s at 50 Hz
        base.step()
        stamps.add(base.observe().image_stamp)
    assert sorted(stamps) == pytest.approx([0.0, 0.25, 0.5, 0.75, 1.0])  # 4 Hz camera
    assert base.observe().stamp == pytest.approx(1.0)


def test_driving_changes_pose_velocity_and_view(base):
    first = base.reset((0.0, 0.0, 0.0))
    base.command(1.0, 0.0)
    base.advance(2.0)
    obs = base.observe()
    assert obs.pose[0] == pytest.approx(1.9, abs=0.15)
    assert obs.velocity[0] == pytest.approx(1.0, abs=0.05)
    assert abs(obs.velocity[1]) < 0.05
    # The landmarks grew in the view as the robot approached them.
    assert np.abs(obs.image.astype(int) - first.image.astype(int)).mean() > 2


def test_reset_pose_and_yaw(base):
    obs = base.reset((1.0, -2.0, math.pi / 2))
    np.testing.assert_allclose(obs.pose, [1.0, -2.0, math.pi / 2], atol=1e-9)
    base.command(0.5, 0.0)
    base.advance(1.0)
    x, y, _ = base.observe().pose
    assert abs(x - 1.0) < 0.02 and y > -1.65  # drove along +y, its heading


def test_collision_with_an_obstacle_is_reported(base):
    base.reset((2.0, 0.8, 0.0))  # post_a stands at (3, 0.8)
    base.command(1.0, 0.0)
    base.advance(1.5)
    obs = base.observe()
    assert obs.collided
    assert any("post_a" in pair for pair in base.contacts)


def test_floor_contact_is_not_a_collision(base):
    base.reset((0.0, -3.0, 0.0))
    base.command(0.0, 2.0)
    base.advance(2.0)
    assert not base.observe().collided


def test_depth_and_segmentation_on_request():
    cam = CameraConfig(depth=True, segmentation=True)
    b = SimBase(worlds.from_xml(camera=cam), SimConfig(camera=cam))
    obs = b.reset((0.0, 0.0, 0.0))
    depth, seg = obs.extras["depth"], obs.extras["segmentation"]
    assert depth.shape == (96, 96) and seg.shape == (96, 96)
    # The floor below the horizon is near, the sky above far; ids name real geoms.
    assert depth[-1].mean() < 2.0 < depth[0].mean()
    assert seg.max() < b.world.model.ngeom and (seg == b.world.model.geom("floor").id).any()
    b.close()


def test_camera_fov_and_pitch_are_applied():
    w = worlds.from_xml(camera=CameraConfig(width=128, height=64, fov_deg=100, pitch_deg=20))
    cam = w.model.cam(worlds.CAMERA)
    # Vertical fov from the horizontal one and the aspect ratio.
    assert cam.fovy[0] == pytest.approx(math.degrees(2 * math.atan(math.tan(math.radians(50)) / 2)))
    view = -w.data.cam_xmat[cam.id].reshape(3, 3)[:, 2]
    assert math.degrees(math.atan2(-view[2], view[0])) == pytest.approx(20.0)
    frame = Camera(w.model, worlds.CAMERA, CameraConfig(width=128, height=64)).render(w.data)
    assert frame["rgb"].shape == (64, 128, 3)


def _renderer_frame(world, config=CameraConfig(), fog=False):
    """What mujoco.Renderer, with a GL context of its own, draws from the front camera."""
    r = mujoco.Renderer(world.model, config.height, config.width)
    r.scene.flags[mujoco.mjtRndFlag.mjRND_FOG] = fog
    r.update_scene(world.data, world.name(worlds.CAMERA))
    frame = r.render()
    r.close()
    return frame


def test_cameras_sharing_one_gl_context_draw_what_mujoco_renderer_draws():
    a = worlds.from_xml()
    b = worlds.compose(worlds.flat_arena(), pose=(1.0, 2.0, 0.5))
    cam_a, cam_b = (Camera(w.model, w.name(worlds.CAMERA), CameraConfig()) for w in (a, b))
    try:
        assert cam_a._gl is cam_b._gl  # one context per thread, whatever the model
        want_a, want_b = _renderer_frame(a), _renderer_frame(b)
        for _ in range(2):  # interleaved: each camera draws into its own buffers
            np.testing.assert_array_equal(cam_a.render(a.data)["rgb"], want_a)
            np.testing.assert_array_equal(cam_b.render(b.data)["rgb"], want_b)
    finally:
        cam_a.close()
        cam_b.close()
    with pytest.raises(RuntimeError, match="after close"):
        cam_a.render(a.data)


def test_a_scene_that_fills_up_is_regrown_with_its_flags(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)  # MuJoCo logs the full scene to MUJOCO_LOG.TXT here
    w = worlds.from_xml()
    cam = Camera(w.model, worlds.CAMERA, CameraConfig())
    try:
        small = mujoco.MjvScene(w.model, maxgeom=3)
        np.copyto(small.flags, cam.scene.flags)
        small.flags[mujoco.mjtRndFlag.mjRND_FOG] = True
        cam._scene = small
        frame = cam.render(w.data)["rgb"]
        assert cam.scene.maxgeom in (12, 48, 192) and cam.scene.ngeom < cam.scene.maxgeom
        assert cam.scene.flags[mujoco.mjtRndFlag.mjRND_FOG]
        np.testing.assert_array_equal(frame, _renderer_frame(w, fog=True))
    finally:
        cam.close()


def test_composed_world_matches_the_scene_file():
    w = worlds.compose(worlds.flat_arena(), pose=(1.0, 2.0, 0.5))
    b = SimBase(w)
    assert b.observe().pose == pytest.approx([1.0, 2.0, 0.5], abs=1e-6)
    assert w.model.opt.integrator == 3  # implicitfast, taken from the robot
    assert w.model.actuator(w.name("front_left_wheel")).ctrlrange[1] == pytest.approx(2.0 / 0.098, rel=1e-4)
    b.close()


@pytest.mark.parametrize("value", [float("nan"), float("inf"), -float("inf")])
def test_non_finite_commands_are_rejected(base, value):
    with pytest.raises(ValueError, match="v must be a finite number"):
        base.command(value, 0.0)
    with pytest.raises(ValueError, match="omega must be a finite number"):
        base.command(0.0, value)


def test_bad_rates_and_durations(base):
    with pytest.raises(ValueError, match="rate_hz"):
        CameraConfig(rate_hz=-1.0)
    with pytest.raises(ValueError, match="control_hz"):
        SimConfig(control_hz=-50.0)
    with pytest.raises(ValueError, match="exceeds the physics rate"):
        SimBase(config=SimConfig(control_hz=1000.0))
    with pytest.raises(ValueError, match="seconds"):
        base.advance(-0.1)


def test_bad_model_paths(tmp_path):
    with pytest.raises(FileNotFoundError, match="model path"):
        worlds.from_xml(tmp_path / "missing.xml")
    broken = tmp_path / "broken.xml"
    broken.write_text("<mujoco><worldbody><geom type='nonsense'/></worldbody></mujoco>")
    with pytest.raises(ValueError, match="not a valid MJCF"):
        worlds.from_xml(broken)
    no_robot = tmp_path / "empty.xml"
    no_robot.write_text("<mujoco><worldbody/></mujoco>")
    with pytest.raises(ValueError, match="no camera 'front'"):
        worlds.from_xml(no_robot)


def test_unknown_camera_name(base):
    with pytest.raises(ValueError, match="camera 'rear' is not in the model"):
        Camera(base.world.model, "rear", CameraConfig())


@pytest.mark.parametrize("kwargs", [dict(width=0), dict(height=5000), dict(fov_deg=200),
                                    dict(pitch_deg=float("nan"))])
def test_bad_camera_config(kwargs):
    with pytest.raises(ValueError):
        CameraConfig(**kwargs)
