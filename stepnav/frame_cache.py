"""Per-frame encoder features for a policy, memoised by frame content across replans.

The navigator replans every 0.25 s with the last T camera frames and the goal image; from one
plan to the next only the newest frame is new. ``FrameEncoder`` keeps the features of the
frames it has seen and encodes only the others. Frames are found by content, since the
navigator stacks a fresh context array for every plan: a CRC-32 of the bytes picks the entry
(a few microseconds for a 96 x 96 frame, ten times less than a cryptographic hash) and a full
comparison with the stored copy confirms it, so a CRC collision costs an encoding, never a
wrong feature.

Frames are encoded one at a time, batch 1, with the cache on or off. A convolution's result
in its last bits depends on how many frames share the batch (oneDNN and MKL choose kernels by
shape), so encoding one frame at a time is what makes a frame's feature a function of that
frame alone, and the cache exact: plans are bit-identical with and without it (tested). This
is also the natural form on the robot: encode each frame once, when it arrives.

A clip encoder (``Encoder.clip`` > 1, V-JEPA 2) gives a frame's feature from the frames before
it too; its features are then stored by the whole window of frames, the newest last.
"""

from __future__ import annotations

import zlib
from collections import OrderedDict
from typing import Sequence

import numpy as np
import torch

from stepnav.nets.images import resize_frames, to_tensor


def frame_key(frame: np.ndarray) -> tuple:
    """Where a frame is stored: its shape, dtype and the CRC-32 of its bytes."""
    f = np.ascontiguousarray(frame)
    return f.shape, f.dtype.str, zlib.crc32(memoryview(f).cast("B"))


class FrameEncoder:
    """``features(observations) -> (B, T+1, D)``: the context frames, oldest first, then the
    goal image (a black frame when there is none; the model masks its feature out)."""

    def __init__(self, encoder: torch.nn.Module, image_size: int, device: torch.device,
                 cache: bool = True, capacity: int = 32):
        if capacity < 1:
            raise ValueError(f"capacity must be >= 1 frame, got {capacity}")
        self.encoder, self.size, self.device = encoder, int(image_size), device
        self.cache, self.capacity = bool(cache), int(capacity)
        self._store: OrderedDict[tuple, tuple[np.ndarray, torch.Tensor]] = OrderedDict()
        self._blank = np.zeros((self.size, self.size, 3), np.uint8)
        self.hits = self.misses = 0

    def clear(self) -> None:
        """Forget every stored feature (needed only if the encoder's weights change)."""
        self._store.clear()

    def _encode(self, window: tuple) -> torch.Tensor:
        x = to_tensor(resize_frames(np.stack(window), self.size)[None], self.device)
        # a window of several frames is a sequence ending at its last; one frame stands alone
        return self.encoder(x, sequence=len(window) if len(window) > 1 else None)[0, -1]

    def _feature(self, window: tuple) -> torch.Tensor:
        """The feature of ``window``'s last frame, seen with the frames before it (a clip
        encoder's ``clip``; one frame for the CNN)."""
        if not self.cache:
            self.misses += 1
            return self._encode(window)
        key = tuple(frame_key(f) for f in window)
        entry = self._store.get(key)
        if entry is not None and all(np.array_equal(a, b) for a, b in zip(entry[0], window)):
            self._store.move_to_end(key)
            self.hits += 1
            return entry[1]
        self.misses += 1
        feat = self._encode(window)
        self._store[key] = (tuple(np.array(f, copy=True) for f in window), feat)
        self._store.move_to_end(key)
        if len(self._store) > self.capacity:
            self._store.popitem(last=False)
        return feat

    def features(self, observations: Sequence) -> torch.Tensor:
        clip = int(getattr(self.encoder, "clip", 1))
        rows = []
        for ob in observations:
            goal = ob.goal_image if ob.goal_image is not None else self._blank
            ctx = list(ob.context)
            # context frame i with the clip - 1 before it, the first repeated before the start,
            # as the encoder forms clips in training
            windows = [tuple(ctx[max(j, 0)] for j in range(i - clip + 1, i + 1))
                       for i in range(len(ctx))]
            rows.append(torch.stack([self._feature(w) for w in windows]
                                    + [self._feature((goal,))]))
        return torch.stack(rows)
