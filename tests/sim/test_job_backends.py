"""Choosing where jobs run: the local backend never imports Ray, its workers run torch on one
thread each, and bad choices are named."""

import json
import subprocess
import sys
from pathlib import Path

import pytest

from sim.pipelines.jobs import run_logged

LOCAL_RUN = """
import sys
from sim.pipelines.evaluate import EvalSpec, run
import stepnav.cli, sim.pipelines.collect
spec = EvalSpec(methods=("expert",), tasks=("basic",), kinds=("indoor",), episodes=1,
                groups=1, max_plans=3)
payload = run(spec, sys.argv[1], workers=1, progress=False)
assert payload["cells"]["expert|5|basic|indoor"]["episodes"] == 1
print("ray imported:", "ray" in sys.modules)
"""


def test_the_local_backend_never_imports_ray(tmp_path):
    r = subprocess.run([sys.executable, "-c", LOCAL_RUN, str(tmp_path)], capture_output=True,
                       text=True, timeout=300)
    assert r.returncode == 0, r.stderr[-2000:]
    assert "ray imported: False" in r.stdout


def _torch_threads(job):
    """Run in a worker: whether torch was imported before the job, then its thread count."""
    before = "torch" in sys.modules
    import torch

    return {"job": job, "torch_before": before, "threads": torch.get_num_threads()}


def test_each_of_several_local_workers_runs_torch_on_one_thread(tmp_path):
    recs = list(run_logged(_torch_threads, [1, 2], tmp_path / "log.jsonl", 2, 2, "x", False))
    assert sorted(r["job"] for r in recs) == [1, 2]
    # The pool's initialiser pins the threads without importing torch itself.
    assert all(r["threads"] == 1 and not r["torch_before"] for r in recs), recs


def _drain(**kw):
    return list(run_logged(str, [1, 2], kw.pop("log"), 1, 2, "x", False, **kw))


def test_bad_backends_and_addresses_are_named(tmp_path):
    log = tmp_path / "log.jsonl"
    with pytest.raises(ValueError, match="backend must be one of local, ray, got 'foo'"):
        _drain(log=log, backend="foo")
    with pytest.raises(ValueError, match="address '127.0.0.1:6379' names a Ray cluster: it "
                                         "needs backend 'ray'"):
        _drain(log=log, address="127.0.0.1:6379")
    assert not log.exists()  # refused before anything ran


def test_ray_missing_says_which_extra_to_install(tmp_path, monkeypatch):
    monkeypatch.setitem(sys.modules, "ray", None)  # `import ray` now fails as if not installed
    with pytest.raises(ImportError, match=r"pip install '\.\[cluster\]'"):
        _drain(log=tmp_path / "log.jsonl", backend="ray")


def test_the_command_line_names_the_argument(tmp_path):
    r = subprocess.run([sys.executable, "-m", "stepnav.cli", "eval", "--methods", "expert",
                        "--out", str(tmp_path), "--backend", "foo"], capture_output=True,
                       text=True, timeout=120)
    assert r.returncode == 2 and "backend must be one of local, ray, got 'foo'" in r.stderr


def _double(job):
    return {"key": job, "value": 2 * job}


def test_a_record_cut_short_by_a_kill_is_dropped_before_the_next_is_appended(tmp_path):
    """A log whose last line lost its newline (the writer was killed mid-line): the next run
    cuts it back to the last complete line, reruns that job, and every line parses again."""
    from sim.pipelines.jobs import drop_partial_line, read_jsonl

    log = tmp_path / "episodes.jsonl"
    log.write_text('{"key": 1, "value": 2}\n{"key": 2, "val')
    assert set(read_jsonl(log, "key")) == {1}
    done = list(run_logged(_double, [2, 3], log, workers=1, total=3, desc="x", progress=False))
    assert [r["key"] for r in done] == [2, 3]
    lines = log.read_text().splitlines()
    assert [json.loads(line)["key"] for line in lines] == [1, 2, 3]
    drop_partial_line(log)  # a complete log is left as it is
    assert log.read_text().splitlines() == lines
    only = tmp_path / "only.jsonl"
    only.write_text('{"key": 1')  # nothing complete at all
    drop_partial_line(only)
    assert only.read_text() == ""


def _children(pid: int) -> list[int]:
    out = []
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            fields = stat.read_text().rsplit(")", 1)[1].split()
        except OSError:
            continue
        if int(fields[1]) == pid:
            out.append(int(stat.parent.name))
    return out


def _running(pid: int) -> bool:
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except OSError:
        return False
    return state != "Z"


POOL_SCRIPT = """
import sys, time
from pathlib import Path
from sim.pipelines.jobs import run_logged
for _ in run_logged(time.sleep, [60, 60], Path(sys.argv[1]), workers=2, total=2, desc="x",
                    progress=False):
    pass
"""


def test_pool_workers_stop_when_their_run_is_killed(tmp_path):
    """SIGKILL the parent of a 2-worker pool in the middle of its jobs: the workers, whose
    parent is gone, exit within seconds instead of finishing their jobs."""
    import signal
    import time

    parent = subprocess.Popen([sys.executable, "-c", POOL_SCRIPT, str(tmp_path / "log.jsonl")])
    deadline = time.monotonic() + 60
    workers = []
    while time.monotonic() < deadline and len(workers) < 2:
        time.sleep(0.2)
        workers = [p for p in _children(parent.pid) if _running(p)]
    assert len(workers) >= 2, "the pool did not start"
    time.sleep(1.0)  # both are inside their 60 s job now
    parent.send_signal(signal.SIGKILL)
    parent.wait()
    deadline = time.monotonic() + 10
    while time.monotonic() < deadline and any(_running(p) for p in workers):
        time.sleep(0.2)
    assert not any(_running(p) for p in workers)
