"""Layouts as MuJoCo worlds: collision classes, randomisation, agents, sensor model, tools."""

import numpy as np
import pytest

import scenarios
from sim import randomize, scene
from sim.base import SimBase, SimConfig
from sim.world import GROUND_BIT, OBSTACLE_BIT


@pytest.fixture(scope="module")
def urban():
    return scenarios.generate("urban", 4, "stress")  # every shift at once


def test_geoms_and_collision_classes(urban):
    w = scene.world(urban)
    m = w.model
    robot = w.robot_geoms()
    scene_geoms = [m.geom(i) for i in range(m.ngeom) if not robot[i]]
    assert len(scene_geoms) == 1 + urban.geom_count  # + the floor
    by_name = {g.name: g for g in scene_geoms}
    for p in urban.primitives:
        g = by_name[p.name]
        if p.collides:
            assert (g.contype, g.conaffinity, g.group) == (OBSTACLE_BIT, OBSTACLE_BIT, 0)
        else:
            assert (g.contype, g.conaffinity, g.group) == (0, 0, 1)
    floor = by_name["floor"]
    assert floor.contype == GROUND_BIT and floor.conaffinity == GROUND_BIT
    assert m.nmocap == len(urban.agents)


def test_dynamics_and_sensor_randomisation_reach_the_model(urban):
    plain, rand = scene.world(urban, randomize=False), scene.world(urban)
    dyn, sensor = urban.params.dynamics, urban.params.sensor
    for tyre in randomize.TYRES:
        assert rand.model.geom(rand.name(tyre)).friction[0] == pytest.approx(dyn.tyre_friction)
        assert plain.model.geom(plain.name(tyre)).friction[0] == pytest.approx(0.6)
    root = rand.root_body
    assert rand.model.body_mass[root] == pytest.approx(plain.model.body_mass[root] * dyn.mass_scale)
    a = rand.model.actuator(rand.name("front_left_wheel")).id
    assert rand.model.actuator_gainprm[a, 0] == pytest.approx(plain.model.actuator_gainprm[a, 0] * dyn.motor_gain)
    assert rand.model.actuator_biasprm[a, 2] == pytest.approx(-rand.model.actuator_gainprm[a, 0])
    cam = rand.model.camera(rand.name("front")).id
    assert rand.model.cam_pos[cam] - plain.model.cam_pos[cam] == pytest.approx(sensor.position_offset)
    fovy = randomize.camera_config(urban).fovy_deg
    assert rand.model.cam_fovy[cam] == pytest.approx(fovy)
    # the world carries the configuration it was compiled with, so nobody computes it again
    assert rand.camera == randomize.camera_config(urban) and rand.camera.fovy_deg != plain.camera.fovy_deg
    assert plain.camera == randomize.camera_config(urban, randomize=False)
    extent = rand.model.stat.extent
    assert rand.model.vis.map.fogend * extent == pytest.approx(urban.appearance.fog.end)


def test_agents_move_with_sim_time(urban):
    w = scene.world(urban)
    driver = scene.AgentDriver(w, urban)
    base = SimBase(w, SimConfig(), on_step=driver.update)
    try:
        base.advance(2.0)
        t = float(w.data.time)
        for a, mid in zip(urban.agents, driver.mocap):
            # Agents tick every period from t = 0 and on_step runs before each step, so the
            # last pose set at t = 2 s is that of t - period.
            p = a.pose_at(t - driver.period)
            assert w.data.mocap_pos[mid, :2] == pytest.approx([p.x, p.y], abs=1e-9)
        moved = [a.pose_at(2.0) != a.pose_at(0.0) for a in urban.agents]
        assert all(moved)
        base.reset(urban.start.as_tuple())
        for a, mid in zip(urban.agents, driver.mocap):
            p = a.pose_at(0.0)
            assert w.data.mocap_pos[mid, :2] == pytest.approx([p.x, p.y], abs=1e-9)
        assert not base.collided
    finally:
        base.close()


def test_agents_move_at_the_control_rate_and_hold_between_ticks(urban):
    w = scene.world(urban)
    driver = scene.AgentDriver(w, urban)
    base = SimBase(w, SimConfig(), on_step=driver.update)
    try:
        steps = round(driver.period / base.timestep)
        assert driver.period == pytest.approx(base.control_period) and steps == 10
        base.reset(urban.start.as_tuple())
        seen = []
        for _ in range(5 * steps):
            t = base.time
            base.advance(base.timestep)
            seen.append((t, w.data.mocap_pos[driver.mocap, :2].copy(),
                         w.data.mocap_quat[driver.mocap].copy()))
        for i, (t, pos, quat) in enumerate(seen):
            tick = (i // steps) * driver.period  # the last tick at or before this step
            assert t - tick == pytest.approx(i % steps * base.timestep, abs=1e-9)
            for a, xy, q in zip(urban.agents, pos, quat):
                # Zero-order hold: the pose of the tick, position and heading both.
                p = a.pose_at(tick)
                assert xy == pytest.approx([p.x, p.y], abs=1e-9)
                assert q == pytest.approx([np.cos(p.yaw / 2), 0, 0, np.sin(p.yaw / 2)],
                                          abs=1e-9)
        moved = [not np.array_equal(seen[k][1], seen[k - 1][1]) for k in range(1, len(seen))]
        assert [k + 1 for k, m in enumerate(moved) if m] == [steps * j for j in range(1, 5)]
    finally:
        base.close()


def test_a_rate_that_is_not_a_whole_number_of_steps_is_rounded(urban):
    w = scene.world(urban)
    assert scene.AgentDriver(w, urban, rate_hz=120.0).period == pytest.approx(0.008)
    assert scene.AgentDriver(w, urban, rate_hz=5000.0).period == pytest.approx(0.002)
    with pytest.raises(ValueError, match="rate_hz must be positive"):
        scene.AgentDriver(w, urban, rate_hz=0.0)


def test_robot_starts_clear_and_touching_an_agent_is_a_collision():
    # Indoor seed 1 has one walker (seeds 0, 3 and 4 have two): the check below must always run.
    lay = scenarios.generate("indoor", 1)
    assert len(lay.agents) == 1
    w = scene.world(lay)
    base = SimBase(w, SimConfig(), on_step=scene.AgentDriver(w, lay).update)
    try:
        base.reset(lay.start.as_tuple())
        base.advance(0.5)
        assert not base.collided
        # Park the agent on the robot: SimBase must call it a collision.
        mid = w.model.body_mocapid[w.model.body(lay.agents[0].name).id]
        assert mid >= 0
        base.on_step = lambda t: w.data.mocap_pos.__setitem__((mid, slice(0, 2)), base.pose()[:2])
        base.advance(0.1)
        assert base.collided
    finally:
        base.close()


def test_degrade_applies_exposure_blur_and_noise(urban):
    rng = np.random.default_rng(0)
    img = np.full((64, 64, 3), 100, np.uint8)
    img[:, 32:] = 200
    out = randomize.degrade(img, urban, rng)
    s = urban.params.sensor
    assert out.dtype == np.uint8 and out.shape == img.shape
    assert out[:, :8].mean() == pytest.approx(min(100 * s.exposure, 255), abs=1.0)
    assert out[:, :8].std() == pytest.approx(s.noise_std, rel=0.15)
    # Blur softens the step between the halves.
    assert 0 < out[:, 31].mean() - out[:, 28].mean()


def test_render_flags_follow_the_fog(urban):
    import mujoco

    w = scene.world(urban)
    r = mujoco.Renderer(w.model, 32, 32)
    try:
        randomize.apply_render_flags(r.scene, urban)
        assert r.scene.flags[mujoco.mjtRndFlag.mjRND_FOG] == urban.appearance.fog.enabled
    finally:
        r.close()


def test_preview_writes_a_png_and_stats_counts(tmp_path):
    from sim.pipelines import scene_tools

    out = tmp_path / "x.png"
    info = scene_tools.preview("indoor", 3, out)
    data = out.read_bytes()
    assert data[:8] == b"\x89PNG\r\n\x1a\n"
    width, height = int.from_bytes(data[16:20], "big"), int.from_bytes(data[20:24], "big")
    assert width > 2 * 128 and height >= 128
    assert info["path_length_m"] > 0
    report = scene_tools.stats("urban", [0, 1])
    assert report["scenes"] == 2 and report["feasible"] == 2
    assert report["generate_ms_median"] > 0 and report["compile_ms_median"] > 0
    with pytest.raises(FileNotFoundError, match="out"):
        scene_tools.preview("indoor", 3, tmp_path / "missing" / "x.png")


def test_cli_scenes_errors_name_the_argument(capsys):
    from stepnav.cli import main

    for argv, word in ((["scenes", "stats", "--kind", "forest"], "kind"),
                       (["scenes", "stats", "--kind", "urban", "--seeds", "5-2"], "seeds"),
                       (["scenes", "stats", "--kind", "urban", "--seeds", "-3"], "seeds"),
                       (["scenes", "preview", "--kind", "urban", "--seed", "-1"], "seed"),
                       (["scenes", "stats", "--kind", "urban", "--randomization", "x"], "randomization")):
        with pytest.raises(SystemExit) as exc:
            main(argv)
        assert exc.value.code == 2
        assert word in capsys.readouterr().err
    assert main(["scenes", "stats", "--kind", "indoor", "--seeds", "0-1"]) == 0
    assert "feasible    2/2" in capsys.readouterr().out
