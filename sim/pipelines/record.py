"""A rerun recording of one closed-loop episode: the camera, the field, the prior candidates
(gray), the refined plan (yellow), the ground-truth path (green), the executed path, the robot
pose and the metrics over time."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from controllers.plan import to_world
from stepnav import atomic


class EpisodeRecorder:
    def __init__(self, path: Path | str, episode):
        import rerun as rr

        self.rr, self.episode = rr, episode
        self._atomic = atomic.atomic_path(Path(path))
        self._tmp = self._atomic.__enter__()
        self.rec = rr.RecordingStream("stepnav_episode")
        self.rec.save(self._tmp)
        layout = episode.layout
        gt = np.asarray(layout.path, float)
        self.rec.log("world/ground_truth_path", rr.LineStrips3D([np.c_[gt, np.zeros(len(gt))]],
                                                                colors=[[0, 200, 0]]), static=True)
        occ = layout.grid.occupied
        self.rec.log("map/occupancy", rr.Image((255 * (1 - occ[::-1])).astype(np.uint8)), static=True)
        self._plans_seen = 0
        self._path: list[np.ndarray] = []

    def tick(self, obs, trace) -> None:
        rr, rec = self.rr, self.rec
        rec.set_time("sim_time", duration=obs.stamp)
        self._path.append(np.asarray(obs.pose[:2], float))
        rec.log("world/robot", rr.Transform3D(
            translation=[obs.pose[0], obs.pose[1], 0.0],
            rotation=rr.RotationAxisAngle(axis=[0, 0, 1], radians=float(obs.pose[2]))))
        rec.log("robot/v", rr.Scalars(float(obs.velocity[0])))
        rec.log("robot/omega", rr.Scalars(float(obs.velocity[1])))
        if len(self._path) % 10 == 1:
            p = np.array(self._path)
            rec.log("world/executed_path", rr.LineStrips3D([np.c_[p, np.zeros(len(p))]],
                                                           colors=[[80, 160, 255]]))
        if len(trace.plans) > self._plans_seen:
            self._plans_seen = len(trace.plans)
            _, pose, plan = trace.plans[-1]
            rec.log("robot/camera", rr.Image(obs.image))
            if plan.field.size:
                rec.log("robot/field", rr.Image((255 * np.clip(plan.field, 0, 1)).astype(np.uint8)))
            priors = [to_world(np.asarray(c, float), pose) for c in plan.priors]
            if priors:
                rec.log("world/prior_candidates", rr.LineStrips3D(
                    [np.c_[c, np.full(len(c), 0.02)] for c in priors], colors=[[150, 150, 150]]))
            wp = to_world(np.asarray(plan.waypoints, float), pose)
            rec.log("world/plan", rr.LineStrips3D([np.c_[wp, np.full(len(wp), 0.04)]],
                                                  colors=[[255, 220, 0]]))
            if plan.timings.get("total_ms") is not None:
                rec.log("metrics/plan_ms", rr.Scalars(float(plan.timings["total_ms"])))
        goal = self.episode.layout.goal.as_tuple()
        rec.log("metrics/distance_to_goal",
                rr.Scalars(float(np.hypot(goal[0] - obs.pose[0], goal[1] - obs.pose[1]))))

    def close(self, metrics: dict) -> None:
        for name, value in metrics.items():
            if value is not None and np.isfinite(value):
                self.rec.log(f"metrics/final/{name}", self.rr.Scalars(float(value)))
        self.rec.flush()
        self.rec.disconnect()
        self._atomic.__exit__(None, None, None)
