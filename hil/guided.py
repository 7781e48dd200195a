"""What a SET_POSITION_TARGET_LOCAL_NED asks of a rover in GUIDED, read as ArduPilot Rover reads
it, and the simulated vehicle's law that does it.

The type mask says which fields count (a set bit ignores one). ArduPilot Rover in GUIDED takes:

- a position (velocity and acceleration ignored): drive there and stop within WP_RADIUS.
  MAVProxy's ``position`` sends mask 3576 in MAV_FRAME_BODY_NED, an offset from the vehicle;
- a velocity with a yaw rate (position, acceleration and yaw ignored): a forward speed and a
  turn rate. ``stepnav hil run`` sends this (mask 1479, body frame);
- a velocity with a heading (yaw rate ignored), or a velocity alone: drive at the velocity's
  speed, turning to the heading or to the velocity's own direction. MAVProxy's ``velocity``
  sends mask 4039 (bit 512, FORCE_SET, is meaningless to a rover and ignored), body frame.

Anything else (an acceleration, a yaw with a yaw rate) is unsupported and ignored, as ArduPilot
ignores it. Frames: LOCAL_NED (absolute), LOCAL_OFFSET_NED (an offset in NED axes), BODY_NED
and BODY_OFFSET_NED (an offset, and a velocity, in the vehicle's forward-right axes). Poses here
are ENU/FLU; NED/FRD meet them through ``hil.frames``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from hil.frames import ned_frd_to_enu_flu, wrap

X, Y, Z, VX, VY, VZ, AX, AY, AZ = (1 << i for i in range(9))
YAW, YAW_RATE = 1024, 2048
POSITION, VELOCITY, ACCELERATION = X | Y, VX | VY, AX | AY | AZ
LOCAL_NED, LOCAL_OFFSET_NED, BODY_NED, BODY_OFFSET_NED = 1, 7, 8, 9
FRAMES = (LOCAL_NED, LOCAL_OFFSET_NED, BODY_NED, BODY_OFFSET_NED)

HEADING_GAIN = 2.0  # 1/s: turn rate per radian of heading error, before the turn-rate limit
APPROACH_GAIN = 1.0  # 1/s: speed per metre left to a position target, before the cruise speed


@dataclass(frozen=True)
class Target:
    """``twist``: (v, omega) held; ``course``: ``speed`` along ``heading`` (ENU, rad);
    ``position``: to (x, y) ENU and stop there."""

    kind: str
    v: float = 0.0
    omega: float = 0.0
    heading: float = 0.0
    speed: float = 0.0
    x: float = 0.0
    y: float = 0.0


def _ignored(mask: int, bits: int) -> bool:
    return mask & bits == bits


def target_of(frame: int, mask: int, position, velocity, yaw: float, yaw_rate: float,
              pose) -> Target | None:
    """The target of one setpoint for a vehicle at ``pose`` (ENU x, y, yaw); None when
    ArduPilot Rover would not act on it. ``position`` and ``velocity`` are the message's (x, y)
    and (vx, vy), ``yaw`` and ``yaw_rate`` its NED/FRD ones."""
    if frame not in FRAMES or not _ignored(mask, ACCELERATION):
        return None
    body = frame in (BODY_NED, BODY_OFFSET_NED)
    x, y, heading = (float(v) for v in pose)

    def to_world(fx: float, fy: float) -> tuple[float, float]:
        """An (x, y) of the message's axes as ENU: body FRD rotated by the heading, or NED."""
        if body:
            (_, twist) = ned_frd_to_enu_flu(twist_frd=(fx, fy, 0.0))
            c, s = math.cos(heading), math.sin(heading)
            return c * twist[0] - s * twist[1], s * twist[0] + c * twist[1]
        return fy, fx  # NED (north, east) -> ENU (east, north)

    uses_position, uses_velocity = not _ignored(mask, POSITION), not _ignored(mask, VELOCITY)
    if uses_position and not uses_velocity:
        dx, dy = to_world(*position)
        if frame == LOCAL_NED:
            return Target("position", x=dx, y=dy)
        return Target("position", x=x + dx, y=y + dy)
    if uses_position or not uses_velocity:
        return None
    wx, wy = to_world(*velocity)
    forward = wx * math.cos(heading) + wy * math.sin(heading)
    uses_yaw, uses_rate = not _ignored(mask, YAW), not _ignored(mask, YAW_RATE)
    if uses_rate and not uses_yaw:
        return Target("twist", v=forward, omega=-float(yaw_rate))  # FRD rate -> FLU
    if uses_yaw and not uses_rate:
        (pose_enu, _) = ned_frd_to_enu_flu(pose_ned=(0.0, 0.0, float(yaw)))
        return Target("course", heading=float(pose_enu[2]), speed=math.copysign(
            math.hypot(wx, wy), forward if forward else 1.0))
    if not uses_yaw and not uses_rate:
        return Target("course", heading=math.atan2(wy, wx), speed=math.hypot(wx, wy))
    return None


def command(target: Target, pose, cruise_speed: float, radius: float) -> tuple[float, float]:
    """(v, omega) that does ``target`` from ``pose`` this tick, before the vehicle's limits."""
    if target.kind == "twist":
        return target.v, target.omega
    x, y, yaw = (float(v) for v in pose)
    if target.kind == "course":
        aim, speed = target.heading, target.speed
        if speed < 0:  # backing along the heading: the tail faces it
            aim = target.heading + math.pi
    else:
        rho = math.hypot(target.x - x, target.y - y)
        if rho <= radius:
            return 0.0, 0.0
        aim, speed = math.atan2(target.y - y, target.x - x), min(cruise_speed, APPROACH_GAIN * rho)
    error = wrap(aim - yaw)
    # pivot first: no speed while facing more than 90 degrees away
    return speed * max(math.cos(error), 0.0), HEADING_GAIN * error
