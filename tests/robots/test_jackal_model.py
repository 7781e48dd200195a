"""Model tests for robots/jackal, in the manner of mujoco_menagerie's."""

import warnings

import mujoco
import numpy as np
import pytest

from controllers.skid_steer import JACKAL
from robots import JACKAL_SCENE_XML, JACKAL_XML
from sim.calibrate import measure_twist

WHEELS = ["front_left_wheel", "front_right_wheel", "rear_left_wheel", "rear_right_wheel"]


@pytest.fixture(scope="module")
def model():
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # MuJoCo's compiler warnings surface as Python warnings
        return mujoco.MjModel.from_xml_path(str(JACKAL_SCENE_XML))


def test_scene_compiles_and_runs_without_warnings(model):
    data = mujoco.MjData(model)
    mujoco.mj_step(model, data, nstep=500)
    counts = {mujoco.mjtWarning(i).name: data.warning[i].number for i in range(len(data.warning))}
    assert not any(counts.values()), counts


def test_robot_file_holds_the_robot_only():
    m = mujoco.MjModel.from_xml_path(str(JACKAL_XML))
    assert m.nbody == 6 and m.ngeom == 4 + 4 * 3  # chassis hull, 3 visuals; tyre+hull+visual a wheel
    assert m.nlight == 0
    assert not any(m.geom(i).type == mujoco.mjtGeom.mjGEOM_PLANE for i in range(m.ngeom))


def test_total_mass(model):
    assert mujoco.mj_getTotalmass(model) == pytest.approx(18.43, rel=0.01)
    assert model.body("base_link").mass[0] == pytest.approx(16.523)
    np.testing.assert_allclose(model.body("base_link").ipos, [0.012, 0.002, 0.067])
    np.testing.assert_allclose(model.body("base_link").inertia, [0.3136, 0.3922, 0.4485])


def test_wheel_layout_and_actuators(model):
    names = [model.actuator(i).name for i in range(model.nu)]
    assert names == WHEELS
    for name in WHEELS:
        body = model.body(name + "_link")
        x, y, z = body.pos
        assert (abs(x), abs(y), z) == pytest.approx((0.131, 0.1878, 0.0345))
        assert body.mass[0] == pytest.approx(0.477)
        assert model.geom(name.replace("wheel", "tyre")).size[0] == pytest.approx(0.098)
        hull = model.geom(name.replace("wheel", "hull")).size
        assert hull[:2] == pytest.approx((0.098, 0.020))  # radius, half-width
        lo, hi = model.actuator(name).ctrlrange
        assert hi == pytest.approx(2.0 / 0.098, rel=1e-4) and lo == -hi
    # Track and wheelbase as the description gives them.
    fl, rr = model.body("front_left_wheel_link").pos, model.body("rear_right_wheel_link").pos
    assert fl[0] - rr[0] == pytest.approx(0.262) and fl[1] - rr[1] == pytest.approx(0.3756, abs=1e-4)


def test_sensors_and_camera(model):
    kinds = {model.sensor(i).name: model.sensor(i).type for i in range(model.nsensor)}
    assert kinds == {
        "imu_gyro": mujoco.mjtSensor.mjSENS_GYRO,
        "imu_accel": mujoco.mjtSensor.mjSENS_ACCELEROMETER,
        "imu_quat": mujoco.mjtSensor.mjSENS_FRAMEQUAT,
        "imu_vel": mujoco.mjtSensor.mjSENS_VELOCIMETER,
    }
    assert model.cam("front").pos == pytest.approx([0.252, 0.0, 0.203])


def test_random_controls_stay_finite(model):
    data = mujoco.MjData(model)
    rng = np.random.default_rng(0)
    lo, hi = model.actuator_ctrlrange.T
    for _ in range(50):  # 1 s: a new random control every 20 ms
        data.ctrl[:] = rng.uniform(lo, hi)
        mujoco.mj_step(model, data, nstep=10)
    assert np.all(np.isfinite(data.qpos)) and np.all(np.isfinite(data.qvel))
    assert data.qpos[2] < 0.5  # it did not launch itself


def test_straight_line_at_one_metre_per_second():
    r = measure_twist(1.0, 0.0, settle=0.0, window=3.0)
    assert r["forward"] == pytest.approx(3.0, rel=0.05)
    assert abs(r["lateral"]) < 0.05


@pytest.mark.parametrize("omega", [1.0, -1.0])
def test_turn_in_place_after_track_calibration(omega):
    r = measure_twist(0.0, omega)
    assert r["yaw_rate"] == pytest.approx(omega, rel=0.10)
    assert r["yaw_rate_std"] < 0.15 * abs(omega)  # no jitter, at the 50 Hz control rate
    assert r["drift"] < 0.10  # it turns about its centre rather than wandering


def test_no_hopping_while_turning():
    from sim.base import SimBase, SimConfig
    from sim.camera import CameraConfig
    from sim.world import compose, flat_arena

    base = SimBase(compose(flat_arena()), SimConfig(camera=CameraConfig(rate_hz=1e-3)))
    base.command(0.0, 2.0)
    base.advance(1.0)
    d, m = base.world.data, base.world.model
    z, tilt = [], []
    for _ in range(1000):
        mujoco.mj_step(m, d)
        z.append(d.qpos[2])
        up = d.xmat[base.world.root_body].reshape(3, 3)[:, 2]
        tilt.append(np.degrees(np.arccos(np.clip(up[2], -1, 1))))
    assert np.ptp(z) < 0.005  # base height varies by under 5 mm
    assert max(tilt) < 2.0


def test_kinematics_use_the_calibrated_multiplier():
    assert 2.4 < JACKAL.track_multiplier < 3.0


def test_the_model_folder_holds_what_a_menagerie_folder_does():
    from robots import JACKAL_DIR

    for name in ("jackal.xml", "scene.xml", "README.md", "LICENSE", "CHANGELOG.md"):
        assert (JACKAL_DIR / name).is_file(), name
    assert "Apache License" in (JACKAL_DIR / "LICENSE").read_text()
    changelog = (JACKAL_DIR / "CHANGELOG.md").read_text()
    assert any(line.startswith("## ") for line in changelog.splitlines())  # dated entries
