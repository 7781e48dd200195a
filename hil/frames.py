"""The one place where MAVLink's NED/FRD meets the stack's ENU/FLU.

World frames: ENU is (x east, y north, z up), NED is (x north, y east, z down); yaw in ENU is
measured from east towards north, in NED from north towards east, so yaw_ned = pi/2 - yaw_enu.
Body frames: FLU is (forward, left, up), FRD is (forward, right, down), so the lateral speed and
the yaw rate change sign. The planar state is a pose (x, y, yaw) and a twist (forward, lateral,
yaw rate); either may be None when only the other is needed.
"""

from __future__ import annotations

import math

import numpy as np

Planar = tuple[np.ndarray | None, np.ndarray | None]


def wrap(angle: float) -> float:
    """An angle in radians wrapped to [-pi, pi)."""
    return float((angle + math.pi) % (2.0 * math.pi) - math.pi)


def _vec3(name: str, value) -> np.ndarray:
    a = np.asarray(value, dtype=float)
    if a.shape != (3,):
        raise ValueError(f"{name} must have 3 elements, got shape {a.shape}")
    return a


def ned_frd_to_enu_flu(pose_ned=None, twist_frd=None) -> Planar:
    """(north, east, yaw_ned), (forward, right, yaw_rate_frd) -> (x, y, yaw), (forward, left, omega)."""
    pose = twist = None
    if pose_ned is not None:
        n, e, yaw = _vec3("pose_ned", pose_ned)
        pose = np.array([e, n, wrap(math.pi / 2 - yaw)])
    if twist_frd is not None:
        f, r, rate = _vec3("twist_frd", twist_frd)
        twist = np.array([f, -r, -rate])
    return pose, twist


def enu_flu_to_ned_frd(pose_enu=None, twist_flu=None) -> Planar:
    """(x, y, yaw), (forward, left, omega) -> (north, east, yaw_ned), (forward, right, yaw_rate_frd)."""
    pose = twist = None
    if pose_enu is not None:
        x, y, yaw = _vec3("pose_enu", pose_enu)
        pose = np.array([y, x, wrap(math.pi / 2 - yaw)])
    if twist_flu is not None:
        f, left, omega = _vec3("twist_flu", twist_flu)
        twist = np.array([f, -left, -omega])
    return pose, twist


def yaw_quaternion(yaw: float) -> list[float]:
    """The (w, x, y, z) quaternion of a rotation by ``yaw`` about the frame's z axis."""
    return [math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2)]


def quaternion_yaw(q) -> float:
    """Yaw about z of a (w, x, y, z) quaternion, the ZYX convention MAVLink uses."""
    w, x, y, z = (float(c) for c in q)
    return math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))


EARTH_RADIUS = 6378137.0  # m, WGS-84 equatorial: within a few hundred metres of the origin the
# flat-earth offset below is good to millimetres


def enu_to_geodetic(origin, x: float, y: float) -> tuple[float, float]:
    """(latitude, longitude) in degrees of the point ``x`` m east and ``y`` m north of
    ``origin`` (latitude, longitude in degrees, altitude), on the tangent plane there."""
    lat0, lon0 = float(origin[0]), float(origin[1])
    lat = lat0 + math.degrees(y / EARTH_RADIUS)
    lon = lon0 + math.degrees(x / (EARTH_RADIUS * math.cos(math.radians(lat0))))
    return lat, lon
