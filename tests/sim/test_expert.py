"""The privileged expert's global path, its way round agents, and the agents' manners."""

import numpy as np
import pytest

import scenarios
from sim import scene
from sim.privileged.expert import ExpertConfig, ExpertPolicy, clearance_map, relax_path, _sample
from stepnav.plan import PolicyObservation


@pytest.fixture(scope="module")
def layout():
    return scenarios.generate("indoor", 8)


def test_relaxed_path_keeps_its_ends_stays_free_and_gains_clearance(layout):
    path = relax_path(layout)
    np.testing.assert_allclose(path[0], layout.start.as_tuple()[:2])
    np.testing.assert_allclose(path[-1], layout.path[-1])
    assert layout.grid.is_traversable(path).all()
    dist = clearance_map(layout)
    shortest = np.linspace(0, 1, 400)[:, None]
    taut = np.vstack([np.interp(shortest[:, 0], np.linspace(0, 1, len(layout.path)), layout.path[:, i])
                      for i in range(2)]).T
    assert np.median(_sample(dist, layout.grid, path)) > np.median(_sample(dist, layout.grid, taut))
    length = np.linalg.norm(np.diff(path, axis=0), axis=1).sum()
    assert layout.shortest_path_length <= length + 0.05 <= 1.25 * layout.shortest_path_length + 0.05


def _observation():
    return PolicyObservation(np.zeros((4, 8, 8, 3), np.uint8), goal_position=np.array([1.0, 0.0]))


def _expert_at(layout, s, agents):
    expert = ExpertPolicy(layout, pose=lambda: pose, agents=agents)
    i = int(np.searchsorted(expert.cum, s))
    d = expert.path[i + 1] - expert.path[i]
    pose = np.array([*expert.path[i], np.arctan2(d[1], d[0])])
    return expert, pose


def test_plans_follow_the_path_without_agents(layout):
    expert, pose = _expert_at(layout, 2.0, agents=None)
    plan = expert.plan(_observation())
    assert plan.waypoints.shape == (8, 2)
    assert np.all(np.diff(plan.waypoints[:, 0]) > 0)  # ahead of the robot, moving away
    assert np.linalg.norm(plan.waypoints[0]) == pytest.approx(0.25, abs=0.05)


def test_plans_pass_an_agent_with_room_to_spare():
    cfg = ExpertConfig()
    sidewalk = scenarios.generate("urban", 3)  # 2 m along its path there is room to pass
    expert, pose = _expert_at(sidewalk, 2.0, agents=None)
    ahead = expert._path_from(expert._locate(pose[:2]) + 1.0)[0]
    walker = np.array([[*ahead, 0.3]])
    expert.agents = lambda dt: walker
    plan = expert.plan(_observation())
    assert plan.waypoints.shape == (8, 2)
    c, s = np.cos(pose[2]), np.sin(pose[2])
    world = plan.waypoints @ np.array([[c, s], [-s, c]]) + pose[:2]
    gap = np.linalg.norm(world - walker[0, :2], axis=1).min()
    assert gap >= 0.3 + cfg.robot_radius + cfg.agent_margin - 1e-6
    assert sidewalk.grid.is_traversable(world).all()
    # It bends round the walker rather than stepping: neighbouring waypoints stay a spacing apart.
    steps = np.linalg.norm(np.diff(world, axis=0), axis=1)
    assert steps.max() < 0.5


def test_a_blocked_way_holds_the_robot(layout):
    expert, pose = _expert_at(layout, 2.0, agents=None)
    # A wall of agents across the corridor ahead: no side is free.
    ahead = expert._path_from(expert._locate(pose[:2]) + 0.8)[0]
    normal = np.array([-np.sin(pose[2]), np.cos(pose[2])])
    wall = np.array([[*(ahead + k * 0.3 * normal), 0.3] for k in range(-10, 11)])
    expert.agents = lambda dt: wall
    plan = expert.plan(_observation())
    assert plan.waypoints.shape == (1, 2) and np.allclose(plan.waypoints, 0)
    assert expert.yields == 1


def test_walkers_wait_for_the_robot_then_give_way():
    lay = scenarios.generate("indoor", 0)
    world = scene.world(lay)
    driver = scene.AgentDriver(world, lay)
    driver.update(0.0)
    x, y, yaw = driver.pose[0]
    # The robot stands 0.8 m in front of walker 0.
    root = world.root_body
    world.data.xpos[root, :2] = [x + 0.8 * np.cos(yaw), y + 0.8 * np.sin(yaw)]
    driver.update(0.5)
    assert driver.waiting[0] and np.allclose(driver.pose[0, :2], [x, y])
    assert np.allclose(driver.states()[0, 2:], 0.0)
    for t in np.arange(0.6, 3.7, 0.1):
        driver.update(t)
    # After 3 s it turned back: it walks away from the robot.
    assert not driver.waiting[0]
    heading = np.array([np.cos(driver.pose[0, 2]), np.sin(driver.pose[0, 2])])
    assert heading @ np.array([np.cos(yaw), np.sin(yaw)]) < -0.9


def _walker_ahead(lay, offset: float, turn: float):
    """Walker 0 of ``lay`` at its start, the robot 0.8 m ahead of it, ``offset`` to its side,
    turned ``turn`` from the walker's heading; returns the driver after one tick."""
    world = scene.world(lay)
    driver = scene.AgentDriver(world, lay)
    driver.update(0.0)
    x, y, yaw = driver.pose[0]
    root = world.root_body
    world.data.xpos[root, :2] = [x + 0.8 * np.cos(yaw) - offset * np.sin(yaw),
                                 y + 0.8 * np.sin(yaw) + offset * np.cos(yaw)]
    c, s = np.cos(yaw + turn), np.sin(yaw + turn)
    world.data.xmat[root] = [c, -s, 0, s, c, 0, 0, 0, 1]
    driver.update(0.5)
    return driver


def test_a_walker_passes_a_robot_its_body_clears_at_the_robots_heading():
    from scenarios.occupancy import FOOTPRINT_HALF_LENGTH, FOOTPRINT_HALF_WIDTH

    lay = scenarios.generate("indoor", 0)
    body = lay.agents[0].parts[0].size[0]  # the walker's capsule
    assert 0.2 <= body <= 0.25
    # beside its way, facing along it, the hull leaves the walker 2 cm beyond its margin
    offset = body + scene.PEDESTRIAN_STOP_MARGIN + FOOTPRINT_HALF_WIDTH + 0.02
    assert offset < body + scene.PEDESTRIAN_STOP_MARGIN + FOOTPRINT_HALF_LENGTH
    assert not _walker_ahead(lay, offset, 0.0).waiting[0]
    assert not _walker_ahead(lay, -offset, np.pi).waiting[0]  # either side, either way round
    # turned across its way, the longer side (or a corner) reaches into it: the walker waits
    for turn in (np.pi / 2, np.pi / 4):
        assert _walker_ahead(lay, offset, turn).waiting[0]


def test_passing_closer_measures_the_footprint_at_its_heading(layout):
    from scenarios.occupancy import FOOTPRINT_HALF_LENGTH, FOOTPRINT_HALF_WIDTH, TURN_MARGIN

    cfg = ExpertConfig()
    expert = ExpertPolicy(layout, pose=lambda: np.zeros(3), agents=None)
    walker = np.array([[0.0, 0.8, 0.3]])
    beside = np.array([[0.0, 0.0], [0.1, 0.0]])  # heading along x, the walker 0.8 m to its left
    disc = expert._gaps(beside, walker, 0.0)
    np.testing.assert_allclose(disc[0], 0.8 - 0.3 - cfg.robot_radius - cfg.agent_margin)
    expert.close = 1
    hull = expert._gaps(beside, walker, 0.0)
    np.testing.assert_allclose(hull[:, 0], 0.8 - 0.3 - FOOTPRINT_HALF_WIDTH - TURN_MARGIN
                               - cfg.close_margin)
    # facing the walker, the hull's front is what comes near it
    facing = expert._gaps(beside[:1], walker, np.pi / 2)
    np.testing.assert_allclose(facing, 0.8 - 0.3 - FOOTPRINT_HALF_LENGTH - TURN_MARGIN
                               - cfg.close_margin)
    # at 45 degrees a corner: nearer than either side
    corner = expert._gaps(beside[:1], walker, np.pi / 4)
    assert corner[0, 0] < facing[0, 0] < hull[0, 0] < 0.8 - 0.3 - cfg.robot_radius + 0.17


def test_a_held_robot_steps_aside_whatever_stands_beyond_a_wall(layout):
    expert, pose = _expert_at(layout, 2.0, agents=None)
    here = pose[:2]
    expert.progress = expert._locate(here)
    base, normal = expert._frame(np.array([expert.progress]))
    ahead = expert._path_from(expert.progress + 1.2)[0]
    walker = np.array([[*ahead, 0.3]])
    expert.agents = lambda dt: walker
    point = expert._aside(base[0], normal[0], here)
    assert point is not None
    # an agent 6 m off on the side the robot steps to, across walls, changes nothing
    side = np.sign(np.dot(point - here, normal[0]))
    far = np.vstack([walker, [*(here + 6.0 * side * normal[0]), 0.3]])
    expert.agents = lambda dt: far
    np.testing.assert_allclose(expert._aside(base[0], normal[0], here), point)


def test_the_scalar_interpolation_is_numpys():
    """The expert's offset profile interpolates on Python floats; the numbers are np.interp's,
    at and between stations, outside them, and on repeated stations."""
    from sim.privileged.expert import _interp

    rng = np.random.default_rng(0)
    for _ in range(2000):
        xp = np.sort(rng.uniform(0, 5, rng.integers(2, 12)))
        xp[-1] = xp[-2] if rng.random() < 0.3 else xp[-1]
        fp = rng.normal(size=len(xp))
        for x in (float(rng.uniform(-0.5, 5.5)), float(rng.choice(xp))):
            assert _interp(x, xp.tolist(), fp.tolist()) == float(np.interp(x, xp, fp))
