"""Median microseconds per tracker control step and per ruckig calculation.

    python -m bench.tracker [--steps N] [--repeats R]

The tracker drives an ideal unicycle (no simulator) along an S-curve at 1 m/s with a new
8-waypoint plan every 0.25 s, the load it has on the robot. Reported: the median of
``Tracker.update`` (one reference step, tracking law and smoothing: two ruckig calculations),
of ``Tracker.set_plan`` (spline fit and projection), and of each ruckig calculation as the
tracker makes it (1-DoF position interface of the arc-length reference, 2-DoF velocity
interface of the smoother), timed in separate runs so that the timing wrapper does not
inflate the control-step figure.
"""

from __future__ import annotations

import argparse
import platform
import time

import numpy as np
import ruckig

from controllers.tracker import Mode, Tracker

DT = 0.02


def route() -> tuple[np.ndarray, np.ndarray]:
    x = np.linspace(0.0, 24.0, 12001)
    xy = np.column_stack([x, np.sin(2 * np.pi * x / 8.0)])
    return xy, np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(xy, axis=0), axis=1))])


def timed(otg_calculate, samples: dict):
    """Wrap ruckig.Ruckig.calculate to time each call, keyed by degrees of freedom."""
    def wrapped(self, inp, traj):
        t0 = time.perf_counter_ns()
        try:
            return otg_calculate(self, inp, traj)
        finally:
            samples.setdefault(inp.degrees_of_freedom, []).append((time.perf_counter_ns() - t0) / 1e3)
    return wrapped


def run(steps: int) -> tuple[list, list]:
    xy, s = route()
    tracker = Tracker()
    pose, velocity = np.array([0.0, 0.0, np.arctan2(2 * np.pi / 8, 1.0)]), np.zeros(2)
    update_us, plan_us, next_plan = [], [], 0.0
    for k in range(steps):
        t = k * DT
        if t >= next_plan - 1e-9:
            next_plan += 0.25
            i = int(np.argmin(np.linalg.norm(xy - pose[:2], axis=1)))
            ss = np.minimum(s[i] + 0.25 * np.arange(1, 9), s[-1])
            pts = np.column_stack([np.interp(ss, s, xy[:, 0]), np.interp(ss, s, xy[:, 1])])
            c, sn = np.cos(pose[2]), np.sin(pose[2])
            local = (pts - pose[:2]) @ np.array([[c, -sn], [sn, c]])
            t0 = time.perf_counter_ns()
            tracker.set_plan(local, pose, t, bool(ss[-1] >= s[-1]))
            plan_us.append((time.perf_counter_ns() - t0) / 1e3)
        t0 = time.perf_counter_ns()
        v, w = tracker.update(pose, velocity, t)
        update_us.append((time.perf_counter_ns() - t0) / 1e3)
        pose = pose + DT * np.array([v * np.cos(pose[2]), v * np.sin(pose[2]), w])
        velocity = np.array([v, w])
        if tracker.mode is Mode.ARRIVED:
            break
    return update_us, plan_us


def main() -> None:
    parser = argparse.ArgumentParser(prog="python -m bench.tracker",
                                     description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=1500, help="control steps per run (50 Hz)")
    parser.add_argument("--repeats", type=int, default=5, help="runs; the median is over all")
    args = parser.parse_args()
    if args.steps < 1 or args.repeats < 1:
        parser.error("--steps and --repeats must be positive")

    updates, plans, calculations = [], [], {}
    original = ruckig.Ruckig.calculate
    for _ in range(args.repeats):
        u, p = run(args.steps)  # untimed ruckig: the control step is measured as it runs
        updates += u
        plans += p
    ruckig.Ruckig.calculate = timed(original, calculations)
    try:
        for _ in range(args.repeats):
            run(args.steps)
    finally:
        ruckig.Ruckig.calculate = original
    ref_us, smooth_us = np.median(calculations[1]), np.median(calculations[2])
    print(f"machine: {platform.processor() or platform.machine()}, Python {platform.python_version()}, "
          f"ruckig {ruckig.__version__}")
    print(f"control step (Tracker.update), median:      {np.median(updates):8.1f} us  "
          f"({len(updates)} steps)")
    print(f"plan (Tracker.set_plan), median:            {np.median(plans):8.1f} us  "
          f"({len(plans)} plans)")
    print(f"ruckig calculation, reference (1-DoF pos):  {ref_us:8.2f} us  "
          f"({len(calculations[1])} calls, Python call included)")
    print(f"ruckig calculation, smoother (2-DoF vel):   {smooth_us:8.2f} us  "
          f"({len(calculations[2])} calls, Python call included)")


if __name__ == "__main__":
    main()
