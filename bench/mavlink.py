"""HIL latency budget: link round trip, camera transport, and camera frame -> setpoint on the wire.

Starts `stepnav hil sim-vehicle` on free loopback ports, connects a MavlinkBase with the camera,
and measures each stage; prints medians and 95th percentiles (ms).

With ``--policy`` it also runs the Navigator with a real policy call against the vehicle serving
an indoor scene, and times each frame the policy planned from until the first setpoint that
carries that plan leaves the bridge. The policy is StepNav from ``checkpoints/stepnav-sim.pt``
or, without that file, an untrained StepNav model of the default config (same network, same
cost per call, meaningless plans); the output says which.
Usage: python -m bench.mavlink [--seconds 5] [--policy [--device auto] [--steps N]] [--json]
"""

from __future__ import annotations

import argparse
import json
import logging
import os
import subprocess
import sys
import threading
import time
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")
ROOT = Path(__file__).resolve().parents[1]  # the vehicle process runs here; checkpoints/

import numpy as np  # noqa: E402

from bench.machine import describe  # noqa: E402
from hil.bridge import BridgeConfig, MavlinkBase  # noqa: E402
from hil.camera import CameraConfig, FrameSource, MjpegServer  # noqa: E402
from hil.link import MODE_GUIDED  # noqa: E402
from hil.link import mavlink as M  # noqa: E402

BITS = 8  # frame index modulo 256, one 12x96 band per bit


def stats(samples) -> dict:
    a = np.asarray(samples) * 1e3
    return {"median_ms": round(float(np.median(a)), 3), "p95_ms": round(float(np.percentile(a, 95)), 3),
            "n": int(a.size)}


def camera_transport(seconds: float, rate: float = 10.0) -> dict:
    """Publish -> JPEG -> HTTP -> FFmpeg decode -> RGB, each frame identified by bands in its pixels."""
    server = MjpegServer()
    published: dict[int, float] = {}
    done = threading.Event()

    def publish():
        i = 0
        while not done.is_set():
            img = np.zeros((96, 96, 3), np.uint8)
            for b in range(BITS):
                img[b * 12:(b + 1) * 12] = 255 if (i >> b) & 1 else 0
            published[i % 256] = time.monotonic()
            server.publish(img, time.time())
            i += 1
            time.sleep(1.0 / rate)

    th = threading.Thread(target=publish, daemon=True)
    th.start()
    source = FrameSource(CameraConfig(server.url))
    source.wait_first(10)
    delays, last = [], None
    t_end = time.monotonic() + seconds
    while time.monotonic() < t_end:
        frame, stamp = source.latest()
        if stamp != last:
            last = stamp
            gray = frame.mean(axis=2)
            index = sum(1 << b for b in range(BITS) if gray[b * 12 + 3:b * 12 + 9, 10:86].mean() > 127)
            if index in published:
                delays.append(stamp - published[index])
        time.sleep(0.0005)
    done.set()
    th.join()
    source.close()
    server.close()
    return stats(delays)


class _Probe:
    """A RobotBase in front of MavlinkBase that notes, per control tick, which plan the command
    carries; with ``_Timed`` it ties each applied plan to the frame it was planned from."""

    def __init__(self, base: MavlinkBase):
        self.base, self.last, self.trace = base, None, None
        self.plans: dict[int, tuple[float, float, float]] = {}  # id(plan) -> (frame, start, end)
        self.first_commands: list[tuple[float, float, float, float, float]] = []
        self._applied = 0

    def reset(self, pose=None):
        return self.base.reset(pose)

    def observe(self):
        self.last = self.base.observe()
        return self.last

    def command(self, v, omega):
        applied = len(self.trace.plans) if self.trace is not None else 0
        before = time.monotonic()
        self.base.command(v, omega)
        after = time.monotonic()
        if applied > self._applied:
            key = id(self.trace.plans[-1][2])
            if key in self.plans:
                self.first_commands.append((*self.plans[key], before, after))
        self._applied = applied

    def advance(self, seconds):
        self.base.advance(seconds)

    def stop(self):
        self.base.stop()


class _Timed:
    def __init__(self, policy, probe: _Probe):
        self.policy, self.probe = policy, probe

    def plan(self, observation):
        frame = self.probe.last.image_stamp
        start = time.monotonic()
        plan = self.policy.plan(observation)
        self.probe.plans[id(plan)] = (frame, start, time.monotonic())
        return plan


def load_bench_policy(device: str, steps: int | None):
    from stepnav import methods
    from stepnav.methods import checkpoint_path, load_policy

    runtime = {"device": device, **({} if steps is None else {"steps": steps})}
    path = ROOT / "checkpoints"
    if checkpoint_path("stepnav", path).is_file():
        return load_policy("stepnav", checkpoints=path, **runtime), f"StepNav from {checkpoint_path('stepnav', path)}"
    from stepnav.nets.normalisation import Normalisation

    spec = methods.get("stepnav")
    model = spec.build_model(spec.default_config(), Normalisation())
    return spec.build_policy(model, **runtime), "untrained StepNav, default config (no checkpoint shipped)"


def navigator_with_policy(seconds: float, device: str, steps: int | None) -> dict:
    """The Navigator driving the indoor-scene vehicle with a real policy call each plan."""
    from stepnav.navigator import Navigator, NavigatorConfig, Waypoint

    policy, source = load_bench_policy(device, steps)
    proc = subprocess.Popen([sys.executable, "-m", "stepnav.cli", "hil", "sim-vehicle", "--scene", "indoor",
                             "--seed", "9", "--listen", "udpin:127.0.0.1:0", "--camera-port", "0"],
                            stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True, cwd=ROOT)
    try:
        info = json.loads(proc.stdout.readline())
        port = int(info["mavlink"].rsplit(":", 1)[1])
        with MavlinkBase(BridgeConfig(f"udpout:127.0.0.1:{port}"), CameraConfig(info["camera"])) as base:
            start = base.reset().pose
            base.set_mode(MODE_GUIDED)
            base.arm()
            probe = _Probe(base)
            config = NavigatorConfig(latency="measured", planning="thread",
                                     max_plans=max(int(4 * seconds), 4))
            nav = Navigator(probe, _Timed(policy, probe), config)
            goal = start[:2] + 5.0 * np.array([np.cos(start[2]), np.sin(start[2])])
            t0 = time.monotonic()
            trace = nav.run([Waypoint(goal)], on_tick=lambda _obs, tr: setattr(probe, "trace", tr))
            wall = time.monotonic() - t0
            camera_hz = base.camera.rate()
            base.stop()
            base.advance(0.3)
            base.disarm()
            sent = {round(c, 9): s for _, c, s in base.latencies}
    finally:
        proc.terminate()
        proc.wait(10)
    rows = {"age": [], "compute": [], "wait": [], "send": [], "total": []}
    for frame, p0, p1, c0, c1 in probe.first_commands:
        s = next((t for c, t in sent.items() if c0 <= c <= c1), None)
        if s is None or not np.isfinite(frame):
            continue  # coalesced with a later command before the I/O thread sent it
        rows["age"].append(p0 - frame)
        rows["compute"].append(p1 - p0)
        rows["wait"].append(c0 - p1)
        rows["send"].append(s - c0)
        rows["total"].append(s - frame)
    return {"policy": source, "device": str(getattr(policy, "device", device)),
            "steps": getattr(policy, "steps", None), "camera_hz": round(camera_hz, 2),
            "control_hz_achieved": round(len(trace.stamps) / wall, 2), "plans": len(trace.compute_ms),
            "plans_applied": len(trace.plans), "plans_rejected": len(trace.rejected),
            "frame_age_at_plan": stats(rows["age"]), "policy_compute": stats(rows["compute"]),
            "plan_to_command": stats(rows["wait"]), "command_to_setpoint_sent": stats(rows["send"]),
            "frame_to_setpoint_sent": stats(rows["total"])}


def main() -> None:
    parser = argparse.ArgumentParser(prog="python -m bench.mavlink",
                                     description=__doc__.split("\n")[0])
    parser.add_argument("--seconds", type=float, default=5.0, help="per measurement (default: 5)")
    parser.add_argument("--json", action="store_true", help="print one JSON object last")
    parser.add_argument("--policy", action="store_true",
                        help="also time the Navigator with a real policy call (StepNav)")
    parser.add_argument("--device", default="auto", help="policy device: auto, cpu or cuda (default: auto)")
    parser.add_argument("--steps", type=int, default=None, help="policy refinement steps (default: the config's)")
    args = parser.parse_args()
    logging.basicConfig(level=logging.ERROR)
    if not args.seconds > 0:
        parser.error("--seconds must be positive")
    proc = subprocess.Popen([sys.executable, "-m", "stepnav.cli", "hil", "sim-vehicle", "--world", "flat",
                             "--listen", "udpin:127.0.0.1:0", "--camera-port", "0", "--camera-hz", "10"],
                            stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True, cwd=ROOT)
    rows = {}
    try:
        info = json.loads(proc.stdout.readline())
        port = int(info["mavlink"].rsplit(":", 1)[1])
        with MavlinkBase(BridgeConfig(f"udpout:127.0.0.1:{port}"), CameraConfig(info["camera"])) as base:
            base.reset()
            rtt = [base.round_trip() for _ in range(int(40 * args.seconds))]
            rows["link_rtt_timesync"] = stats(rtt)
            acks = []
            for _ in range(int(10 * args.seconds)):
                t = time.monotonic()
                base.command_long(M.MAV_CMD_SET_MESSAGE_INTERVAL, M.MAVLINK_MSG_ID_ODOMETRY, 20000)
                acks.append(time.monotonic() - t)
            rows["link_rtt_command_ack"] = stats(acks)
            base.set_mode(MODE_GUIDED)
            base.arm()
            base.latencies.clear()
            last, t_end = None, time.monotonic() + args.seconds
            while time.monotonic() < t_end:  # a caller that acts on each new frame at once
                obs = base.observe()
                if obs.image_stamp != last:  # 10 Hz frames keep commands inside the 0.5 s timeout
                    last = obs.image_stamp
                    base.command(0.0, 0.0)
                time.sleep(0.0005)
            lat = [(c - i, s - c, s - i) for i, c, s in base.latencies if np.isfinite(i)]
            rows["frame_to_observe"] = stats([x[0] for x in lat])
            rows["command_to_setpoint_sent"] = stats([x[1] for x in lat])
            rows["frame_to_setpoint_sent"] = stats([x[2] for x in lat])
            base.disarm()
        rows["camera_transport"] = camera_transport(args.seconds)
    finally:
        proc.terminate()
        proc.wait(10)
    one_way = rows["link_rtt_timesync"]["median_ms"] / 2
    rows["budget_median_ms"] = {
        "camera_transport": rows["camera_transport"]["median_ms"],
        "frame_to_setpoint_sent (bridge, policy excluded)": rows["frame_to_setpoint_sent"]["median_ms"],
        "link_one_way (rtt / 2)": round(one_way, 3),
        "vehicle_tick_wait (half a 20 ms period, mean)": 10.0,
    }
    rows["budget_median_ms"]["total_excluding_policy"] = round(sum(rows["budget_median_ms"].values()), 3)
    if args.policy:
        nav = rows["navigator_with_policy"] = navigator_with_policy(args.seconds, args.device, args.steps)
        b = rows["budget_median_ms"]
        rows["budget_with_policy_median_ms"] = {
            "camera_transport": b["camera_transport"],
            "frame_to_setpoint_sent (navigator + policy)": nav["frame_to_setpoint_sent"]["median_ms"],
            "link_one_way (rtt / 2)": b["link_one_way (rtt / 2)"],
            "vehicle_tick_wait (half a 20 ms period, mean)": 10.0,
        }
        rows["budget_with_policy_median_ms"]["total"] = round(
            sum(rows["budget_with_policy_median_ms"].values()), 3)
    machine = describe()
    print(f"machine: {machine}; loopback UDP; camera 96x96 MJPEG over HTTP")
    for name, value in rows.items():
        print(f"{name:>28}: {value}")
    if args.json:
        print(json.dumps({"rows": rows, "machine": machine}))


if __name__ == "__main__":
    main()
