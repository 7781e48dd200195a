"""The world <-> robot frame pair."""

import numpy as np

from controllers.frames import to_robot_frame, to_world


def test_round_trip_and_a_known_case():
    rng = np.random.default_rng(0)
    pose = np.array([2.0, -1.0, 0.7])
    points = rng.normal(size=(5, 2))
    np.testing.assert_allclose(to_robot_frame(pose, to_world(points, pose)), points, atol=1e-12)
    # Facing north from (2, 3): 1 m ahead is (2, 4), 1 m to the left is (1, 3).
    np.testing.assert_allclose(to_world([[1.0, 0.0], [0.0, 1.0]], [2.0, 3.0, np.pi / 2]),
                               [[2.0, 4.0], [1.0, 3.0]], atol=1e-12)
