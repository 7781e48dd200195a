import numpy as np
import pytest

from controllers.tracking import GoalApproach, TrackingGains, kanayama, tracking_error, wrap

GAINS = TrackingGains()


def test_zero_error_gives_the_feedforward():
    e = tracking_error(np.array([1.0, 2.0, 0.5]), 1.0, 2.0, 0.5)
    assert (e.x, e.y, e.heading) == pytest.approx((0.0, 0.0, 0.0))
    assert kanayama(e, 0.8, 0.3, GAINS) == pytest.approx((0.8, 0.3))


def test_error_is_in_the_robot_frame():
    e = tracking_error(np.array([0.0, 0.0, np.pi / 2]), 0.0, 1.0, np.pi / 2 + 0.1)
    assert (e.x, e.y, e.heading) == pytest.approx((1.0, 0.0, 0.1))


def test_corrections_point_the_right_way():
    # reference to the left: turn left; ahead: speed up (bounded); behind: slow down
    left = tracking_error(np.zeros(3), 0.0, 0.1, 0.0)
    assert kanayama(left, 1.0, 0.0, GAINS)[1] == pytest.approx(GAINS.k_y * 0.1)
    ahead = tracking_error(np.zeros(3), 1.0, 0.0, 0.0)
    assert kanayama(ahead, 1.0, 0.0, GAINS)[0] == pytest.approx(1.0 + GAINS.max_correction)
    behind = tracking_error(np.zeros(3), -0.1, 0.0, 0.0)
    assert kanayama(behind, 1.0, 0.0, GAINS)[0] == pytest.approx(1.0 - GAINS.k_x * 0.1)
    # at rest the heading is still corrected, at the floor speed
    turned = tracking_error(np.zeros(3), 0.0, 0.0, 0.2)
    assert kanayama(turned, 0.0, 0.0, GAINS)[1] == pytest.approx(
        GAINS.min_gain_speed * GAINS.k_theta * np.sin(0.2))


def test_lateral_offset_decays_like_the_linear_design():
    # unicycle at 1 m/s on a straight reference, 0.2 m off to the right
    pose, dt = np.array([0.0, -0.2, 0.0]), 0.01
    ys = []
    for k in range(400):
        e = tracking_error(pose, k * dt * 1.0, 0.0, 0.0)
        v, w = kanayama(e, 1.0, 0.0, GAINS)
        pose = pose + dt * np.array([v * np.cos(pose[2]), v * np.sin(pose[2]), w])
        ys.append(pose[1])
    ys = np.array(ys)
    assert abs(ys[-1]) < 0.002  # settled after 4 m of travel
    assert ys.max() < 0.05 * 0.2  # approached from the right, overshooting by under 5 %


@pytest.mark.parametrize("goal", [(0.5, 0.0), (0.3, 0.3), (-0.4, 0.1), (0.0, -0.5)])
def test_goal_approach_converges(goal):
    law = GoalApproach(GAINS, tolerance=0.02, near=0.06)
    pose, dt = np.zeros(3), 0.01
    for _ in range(3000):
        v, w = law(pose, np.asarray(goal))
        if law.arrived:
            break
        pose = pose + dt * np.array([v * np.cos(pose[2]), v * np.sin(pose[2]), w])
    assert law.arrived
    assert np.linalg.norm(pose[:2] - goal) < 0.03
    assert law.forward == (goal[0] >= 0 or abs(goal[1]) > abs(goal[0]) * 2)


def test_approach_caps_yaw_rate_and_keeps_curvature():
    law = GoalApproach(GAINS, tolerance=0.02, near=0.06)
    v, w = law(np.zeros(3), np.array([1.0, 1.0]))
    assert abs(w) == pytest.approx(GAINS.approach_yaw_rate)
    uncapped_v = GAINS.k_rho * np.sqrt(2) * np.cos(np.pi / 4)
    assert v / w == pytest.approx(uncapped_v / (GAINS.k_alpha * np.pi / 4))


def test_gain_validation():
    with pytest.raises(ValueError, match="k_alpha"):
        TrackingGains(k_rho=3.0, k_alpha=2.0)
    with pytest.raises(ValueError, match="k_y"):
        TrackingGains(k_y=-1.0)


def test_wrap():
    assert wrap(3 * np.pi) == pytest.approx(-np.pi)
    assert wrap(-0.5) == pytest.approx(-0.5)
