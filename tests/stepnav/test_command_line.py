"""The stepnav command: instant help, the demo run, clear errors."""

import json
import subprocess
import sys

import cv2
import numpy as np
import pytest


def _run(*args, **kw):
    return subprocess.run([sys.executable, "-m", "stepnav.cli", *args], capture_output=True,
                          text=True, **kw)


def test_help_is_instant_and_imports_nothing_heavy():
    code = ("import sys; from stepnav import cli; cli.build_parser().format_help(); "
            "print(sorted(m for m in ('mujoco', 'torch', 'rerun', 'cv2') if m in sys.modules))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]"
    assert "demo" in _run("--help").stdout


def test_demo_writes_frames_and_a_recording(tmp_path):
    out = tmp_path / "demo"
    r = _run("demo", "--out", str(out), "--seconds", "2")
    assert r.returncode == 0, r.stderr
    frames = sorted((out / "frames").glob("*.png"))
    assert len(frames) == 9  # t = 0 and every 0.25 s up to 2 s
    image = cv2.imread(str(frames[-1]))
    assert image.shape == (96, 96, 3) and image.std() > 10
    first = cv2.imread(str(frames[0])).astype(int)
    assert np.abs(image.astype(int) - first).mean() > 1  # the view moved with the robot
    rrd = out / "demo.rrd"
    assert rrd.stat().st_size > 10_000 and rrd.read_bytes()[:4] == b"RRF2"
    summary = json.loads((out / "summary.json").read_text())
    assert summary["frames"] == 9 and not summary["collided"]
    assert summary["distance_m"] > 1.2
    assert not list(out.glob(".*"))  # no temporary files left behind


def test_bad_arguments_exit_with_a_message(tmp_path):
    r = _run("demo", "--out", str(tmp_path), "--seconds", "-1")
    assert r.returncode == 2 and "seconds must be a positive number" in r.stderr
    r = _run("relabel", "--data", str(tmp_path / "none"))
    assert r.returncode == 2 and "must hold a stepnav collect dataset" in r.stderr
    r = _run("nonsense")
    assert r.returncode == 2 and "invalid choice" in r.stderr


def test_plan_weight_default_is_the_navigators_and_bad_weights_are_refused(tmp_path):
    from stepnav.arguments import PLAN_WEIGHT_HELP
    from stepnav.navigator import LEARNED_PLAN_WEIGHT

    assert f"{LEARNED_PLAN_WEIGHT:g} for learned plans" in PLAN_WEIGHT_HELP  # it states the value
    r = _run("eval", "--methods", "expert", "--episodes", "1", "--plan-weight", "1.5",
             "--out", str(tmp_path))
    assert r.returncode == 2 and "plan_weight must be a number in (0, 1]" in r.stderr
    assert not list(tmp_path.iterdir())  # refused before anything ran


def test_comma_lists_are_refused_by_name():
    from stepnav.arguments import comma_list

    assert comma_list(" a, b ,,c", "methods") == ("a", "b", "c")
    assert comma_list("1,2,10", "steps", int) == (1, 2, 10)
    with pytest.raises(ValueError, match="--kinds must list values separated by commas"):
        comma_list(" , ", "kinds")
    with pytest.raises(ValueError, match="--steps must list values of type int"):
        comma_list("1,x", "steps", int)


def test_method_lists_are_checked_by_name():
    from stepnav import methods
    from stepnav.arguments import method_names

    assert method_names("stepnav, flownav") == ("stepnav", "flownav")
    assert method_names(" ") == tuple(methods.names())
    with pytest.raises(ValueError, match="method must be one of"):
        method_names("stepnav,nope")


@pytest.mark.parametrize("command, said", [
    (["collect", "--episodes", "1", "--out", "{file}"], "--out '{file}' must be a folder"),
    (["collect", "--episodes", "1", "--out", "{file}/data"], "must be a folder, but '{file}' is a file"),
    (["collect", "--episodes", "0", "--out", "{tmp}/data"], "--episodes must be a whole number >= 1, got 0"),
    (["eval", "--episodes", "-1", "--out", "{tmp}/r"], "--episodes must be a whole number >= 1, got -1"),
    (["eval", "--out", "{file}/r"], "must be a folder, but '{file}' is a file"),
    (["collect", "--episodes", "-1", "--out", "{tmp}/data"], "--episodes must be a whole number >= 1, got -1"),
    # sysfs refuses new files to root too, whose permission bits never say no
    (["eval", "--out", "/sys/stepnav-results"], "--out '/sys/stepnav-results' is not writable ('/sys' refuses writes"),
    (["train", "--data", "{tmp}", "--out", "/sys/stepnav.pt"], "--out '/sys/stepnav.pt' is not writable"),
    (["train", "--data", "{tmp}", "--out", "{tmp}"], "--out '{tmp}' must be a file, but it is a folder"),
    (["train", "--data", "{tmp}", "--out", "{file}/x.pt"], "must be a folder, but '{file}' is a file"),
    (["ship", "--checkpoint", "{file}", "--out", "{file}/x.pt"], "must be a folder, but '{file}' is a file"),
    (["ship", "--checkpoint", "{file}", "--out", "{tmp}/x.pt"], "is not a checkpoint of this stack"),
    (["export", "--checkpoint", "{file}", "--out", "{file}/onnx"], "must be a folder, but '{file}' is a file"),
    (["hil", "run", "--connect", "udpout:127.0.0.1:9", "--camera", "http://127.0.0.1:9/x",
      "--out", "{tmp}"], "--out '{tmp}' must be a file, but it is a folder"),
    (["hil", "check", "--connect", "udpout:127.0.0.1:9", "--out", "{file}"],
     "--out '{file}' must be a folder"),
    (["hil", "keygen", "--out", "{file}/key"], "must be a folder, but '{file}' is a file"),
])
def test_a_bad_path_is_one_line_naming_the_argument_before_any_work(tmp_path, command, said):
    plain = tmp_path / "plain.txt"
    plain.write_text("not a checkpoint")
    fill = {"file": str(plain), "tmp": str(tmp_path)}
    r = _run(*[c.format(**fill) for c in command])
    assert r.returncode == 2, r.stderr
    assert said.format(**fill) in r.stderr and r.stderr.count("\n") == 1, r.stderr
    assert "Traceback" not in r.stderr and "weights_only" not in r.stderr
    assert sorted(p.name for p in tmp_path.iterdir()) == ["plain.txt"]  # nothing written
