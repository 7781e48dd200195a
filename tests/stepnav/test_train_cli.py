"""`stepnav train` through the command line: it trains, and bad arguments exit with a message."""

import subprocess
import sys

import torch

from fixture_data import write_dataset


def _run(*args):
    return subprocess.run([sys.executable, "-m", "stepnav.cli", *args], capture_output=True,
                          text=True)


def test_train_command_writes_a_checkpoint(tmp_path):
    write_dataset(tmp_path / "data", n_traj=3, frames=12, test_names=1)
    out = tmp_path / "ck.pt"
    r = _run("train", "--method", "stepnav-cfm", "--data", str(tmp_path / "data"), "--out",
             str(out), "--epochs", "1", "--batch-size", "8", "--max-samples", "16",
             "--no-progress", "--threads", "1")
    assert r.returncode == 0, r.stderr
    assert "1 epochs" in r.stdout and torch.load(out, weights_only=True)["method"] == "stepnav-cfm"


def test_train_command_names_bad_arguments(tmp_path):
    r = _run("train", "--data", str(tmp_path / "missing"), "--out", str(tmp_path / "x.pt"))
    assert r.returncode == 2 and "data directory" in r.stderr
    r = _run("train", "--method", "nope", "--data", str(tmp_path), "--out", str(tmp_path / "x.pt"))
    assert r.returncode == 2 and "method must be one of" in r.stderr
