"""Training recipes (``stepnav pipeline``): real stages in subprocesses, on a tiny recipe."""

import dataclasses
import json
import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from sim.pipelines.recipe import RecipeError, Runner, _input_files, load

TINY = """
name = "tiny"
method = "stepnav"

[[stages]]
name = "expert"
command = "collect"
args = {{ kinds = "indoor", split = "train", episodes = {episodes} }}

[[stages]]
name = "expert-val"
command = "collect"
args = {{ kinds = "indoor", split = "val", episodes = 1 }}

[[stages]]
name = "train"
command = "train"
args = {{ epochs = {epochs}, batch_size = 16, max_samples = 32, threads = 1, own_priors = 0.5, set = ["field_target=success", "frame_mlp=true"] }}

[[stages]]
name = "ship"
command = "ship"
args = {{ checkpoint = "@train", dtype = "float16" }}
"""


def _recipe(tmp_path: Path, episodes: int = 1, epochs: int = 1) -> Path:
    path = tmp_path / "tiny.toml"
    path.write_text(TINY.format(episodes=episodes, epochs=epochs))
    return path


def _pipeline(*args, **kw) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "stepnav.cli", "pipeline", *map(str, args)],
                          capture_output=True, text=True, timeout=600, **kw)


def _statuses(stdout: str) -> dict[str, str]:
    """The runner's line per stage (stage: status (fingerprint)...), the stages' own output left
    out."""
    found = (re.match(r"([\w-]+): (done|run|resume|stale) \(", line) for line in stdout.splitlines())
    return {m[1]: m[2] for m in found if m}


def test_a_dry_run_says_what_each_stage_would_run_and_writes_nothing(tmp_path):
    work = tmp_path / "work"
    result = _pipeline(_recipe(tmp_path), "--workdir", work, "--dry-run")
    assert result.returncode == 0, result.stderr
    lines = result.stdout.splitlines()
    assert [line.split(":")[0] for line in lines] == ["expert", "expert-val", "train", "ship"]
    assert all(": run (" in line for line in lines)
    assert f"--data {work / 'data'} --out {work / 'train.pt'}" in lines[2]
    assert "--set field_target=success --set frame_mlp=true --data" in lines[2]
    assert f"ship --checkpoint {work / 'train.pt'} --dtype float16 --out " \
           f"{work / 'ship' / 'stepnav-sim.pt'}" in lines[3]
    assert not work.exists()


def test_a_recipe_runs_then_skips_what_is_done_and_redoes_what_changed(tmp_path):
    work = tmp_path / "work"
    first = _pipeline(_recipe(tmp_path), "--workdir", work)
    assert first.returncode == 0, first.stderr
    shipped = work / "ship" / "stepnav-sim.pt"
    card = shipped.with_suffix(".md").read_text()
    runner = Runner(load(_recipe(tmp_path)), work)
    prints = runner.fingerprints()
    # every stage before the shipping, which writes the card, with its fingerprint
    assert "## Recipe" in card and all(f"`{prints[s]}`" in card for s in prints if s != "ship")
    records = {s.name: runner.record(s) for s in runner.recipe.stages}
    assert records["train"]["epochs"] == 1 and records["train"]["val_loss"] > 0
    assert records["expert"]["trajectories_logged"] == 1
    assert records["expert-val"]["trajectories_logged"] == 1  # its own, in the shared dataset
    assert not list((work / "stages").glob("*.started.json"))

    again = _pipeline(_recipe(tmp_path), "--workdir", work)
    assert again.returncode == 0, again.stderr
    assert list(_statuses(again.stdout).values()) == ["done"] * 4
    assert runner.record(runner.recipe.stage("train")) == records["train"]  # not rerun

    more = _pipeline(_recipe(tmp_path, epochs=2), "--workdir", work)
    assert more.returncode == 0, more.stderr
    assert _statuses(more.stdout) == {"expert": "done", "expert-val": "done", "train": "stale",
                                      "ship": "stale"}
    rerun = Runner(load(_recipe(tmp_path, epochs=2)), work)
    assert rerun.record(rerun.recipe.stage("train"))["epochs"] == 2  # from scratch, not resumed

    changed = _pipeline(_recipe(tmp_path, episodes=2), "--workdir", work)
    assert changed.returncode == 2 and changed.stdout == ""
    assert changed.stderr.count("\n") == 1 and "new --workdir" in changed.stderr


def test_a_stage_killed_midway_resumes_where_it_stopped(tmp_path):
    work = tmp_path / "work"
    recipe = _recipe(tmp_path, episodes=3)
    proc = subprocess.Popen([sys.executable, "-m", "stepnav.cli", "pipeline", str(recipe),
                             "--workdir", str(work), "--until", "expert"],
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                            start_new_session=True)
    log = work / "data" / "collect_log.jsonl"
    deadline = time.monotonic() + 300
    while time.monotonic() < deadline and not (log.is_file() and log.read_text().strip()):
        time.sleep(0.2)
    os.killpg(proc.pid, signal.SIGKILL)  # the runner and its collect, at once
    proc.wait()
    assert (work / "stages" / "expert.started.json").is_file()
    assert not (work / "stages" / "expert.json").exists()
    logged = len(log.read_text().splitlines())
    assert 1 <= logged < 3

    resumed = _pipeline(recipe, "--workdir", work, "--until", "expert")
    assert resumed.returncode == 0, resumed.stderr
    assert resumed.stdout.startswith("expert: resume (")
    record = json.loads((work / "stages" / "expert.json").read_text())
    assert record["resumed"] and record["trajectories_logged"] == 3


@pytest.mark.parametrize("body, reason", [
    ('name = "x"\nmethod = "stepnav"\n[[stages]]\nname = "a"\ncommand = "fly"\n',
     "command must be one of"),
    ('name = "x"\nmethod = "stepnav"\n[[stages]]\nname = "a"\ncommand = "collect"\n'
     'args = { out = "elsewhere" }\n', "'out' is set by the runner"),
    ('name = "x"\nmethod = "stepnav"\n[[stages]]\nname = "a"\ncommand = "ship"\n'
     'args = { checkpoint = "@train" }\n', "@train names no earlier stage"),
    ('name = "x"\nmethod = "stepnav"\n[[stages]]\nname = "a"\ncommand = "train"\n'
     '[[stages]]\nname = "a"\ncommand = "ship"\n', "taken by an earlier stage"),
    ('name = "x"\nmethod = "stepnav"\n[[stages]]\nname = "a"\ncommand = "train"\n'
     'args = { set = [] }\n', "or a list of them"),
    ('name = "x"\nmethod = "stepnav"\n', "has no [[stages]]"),
    ('name = "x"\nmethod = "stepnav"\n[sets]\nm = "a=1"\n[[stages]]\nname = "a"\ncommand = "train"\n',
     "[sets] of bad.toml must name lists of FIELD=VALUE strings"),
    ('name = "x"\nmethod = "stepnav"\n[sets]\nm = ["a=1"]\n[[stages]]\nname = "a"\n'
     'command = "train"\nargs = { sets = ["n"] }\n', "sets names 'n', which [sets] does not define"),
    ('name = "x"\nmethod = ', "is not valid TOML"),
    ('method = "stepnav"\n[[stages]]\nname = "a"\ncommand = "train"\n', "needs a string 'name'"),
])
def test_a_bad_recipe_is_refused_with_the_reason(tmp_path, body, reason):
    path = tmp_path / "bad.toml"
    path.write_text(body)
    with pytest.raises(RecipeError, match=reason.replace("[", r"\[").replace("]", r"\]")):
        load(path)
    result = _pipeline(path, "--workdir", tmp_path / "work")
    assert result.returncode == 2 and reason in result.stderr
    assert result.stderr.count("\n") == 1 and not (tmp_path / "work").exists()


def test_named_set_lists_come_in_order_before_a_stages_own(tmp_path):
    path = tmp_path / "sets.toml"
    path.write_text('name = "x"\nmethod = "stepnav"\n[sets]\nmodel = ["frame_mlp=true", "difp=false"]\n'
                    'aug = ["augment.shift=3"]\n[[stages]]\nname = "a"\ncommand = "train"\n'
                    'args = { epochs = 1, sets = ["model", "aug"], set = ["cond_dim=16"] }\n'
                    '[[stages]]\nname = "b"\ncommand = "train"\nargs = { epochs = 1, set = '
                    '["frame_mlp=true", "difp=false", "augment.shift=3", "cond_dim=16"] }\n')
    recipe = load(path)
    a, b = recipe.stage("a"), recipe.stage("b")
    assert a.args == b.args and "sets" not in a.args
    runner = Runner(recipe, tmp_path / "work")
    argv = runner.argv(a)
    assert [v for k, v in zip(argv, argv[1:]) if k == "--set"] == [
        "frame_mlp=true", "difp=false", "augment.shift=3", "cond_dim=16"]


def test_a_missing_recipe_or_stage_is_one_line_before_anything_runs(tmp_path):
    missing = _pipeline(tmp_path / "none.toml")
    assert missing.returncode == 2 and "no such file" in missing.stderr
    until = _pipeline(_recipe(tmp_path), "--workdir", tmp_path / "work", "--until", "nowhere")
    assert until.returncode == 2 and "--until must name a stage" in until.stderr
    assert until.stderr.count("\n") == 1 and not (tmp_path / "work").exists()


def test_the_shipped_recipe_loads_and_chains_its_rounds():
    recipe = load(Path(__file__).resolve().parents[2] / "recipes" / "stepnav-sim.toml")
    runner = Runner(recipe, "runs/x")
    stages = {s.name: s for s in recipe.stages}
    assert runner.output(stages["ship"]) == Path("checkpoints/stepnav-sim.pt")
    assert "--checkpoints runs/x/ship0" in " ".join(runner.argv(stages["dagger1"]))
    starts = [s.args.get("start", 0) for s in recipe.stages if s.command == "collect"
              and s.args.get("split") == "train"]
    assert len(set(starts)) == len(starts)  # no round reuses another's seeds


def test_a_model_read_by_path_is_fingerprinted_by_its_bytes(tmp_path):
    model = tmp_path / "checkpoints" / "stepnav-sim.pt"
    model.parent.mkdir()
    model.write_bytes(b"first")
    path = tmp_path / "next.toml"
    path.write_text('name = "next"\nmethod = "stepnav"\n[[stages]]\nname = "drive"\ncommand = '
                    f'"collect"\nargs = {{ driver = "stepnav", checkpoints = "{model.parent}" }}\n'
                    '[[stages]]\nname = "tune"\ncommand = "train"\n'
                    f'args = {{ init = "{model}", epochs = 1 }}\n')
    runner = Runner(load(path), tmp_path / "work")
    before = runner.fingerprints()
    (model.parent / "other-sim.pt").write_bytes(b"another method's model")
    assert runner.fingerprints() == before  # a driver's folder counts by the driver's file
    model.write_bytes(b"second")
    after = runner.fingerprints()
    assert after["drive"] != before["drive"] and after["tune"] != before["tune"]


def test_the_readout_recipe_goes_on_from_the_shipped_model_one_change_apart():
    root = Path(__file__).resolve().parents[2]
    recipe = load(root / "recipes" / "stepnav-sim-readout.toml")
    shipped = load(root / "recipes" / "stepnav-sim.toml").stage("train3")
    control, readout = recipe.stage("train-control"), recipe.stage("train-readout")
    assert control.args["init"] == readout.args["warm_start"] == "checkpoints/stepnav-sim.pt"
    assert control.args["set"] == shipped.args["set"]  # an --init run keeps the config
    assert readout.args["set"] == control.args["set"] + ["field_readout=true"]
    same = {k: v for k, v in control.args.items() if k not in ("init", "set")}
    assert same == {k: v for k, v in readout.args.items() if k not in ("warm_start", "set")}
    augment = recipe.stage("train-augment")  # the augmentation's strengths alone differ
    assert augment.args["warm_start"] == "checkpoints/stepnav-sim.pt"
    assert same == {k: v for k, v in augment.args.items() if k not in ("warm_start", "set")}
    changed = [(a, b) for a, b in zip(control.args["set"], augment.args["set"]) if a != b]
    assert len(augment.args["set"]) == len(control.args["set"]) and changed
    assert all(a.startswith("augment.") and a.split("=")[0] == b.split("=")[0]
               and float(b.split("=")[1]) > float(a.split("=")[1]) for a, b in changed)
    runner = Runner(recipe, "runs/x")
    assert "--checkpoints checkpoints" in " ".join(runner.argv(recipe.stage("dagger4")))
    assert list(_input_files(control)) == ["checkpoints/stepnav-sim.pt"]  # read from the root


def test_a_stage_run_from_a_dirty_tree_is_said_in_words_on_the_card(tmp_path):
    import json

    runner = Runner(load(_recipe(tmp_path)), tmp_path / "work")
    stage = runner.recipe.stage("expert")
    path = runner.record_path(stage)
    path.parent.mkdir(parents=True)
    path.write_text(json.dumps({"fingerprint": "f" * 16, "commit": "abc123-dirty", "wall_s": 5.0}))
    notes = runner.card_notes()
    assert "| expert | `collect` | `ffffffffffffffff` | `abc123` (uncommitted changes) | 5 |" in notes
    assert "-dirty" not in notes and "the commit alone does not reproduce that stage" in notes


# StepNav's first round trains on every sample of the recipe's expert collection: 89,644
# (docs/training.md); its later rounds cap theirs with max_samples.
ROUND0_SAMPLES = 89_644
COMPARED = ("vint", "nomad", "navibridger", "flownav", "stepnav-nodifp", "stepnav-gaussian",
            "stepnav-regress", "stepnav-cfm", "stepnav-cfm-smooth", "stepnav-cfm-safe",
            "stepnav-ddim")


def _with_changes(cfg, own, base):
    """``cfg`` with every leaf field where ``own`` differs from ``base`` set to ``own``'s."""
    import dataclasses

    changes = {}
    for f in dataclasses.fields(own):
        a, b = getattr(own, f.name), getattr(base, f.name)
        if a != b:
            changes[f.name] = (_with_changes(getattr(cfg, f.name), a, b)
                               if dataclasses.is_dataclass(a) else a)
    return dataclasses.replace(cfg, **changes)


def test_the_shipped_recipe_trains_every_compared_method_from_scratch_at_stepnavs_budget():
    from stepnav import methods
    from stepnav.config import with_overrides

    recipe = load(Path(__file__).resolve().parents[2] / "recipes" / "stepnav-sim.toml")
    runner = Runner(recipe, "runs/x")
    lineage, stage = [], recipe.stage("ship").args["checkpoint"][1:]
    while stage:  # the shipped StepNav's train stages, last first
        lineage.append(recipe.stage(stage))
        stage = lineage[-1].args.get("init", "@")[1:]
    first = lineage[-1]
    budget = sum(s.args["epochs"] * s.args.get("max_samples", ROUND0_SAMPLES) for s in lineage)
    assert budget == 389_288 and "max_samples" not in first.args

    def config(s):
        return with_overrides(methods.get(s.args.get("method", recipe.method)).default_config(),
                              s.args.get("set", []))

    shipped, threads = {}, set()
    for s in recipe.stages:
        if s.command == "ship" and str(runner.output(s)).startswith("checkpoints/"):
            shipped[recipe.stage(s.args["checkpoint"][1:]).args.get("method", recipe.method)] = s
    for name in COMPARED:
        ship = shipped[name]
        assert runner.output(ship) == Path(f"checkpoints/{name}-sim.pt")
        assert ship.args["dtype"] == "float16"  # the 60 MB of checkpoints
        train = recipe.stage(ship.args["checkpoint"][1:])
        assert "init" not in train.args and "warm_start" not in train.args  # from scratch
        assert train.args["epochs"] * train.args["max_samples"] == budget, name
        for key in ("lr", "lr_schedule", "seed", "batch_size"):
            assert train.args.get(key) == first.args.get(key), (name, key)
        threads.add(train.args.get("threads"))  # speed only: the same count for every compared
        assert config(train).augment == config(first).augment, name  # the same frames
        if name.startswith("stepnav-"):  # StepNav's config but for the ablation's one change
            own, base = methods.get(name).default_config(), methods.get("stepnav").default_config()
            assert own != base and config(train) == _with_changes(config(first), own, base), name
            assert train.args.get("own_priors", 0) in (0, first.args["own_priors"]), name
    # StepNav itself at that budget, with the field's readout and without: one change apart
    plain, read = recipe.stage("train-stepnav"), recipe.stage("train-readout")
    for train in (plain, read):
        assert "init" not in train.args and train.args["epochs"] * train.args["max_samples"] == budget
        assert train.args["own_priors"] == first.args["own_priors"]
        threads.add(train.args.get("threads"))
    assert config(plain) == config(first) and not config(plain).field_readout
    assert config(read) == dataclasses.replace(config(first), field_readout=True)
    assert len(threads) == 1, threads


def test_a_stage_records_the_commit_of_the_code_it_ran_not_the_runners(tmp_path, monkeypatch):
    """The stages run ``python -m stepnav.cli`` in the runner's folder, which may hold a
    checkout other than the one the runner was imported from: the record names the stages'
    code, and a stage resumed on other code says where it started."""
    import json

    here = Runner(load(_recipe(tmp_path)), tmp_path / "work")
    from stepnav.checkpoint import git_commit

    assert here.code_commit() == git_commit()
    other = tmp_path / "checkout"
    (other / "stepnav").mkdir(parents=True)
    (other / "stepnav" / "__init__.py").write_text("")
    (other / "stepnav" / "checkpoint.py").write_text("def git_commit():\n    return 'f00d' * 10\n")
    monkeypatch.chdir(other)
    assert Runner(load(_recipe(tmp_path)), tmp_path / "work").code_commit() == "f00d" * 10
    record = here.record_path(here.recipe.stage("expert"))
    record.parent.mkdir(parents=True)
    record.write_text(json.dumps({"fingerprint": "f" * 16, "commit": "abc123", "wall_s": 5.0,
                                  "started_at_commit": "def456-dirty", "resumed": True}))
    assert "| `abc123`, started at `def456` (uncommitted changes) | 5 (its last run) |" in \
        here.card_notes()


def test_a_stage_cut_off_before_its_output_starts_again_on_the_code_that_resumes_it(tmp_path):
    from sim.pipelines.recipe import Stage, started_here

    first = {"fingerprint": "f" * 16, "logged_before": 3, "commit": "old"}
    train, collect = Stage("t", "train"), Stage("c", "collect")
    assert started_here(first, train, tmp_path / "t.pt", "new") == first | {"commit": "new"}
    (tmp_path / "t.pt").write_bytes(b"a checkpoint")
    assert started_here(first, train, tmp_path / "t.pt", "new") == first  # went on from it
    assert started_here(first, collect, tmp_path / "data", "new") == first
