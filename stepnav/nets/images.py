"""Camera frames into network inputs: the one resize and the one scaling, for training and
deployment alike (a mismatch between the two is a silent sim-to-real gap)."""

from __future__ import annotations

from dataclasses import dataclass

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


@dataclass(frozen=True)
class AugmentConfig:
    """Training-time image augmentation, all off by default. Per sample, one draw for all its
    frames (the context and the goal image come from one camera): brightness scales by
    1 +- ``brightness``, contrast about the frame mean by 1 +- ``contrast``, saturation about
    the grey level by 1 +- ``saturation``, then pixel noise of std ``noise`` and a shift of up
    to ``shift`` pixels each way (edges replicated), the camera mount's play. Never at
    inference."""

    brightness: float = 0.0
    contrast: float = 0.0
    saturation: float = 0.0
    noise: float = 0.0
    shift: int = 0

    def __post_init__(self):
        for name in ("brightness", "contrast", "saturation", "noise"):
            if not 0.0 <= getattr(self, name) < 1.0:
                raise ValueError(f"AugmentConfig.{name} must be in [0, 1), got {getattr(self, name)!r}")
        if not (isinstance(self.shift, int) and self.shift >= 0):
            raise ValueError(f"AugmentConfig.shift must be a whole number of pixels >= 0, got "
                             f"{self.shift!r}")

    @property
    def active(self) -> bool:
        return any((self.brightness, self.contrast, self.saturation, self.noise, self.shift))


def augment(frames, cfg: AugmentConfig, generator=None):
    """(B, T, 3, H, W) float frames in [0, 1] -> the same, augmented per sample (see
    ``AugmentConfig``), clamped to [0, 1]."""
    import torch
    import torch.nn.functional as F

    if not cfg.active:
        return frames
    b, dev = frames.shape[0], frames.device

    def factor(spread):
        u = torch.rand(b, generator=generator, device=dev) * 2 - 1
        return (1 + spread * u).view(b, 1, 1, 1, 1)

    a, c, k = factor(cfg.brightness), factor(cfg.contrast), factor(cfg.saturation)
    # Brightness a, contrast c about the frame's mean m and saturation k about the pixel's grey
    # level g, one after the other, are one affine map of the frame and its grey level:
    #   g' + k (a (m + c (x - m)) - g'), g' = a (m + c (g - m)),
    #   = a c k x + a c (1 - k) g + a (1 - c) m
    # (the same numbers but for rounding, in three passes over the batch instead of nine)
    mean = frames.mean(dim=(2, 3, 4), keepdim=True)
    grey = frames.mean(dim=2, keepdim=True)
    out = torch.addcmul(a * (1 - c) * mean, grey, a * c * (1 - k)).expand_as(frames) \
        .addcmul(frames, a * c * k)
    if cfg.noise:
        out.add_(torch.randn(out.shape, generator=generator, device=dev), alpha=cfg.noise)
    if cfg.shift:
        s = cfg.shift
        h, w = out.shape[-2:]
        padded = F.pad(out.flatten(0, 1), (s, s, s, s), mode="replicate").view(
            *out.shape[:3], h + 2 * s, w + 2 * s)
        dy = torch.randint(0, 2 * s + 1, (b,), generator=generator, device=dev)
        dx = torch.randint(0, 2 * s + 1, (b,), generator=generator, device=dev)
        out = torch.stack([padded[i, ..., dy[i]:dy[i] + h, dx[i]:dx[i] + w] for i in range(b)])
    return out.clamp_(0.0, 1.0)


def batch_frames(batch, cfg: AugmentConfig | None = None, generator=None):
    """A batch's context frames, then its goal image: (B, T+1, 3, H, W) floats in [0, 1],
    augmented by ``cfg`` when given (training only). Every method reads its frames here, so
    that they all see the same inputs and, in training, the same augmentation."""
    import torch

    frames = torch.cat([batch["context"], batch["goal_image"][:, None]], dim=1)
    frames = to_tensor(frames) if frames.dtype == torch.uint8 else frames
    return augment(frames, cfg, generator) if cfg is not None and cfg.active else frames
