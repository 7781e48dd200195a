"""Rasterisation, inflation, ray distances and shortest paths on hand-made maps."""

import numpy as np
import pytest

from scenarios.layout import Primitive
from scenarios.occupancy import BAND_TOP, ROBOT_RADIUS, Planner, rasterize
from scenarios.shapes import box, cylinder

BOUNDS = (0.0, 0.0, 10.0, 6.0)


def test_snapped_box_rasterises_exactly_and_inflates_by_the_robot_radius():
    g = rasterize([box("b", 2.0, 4.0, 1.0, 2.5, 0.0, 1.0, "m")], BOUNDS)
    assert g.shape == (120, 200)
    assert g.occupied.sum() == round(2.0 * 1.5 / 0.05 ** 2)
    # Cell centres beside the +x face: blocked up to the radius, traversable beyond.
    y = 1.775
    inside = [x for x in np.arange(4.025, 5.0, 0.05) if not g.is_traversable((x, y))]
    assert max(inside) == pytest.approx(4.325)  # 0.325 < 0.37 < 0.375
    assert g.is_traversable((4.0 + ROBOT_RADIUS + 0.02, y))
    # Corners inflate round (Minkowski sum), not square.
    assert g.is_traversable((4.275, 2.775))  # 0.389 m from the corner, inside the square
    assert not g.is_traversable((4.225, 2.725))  # 0.318 m


def test_cylinder_rotated_box_and_height_band():
    g = rasterize([cylinder("c", 5.0, 3.0, 0.5, 0.0, 1.0, "m"),
                   Primitive("r", "box", (2.0, 3.0, 0.5), (1.0, 0.1, 0.5), "m", yaw=np.pi / 4),
                   box("top", 7.0, 9.0, 1.0, 3.0, BAND_TOP + 0.3, BAND_TOP + 0.35, "m"),
                   box("visual", 7.0, 9.0, 4.0, 5.0, 0.0, 0.01, "m", collides=False)], BOUNDS)
    left = g.occupied[:, :int(3.5 / 0.05)].sum() * 0.05 ** 2
    right = g.occupied[:, int(3.5 / 0.05):].sum() * 0.05 ** 2
    assert right == pytest.approx(np.pi * 0.25, rel=0.02)
    assert left == pytest.approx(0.4, rel=0.15)  # a 45 degree strip aliases with the lattice
    assert g.is_occupied((2.0 + 0.6, 3.0 + 0.6)) and not g.is_occupied((2.6, 3.0))
    assert not g.is_occupied((8.0, 2.0)) and g.is_traversable((8.0, 2.0))  # under a table top
    assert g.is_traversable((8.0, 4.5))  # visual plates do not block


def test_ray_distance_is_exact_for_snapped_faces():
    g = rasterize([box("b", 6.0, 7.0, 0.0, 6.0, 0.0, 1.0, "m")], BOUNDS)
    o = np.array([[1.025, 3.025]] * 4)
    ang = np.array([0.0, 0.5, -0.4, np.pi])
    d = g.ray_distances(o, ang, max_range=20.0)
    expect = (6.0 - 1.025) / np.cos(ang[:3])
    assert d[:3] == pytest.approx(expect, abs=1e-9)
    assert np.isinf(d[3])  # leaves the grid without a hit


def test_straight_path_in_open_space_is_euclidean():
    g = rasterize([], BOUNDS)
    search = Planner(g).search((1.025, 1.025))
    length, path = search.path_to((8.975, 5.025))
    assert length == pytest.approx(np.hypot(7.95, 4.0), abs=1e-9)
    assert len(path) == 2


def test_path_around_a_wall_is_close_to_the_geodesic():
    wall = box("w", 4.0, 4.2, 0.0, 4.5, 0.0, 2.0, "m")
    g = rasterize([wall], BOUNDS)
    length, path = Planner(g).search((2.025, 2.025)).path_to((6.025, 2.025))
    # The geodesic wraps the inflated corners (discs of radius r around the wall's top
    # corners A and B): tangent, arc, top edge, arc, tangent.
    r = ROBOT_RADIUS
    a, b = np.array([2.025, 2.025]), np.array([6.025, 2.025])

    def wrap(p, c, side):
        d = np.linalg.norm(p - c)
        phi = np.arctan2(*(p - c)[::-1]) + side * np.arccos(r / d)
        return np.sqrt(d * d - r * r) + r * abs(np.angle(np.exp(1j * (phi - np.pi / 2))))

    geodesic = wrap(a, np.array([4.0, 4.5]), -1) + 0.2 + wrap(b, np.array([4.2, 4.5]), 1)
    assert geodesic == pytest.approx(7.16, abs=0.01)
    # Cell-centre clearance and line-of-sight shortening on grid vertices: an upper bound
    # within a few per cent.
    assert geodesic < length < geodesic * 1.04
    planner = Planner(g)
    assert all(planner.visible(a, b) for a, b in zip(path[:-1], path[1:]))


def test_unreachable_goal_and_blocked_start_raise():
    g = rasterize([box("w", 4.0, 4.2, 0.0, 6.0, 0.0, 2.0, "m")], BOUNDS)
    search = Planner(g).search((2.025, 2.025))
    with pytest.raises(ValueError, match="not reachable"):
        search.path_to((6.025, 2.025))
    with pytest.raises(ValueError, match="start"):
        Planner(g).search((4.1, 2.0))


def test_walkable_restricts_traversability():
    g = rasterize([], BOUNDS, walkable=[(0.0, 0.0, 3.0, 6.0)])
    assert g.is_traversable((1.0, 1.0)) and not g.is_traversable((5.0, 1.0))
    assert not g.occupied.any()
