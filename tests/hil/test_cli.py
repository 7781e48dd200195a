"""stepnav hil: instant help, clear refusals, the keygen and the check suite's report."""

import json
import subprocess
import sys

import pytest


def test_help_imports_nothing_heavy(cli):
    code = ("import sys; from stepnav import cli; cli.build_parser().parse_args(['hil', 'keygen', '--out', 'x']); "
            "print(sorted(m for m in ('mujoco', 'cv2', 'pymavlink', 'hil.bridge') if m in sys.modules))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]"
    r = cli("hil", "--help")
    for name in ("sim-vehicle", "run", "check", "stop", "keygen"):
        assert name in r.stdout


def test_run_refuses_a_missing_checkpoint_method_goal_or_camera_before_connecting(
        cli, stepnav_in_process, tmp_path):
    link = ("hil", "run", "--connect", "udpout:127.0.0.1:9", "--camera", "http://127.0.0.1:9/x")
    r = cli(*link, "--checkpoints", str(tmp_path))  # the real process: one line, exit 2
    assert r.returncode == 2 and "does not exist" in r.stderr and "stepnav-sim.pt" in r.stderr
    assert r.stderr.count("\n") == 1 and "Traceback" not in r.stderr
    cli = stepnav_in_process  # the other cases in this process
    r = cli(*link, "--checkpoint", str(tmp_path / "none.pt"))
    assert r.returncode == 2 and "--checkpoint" in r.stderr and "does not exist" in r.stderr
    r = cli(*link, "--method", "nope")
    assert r.returncode == 2 and "method must be one of" in r.stderr
    for sim_only in ("stepnav-mapfield", "stepnav-mapfield-static"):
        r = cli(*link, "--method", sim_only)
        assert r.returncode == 2 and f"--method {sim_only} plans on the simulator's map" in r.stderr
    for needs_depth in ("stepnav-depthfield", "stepnav-depthrelax", "stepnav-depthsafe"):
        r = cli(*link, "--method", needs_depth)
        assert r.returncode == 2 and f"--method {needs_depth} reads a depth camera: give --depth URL" in r.stderr
    r = cli("hil", "check", "--connect", "udpout:127.0.0.1:9", "--depth", "http://127.0.0.1:9/depth",
            "--out", str(tmp_path / "r"))
    assert r.returncode == 2 and "--depth needs --camera" in r.stderr
    r = cli(*link, "--goal", "3")
    assert r.returncode == 2 and "--goal must be X,Y" in r.stderr
    # beyond the trained goal range every plan is rejected and the robot sits: refused, with
    # the way to go there
    r = cli(*link, "--goal", "300,0")
    assert r.returncode == 2 and "Traceback" not in r.stderr
    assert ("--goal: the goal lies 300.0 m from the start, beyond the 8 m goal range the policy "
            "was trained on: give subgoals in between (repeat --goal X,Y)") in r.stderr
    r = cli(*link, "--goal", "6,0", "--goal", "6,9")
    assert r.returncode == 2 and "subgoal 2 lies 9.0 m from the one before" in r.stderr
    r = cli(*link, "--command-latency", "-0.1")
    assert r.returncode == 2 and "--command-latency must be in [0, 1) s" in r.stderr
    r = cli("hil", "run", "--connect", "udpout:127.0.0.1:9")
    assert r.returncode == 2 and "--camera is required" in r.stderr
    bad = tmp_path / "policy.pt"
    bad.write_bytes(b"\0")
    r = cli(*link, "--checkpoint", str(bad))
    assert r.returncode == 2 and "could not be read" in r.stderr


@pytest.mark.wallclock
@pytest.mark.parametrize("method", ["stepnav", "stepnav-depthsafe"])
def test_run_drives_the_navigator_with_a_checkpoint_over_mavlink(cli, vehicle, tmp_path, method):
    """The wiring from the command line through ``--checkpoint``, the policy and the Navigator
    to setpoints the vehicle obeys, with an untrained StepNav checkpoint written here (and, for
    ``stepnav-depthsafe``, the vehicle's depth over ``--depth``, without which its plans raise
    and the run fails): the test
    is about the path a file takes, not about driving well (tests/hil/test_loop.py drives the
    shipped checkpoint to a subgoal)."""
    from stepnav import checkpoint, methods
    from stepnav.config import to_dict
    from stepnav.nets.normalisation import Normalisation

    spec = methods.get("stepnav")
    config, norm = spec.default_config(), Normalisation()
    path = tmp_path / "untrained.pt"
    checkpoint.save(path, {"method": "stepnav", "config": to_dict(config), "normalisation": to_dict(norm),
                           "model": spec.build_model(config, norm).state_dict()})
    depth = method.endswith("depthsafe")
    veh = vehicle("--world", "flat", "--param", "FS_GCS_ENABLE=1", "--param", "FS_GCS_TIMEOUT=2",
                  *(["--depth"] if depth else []))
    out = tmp_path / "run.json"
    r = cli("hil", "run", "--connect", veh.connect, "--camera", veh.camera, "--checkpoint", str(path),
            "--method", method, *(["--depth", veh.depth] if depth else []),
            "--device", "cpu", "--goal", "3,1", "--max-plans", "12", "--arm", "--out", str(out), timeout=120)
    result = json.loads(out.read_text())
    assert r.returncode == (0 if result["outcome"] == "success" else 1), r.stderr[-2000:]
    assert result["outcome"] in ("success", "timeout") and result["plans"] <= 12
    assert result["goal"] == [3.0, 1.0]  # the start is the origin, facing +x
    assert result["plan_ms_median"] > 0 and result["ticks"] >= result["plans"]
    # the tracker compensated the link's latency, measured by TIMESYNC: on loopback, under 50 ms
    assert 0 < result["command_latency_s"] < 0.05
    s = veh.finish()
    assert s["arms"] == 1 and s["disarms"] == 1 and not s["armed"]
    assert s["setpoints_obeyed"] > 50 and s["gcs_failsafes"] == 0


def test_keygen_writes_a_private_key_once(cli, tmp_path):
    path = tmp_path / "k"
    assert cli("hil", "keygen", "--out", str(path)).returncode == 0
    assert (path.stat().st_mode & 0o777) == 0o600 and len(bytes.fromhex(path.read_text().strip())) == 32
    r = cli("hil", "keygen", "--out", str(path))
    assert r.returncode == 2 and "--force" in r.stderr


@pytest.mark.wallclock
def test_check_suite_passes_against_the_simulated_vehicle_and_writes_its_report(cli, vehicle, tmp_path, key_file):
    veh = vehicle("--world", "flat", "--key", str(key_file), "--param", "FS_GCS_ENABLE=1", "--param", "FS_GCS_TIMEOUT=2")
    out = tmp_path / "report"
    r = cli("hil", "check", "--connect", veh.connect, "--camera", veh.camera, "--key", str(key_file),
            "--require-signing", "--yes", "--out", str(out), timeout=120)
    assert r.returncode == 0, r.stdout + r.stderr
    report = json.loads((out / "report.json").read_text())
    checks = {c["name"]: c for c in report["checks"]}
    assert report["passed"] and report["signing"] and len(checks) == 7
    assert not any(c["skipped"] for c in checks.values())
    assert checks["heartbeat and link round trip"]["figures"]["rtt_median_ms"] < 50
    # ArduPilot Rover's 3 s GUIDED timeout, and the 2 s FS_GCS_TIMEOUT read from the vehicle
    assert 2.8 < checks["setpoint-timeout stop"]["figures"]["stop_s"] < 4.0
    hb = checks["heartbeat-loss stop"]["figures"]
    assert hb["mode_after"] == "HOLD" and hb["fs_gcs_enable"] == 1 and hb["fs_gcs_timeout_s"] == 2
    # the vehicle's silence began at the last heartbeat, up to a 1 Hz period before the mute
    assert 1.0 < hb["left_guided_s"] < 3.5 and hb["stop_s"] < hb["left_guided_s"] + 1.0
    assert abs(checks["bounded motion at low speed"]["figures"]["measured_mean_mps"] - 0.3) < 0.05
    assert checks["camera frame rate and age"]["figures"]["rate_hz"] > 3
    md = (out / "report.md").read_text()
    assert "| setpoint-timeout stop | pass |" in md and "**PASS**" in md
    assert (out / "speed.png").read_bytes()[:4] == b"\x89PNG"
    print("\n" + md)
    s = veh.finish()
    assert s["setpoints_obeyed_unsigned"] == 0 and s["gcs_failsafes"] == 1 and not s["armed"]


def test_sim_vehicle_refuses_a_bad_scene_request(cli):
    base = ("hil", "sim-vehicle", "--listen", "udpin:127.0.0.1:0", "--camera-port", "-1", "--scene", "indoor")
    r = cli(*base, "--randomization", "nope", timeout=60)
    assert r.returncode == 2 and "randomization must be one of" in r.stderr
    r = cli(*base, "--seed", "-1", timeout=60)
    assert r.returncode == 2 and "seed must be a non-negative integer" in r.stderr
    r = cli(*base, "--camera-quality", "0", timeout=60)
    assert r.returncode == 2 and "--camera-quality must be a JPEG quality in [1, 100], got 0" \
        in r.stderr and r.stderr.count("\n") == 1
    r = cli("hil", "eval", "--camera-jpeg", "101", "--out", "runs/never", timeout=60)
    assert r.returncode == 2 and "--camera-jpeg must be a JPEG quality in [1, 100], got 101" \
        in r.stderr and r.stderr.count("\n") == 1


def test_link_arguments_are_refused_in_one_line_before_anything_connects(cli, stepnav_in_process, tmp_path):
    """A connection string, a key or a port that cannot work is named at once (not after the
    10 s connect timeout, and not as a traceback), by every command that takes it."""
    import time

    loose = tmp_path / "loose.key"
    link_key = tmp_path / "short.key"
    link_key.write_text("abcd\n")
    link_key.chmod(0o600)
    loose.write_text("00" * 32 + "\n")
    loose.chmod(0o644)
    cases = [
        (["--connect", "udpout:127.0.0.1:99999"], "the port of --connect must be in [1, 65535], got '99999'"),
        (["--connect", "foo:bar"], "--connect must be udpin:HOST:PORT, udpout:HOST:PORT, tcp:HOST:PORT or "
                                   "a serial DEVICE[,BAUD] such as /dev/ttyTHS0,921600, got 'foo:bar'"),
        (["--connect", "/dev/ttyTHS9,921600"], "--connect: serial device '/dev/ttyTHS9' does not exist"),
        (["--connect", "/dev/null,fast"], "the baud rate after the comma must be a positive integer"),
        (["--connect", "udpout:127.0.0.1:9", "--key", str(tmp_path / "none.key")],
         f"--key: key file {str(tmp_path / 'none.key')!r} does not exist"),
        (["--connect", "udpout:127.0.0.1:9", "--key", str(link_key)], "must hold 32 raw bytes or 64 hex digits"),
        (["--connect", "udpout:127.0.0.1:9", "--key", str(loose)], "accessible by group or others; chmod 600"),
    ]
    for command in (("hil", "stop"), ("hil", "check", "--out", str(tmp_path / "r"))):
        for i, (args, message) in enumerate(cases):  # the first in a real process, then in this one
            t0 = time.monotonic()
            r = (cli if i == 0 else stepnav_in_process)(*command, *args, timeout=60)
            assert r.returncode == 2 and message in r.stderr, (command, args, r.stderr)
            assert "Traceback" not in r.stderr and len(r.stderr.strip().splitlines()) == 1
            assert time.monotonic() - t0 < 8
    r = cli("hil", "check", "--connect", "udpout:127.0.0.1:9", "--require-signing", "--out", str(tmp_path / "r"))
    assert r.returncode == 2 and "refusing to run unsigned" in r.stderr
    assert not (tmp_path / "r" / "report.json").exists()  # nothing ran, so nothing was reported


def test_sim_vehicle_names_a_port_or_parameter_it_cannot_take(cli, stepnav_in_process):
    import socket

    udp = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    udp.bind(("127.0.0.1", 0))
    tcp = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
    tcp.bind(("127.0.0.1", 0))
    tcp.listen(1)
    busy_udp, busy_tcp = udp.getsockname()[1], tcp.getsockname()[1]
    base = ("hil", "sim-vehicle", "--world", "flat")
    cases = [
        (["--listen", f"udpin:127.0.0.1:{busy_udp}", "--camera-port", "-1"],
         f"--listen: cannot serve on 127.0.0.1:{busy_udp}: Address already in use"),
        (["--listen", "udpin:127.0.0.1:0", "--camera-port", str(busy_tcp)],
         f"--camera-port: cannot serve on 127.0.0.1:{busy_tcp}: Address already in use"),
        # 192.0.2.1 is TEST-NET-1: never an address of this machine
        (["--listen", "udpin:192.0.2.1:14550", "--camera-port", "-1", "--unsigned"],
         "--listen: cannot serve on 192.0.2.1:14550: Cannot assign requested address"),
        (["--listen", "udpin:127.0.0.1:0", "--camera-port", "99999"], "--camera-port must be in [0, 65535], got 99999"),
        (["--listen", "udp:127.0.0.1:0"], "--listen must be udpin:HOST:PORT (port 0 picks a free one)"),
        (["--listen", "udpin:127.0.0.1:70000"], "the port of --listen must be in [0, 65535], got '70000'"),
        (["--param", "FS_GCS_TIMEOUT=1"], "--param: FS_GCS_TIMEOUT must be in [2, 120], got '1'"),
        (["--param", "FS_ACTION=1"], "--param: FS_ACTION must be one of 0, 2 here, got '1'"),
        (["--param", "FS_TIMEOUT=3"], "--param: parameter must be one of ['ATC_STR_RAT_MAX', 'CRUISE_SPEED'"),
        (["--param", "FS_GCS_ENABLE"], "--param must be NAME=VALUE, got 'FS_GCS_ENABLE'"),
        (["--origin", "47,8"], "--origin must be LAT,LON,ALT in degrees and metres, got '47,8'"),
        (["--origin", "95,8,0"], "--origin must be LAT,LON,ALT with latitude in (-90, 90)"),
        (["--setpoint-timeout", "0"], "--setpoint-timeout must be a positive number, got 0"),
    ]
    try:
        for i, (args, message) in enumerate(cases):  # the first in a real process, then in this one
            r = (cli if i == 0 else stepnav_in_process)(*base, *args, timeout=60)
            assert r.returncode == 2 and message in r.stderr, (args, r.stderr)
            # one error line; --unsigned off loopback also warns, on its own line
            lines = [ln for ln in r.stderr.strip().splitlines() if " hil WARNING --listen " not in ln]
            assert "Traceback" not in r.stderr and len(lines) == 1, r.stderr
    finally:
        udp.close()
        tcp.close()


@pytest.mark.wallclock
def test_check_without_confirmation_is_incomplete_not_passed(cli, vehicle, tmp_path):
    """Motion unconfirmed, three checks do not run: they are SKIPPED, named on the console with
    the reason, and the verdict is INCOMPLETE (exit 3), never PASS."""
    veh = vehicle("--world", "flat")
    out = tmp_path / "report"
    r = cli("hil", "check", "--connect", veh.connect, "--camera", veh.camera, "--out", str(out),
            timeout=120, stdin=subprocess.DEVNULL)
    assert r.returncode == 3, r.stdout + r.stderr
    report = json.loads((out / "report.json").read_text())
    assert report["verdict"] == "INCOMPLETE" and report["passed"] is False
    skipped = [c["name"] for c in report["checks"] if c["skipped"]]
    assert skipped == ["bounded motion at low speed", "setpoint-timeout stop", "heartbeat-loss stop"]
    assert all(c["passed"] is None for c in report["checks"] if c["skipped"])
    assert all(c["passed"] is True for c in report["checks"] if not c["skipped"])
    for name in skipped:
        assert f"SKIPPED: {name}: motion not confirmed (answer y, or pass --yes)" in r.stdout
    assert "4/7 checks passed, 3 skipped, overall INCOMPLETE" in r.stdout
    md = (out / "report.md").read_text()
    assert "**INCOMPLETE**" in md and "| heartbeat-loss stop | SKIPPED |" in md and "PASS" not in md
    s = veh.finish()
    assert s["setpoints_obeyed"] == 0 or s["arms"] == 1  # it armed, and never drove


def test_signing_is_the_default_on_a_link_that_leaves_the_machine(cli, tmp_path):
    """Unsigned, anyone who reaches the link drives the robot: off loopback a key is required,
    --unsigned opts out with a warning, and an e-stop is never refused (only warned of)."""
    far = "udpout:192.0.2.1:14550"  # TEST-NET-1: off this machine, and nobody answers
    r = cli("hil", "check", "--connect", far, "--out", str(tmp_path / "r"))
    assert r.returncode == 2 and f"--connect '{far}' leaves this machine: give --key" in r.stderr
    assert "or pass --unsigned" in r.stderr
    r = cli("hil", "run", "--connect", far, "--camera", "http://127.0.0.1:9/x")
    assert r.returncode == 2 and "leaves this machine: give --key" in r.stderr
    r = cli("hil", "sim-vehicle", "--listen", "udpin:0.0.0.0:0", "--camera-port", "-1", timeout=60)
    assert r.returncode == 2 and "--listen 'udpin:0.0.0.0:0' leaves this machine" in r.stderr
    r = cli("hil", "stop", "--connect", far, "--retries", "1", timeout=60)
    assert r.returncode == 1 and "leaves this machine unsigned" in r.stderr
    assert "no disarm acknowledgement after 1 tries" in r.stdout
    proc = subprocess.Popen([sys.executable, "-m", "stepnav.cli", "hil", "sim-vehicle", "--world", "flat",
                             "--listen", "udpin:0.0.0.0:0", "--camera-port", "-1", "--unsigned"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        info = json.loads(proc.stdout.readline())
        assert info["signing"] is False and info["mavlink"].startswith("udpin:0.0.0.0:")
    finally:
        proc.terminate()
        _, err = proc.communicate(timeout=20)
    assert "leaves this machine unsigned (--unsigned): anyone who can reach it" in err
