"""bench.field_probe: its scores are bench.offline's, and a probe starts as the frozen field."""

import numpy as np
import pytest
import torch

from bench import field_probe
from stepnav.planning.field_grid import FieldGrid


def _cache(n: int = 2) -> dict:
    grid = FieldGrid()
    label = torch.zeros((n,) + grid.shape, dtype=torch.bool)
    label[:, 20:44, 30:34] = True
    seen = torch.zeros_like(label)
    seen[:, 16:48] = True
    islands = torch.zeros_like(label)
    islands[0, 30:32, 36:38] = True  # four island cells beside the corridor, sample 0 only
    return {"label": label, "seen": seen, "islands": islands,
            "logits": torch.full((n,) + grid.shape, -4.0).half(),
            "enc2": torch.randn(n, 32, 24, 24).half(), "enc3": torch.randn(n, 64, 12, 12).half(),
            "flat": torch.randn(n, 128 * 6 * 6).half(),
            "frame": torch.randint(0, 255, (n, 3, 96, 96), dtype=torch.uint8)}


def test_scores_count_the_islands_held_blocked_and_the_iou_on_seen_cells():
    c = _cache()
    f = c["label"].float() * 0.9
    f[0, 30, 36] = 0.8  # one of the four island cells read free
    s = field_probe.scores(f, c)
    assert s["islands_blocked"] == pytest.approx(0.75) and s["island_samples"] == 1
    assert s["iou_seen"] == pytest.approx((96 / 97 + 1) / 2)  # the island cell read free: one too many
    f[0, 30, 36] = 0.0
    f[:, 16:48, 0:4] = 0.9  # 128 seen cells wrongly free beside the 96 of the corridor
    assert field_probe.scores(f, c)["iou_seen"] == pytest.approx(96 / (96 + 128))


@pytest.mark.parametrize("kind", field_probe.PROBES)
def test_an_untrained_probe_reads_the_frozen_field(kind):
    """Its head's last layer starts at zero: any gain it reports is learned."""
    c = _cache()
    _, correct = field_probe.build_probe(kind, FieldGrid(), 96)
    out = correct(c, torch.arange(2))
    assert torch.equal(out, c["logits"].float())


@pytest.mark.parametrize("kind", ["none", "enc2"])
def test_only_a_probe_that_sees_the_walker_holds_it_blocked(kind):
    """A walker stands at one of two places in open space, half the samples each, and the
    frozen field reads both free: enc2 features bright at its floor point let the head learn
    each sample's walker; without them (``none``) it cannot tell the two apart."""
    from stepnav.nets.ground import GroundLift
    from stepnav.nets.model import StepNavConfig

    grid = FieldGrid()
    c = _cache(4)
    c["label"][:] = False
    c["label"][:, 20:44, 26:46] = True
    c["logits"] = torch.where(c["label"], 4.0, -4.0).half()
    c["islands"][:] = False
    c["enc2"] = torch.zeros(4, 32, 24, 24).half()
    lift = GroundLift(grid, 96)
    for n in range(4):
        r, q = (30, 36) if n % 2 else (36, 30)  # the walker's 2 x 2 cells, one coarse cell
        c["label"][n, r:r + 2, q:q + 2] = False
        c["islands"][n, r:r + 2, q:q + 2] = True
        u, v = lift.where[0, r // 2, q // 2]  # its floor point in the image, in [-1, 1]
        c["enc2"][n, :, int((v + 1) / 2 * 24), int((u + 1) / 2 * 24)] = 3.0
    correct = field_probe.train_probe(kind, c, StepNavConfig(field_unseen_weight=0.2), grid,
                                      epochs=50, island_weight=10.0, batch=4, lr=1e-2)
    with torch.no_grad():
        f = torch.sigmoid(correct(c, torch.arange(4)))
    blocked = field_probe.scores(f, c)["islands_blocked"]
    if kind == "none":
        assert blocked <= 0.5
        return
    assert blocked == 1.0
    # and the open space stays free, but for a few cells along the walker's ray in the image
    # (its feature lifts to every floor point that ray crosses) and beside it (the field's
    # smoothness penalties)
    assert np.mean((f[c["label"]] > 0.5).numpy()) > 0.95


def test_an_island_s_centre_is_its_deepest_cell_and_only_islands_in_the_way_count():
    whole = np.zeros((16, 16), bool)
    whole[2:7, 2:7] = True  # a 5 x 5 disc in the way: its centre (4, 4)
    whole[10:13, 10:13] = True  # another, out of the way
    in_way = np.zeros_like(whole)
    in_way[2, 2:7] = True  # only its rim beside the corridor
    centres = field_probe.island_centres(whole, in_way)
    assert np.argwhere(centres).tolist() == [[4, 4]]
    assert not field_probe.island_centres(np.zeros_like(whole), in_way).any()
