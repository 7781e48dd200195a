"""stepnav hil: instant help, clear refusals, the keygen and the check suite's report."""

import json
import subprocess
import sys


def test_help_imports_nothing_heavy(cli):
    code = ("import sys; from stepnav import cli; cli.build_parser().parse_args(['hil', 'keygen', '--out', 'x']); "
            "print(sorted(m for m in ('mujoco', 'cv2', 'pymavlink', 'hil.bridge') if m in sys.modules))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]"
    r = cli("hil", "--help")
    for name in ("sim-vehicle", "run", "check", "stop", "keygen"):
        assert name in r.stdout


def test_run_says_the_navigator_is_unavailable_and_checks_its_checkpoint(cli, tmp_path):
    r = cli("hil", "run", "--connect", "udpout:127.0.0.1:9", "--checkpoint", str(tmp_path / "none.pt"))
    assert r.returncode == 2 and "does not exist" in r.stderr
    ckpt = tmp_path / "policy.pt"
    ckpt.write_bytes(b"\0")
    r = cli("hil", "run", "--connect", "udpout:127.0.0.1:9", "--checkpoint", str(ckpt))
    try:
        import stepnav.navigator  # noqa: F401
    except ImportError:
        assert r.returncode == 2 and "navigator is unavailable" in r.stderr


def test_keygen_writes_a_private_key_once(cli, tmp_path):
    path = tmp_path / "k"
    assert cli("hil", "keygen", "--out", str(path)).returncode == 0
    assert (path.stat().st_mode & 0o777) == 0o600 and len(bytes.fromhex(path.read_text().strip())) == 32
    r = cli("hil", "keygen", "--out", str(path))
    assert r.returncode == 2 and "--force" in r.stderr


def test_check_suite_passes_against_the_simulated_vehicle_and_writes_its_report(cli, vehicle, tmp_path, key_file):
    veh = vehicle("--world", "flat", "--key", str(key_file))
    out = tmp_path / "report"
    r = cli("hil", "check", "--connect", veh.connect, "--camera", veh.camera, "--key", str(key_file),
            "--require-signing", "--yes", "--out", str(out), timeout=120)
    assert r.returncode == 0, r.stdout + r.stderr
    report = json.loads((out / "report.json").read_text())
    checks = {c["name"]: c for c in report["checks"]}
    assert report["passed"] and report["signing"] and len(checks) == 7
    assert not any(c["skipped"] for c in checks.values())
    assert checks["heartbeat and link round trip"]["figures"]["rtt_median_ms"] < 50
    assert 0.8 < checks["setpoint-timeout stop"]["figures"]["stop_s"] < 2.0
    assert checks["heartbeat-loss stop"]["figures"]["mode_after"] == "HOLD"
    assert abs(checks["bounded motion at low speed"]["figures"]["measured_mean_mps"] - 0.3) < 0.05
    assert checks["camera frame rate and age"]["figures"]["rate_hz"] > 3
    md = (out / "report.md").read_text()
    assert "| setpoint-timeout stop | pass |" in md and "**PASS**" in md
    assert (out / "speed.png").read_bytes()[:4] == b"\x89PNG"
    print("\n" + md)
    s = veh.finish()
    assert s["setpoints_obeyed_unsigned"] == 0 and s["gcs_failsafes"] == 1 and not s["armed"]
