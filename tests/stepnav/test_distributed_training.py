"""Data-parallel training: two gloo ranks under torchrun against one process, same global batch."""

import json
import subprocess
import sys
from pathlib import Path

import pytest
import torch

from stepnav.training import distributed

from fixture_data import write_dataset

WORKER = Path(__file__).with_name("ddp_worker.py")
EPOCHS, BATCH = 2, 16


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    import ddp_worker

    root = tmp_path_factory.mktemp("ddp")
    write_dataset(root / "data", n_traj=4, frames=32, test_names=1)  # 24 samples a trajectory
    one, two = root / "one", root / "two"
    one.mkdir()
    two.mkdir()
    for method in ("exact", "stepnav"):
        ddp_worker.run(root / "data", one, EPOCHS, BATCH, method)
    # One launch per method: a process group is created once per process, as under torchrun
    # in use (re-creating it in one process can leave a rank waiting on the other).
    for method in ("exact", "stepnav"):
        r = subprocess.run([sys.executable, "-m", "torch.distributed.run", "--standalone",
                            "--nproc_per_node", "2", str(WORKER), str(root / "data"), str(two),
                            str(EPOCHS), str(BATCH), method],
                           capture_output=True, text=True, timeout=300)
        assert r.returncode == 0, r.stderr[-3000:]
    return one, two


def _summary(folder, method):
    return json.loads((folder / f"{method}.json").read_text())


def test_two_ranks_reproduce_one_process(runs):
    """A deterministic loss: any slip in the shares, the per-rank batch or the gradient
    averaging moves the losses and the weights far beyond rounding."""
    one, two = runs
    a, b = _summary(one, "exact"), _summary(two, "exact")
    assert b["world_size"] == 2 and a["world_size"] == 1
    assert a["train_samples"] == b["train_samples"] > 40  # every rank indexes the whole data set
    for ea, eb in zip(a["history"], b["history"], strict=True):
        assert eb["train_loss"] == pytest.approx(ea["train_loss"], rel=1e-5)
        assert eb["val_loss"] == pytest.approx(ea["val_loss"], rel=1e-5)
    wa = torch.load(one / "exact.pt", weights_only=True)
    wb = torch.load(two / "exact.pt", weights_only=True)
    assert wb["world_size"] == 2 and wb["epoch"] == EPOCHS
    for name, t in wa["model"].items():
        torch.testing.assert_close(wb["model"][name], t, rtol=1e-3, atol=1e-3)


def test_stepnav_trains_alike_on_two_ranks(runs):
    """StepNav draws its noise per rank and normalises each rank's half batch, so it is close,
    not equal."""
    one, two = runs
    a, b = _summary(one, "stepnav"), _summary(two, "stepnav")
    for ea, eb in zip(a["history"], b["history"], strict=True):
        assert eb["train_loss"] == pytest.approx(ea["train_loss"], rel=0.05)
        assert eb["val_loss"] == pytest.approx(ea["val_loss"], rel=0.05)
    assert b["history"][-1]["train_loss"] < b["history"][0]["train_loss"]


def test_only_rank_zero_logs_and_writes(runs):
    _, two = runs
    assert "epoch 2:" in (two / "exact.rank0.log").read_text()
    assert not (two / "exact.rank1.log").exists()
    assert sorted(p.name for p in two.glob("*.pt")) == ["exact.pt", "stepnav.pt"]


def test_world_from_the_environment():
    assert distributed.from_env({}) == distributed.World()
    w = distributed.from_env({"WORLD_SIZE": "4", "RANK": "3", "LOCAL_RANK": "1",
                              "LOCAL_WORLD_SIZE": "2"})
    assert (w.size, w.rank, w.local_rank, w.local_size, w.main) == (4, 3, 1, 2, False)
    with pytest.raises(ValueError, match="RANK"):
        distributed.from_env({"WORLD_SIZE": "2", "RANK": "2"})
    assert distributed.rank_batch(64, w) == 16
    with pytest.raises(ValueError, match="batch_size 30 must be a multiple of the world size 4"):
        distributed.rank_batch(30, w)
