"""Frame encoders: frames (B, T, 3, H, W) in [0, 1] -> per-frame features Z (B, T, D).

``CNNEncoder`` is the default, small and trained from scratch (fast on a CPU).
``VJEPA2Encoder`` wraps a V-JEPA 2 video model from ``transformers`` (the optional ``vjepa``
extra), loaded only from a local directory, frozen, with a trained linear projection. A context
frame is presented as the clip of the ``tubelet_size`` frames that end at it (the first frame
repeated before the start), so that its feature sees the motion into it, one feature per frame
as the DIFP stage expects; a frame that stands alone (the goal image) is a clip of copies of
itself. The patch tokens keep their grid: pooled to ``vjepa2_grid`` x ``vjepa2_grid`` cells and
flattened before the projection, as the CNN keeps its last map.

``forward(frames, sequence=None)``: the first ``sequence`` frames are consecutive in time,
oldest first (the context); the others stand alone. ``clip`` is the number of frames one
feature sees (1 for the CNN), which the inference frame cache keys its features by.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import torch
from torch import nn


@dataclass(frozen=True)
class EncoderConfig:
    kind: str = "cnn"  # "cnn" or "vjepa2"
    dim: int = 128  # D, the feature size every later stage sees
    image_size: int = 96  # frames are resized to image_size x image_size
    channels: tuple = (16, 32, 64, 128)  # CNN widths, each stage halves the resolution
    # "flatten": the last feature map is flattened before the projection, so the feature keeps
    # where in the image things are (a wall on the left vs the right), which the success field
    # needs; "mean" pools it away.
    pool: str = "flatten"
    vjepa2_path: str = ""  # local directory of a VJEPA2 checkpoint (config.json + weights)
    vjepa2_grid: int = 2  # the V-JEPA 2 patch tokens pooled to this grid, then flattened

    def __post_init__(self):
        if self.pool not in ("flatten", "mean"):
            raise ValueError(f"EncoderConfig.pool must be 'flatten' or 'mean', got {self.pool!r}")
        if self.kind not in ("cnn", "vjepa2"):
            raise ValueError(f"EncoderConfig.kind must be 'cnn' or 'vjepa2', got {self.kind!r}")
        if not (isinstance(self.vjepa2_grid, int) and self.vjepa2_grid >= 1):
            raise ValueError(f"EncoderConfig.vjepa2_grid must be an integer >= 1, got "
                             f"{self.vjepa2_grid!r}")
        if self.dim < 1 or self.image_size < 16:
            raise ValueError(f"EncoderConfig.dim must be >= 1 and image_size >= 16, got "
                             f"{self.dim}, {self.image_size}")


class Encoder(nn.Module):
    """Interface: ``forward(frames (B, T, 3, H, W), sequence=None) -> (B, T, dim)``."""

    dim: int
    clip: int = 1  # frames one feature sees, the frame itself last


class CNNEncoder(Encoder):
    def __init__(self, cfg: EncoderConfig = EncoderConfig()):
        super().__init__()
        layers, c_in = [], 3
        for c in cfg.channels:
            layers += [nn.Conv2d(c_in, c, 3, stride=2, padding=1, bias=False), nn.BatchNorm2d(c),
                       nn.ReLU(inplace=True)]
            c_in = c
        self.body = nn.Sequential(*layers)
        side = cfg.image_size
        for _ in cfg.channels:
            side = (side + 1) // 2  # stride 2, padding 1, kernel 3
        self.pool = cfg.pool
        self.head = nn.Linear(c_in * (side * side if cfg.pool == "flatten" else 1), cfg.dim)
        self.dim = cfg.dim

    def feature_map(self, frames: torch.Tensor) -> torch.Tensor:
        """Frames (B, 3, H, W) in [0, 1] -> the last map (B, C, h, w), before the projection."""
        return self.body((frames - 0.5) * 2.0)

    def forward(self, frames: torch.Tensor, sequence: int | None = None) -> torch.Tensor:
        b, t = frames.shape[:2]  # each frame alone: ``sequence`` changes nothing here
        x = self.feature_map(frames.flatten(0, 1))  # all frames in one pass
        x = x.flatten(1) if self.pool == "flatten" else x.mean(dim=(2, 3))
        return self.head(x).view(b, t, self.dim)


class VJEPA2Encoder(Encoder):
    """A frozen V-JEPA 2 backbone from a local directory; each feature from a clip of
    ``tubelet_size`` frames, its token grid pooled and flattened, then projected to dim."""

    def __init__(self, cfg: EncoderConfig, model: nn.Module | None = None):
        super().__init__()
        if model is None:
            model = load_vjepa2(cfg.vjepa2_path)
        self.backbone = model
        for p in self.backbone.parameters():
            p.requires_grad_(False)
        self.backbone.eval()
        conf = self.backbone.config
        self.tubelet = int(getattr(conf, "tubelet_size", 2))
        self.crop = int(getattr(conf, "crop_size", cfg.image_size))
        self.patches = self.crop // int(getattr(conf, "patch_size", 16))
        self.grid = min(cfg.vjepa2_grid, self.patches)
        self.proj = nn.Linear(int(conf.hidden_size) * self.grid ** 2, cfg.dim)
        self.dim, self.clip = cfg.dim, self.tubelet

    def train(self, mode: bool = True):
        super().train(mode)
        self.backbone.eval()  # frozen: never in training mode
        return self

    def clips(self, frames: torch.Tensor, sequence: int | None) -> torch.Tensor:
        """(B, T, 3, H, W) -> (B, T, tubelet, 3, H, W): frame t of the sequence with the frames
        before it (the first repeated), each other frame with copies of itself."""
        t = frames.shape[1]
        seq = min(sequence or 0, t)
        offsets = torch.arange(self.tubelet - 1, -1, -1)
        index = [(torch.clamp(i - offsets, min=0) if i < seq else torch.full_like(offsets, i))
                 for i in range(t)]
        return frames[:, torch.stack(index).to(frames.device)]

    def forward(self, frames: torch.Tensor, sequence: int | None = None) -> torch.Tensor:
        b, t = frames.shape[:2]
        x = self.clips(frames, sequence).flatten(0, 2)  # (B T tubelet, 3, H, W)
        if x.shape[-1] != self.crop or x.shape[-2] != self.crop:
            x = nn.functional.interpolate(x, size=(self.crop, self.crop), mode="bilinear",
                                          align_corners=False, antialias=True)
        mean = x.new_tensor([0.485, 0.456, 0.406]).view(1, 3, 1, 1)
        std = x.new_tensor([0.229, 0.224, 0.225]).view(1, 3, 1, 1)
        clip = ((x - mean) / std).view(b * t, self.tubelet, 3, self.crop, self.crop)
        with torch.no_grad():
            tokens = self.backbone(pixel_values_videos=clip).last_hidden_state  # (BT, N, C)
        # one tubelet in time: the tokens are the patch grid, row by row
        grid = tokens.transpose(1, 2).reshape(b * t, -1, self.patches, self.patches)
        pooled = nn.functional.adaptive_avg_pool2d(grid, self.grid).flatten(1)
        return self.proj(pooled).view(b, t, self.dim)


def load_vjepa2(path: str | Path) -> nn.Module:
    """A VJEPA2Model from a local directory; never contacts a model hub."""
    if not path:
        raise FileNotFoundError("vjepa2_path is empty: give the local directory of a VJEPA2 "
                                "checkpoint (config.json and weights)")
    p = Path(path)
    if not (p / "config.json").is_file():
        raise FileNotFoundError(f"vjepa2_path {str(p)!r} is not a directory holding a VJEPA2 "
                                "checkpoint (no config.json there); nothing is downloaded")
    try:
        from transformers import VJEPA2Model
    except ImportError as exc:
        raise ImportError("the V-JEPA 2 encoder needs the optional extra: "
                          "pip install 'stepnav-stack[vjepa]'") from exc
    return VJEPA2Model.from_pretrained(str(p), local_files_only=True)


def build_encoder(cfg: EncoderConfig) -> Encoder:
    return CNNEncoder(cfg) if cfg.kind == "cnn" else VJEPA2Encoder(cfg)
