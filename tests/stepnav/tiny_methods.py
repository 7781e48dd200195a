"""Tiny configs of every registered method, for fast tests (same structure, small widths)."""

import dataclasses

from stepnav import methods
from stepnav.baselines.unet1d import UNet1DConfig
from stepnav.nets.encoders import EncoderConfig
from stepnav.planning.field_grid import FieldGrid
from stepnav.nets.model import StepNavConfig

ENCODER = EncoderConfig(dim=16, image_size=32, channels=(8, 16, 16, 16))
GRID = FieldGrid(rows=16, cols=16)  # coarse: the structured prior's search is the slow part


def tiny_config(name: str):
    cfg = methods.get(name).default_config()
    if isinstance(cfg, StepNavConfig):
        return dataclasses.replace(cfg, encoder=ENCODER, grid=GRID, cond_dim=32, regress_hidden=32,
                                   cfm=dataclasses.replace(cfg.cfm, width=16, time_dim=16))
    changes = {"encoder": ENCODER, "grid": GRID, "cond_dim": 32, "layers": 1}
    for f in ("cfm", "unet"):
        if isinstance(getattr(cfg, f, None), UNet1DConfig):  # NoMaD's public-size U-Net
            changes[f] = UNet1DConfig(down_dims=(16, 16, 32), time_dim=16)
        elif hasattr(cfg, f):
            changes[f] = dataclasses.replace(getattr(cfg, f), width=16, time_dim=16)
    if hasattr(cfg, "hidden"):
        changes["hidden"] = 32
    if hasattr(cfg, "bridge"):
        changes["bridge"] = dataclasses.replace(cfg.bridge, hidden=32)
    return dataclasses.replace(cfg, **changes)
