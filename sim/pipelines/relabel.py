"""Success-field labels of collected trajectories, computed again with today's definition.

Channel 0 of a sidecar's ``field_labels`` is derived from the map (``sim.pipelines.collect.field_labels``,
``sim.privileged.map_field.connected_free``), so when its definition changes the frames, poses and expert
plans need no new drive. The scene comes back from its seed. The agents are replayed: their
tracks are a function of their clocks, and a clock only stops while the robot is in the agent's
way, which the replay decides from the recorded poses, interpolated between frames at the
agents' tick rate. The replayed discs are therefore the drive's to within those waits (the test
holds a fresh drive's labels against its relabelling). Channel 1 and every other array are kept
as they are; ``label_version`` marks a relabelled sidecar, so a rerun skips it.
"""

from __future__ import annotations

import io
import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from stepnav import atomic

LOG = "relabel_log.jsonl"


@dataclass(frozen=True)
class RelabelJob:
    folder: str
    frame_period: float  # s between consecutive frames of the trajectory


def agent_discs(layout, poses: np.ndarray, frame_period: float) -> list[np.ndarray]:
    """Each frame's agent discs ((M, 3) world x, y, radius) in scene ``layout``, the robot at
    ``poses`` (N, 3), frame ``i`` taken at ``i * frame_period`` s."""
    from sim import scene

    world = scene.world(layout)
    agents = scene.AgentDriver(world, layout)
    robot = world.root_body
    stamps = np.arange(len(poses)) * frame_period
    out, t = [], 0.0
    for stamp in stamps:
        while t <= stamp + 1e-9:  # every agent tick up to this frame, the robot where it was
            world.data.xpos[robot, :2] = [np.interp(t, stamps, poses[:, k]) for k in (0, 1)]
            agents.update(t)
            t += agents.period
        out.append(agents.circles())
    return out


def relabel_trajectory(job: RelabelJob) -> dict:
    """Rewrite one trajectory's sidecar with channel 0 of today's labels; its log record."""
    import pickle

    import scenarios
    from sim.pipelines.collect import LABEL_VERSION
    from sim.privileged.map_field import connected_free
    from stepnav.planning.field_grid import FieldGrid

    folder = Path(job.folder)
    side = folder / "sidecar.npz"
    with np.load(side) as z:
        arrays = {k: np.asarray(z[k]) for k in z}
    record = {"name": folder.name}
    if int(arrays.get("label_version", 1)) >= LABEL_VERSION:
        return {**record, "outcome": "current"}
    with open(folder / "traj_data.pkl", "rb") as f:
        traj = pickle.load(f)
    poses = np.c_[np.asarray(traj["position"], float), np.asarray(traj["yaw"], float)]
    layout = scenarios.generate(folder.name.split("_")[0], int(arrays["scene_seed"]))
    discs = agent_discs(layout, poses, job.frame_period)
    x0, x1, y0, y1, rows, cols = arrays["grid"]  # the grid the labels were written on
    grid = FieldGrid(x0, x1, y0, y1, int(rows), int(cols))
    new = np.stack([connected_free(layout, pose, grid, d) for pose, d in zip(poses, discs)])
    old = arrays["field_labels"][:, 0].astype(bool)
    arrays["field_labels"] = arrays["field_labels"].copy()
    arrays["field_labels"][:, 0] = new
    arrays["label_version"] = np.int64(LABEL_VERSION)
    buf = io.BytesIO()
    np.savez_compressed(buf, **arrays)
    atomic.write_bytes(side, buf.getvalue())
    return {**record, "outcome": "relabelled", "frames": len(poses),
            "cells_changed": float((old != new).mean()),
            "empty_before": int((~old.reshape(len(old), -1).any(1)).sum()),
            "empty_after": int((~new.reshape(len(new), -1).any(1)).sum())}


def relabel(data_dir: Path | str, workers: int = 1, progress: bool = True) -> dict:
    """Relabel every trajectory of ``data_dir`` (a ``stepnav collect`` output) that is not
    current; resumable. Returns the totals."""
    from sim.pipelines.jobs import run_logged

    data_dir = Path(data_dir)
    info_path = data_dir / "dataset.json"
    if not info_path.is_file():
        raise ValueError(f"data_dir {str(data_dir)!r} must hold a stepnav collect dataset "
                         f"(dataset.json); it does not")
    rate = json.loads(info_path.read_text()).get("frame_rate_hz")
    if not isinstance(rate, (int, float)) or not rate > 0:
        raise ValueError(f"{info_path} must give frame_rate_hz, a positive number of frames a "
                         f"second, got {rate!r}")
    frame_period = 1.0 / float(rate)
    folders = sorted(p for p in data_dir.iterdir() if (p / "sidecar.npz").is_file())
    jobs = [RelabelJob(str(p), frame_period) for p in folders]
    totals = {"trajectories": len(jobs), "relabelled": 0, "current": 0, "frames": 0,
              "empty_before": 0, "empty_after": 0}
    changed = []
    for rec in run_logged(relabel_trajectory, jobs, data_dir / LOG, workers, len(jobs),
                          "relabel", progress):
        totals[rec["outcome"]] += 1
        for key in ("frames", "empty_before", "empty_after"):
            totals[key] += rec.get(key, 0)
        if "cells_changed" in rec:
            changed.append(rec["cells_changed"])
    totals["median_cells_changed"] = float(np.median(changed)) if changed else 0.0
    return totals
