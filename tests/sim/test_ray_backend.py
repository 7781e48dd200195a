"""The Ray backend on a local Ray instance of two workers gives what the process pool gives:
the same summary, the same trajectory files, and the same resumption."""

import hashlib
import json

import pytest

ray = pytest.importorskip("ray")

from sim.pipelines.collect import collect  # noqa: E402
from sim.pipelines.evaluate import EvalSpec, read_episodes, run  # noqa: E402

SPEC = EvalSpec(methods=("expert",), tasks=("basic",), kinds=("indoor",), episodes=2, groups=2,
                max_plans=16)  # 4 s of driving an episode: enough to differ, if anything does
SEED = dict(kinds=["indoor"], split="train", episodes=1, start=8)  # a short expert episode


@pytest.fixture(scope="module")
def cluster():
    ray.init(num_cpus=2, include_dashboard=False, object_store_memory=128 * 2 ** 20)
    yield
    ray.shutdown()


def _digest(folder):
    h = hashlib.sha256()
    for f in sorted(folder.rglob("*")):
        if f.is_file():
            h.update(f.name.encode() + f.read_bytes())
    return h.hexdigest()


def _strip(rec):  # wall-clock figures are the only thing allowed to differ
    return {k: v for k, v in rec.items() if k != "plan_ms_median"}


def test_evaluation_on_ray_matches_the_process_pool_and_resumes(cluster, tmp_path):
    local = run(SPEC, tmp_path / "local", workers=1, progress=False)
    remote = run(SPEC, tmp_path / "ray", workers=2, progress=False, backend="ray")
    assert remote["cells"] == local["cells"]
    assert (json.loads((tmp_path / "ray" / "summary.json").read_text())["cells"]
            == json.loads((tmp_path / "local" / "summary.json").read_text())["cells"])
    a, b = read_episodes(tmp_path / "local"), read_episodes(tmp_path / "ray")
    assert {k: _strip(v) for k, v in a.items()} == {k: _strip(v) for k, v in b.items()}
    # an interrupted run: one episode logged, the other reruns, and only that one
    log = tmp_path / "ray" / "episodes.jsonl"
    first = log.read_text().splitlines()[0]
    log.write_text(first + "\n")
    again = run(SPEC, tmp_path / "ray", workers=2, progress=False, backend="ray")
    lines = log.read_text().splitlines()
    assert len(lines) == 2 and lines[0] == first and again["cells"] == local["cells"]


def test_collection_on_ray_writes_the_same_trajectory(cluster, tmp_path):
    local = collect(out=tmp_path / "local", workers=1, progress=False, **SEED)
    remote = collect(out=tmp_path / "ray", workers=2, progress=False, backend="ray", **SEED)
    assert remote == local == {"episodes": 1, "trajectories": 1, "failed": {}}
    name = "indoor_000008"
    assert _digest(tmp_path / "ray" / name) == _digest(tmp_path / "local" / name)
    assert ((tmp_path / "ray" / "collect_log.jsonl").read_text()
            == (tmp_path / "local" / "collect_log.jsonl").read_text())


def test_a_head_address_where_nothing_listens_is_one_line_naming_it(tmp_path):
    import socket
    import subprocess
    import sys

    with socket.socket() as s:  # a port that was free a moment ago
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    r = subprocess.run([sys.executable, "-m", "stepnav.cli", "eval", "--backend", "ray",
                        "--address", f"127.0.0.1:{port}", "--methods", "expert", "--tasks",
                        "basic", "--kinds", "indoor", "--episodes", "1", "--out",
                        str(tmp_path / "r"), "--no-progress"], capture_output=True, text=True,
                       timeout=120)
    assert r.returncode == 2 and r.stderr.count("\n") == 1, r.stderr
    assert f"--address 127.0.0.1:{port}: no Ray head answers there" in r.stderr
    assert "ray start --head" in r.stderr


def test_a_cluster_started_with_ray_start_runs_the_episodes(tmp_path):
    """The README's cluster path: a head started with ``ray start --head`` in its own process,
    joined with ``--address HOST:PORT``, runs the episodes and gives the records the process
    pool gives."""
    import os
    import secrets
    import shutil
    import socket
    import subprocess
    import sys
    from pathlib import Path

    ray_cli = Path(sys.executable).with_name("ray")
    assert ray_cli.is_file() or shutil.which("ray"), "the cluster extra installs the ray command"
    # `ray stop --force` below ends every Ray process here: the module's in-process cluster
    # (the `cluster` fixture, the tests before this one) is shut down first, not killed under it
    ray.shutdown()
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    import tempfile

    # Ray's sockets live under its temp folder, whose path may not pass 107 bytes
    temp = tempfile.mkdtemp(prefix="ray", dir="/tmp")
    # token authentication, the same token on the head and the client, as the README sets it up
    env = {**os.environ, "RAY_TMPDIR": temp, "RAY_AUTH_MODE": "token",
           "RAY_AUTH_TOKEN": secrets.token_hex(32)}
    start = subprocess.run([str(ray_cli), "start", "--head", "--port", str(port), "--num-cpus", "2",
                            "--include-dashboard", "false", "--temp-dir", temp,
                            "--disable-usage-stats"],
                           capture_output=True, text=True, timeout=120, env=env)
    assert start.returncode == 0, start.stdout + start.stderr
    address = f"127.0.0.1:{port}"
    evaluate = [sys.executable, "-m", "stepnav.cli", "eval", "--backend", "ray", "--address", address,
                "--methods", "expert", "--tasks", "basic", "--kinds", "indoor", "--episodes", "1",
                "--workers", "1", "--out", str(tmp_path / "r"), "--no-progress"]
    try:
        # a client without the token: refused in one line that says what to set
        bare = {k: v for k, v in env.items() if k not in ("RAY_AUTH_MODE", "RAY_AUTH_TOKEN")}
        r = subprocess.run(evaluate, capture_output=True, text=True, timeout=300, env=bare)
        assert r.returncode == 2 and r.stderr.count("\n") == 1, r.stderr[-3000:]
        assert f"--address {address}: the Ray cluster refused this client's token" in r.stderr
        r = subprocess.run(evaluate, capture_output=True, text=True, timeout=300, env=env)
        assert r.returncode == 0, r.stdout[-2000:] + r.stderr[-3000:]
    finally:
        subprocess.run([str(ray_cli), "stop", "--force"], capture_output=True, timeout=120, env=env)
        shutil.rmtree(temp, ignore_errors=True)
    local = run(EvalSpec(methods=("expert",), tasks=("basic",), kinds=("indoor",), episodes=1),
                tmp_path / "local", workers=1, progress=False)
    a, b = read_episodes(tmp_path / "local"), read_episodes(tmp_path / "r")
    assert {k: _strip(v) for k, v in a.items()} == {k: _strip(v) for k, v in b.items()}
    assert local["cells"]
