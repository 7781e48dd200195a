"""The pre-field-trial validation suite: ``stepnav hil check`` against any MAVLink base.

Each check returns figures and a verdict; the suite writes report.json, report.md and a plot of
commanded against measured speed. Motion checks run only after confirmation (or ``--yes``).
"""

from __future__ import annotations

import json
import logging
import math
import statistics
import time
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Callable

import cv2
import numpy as np

from hil.bridge import BridgeConfig, MavlinkBase
from hil.camera import CameraConfig
from hil.link import MODE_GUIDED, MODE_NAMES
from stepnav import atomic

log = logging.getLogger("hil.check")


@dataclass(frozen=True)
class CheckConfig:
    """Bounds of the checks and their pass limits.

    Motion stays below ``speed`` (0.3 m/s) and within ``distance`` (1.0 m) per drive. A stop
    must come within ``stop_limit`` (4.0 s: ArduPilot Rover's fixed 3 s GUIDED timeout and a
    second to brake) of the lost setpoints. Of the lost heartbeats, the vehicle must leave
    GUIDED within its own FS_GCS_TIMEOUT (read from it) plus ``heartbeat_margin`` (1.5 s: a
    heartbeat period and its jitter), and be at rest ``stopped_within`` (1.0 s) after that; a
    vehicle whose GCS failsafe is off (FS_GCS_ENABLE 0, ArduPilot's default) fails the check,
    since it would drive on. Where the vehicle has no such parameters, ``heartbeat_stop_limit``
    stands in for the timeout and the margin.
    """

    speed: float = 0.3
    distance: float = 1.0
    rtt_samples: int = 20
    rtt_limit: float = 0.05  # s, median round trip
    speed_tolerance: float = 0.25  # fraction of the commanded speed, steady state
    stop_limit: float = 4.0
    heartbeat_margin: float = 1.5
    heartbeat_stop_limit: float = 6.5
    stopped_within: float = 1.0
    stopped_speed: float = 0.05  # m/s
    camera_seconds: float = 2.0
    camera_min_hz: float = 2.0
    latency_limit: float = 0.1  # s, 95th percentile frame -> setpoint, policy excluded

    def __post_init__(self) -> None:
        if not (math.isfinite(self.speed) and 0 < self.speed <= 1.0):
            raise ValueError(f"speed must be in (0, 1] m/s for a bounded test, got {self.speed!r}")
        if not (math.isfinite(self.distance) and 0 < self.distance <= 5.0):
            raise ValueError(f"distance must be in (0, 5] m, got {self.distance!r}")
        if not isinstance(self.rtt_samples, int) or self.rtt_samples < 1:
            raise ValueError(f"rtt_samples must be a positive integer, got {self.rtt_samples!r}")


def _result(name: str, passed: bool | None, figures: dict, detail: str = "") -> dict:
    """One check's record; ``passed`` None is a check that did not run (``skipped``), which
    neither passes nor fails and leaves the suite's verdict incomplete."""
    return {"name": name, "passed": bool(passed) if passed is not None else None,
            "skipped": passed is None, "figures": figures, "detail": detail}


def outcome(check: dict) -> str:
    return "SKIPPED" if check["skipped"] else ("pass" if check["passed"] else "**FAIL**")


def verdict(checks: list[dict]) -> str:
    """FAIL if any check failed; else INCOMPLETE if any was skipped; else PASS."""
    if any(c["passed"] is False for c in checks):
        return "FAIL"
    return "INCOMPLETE" if any(c["skipped"] for c in checks) else "PASS"


def _percentile(values, q: float) -> float:
    return float(np.percentile(values, q)) if len(values) else math.nan


def check_link(base: MavlinkBase, cfg: CheckConfig, connect_s: float) -> dict:
    rtts, lost = [], 0
    for _ in range(cfg.rtt_samples):
        try:
            rtts.append(base.round_trip(timeout=0.5))
        except TimeoutError:
            lost += 1
    v = base.vehicle
    figures = {"connect_s": round(connect_s, 3), "vehicle_type": v["type"],
               "mode": MODE_NAMES.get(v["mode"], v["mode"]),
               "rtt_median_ms": round(1e3 * statistics.median(rtts), 3) if rtts else None,
               "rtt_p95_ms": round(1e3 * _percentile(rtts, 95), 3) if rtts else None,
               "rtt_max_ms": round(1e3 * max(rtts), 3) if rtts else None,
               "timesync_lost": lost, "timesync_sent": cfg.rtt_samples}
    ok = bool(rtts) and statistics.median(rtts) < cfg.rtt_limit
    return _result("heartbeat and link round trip", ok, figures,
                   f"median TIMESYNC round trip below {cfg.rtt_limit * 1e3:.0f} ms")


def check_arming(base: MavlinkBase) -> dict:
    t0 = time.monotonic()
    try:
        base.set_mode(MODE_GUIDED)
        t_mode = time.monotonic() - t0
        base.arm()
        t_arm = time.monotonic() - t0 - t_mode
    except (TimeoutError, RuntimeError) as exc:
        return _result("mode switch and arming", False, {}, str(exc))
    hb0 = base.vehicle["heartbeat"]
    deadline = time.monotonic() + 2.5
    while time.monotonic() < deadline and base.vehicle["heartbeat"] <= hb0:
        time.sleep(0.01)
    v = base.vehicle
    ok = v["armed"] and v["mode"] == MODE_GUIDED and v["heartbeat"] > hb0
    return _result("mode switch and arming", ok,
                   {"mode_ack_s": round(t_mode, 3), "arm_ack_s": round(t_arm, 3),
                    "heartbeat_armed": v["armed"], "heartbeat_mode": MODE_NAMES.get(v["mode"], v["mode"])},
                   "GUIDED and armed acknowledged and confirmed by the next HEARTBEAT")


def _drive(base: MavlinkBase, v: float, seconds: float, trace: list, t0: float, start=None,
           bound: float = math.inf, until=None) -> float:
    """Command v for up to ``seconds`` (stopping early past ``bound`` metres or when ``until(obs)``)."""
    t_end = time.monotonic() + seconds
    start = base.observe().pose[:2] if start is None else start
    while time.monotonic() < t_end:
        base.command(v, 0.0)
        obs = base.observe()
        trace.append((time.monotonic() - t0, v, float(obs.velocity[0])))
        if np.hypot(*(obs.pose[:2] - start)) >= bound or (until is not None and until(obs)):
            break
        time.sleep(0.02)
    return time.monotonic()


def check_motion(base: MavlinkBase, cfg: CheckConfig, trace: list, t0: float) -> dict:
    start = base.observe().pose[:2].copy()
    t_start = time.monotonic()
    _drive(base, cfg.speed, cfg.distance / cfg.speed, trace, t0, start, bound=cfg.distance)
    base.stop()
    t_stop = time.monotonic()
    _drive(base, 0.0, 1.0, trace, t0, until=lambda o: abs(o.velocity[0]) < cfg.stopped_speed)
    travelled = float(np.hypot(*(base.observe().pose[:2] - start)))
    steady = [m for t, c, m in trace if c > 0 and t - (t_start - t0) > 0.6 and t <= t_stop - t0]
    mean = float(np.mean(steady)) if steady else math.nan
    err = abs(mean - cfg.speed) / cfg.speed if steady else math.inf
    ok = err <= cfg.speed_tolerance and travelled <= cfg.distance + 0.3
    return _result("bounded motion at low speed", ok,
                   {"commanded_mps": cfg.speed, "measured_mean_mps": round(mean, 4),
                    "relative_error": round(err, 4), "travelled_m": round(travelled, 3),
                    "bound_m": cfg.distance, "samples": len(steady)},
                   f"steady-state speed within {cfg.speed_tolerance:.0%} of the command")


def _stop_time(base: MavlinkBase, cfg: CheckConfig, trace: list, t0: float, mute: dict,
               limit: float) -> tuple[float, dict]:
    """Drive at speed, withhold what ``mute`` names, time until the measured speed is ~0."""
    start = base.observe().pose[:2].copy()
    _drive(base, cfg.speed, 3.0, trace, t0, start, bound=cfg.distance / 2,
           until=lambda o: o.velocity[0] > 0.6 * cfg.speed)
    t_cut = time.monotonic()
    base.mute(seconds=limit + 1.0, **mute)
    stopped = math.nan
    while time.monotonic() - t_cut < limit + 1.0:
        base.command(cfg.speed, 0.0)  # the bridge still wants to drive: only the vehicle can stop it
        obs = base.observe()
        trace.append((time.monotonic() - t0, math.nan, float(obs.velocity[0])))
        if abs(obs.velocity[0]) < cfg.stopped_speed and obs.stamp > t_cut:
            stopped = obs.stamp - t_cut
            break
        time.sleep(0.01)
    base.mute(heartbeat=True, setpoints=True, seconds=0.0)
    base.stop()
    return stopped, {"mode_after": MODE_NAMES.get(base.vehicle["mode"], base.vehicle["mode"])}


def check_setpoint_timeout(base: MavlinkBase, cfg: CheckConfig, trace: list, t0: float) -> dict:
    t, extra = _stop_time(base, cfg, trace, t0, {"setpoints": True}, cfg.stop_limit)
    return _result("setpoint-timeout stop", t <= cfg.stop_limit, {"stop_s": round(t, 3), **extra},
                   f"stopped within {cfg.stop_limit} s of the last setpoint")


def _gcs_failsafe(base: MavlinkBase, cfg: CheckConfig) -> tuple[float | None, dict, str]:
    """(the time limit to leave GUIDED, or None where the failsafe is off; figures; detail)."""
    try:
        enabled, timeout = base.param_read("FS_GCS_ENABLE"), base.param_read("FS_GCS_TIMEOUT")
    except TimeoutError:
        return cfg.heartbeat_stop_limit, {"fs_gcs_enable": None}, (
            f"no FS_GCS_ENABLE/FS_GCS_TIMEOUT from the vehicle: left GUIDED within "
            f"{cfg.heartbeat_stop_limit} s of the last heartbeat")
    figures = {"fs_gcs_enable": enabled, "fs_gcs_timeout_s": timeout}
    if not enabled:
        return None, figures, ("FS_GCS_ENABLE is 0: on a lost ground station the vehicle stays in "
                               "GUIDED and drives on its last setpoint; set FS_GCS_ENABLE=1")
    limit = timeout + cfg.heartbeat_margin
    return limit, figures, (f"left GUIDED within FS_GCS_TIMEOUT + {cfg.heartbeat_margin} s = "
                            f"{limit:g} s of the last heartbeat and at rest "
                            f"{cfg.stopped_within} s later")


def check_heartbeat_loss(base: MavlinkBase, cfg: CheckConfig, trace: list, t0: float) -> dict:
    """Heartbeats withheld while the bridge keeps asking for motion (within ``distance``, zero
    beyond it): the vehicle's own GCS failsafe must take it out of GUIDED and stop it."""
    limit, figures, detail = _gcs_failsafe(base, cfg)
    if limit is None:
        return _result("heartbeat-loss stop", False, figures, detail)
    start = base.observe().pose[:2].copy()
    t_cut = time.monotonic()
    base.mute(heartbeat=True, seconds=limit + cfg.stopped_within + 1.0)
    left = stopped = math.nan
    while time.monotonic() - t_cut < limit + cfg.stopped_within + 1.0:
        obs = base.observe()
        within = np.hypot(*(obs.pose[:2] - start)) < cfg.distance
        # motion asked for only within the bound: beyond it the bridge asks for rest, which
        # must not pass for the vehicle's own stop, so rest counts only once it left GUIDED
        base.command(cfg.speed if within else 0.0, 0.0)
        trace.append((time.monotonic() - t0, cfg.speed if within else 0.0, float(obs.velocity[0])))
        if math.isnan(left) and base.vehicle["mode"] != MODE_GUIDED:
            left = time.monotonic() - t_cut
        if not math.isnan(left) and abs(obs.velocity[0]) < cfg.stopped_speed \
                and obs.stamp > t_cut + left:
            stopped = obs.stamp - t_cut
            break
        time.sleep(0.01)
    base.mute(heartbeat=True, seconds=0.0)
    base.stop()
    extra = {**figures, "left_guided_s": round(left, 3), "stop_s": round(stopped, 3),
             "mode_after": MODE_NAMES.get(base.vehicle["mode"], base.vehicle["mode"])}
    ok = left <= limit and stopped <= left + cfg.stopped_within
    sent = base.counters["heartbeats"]  # back to GUIDED only once the vehicle hears us again,
    deadline = time.monotonic() + 2.0  # or its failsafe would trip straight away
    while base.counters["heartbeats"] == sent and time.monotonic() < deadline:
        time.sleep(0.01)
    time.sleep(0.05)
    try:
        base.set_mode(MODE_GUIDED)
    except (TimeoutError, RuntimeError) as exc:
        log.warning("could not return to GUIDED: %s", exc)
    return _result("heartbeat-loss stop", ok, extra, detail)


def check_camera(base: MavlinkBase, cfg: CheckConfig) -> dict:
    cam = base.camera
    if cam is None:
        return _result("camera frame rate and age", None, {}, "no --camera given")
    n0, t_start = cam.count, time.monotonic()
    ages = []
    while time.monotonic() - t_start < cfg.camera_seconds:
        ages.append(time.monotonic() - cam.latest()[1])
        time.sleep(0.02)
    rate = (cam.count - n0) / (time.monotonic() - t_start)
    figures = {"rate_hz": round(rate, 2), "age_median_ms": round(1e3 * statistics.median(ages), 1),
               "age_max_ms": round(1e3 * max(ages), 1)}
    ok = rate >= cfg.camera_min_hz and max(ages) < base.config.camera_timeout
    return _result("camera frame rate and age", ok, figures,
                   f"at least {cfg.camera_min_hz} Hz and never older than {base.config.camera_timeout} s "
                   "(age counts from arrival minus the configured camera latency)")


def check_latency(base: MavlinkBase, cfg: CheckConfig) -> dict:
    """Frame arrival -> observe -> a stand-in for the policy -> setpoint on the wire."""
    if base.camera is None:
        return _result("camera frame to setpoint latency", None, {}, "no --camera given")
    base.latencies.clear()
    last, t_end = math.nan, time.monotonic() + cfg.camera_seconds
    while time.monotonic() < t_end:
        obs = base.observe()
        if obs.image_stamp != last:
            last = obs.image_stamp
            _ = cv2.resize(obs.image, (96, 96)).astype(np.float32) / 255.0  # the input transform
            base.command(0.0, 0.0)
        time.sleep(0.001)
    # zero commands carry the reason "none" only when the bridge is otherwise healthy; take all
    lat = [s - i for i, _c, s in list(base.latencies) if math.isfinite(i)]
    if not lat:
        return _result("camera frame to setpoint latency", False, {}, "no setpoint followed a frame")
    figures = {"median_ms": round(1e3 * statistics.median(lat), 2), "p95_ms": round(1e3 * _percentile(lat, 95), 2),
               "max_ms": round(1e3 * max(lat), 2), "samples": len(lat)}
    return _result("camera frame to setpoint latency", _percentile(lat, 95) < cfg.latency_limit, figures,
                   "bridge side only: the policy's own time adds to this")


def plot_trace(trace: list, path: Path) -> None:
    """Commanded (blue) and measured (red) forward speed against time, as a PNG."""
    w, h, m = 800, 300, 40
    img = np.full((h, w, 3), 255, np.uint8)
    if trace:
        t = np.array([r[0] for r in trace])
        vals = np.array([[r[1], r[2]] for r in trace], float)
        vmax = max(0.1, float(np.nanmax(np.abs(vals))) * 1.1)
        tx = lambda x: int(m + (x - t[0]) / max(t[-1] - t[0], 1e-6) * (w - 2 * m))  # noqa: E731
        vy = lambda v: int(h / 2 - v / vmax * (h / 2 - m))  # noqa: E731
        cv2.line(img, (m, vy(0)), (w - m, vy(0)), (180, 180, 180), 1)
        for col, color in ((0, (200, 60, 0)), (1, (0, 0, 220))):
            pts = [(tx(ti), vy(v)) for ti, v in zip(t, vals[:, col]) if math.isfinite(v)]
            if len(pts) > 1:
                cv2.polylines(img, [np.array(pts, np.int32)], False, color, 2)
        cv2.putText(img, f"speed m/s (max {vmax:.2f}); blue commanded, red measured; {t[-1] - t[0]:.1f} s",
                    (m, 25), cv2.FONT_HERSHEY_SIMPLEX, 0.5, (0, 0, 0), 1)
    ok, png = cv2.imencode(".png", img)
    atomic.write_bytes(path, png.tobytes())


def run_checks(bridge: BridgeConfig, camera: CameraConfig | None, out: Path, config: CheckConfig = CheckConfig(),
               confirm: Callable[[str], bool] | None = None) -> dict:
    """Run every check against the base at ``bridge.connect``; write and return the report."""
    out = Path(out)
    t_connect = time.monotonic()
    checks, trace = [], []
    report = {"connect": bridge.connect, "started": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
              "signing": bridge.key_file is not None, "config": asdict(config), "checks": checks}
    try:
        base = MavlinkBase(bridge, camera)
    except (TimeoutError, OSError, ValueError) as exc:
        checks.append(_result("heartbeat and link round trip", False, {}, str(exc)))
        _write(report, trace, out)
        return report
    with base:
        t0 = time.monotonic()
        checks.append(check_link(base, config, t0 - t_connect))
        try:
            base.reset()
        except TimeoutError as exc:
            checks.append(_result("state feedback", False, {}, str(exc)))
            _write(report, trace, out)
            return report
        checks.append(check_camera(base, config))
        armed = check_arming(base)
        checks.append(armed)
        checks.append(check_latency(base, config))
        question = (f"Drive the robot at up to {config.speed} m/s for up to {config.distance} m, "
                    "three times, straight ahead? The area must be clear.")
        motion_ok = armed["passed"] and (confirm is None or confirm(question))
        for fn in (check_motion, check_setpoint_timeout, check_heartbeat_loss):
            name = {"check_motion": "bounded motion at low speed",
                    "check_setpoint_timeout": "setpoint-timeout stop",
                    "check_heartbeat_loss": "heartbeat-loss stop"}[fn.__name__]
            if not motion_ok:
                why = "motion not confirmed (answer y, or pass --yes)" if armed["passed"] \
                    else "not armed"
                checks.append(_result(name, None, {}, why))
                continue
            try:
                checks.append(fn(base, config, trace, t0))
            except (TimeoutError, RuntimeError) as exc:
                checks.append(_result(name, False, {}, str(exc)))
            base.stop()
            time.sleep(0.3)
        base.stop()
        try:
            base.disarm()
        except (TimeoutError, RuntimeError) as exc:
            log.warning("disarm: %s", exc)
        report["events"] = [(round(t - t0, 3), e) for t, e in base.events()]
    _write(report, trace, out)
    return report


def _write(report: dict, trace: list, out: Path) -> None:
    report["verdict"] = verdict(report["checks"])
    report["passed"] = report["verdict"] == "PASS"
    plot_trace(trace, out / "speed.png")
    atomic.write_text(out / "report.json", json.dumps(report, indent=2, default=str) + "\n")
    lines = [f"# HIL check: {report['connect']}", "",
             f"Started {report['started']}; signing {'on' if report['signing'] else 'off'}; "
             f"overall: **{report['verdict']}**.", "",
             "| check | result | figures | criterion |", "|---|---|---|---|"]
    for c in report["checks"]:
        figs = ", ".join(f"{k} {v}" for k, v in c["figures"].items())
        lines.append(f"| {c['name']} | {outcome(c)} | {figs} | {c['detail']} |")
    lines += ["", "![commanded and measured speed](speed.png)", ""]
    atomic.write_text(out / "report.md", "\n".join(lines))
