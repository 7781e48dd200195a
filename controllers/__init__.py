"""Skid-steer kinematics and trajectory tracking for the Jackal (numpy and ruckig only)."""

from controllers.skid_steer import JACKAL, SkidSteer

__all__ = ["JACKAL", "SkidSteer"]
