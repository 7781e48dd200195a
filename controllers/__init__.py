"""Skid-steer kinematics and trajectory tracking for the Jackal (numpy and ruckig only)."""

from controllers.limits import JACKAL_LIMITS, MotionLimits, braking_distance
from controllers.path import Path
from controllers.reference import ArcLengthReference, ReferencePoint, SpeedPolicy
from controllers.skid_steer import JACKAL, SkidSteer
from controllers.smoothing import VelocitySmoother
from controllers.tracker import Mode, Tracker, TrackerConfig
from controllers.tracking import GoalApproach, TrackingGains, kanayama, tracking_error

__all__ = ["JACKAL", "JACKAL_LIMITS", "ArcLengthReference", "GoalApproach", "Mode", "MotionLimits",
           "Path", "ReferencePoint", "SkidSteer", "SpeedPolicy", "Tracker", "TrackerConfig",
           "TrackingGains", "VelocitySmoother", "braking_distance", "kanayama", "tracking_error"]
