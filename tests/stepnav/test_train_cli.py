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


def test_set_trains_another_config_and_the_checkpoint_keeps_it(tmp_path):
    write_dataset(tmp_path / "data", n_traj=3, frames=12, test_names=1)
    out = tmp_path / "ck.pt"
    r = _run("train", "--method", "stepnav-cfm", "--data", str(tmp_path / "data"), "--out",
             str(out), "--epochs", "1", "--batch-size", "8", "--max-samples", "16",
             "--no-progress", "--threads", "1", "--own-priors", "0.5",
             "--set", "prior.selection=horizon,cfm.barrier_input=distance",
             "--set", "prior.mode_temperature=2,field_widths=[16,8,8,8]")
    assert r.returncode == 0, r.stderr
    ck = torch.load(out, weights_only=True)
    assert ck["config"]["field_widths"] == [16, 8, 8, 8]  # a list's commas split no assignment
    assert ck["config"]["prior"]["selection"] == "horizon"
    assert ck["config"]["prior"]["mode_temperature"] == 2
    assert ck["config"]["cfm"]["barrier_input"] == "distance"
    assert ck["train_config"]["own_priors"] == 0.5
    from stepnav.methods import load_policy

    policy = load_policy(checkpoint=out)  # plans with the config it was trained with
    assert policy.extractor.cfg.selection == "horizon"


def test_train_command_names_bad_arguments(tmp_path, stepnav_in_process):
    r = _run("train", "--data", str(tmp_path / "missing"), "--out", str(tmp_path / "x.pt"))
    assert r.returncode == 2 and "data directory" in r.stderr  # the real process: one line
    assert r.stderr.count("\n") == 1 and "Traceback" not in r.stderr
    run = stepnav_in_process  # the other cases in this process
    r = run("train", "--method", "nope", "--data", str(tmp_path), "--out", str(tmp_path / "x.pt"))
    assert r.returncode == 2 and "method must be one of" in r.stderr
    for bad, said in (("prior.nope=1", "has no field 'prior.nope'"),
                      ("nope.x=1", "has no section 'nope.x'"), ("prior", "takes FIELD=VALUE"),
                      ("prior.selection=best", "selection must be one of"),
                      ("field_widths=[0,8]", "field_widths must be 2 or more positive")):
        r = run("train", "--method", "stepnav", "--data", str(tmp_path), "--out",
                str(tmp_path / "x.pt"), "--set", bad)
        assert r.returncode == 2 and said in r.stderr and r.stderr.count("\n") == 1, r.stderr
