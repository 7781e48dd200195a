"""Measure the Jackal's effective track multiplier in MuJoCo.

An in-place turn is commanded through the kinematics with a trial multiplier; the achieved yaw
rate (after 1 s of spin-up, averaged over 3 s) corrects the multiplier until they agree. Run
`python -m sim.calibrate` to reproduce the figure in robots/jackal/README.md.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from controllers.skid_steer import JACKAL, SkidSteer
from sim.base import SimBase, SimConfig
from sim.camera import CameraConfig
from sim.world import compose, flat_arena

# Rendering is irrelevant here: a long camera period keeps it out of the measurement.
_NO_CAMERA = CameraConfig(rate_hz=1e-3)


def measure_twist(v: float, omega: float, drive: SkidSteer = JACKAL, settle: float = 1.0,
                  window: float = 3.0) -> dict[str, float]:
    """Command (v, omega) on a flat floor; return the achieved mean and spread at 50 Hz."""
    base = SimBase(compose(flat_arena()), SimConfig(camera=_NO_CAMERA, drive=drive))
    base.command(v, omega)
    base.advance(settle)
    start = base.observe()
    yaws, speeds = [start.pose[2]], []
    for _ in range(int(round(window / base.control_period))):
        base.step()
        obs = base.observe()
        yaws.append(obs.pose[2])
        speeds.append(obs.velocity[0])
    base.close()
    rates = np.diff(np.unwrap(yaws)) / base.control_period
    travel = obs.pose[:2] - start.pose[:2]
    heading = np.array([np.cos(start.pose[2]), np.sin(start.pose[2])])
    lateral = float(heading[0] * travel[1] - heading[1] * travel[0])
    return {"yaw_rate": float(rates.mean()), "yaw_rate_std": float(rates.std()),
            "speed": float(np.mean(speeds)), "forward": float(travel @ heading),
            "lateral": lateral, "drift": float(np.hypot(*travel))}


def calibrate_track_multiplier(omega: float = 1.0, start: float = JACKAL.track_multiplier,
                               iterations: int = 4) -> float:
    """Fixed-point iteration: multiplier *= commanded / achieved yaw rate."""
    multiplier = start
    for _ in range(iterations):
        drive = dataclasses.replace(JACKAL, track_multiplier=multiplier)
        achieved = measure_twist(0.0, omega, drive)["yaw_rate"]
        multiplier *= omega / achieved
    return multiplier


if __name__ == "__main__":
    m = calibrate_track_multiplier()
    print(f"effective track multiplier: {m:.3f} (shipped: {JACKAL.track_multiplier})")
    for w in (0.25, 0.5, 1.0, 2.0, 3.0):
        r = measure_twist(0.0, w)
        print(f"commanded {w:4.2f} rad/s -> achieved {r['yaw_rate']:.3f} rad/s "
              f"(std {r['yaw_rate_std']:.3f}, centre drift {r['drift']:.3f} m)")
