"""Real processes over UDP loopback: the simulated vehicle, a monitoring GCS and a lossy link.

The ``wallclock`` tests (marker registered in pyproject.toml). These assert against real time:
the vehicle process, the bridge's 50 Hz loop and 20 Hz setpoint stream, the 1 Hz heartbeats and
the failsafe timers all run on the wall clock, so a machine too loaded to schedule them on time
fails them without anything being wrong. ``pytest -m "not wallclock"`` deselects them. The
slack each allows, beyond the nominal figure it tests (loopback itself takes well under 1 ms):

| test | asserts | slack and why |
|---|---|---|
| test_bridge: stale odometry | zero setpoint < 0.6 s after odometry stops | 0.1 s past the 0.5 s ``odometry_timeout``: 5 ticks of the loop, 2 setpoints |
| test_bridge: invalid, stale command, stale camera | zero < 30 ms after an invalid command; 0.45-0.6 s after the caller falls silent; < 0.6 s after the camera stops | 1.5 loop ticks; -50/+100 ms around the 0.5 s ``command_timeout`` and ``camera_timeout`` |
| test_bridge: beyond the Jackal limits | zero < 30 ms after the refused command | 1.5 loop ticks |
| test_bridge: SIGTERM | zero, then disarm, within 0.5 s; stopped < 0.8 s | half a second for two messages; 2.2 s before the vehicle's own 3 s setpoint timeout could be the cause |
| test_bridge: hil stop (plain and signed) | stopped within 2 s of the stop command | 2 s for a command and its acknowledgement (0.4 s ack timeout, retries) and the deceleration |
| test_bridge: signing required, unsigned vehicle | the refusal names "unsigned" within a 2 s connect timeout | two periods of the vehicle's 1 Hz heartbeat |
| test_bridge: fixed rate after a stall | 50 ticks of 20 ms take 1.0 +- 0.05 s; 5 ticks after a stall 0.095-0.13 s | 5%: 2.5 ticks over 50; -5/+30 ms on 0.1 s |
| test_camera: frames | >= 12 frames in 1 s and 12-30 Hz from a 20 Hz publisher; newest frame < 0.2 s old | -40%/+50% on the rate; 4 frame periods of age |
| test_camera: silent stream | reopened within 1.5 s of silence; close < 2 s; a gone source retried <= 6 times in 2 s | 3 read timeouts of 0.5 s; twice the read timeout + 1 s; 2 tries over the nominal 4 |
| test_vehicle: conventions | ODOMETRY at 45-55 Hz; 0.6 +- 0.06 m/s after 1.2 s of setpoints | 10% on the rate and the speed |
| test_vehicle: rate request | 20-30 Hz for the 25 Hz requested | 20% |
| test_vehicle: NaN setpoint | stopped 0.5 s after it | a sixth of the 3 s ``setpoint_timeout``, so the stop is the NaN's doing |
| test_vehicle: killed bridge | stopped < 2 s; HOLD within 6 s | the 1 s setpoint timeout (set so) plus 1 s to stop; the 2 s FS_GCS_TIMEOUT plus 4 s |
| test_fuzz: UDP flood | > 0.4 m/s after 1 s at 0.5; > 1300 of 4000 datagrams counted | 20%; the socket buffer may drop two thirds of the flood |
| test_link: open_connection | three loopback heartbeats received within 0.5 s | 0.5 s for sub-millisecond deliveries |
| test_cli: hil run | no GCS failsafe; > 50 setpoints obeyed | 1 s of heartbeat jitter (1 Hz against the 2 s FS_GCS_TIMEOUT) |
| test_cli: hil check | RTT < 50 ms; setpoint-timeout stop 2.8-4.0 s; out of GUIDED 1.0-3.5 s after the mute; 0.3 +- 0.05 m/s; camera > 3 Hz | 50 ms on a sub-ms RTT; -0.2/+1.0 s on 3 s; -1/+1.5 s on the 2 s FS_GCS_TIMEOUT (the last heartbeat came up to 1 s before the mute; the next vehicle heartbeat shows the mode); 17%; 25% below the 4 Hz camera |
| test_loop (all) | the loop at 50 +- 3 Hz and >= 90% of the 4 Hz plans (expert); no GCS failsafe; arrival within max_plans | 6% and 10%; 1 s of heartbeat jitter on the 2 s FS_GCS_TIMEOUT (3 s on the lossy link's 4 s); 20-25 s for a 6-10 s drive |
"""

from __future__ import annotations

import os
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from hil import link
from hil.link import mavlink as M
from hil.link import mavutil
from hil.process import SimVehicleProcess

ROOT = Path(__file__).resolve().parents[2]


def _cli(*args, **kw) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "stepnav.cli", *args], capture_output=True, text=True,
                          cwd=ROOT, **kw)


@pytest.fixture
def cli():
    """Run ``stepnav ARGS...`` in a fresh process."""
    return _cli


class VehicleProcess(SimVehicleProcess):
    """``stepnav hil sim-vehicle`` on free ports, its log in the test's folder."""

    def __init__(self, *args: str, tmp: Path):
        super().__init__(*args, log=tmp / f"vehicle-{time.monotonic_ns()}.log")
        self.stderr_path = self.log_path


@pytest.fixture
def vehicle(tmp_path):
    started = []

    def start(*args: str) -> VehicleProcess:
        v = VehicleProcess(*args, tmp=tmp_path)
        started.append(v)
        return v

    yield start
    for v in started:
        v.kill()


@pytest.fixture
def key_file(tmp_path) -> Path:
    path = tmp_path / "signing.key"
    link.write_key(path)
    return path


class Monitor:
    """A second GCS (system 254, so its heartbeats must not count for the failsafe) that records
    the vehicle's ODOMETRY speed and HEARTBEAT state with arrival times."""

    def __init__(self, port: int, key: bytes | None = None, system_id: int = 254):
        self.conn = mavutil.mavlink_connection(f"udpout:127.0.0.1:{port}", source_system=system_id,
                                               source_component=1, dialect="ardupilotmega")
        self.conn.first_byte = False
        if key is not None:
            link.setup_signing(self.conn.mav, key, link_id=9)
        self.speeds: list[tuple[float, float]] = []
        self.poses: list[tuple[float, float, float]] = []
        self.states: list[tuple[float, bool, int]] = []
        self._running = True
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _run(self) -> None:
        next_hb = 0.0
        while self._running:
            now = time.monotonic()
            if now >= next_hb:
                self.conn.mav.heartbeat_send(M.MAV_TYPE_GCS, M.MAV_AUTOPILOT_INVALID, 0, 0, 0)
                next_hb = now + 0.5
            msg = self.conn.recv_match(blocking=True, timeout=0.05)
            if msg is None:
                continue
            t = time.monotonic()
            if msg.get_type() == "ODOMETRY":
                self.speeds.append((t, float(np.hypot(msg.vx, msg.vy))))
                self.poses.append((t, msg.x, msg.y))
            elif msg.get_type() == "HEARTBEAT" and msg.get_srcSystem() == 1:
                self.states.append((t, bool(msg.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED), msg.custom_mode))

    def speed_since(self, t: float) -> list[tuple[float, float]]:
        return [(ti - t, v) for ti, v in list(self.speeds) if ti >= t]

    def wait_for(self, predicate, timeout: float) -> bool:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if predicate(self):
                return True
            time.sleep(0.01)
        return False

    def close(self) -> None:
        self._running = False
        self._thread.join(2)
        self.conn.close()


@pytest.fixture
def monitor():
    made = []

    def make(port: int, key: bytes | None = None, **kw) -> Monitor:
        m = Monitor(port, key, **kw)
        made.append(m)
        return m

    yield make
    for m in made:
        m.close()


class LossProxy:
    """A UDP relay between a bridge (which sends to ``port``) and a vehicle, dropping a seeded
    fraction of the datagrams each way and, on demand, every vehicle message of chosen ids."""

    def __init__(self, vehicle_port: int, loss: float = 0.0, seed: int = 0):
        self.front = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.front.bind(("127.0.0.1", 0))
        self.back = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.back.bind(("127.0.0.1", 0))
        self.port = self.front.getsockname()[1]
        self.vehicle = ("127.0.0.1", vehicle_port)
        self.loss = loss
        self.up_rng, self.down_rng = np.random.default_rng(seed), np.random.default_rng(seed + 1)
        self.drop_ids: set[int] = set()
        self.dropped = {"up": 0, "down": 0}
        self.passed = {"up": 0, "down": 0}
        self.setpoints: list[tuple[float, float, float]] = []  # (t, vx, yaw_rate) bridge -> vehicle
        self.up_log: list[tuple[float, int]] = []  # (t, message id) of every bridge datagram
        self._parser = M.MAVLink(None)
        self._parser.robust_parsing = True
        self._bridge = None
        self._running = True
        self._threads = [threading.Thread(target=self._up, daemon=True),
                         threading.Thread(target=self._down, daemon=True)]
        for th in self._threads:
            th.start()

    @staticmethod
    def msg_id(data: bytes) -> int:
        if data[:1] == b"\xfd" and len(data) >= 10:
            return data[7] | data[8] << 8 | data[9] << 16
        if data[:1] == b"\xfe" and len(data) >= 6:
            return data[5]
        return -1

    def _up(self) -> None:
        self.front.settimeout(0.1)
        while self._running:
            try:
                data, addr = self.front.recvfrom(65536)
            except (socket.timeout, OSError):
                continue
            self._bridge = addr
            self.up_log.append((time.monotonic(), self.msg_id(data)))
            if self.msg_id(data) == M.MAVLINK_MSG_ID_SET_POSITION_TARGET_LOCAL_NED:
                for m in self._parser.parse_buffer(data) or []:
                    if m.get_type() == "SET_POSITION_TARGET_LOCAL_NED":
                        self.setpoints.append((time.monotonic(), m.vx, m.yaw_rate))
            if self.up_rng.random() < self.loss:
                self.dropped["up"] += 1
                continue
            self.passed["up"] += 1
            self.back.sendto(data, self.vehicle)

    def _down(self) -> None:
        self.back.settimeout(0.1)
        while self._running:
            try:
                data, _ = self.back.recvfrom(65536)
            except (socket.timeout, OSError):
                continue
            if self._bridge is None or self.msg_id(data) in self.drop_ids:
                continue
            if self.down_rng.random() < self.loss:
                self.dropped["down"] += 1
                continue
            self.passed["down"] += 1
            self.front.sendto(data, self._bridge)

    def close(self) -> None:
        self._running = False
        for th in self._threads:
            th.join(1)
        self.front.close()
        self.back.close()


@pytest.fixture
def proxy():
    made = []

    def make(vehicle_port: int, **kw) -> LossProxy:
        p = LossProxy(vehicle_port, **kw)
        made.append(p)
        return p

    yield make
    for p in made:
        p.close()


BRIDGE_SCRIPT = """
import sys, time, math
from hil.bridge import BridgeConfig, MavlinkBase, install_signal_stop
from hil.link import MODE_GUIDED
connect, v, omega = sys.argv[1], float(sys.argv[2]), float(sys.argv[3])
key = sys.argv[4] if len(sys.argv) > 4 else None
base = MavlinkBase(BridgeConfig(connect, key_file=key, require_signing=key is not None))
install_signal_stop(base)
base.set_mode(MODE_GUIDED)
base.arm()
base.reset()
print("driving", flush=True)
while True:
    base.command(v, omega)
    base.advance(0.02)
"""


@pytest.fixture
def bridge_process(tmp_path):
    """A bridge in its own process that arms, then drives at a constant twist until signalled."""
    procs = []

    def start(connect: str, v: float, omega: float = 0.0, key: Path | None = None) -> subprocess.Popen:
        args = [sys.executable, "-c", BRIDGE_SCRIPT, connect, str(v), str(omega)] + ([str(key)] if key else [])
        p = subprocess.Popen(args, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=ROOT,
                             env={**os.environ, "PYTHONPATH": str(ROOT)})
        procs.append(p)
        line = p.stdout.readline()
        assert line.strip() == "driving", p.stderr.read()
        return p

    yield start
    for p in procs:
        if p.poll() is None:
            p.kill()
            p.wait(5)
