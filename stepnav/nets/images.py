"""Camera frames into network inputs: the one resize and the one scaling, for training and
deployment alike (a mismatch between the two is a silent sim-to-real gap)."""

from __future__ import annotations

import numpy as np


def resize_frames(frames: np.ndarray, size: int) -> np.ndarray:
    """(..., H, W, 3) uint8 RGB -> (..., size, size, 3) uint8, area-averaged."""
    import cv2

    f = np.asarray(frames)
    if f.shape[-3:-1] == (size, size):
        return f
    flat = f.reshape((-1,) + f.shape[-3:])
    out = np.stack([cv2.resize(im, (size, size), interpolation=cv2.INTER_AREA) for im in flat])
    return out.reshape(f.shape[:-3] + (size, size, 3))


def to_tensor(frames: np.ndarray, device=None):
    """(..., H, W, 3) uint8 -> float tensor (..., 3, H, W) in [0, 1]."""
    import torch

    t = torch.from_numpy(np.ascontiguousarray(frames)).to(device)
    return t.movedim(-1, -3).float().div_(255.0)
