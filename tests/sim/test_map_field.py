"""The privileged map field: the training label read off the map, with the agents, per frame."""

import numpy as np
import pytest

import scenarios
from controllers.frames import to_world
from scenarios.occupancy import ROBOT_RADIUS
from sim.pipelines.collect import field_labels
from sim.privileged.map_field import MapFieldBase, connected_free
from stepnav.planning.field_grid import FieldGrid
from stepnav.planning.geometry import to_robot_frame
from stepnav.planning.prior import label_field

GRID = FieldGrid()


@pytest.fixture(scope="module")
def layout():
    return scenarios.generate("indoor", 8)


def test_without_agents_it_is_the_training_label(layout):
    pose = np.array(layout.start.as_tuple())
    labels, occupancy = field_labels(layout, pose[None])
    free = connected_free(layout, pose, GRID)
    assert np.array_equal(free, labels[0, 0].astype(bool))
    assert free[tuple(GRID.robot_cell())] and not (free & occupancy[0].astype(bool)).any()


def test_an_agent_takes_its_disc_grown_by_the_robot_radius_out(layout):
    pose = np.array(layout.start.as_tuple())
    static = connected_free(layout, pose, GRID)
    # an agent of radius 0.25 m at the farthest free cell ahead-ish of the robot
    centres = GRID.centres()
    ahead = np.flatnonzero((static & (np.linalg.norm(centres, axis=-1) > 1.5)).ravel())
    spot = centres.reshape(-1, 2)[ahead[0]]
    x, y = to_world(spot, pose)
    free = connected_free(layout, pose, GRID, np.array([[x, y, 0.25]]))
    gap = np.linalg.norm(centres - spot, axis=-1)
    assert not free[gap < 0.25 + ROBOT_RADIUS].any()
    assert free[tuple(GRID.robot_cell())]
    inside = static & (gap < 0.25 + ROBOT_RADIUS)
    assert inside.sum() > 5 and not (free & ~static).any()  # it only takes cells away
    # beyond the disc a cell stays free unless the disc cuts it off from the robot
    from scipy import ndimage

    comp, _ = ndimage.label(static & (gap >= 0.25 + ROBOT_RADIUS), structure=np.ones((3, 3)))
    assert np.array_equal(free, comp == comp[tuple(GRID.robot_cell())])


def test_a_robot_inside_the_margin_gets_the_nearest_free_component(layout):
    """An agent at the robot leaves the robot's own cell unfree: the field is then the
    component of the nearest free cell, not empty."""
    from scipy import ndimage

    pose = np.array(layout.start.as_tuple())
    x, y = pose[:2]
    free = connected_free(layout, pose, GRID, np.array([[x + 0.1, y, 0.1]]))
    centres = GRID.centres()
    robot = tuple(GRID.robot_cell())
    gap = np.linalg.norm(centres - to_robot_frame(pose, np.array([x + 0.1, y])), axis=-1)
    assert not free[robot] and free.sum() > 100
    assert not free[gap < 0.1 + ROBOT_RADIUS].any()
    comp, count = ndimage.label(free, structure=np.ones((3, 3)))
    assert count == 1  # one component, and the one nearest the robot
    rest = connected_free(layout, pose, GRID) & (gap >= 0.1 + ROBOT_RADIUS)
    cells = np.argwhere(rest)
    nearest = tuple(cells[np.argmin(np.linalg.norm(cells - np.array(robot), axis=1))])
    assert free[nearest]


def test_the_base_gives_one_field_per_camera_frame():
    from sim.episode import build

    episode = build("indoor", 8, "basic", goal_images=False)
    try:
        base = MapFieldBase(episode.base, episode.layout, episode.agents, GRID)
        first = base.observe()
        field = first.extras["field"]
        assert field.shape == GRID.shape and field.dtype == np.float32
        assert 0.0 <= field.min() and field.max() <= 1.0
        free = connected_free(episode.layout, first.pose, GRID, episode.agents.circles())
        assert np.array_equal(field, label_field(free))
        base.command(0.5, 0.0)
        base.advance(0.02)  # within the same camera frame: the same field
        assert base.observe().extras["field"] is field
        while base.observe().image_stamp == first.image_stamp:
            base.advance(0.02)
        later = base.observe()
        assert later.extras["field"] is not field and later.pose[0] != first.pose[0]
        static = MapFieldBase(episode.base, episode.layout, None, GRID).observe()
        assert np.array_equal(static.extras["field"],
                              label_field(connected_free(episode.layout, later.pose, GRID)))
    finally:
        episode.close()
