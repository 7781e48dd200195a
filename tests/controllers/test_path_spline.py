import numpy as np
import pytest

from controllers.path import Path


def arc(radius=2.0, n=8, span=np.pi / 2):
    t = np.linspace(0, span, n)
    return np.column_stack([radius * np.sin(t), radius * (1 - np.cos(t))])


def test_circle_arc_length_heading_curvature():
    path = Path.through(arc(), resolution=0.01)
    assert path.length == pytest.approx(np.pi, rel=2e-3)
    inner = (path.s > 0.2) & (path.s < path.length - 0.2)
    assert np.abs(path.curvature[inner] - 0.5).max() < 0.02
    # not-a-knot: the end curvature is extrapolated, not forced to zero
    assert path.curvature[0] == pytest.approx(0.5, abs=0.05)
    x, y, heading, kappa = path.at(path.length / 2)
    assert np.hypot(x, y - 2.0) == pytest.approx(2.0, abs=1e-3)
    assert heading == pytest.approx(np.pi / 4, abs=2e-3)


def test_straight_line_and_extrapolation():
    path = Path.through(np.array([[0.0, 0.0], [1.0, 0.0]]))
    assert path.length == pytest.approx(1.0)
    assert path.at(1.5) == pytest.approx((1.5, 0.0, 0.0, 0.0))
    assert path.at(-0.5) == pytest.approx((-0.5, 0.0, 0.0, 0.0))
    assert np.all(path.curvature == 0)


def test_three_points_make_a_parabola():
    path = Path.through(np.array([[0.0, 0.0], [1.0, 0.5], [2.0, 0.0]]), resolution=0.01)
    assert path.at(path.length / 2)[:2] == pytest.approx((1.0, 0.5), abs=1e-3)
    assert path.curvature.max() < 0  # a right turn all along


def test_lead_in_continues_the_curve_backwards():
    points = arc()[1:]
    plain = Path.through(points, resolution=0.01)
    led = Path.through(points, resolution=0.01, lead_in=0.2)
    assert led.length == pytest.approx(plain.length + 0.2, abs=2e-3)
    assert led.curvature[0] == pytest.approx(0.5, abs=0.05)
    x, y, _, _ = led.at(0.0)
    assert np.hypot(x, y - 2.0) == pytest.approx(2.0, abs=2e-3)


def test_projection_signed_lateral_and_heading_filter():
    path = Path.through(np.array([[0.0, 0.0], [1.0, 0.0], [2.0, 0.0]]))
    s, lateral = path.project((0.7, 0.3))
    assert s == pytest.approx(0.7) and lateral == pytest.approx(0.3)
    s, lateral = path.project((-0.5, -0.1))
    assert s == pytest.approx(-0.5) and lateral == pytest.approx(-0.1)
    # an out-and-back path: the heading picks the leg
    loop = Path.through(np.array([[0, 0], [1, 0], [2, 0], [3, 1], [2, 2], [1, 2], [0, 2]], dtype=float))
    s_out, lateral_out = loop.project((1.0, 1.0), heading=0.0)
    s_back, lateral_back = loop.project((1.0, 1.0), heading=np.pi)
    # (equidistant from both legs; a spline leg is not quite straight, hence the slack)
    assert s_out < 1.5 and lateral_out > 0.8
    assert s_back > loop.length - 1.5 and lateral_back > 0.8  # left of the way back too


@pytest.mark.parametrize("points", [np.zeros((1, 2)), np.zeros((3, 3)), np.array([[0, 0], [0, 0.0]])])
def test_rejects_degenerate_points(points):
    with pytest.raises(ValueError, match="points"):
        Path.through(points)
