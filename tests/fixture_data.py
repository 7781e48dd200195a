"""A tiny dataset in the GNM trajectory format, written exactly as the public scripts lay it out
(shared by the tests of training, the offline benchmarks and the data loaders)."""

import json
import pickle
from pathlib import Path

import cv2
import numpy as np


def write_dataset(root: Path, n_traj: int = 6, frames: int = 30, seed: int = 0,
                  name: str = "fixture", spacing: float = 0.25, test_names: int = 2) -> list[str]:
    rng = np.random.default_rng(seed)
    names = []
    for k in range(n_traj):
        tname = f"traj_{k:03d}"
        folder = root / tname
        folder.mkdir(parents=True)
        # a gentle arc at ~spacing per frame, turning left or right
        yaw0 = rng.uniform(-np.pi, np.pi)
        turn = rng.choice([-1, 1]) * rng.uniform(0.02, 0.12)
        yaw = yaw0 + turn * np.arange(frames)
        step = spacing * np.stack([np.cos(yaw), np.sin(yaw)], -1)
        pos = np.cumsum(step, axis=0) + rng.uniform(-5, 5, 2)
        for i in range(frames):
            # the picture shows which way the path bends: a bright band that drifts
            im = np.full((120, 160, 3), 40, np.uint8)
            c = int(80 + 60 * np.sign(turn) * min(1.0, i / frames + 0.3))
            im[:, max(0, c - 15):c + 15] = (200, 180, 60)
            im += rng.integers(0, 20, im.shape, dtype=np.uint8)
            cv2.imwrite(str(folder / f"{i}.jpg"), im)
        with open(folder / "traj_data.pkl", "wb") as f:
            pickle.dump({"position": pos.astype(np.float64), "yaw": yaw.astype(np.float64)}, f)
        names.append(tname)
    splits = root / "data_splits" / name
    for split, sel in (("train", names[:-test_names]), ("test", names[-test_names:])):
        (splits / split).mkdir(parents=True)
        (splits / split / "traj_names.txt").write_text("\n".join(sel) + "\n")
    (root / "dataset.json").write_text(json.dumps({"name": name, "metric_waypoint_spacing": spacing}))
    return names
