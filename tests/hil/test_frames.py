"""The one NED/FRD <-> ENU/FLU pair."""

import math

import numpy as np
import pytest

from hil.frames import enu_flu_to_ned_frd, ned_frd_to_enu_flu, quaternion_yaw, wrap, yaw_quaternion


def test_known_values():
    # Facing north in ENU (yaw pi/2) is facing north in NED (yaw 0); east is x in ENU, y in NED.
    pose, twist = enu_flu_to_ned_frd((3.0, 4.0, math.pi / 2), (1.0, 0.2, 0.5))
    np.testing.assert_allclose(pose, [4.0, 3.0, 0.0], atol=1e-12)
    np.testing.assert_allclose(twist, [1.0, -0.2, -0.5])  # a left turn is a negative FRD yaw rate
    pose, _ = enu_flu_to_ned_frd((0.0, 0.0, 0.0), None)  # facing east
    assert pose[2] == pytest.approx(math.pi / 2)
    pose, _ = ned_frd_to_enu_flu((0.0, 0.0, math.pi), None)  # facing south
    assert wrap(pose[2] + math.pi / 2) == pytest.approx(0.0, abs=1e-12)


def test_the_pair_are_inverses():
    rng = np.random.default_rng(4)
    for _ in range(200):
        pose = np.array([*rng.uniform(-50, 50, 2), rng.uniform(-math.pi, math.pi)])
        twist = rng.uniform(-3, 3, 3)
        p2, t2 = ned_frd_to_enu_flu(*enu_flu_to_ned_frd(pose, twist))
        np.testing.assert_allclose(p2[:2], pose[:2])
        assert wrap(p2[2] - pose[2]) == pytest.approx(0.0, abs=1e-9)
        np.testing.assert_allclose(t2, twist)


def test_shapes_are_checked_and_none_passes_through():
    with pytest.raises(ValueError, match="pose_enu"):
        enu_flu_to_ned_frd((1.0, 2.0), None)
    with pytest.raises(ValueError, match="twist_frd"):
        ned_frd_to_enu_flu(None, (1.0,))
    assert enu_flu_to_ned_frd(None, None) == (None, None)


def test_quaternion_yaw_round_trip():
    for yaw in np.linspace(-3.1, 3.1, 13):
        assert quaternion_yaw(yaw_quaternion(yaw)) == pytest.approx(yaw)
