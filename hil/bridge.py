"""MavlinkBase: the RobotBase protocol over MAVLink, for the simulated vehicle and the real rover.

One I/O thread owns the link. Each pass it reads what arrived, judges whether the state it holds
is fresh enough to drive on (odometry, camera frames, the caller's commands, their values), and
sends the setpoint that follows: the caller's twist, or zero with the reasons recorded. The
HEARTBEAT comes from the same pass and carries that judgement, so it stops when the loop stops.
"""

from __future__ import annotations

import collections
import logging
import math
import os
import select
import signal
import threading
import time
from dataclasses import dataclass

import numpy as np

from controllers.skid_steer import JACKAL
from hil import frames, link
from hil.camera import CameraConfig, DepthSource, FrameSource, LosslessFrameSource, open_camera
from hil.link import mavlink as M
from stepnav.robot_base import Observation

log = logging.getLogger("hil.bridge")

# Zero reasons that are the normal state of an idle bridge, not a fault: quiet in the log and
# in the HEARTBEAT's system status.
_IDLE_REASONS = frozenset({"vehicle not armed in GUIDED", "command stale"})


@dataclass(frozen=True)
class BridgeConfig:
    """How the bridge reaches the vehicle and when it refuses to drive.

    ``connect`` is any pymavlink connection string (``udpout:host:port``, ``udpin:host:port``,
    ``tcp:host:port``, ``/dev/ttyTHS0,921600``). Defaults:

    - ``system_id`` 255 and ``component_id`` 190: a GCS, the id ArduPilot's SYSID_MYGCS expects.
    - ``setpoint_hz`` 20: twice the 10 Hz ArduPilot needs to hold a guided velocity smoothly.
    - ``odometry_timeout``, ``camera_timeout`` 0.5 s; ``command_timeout`` 0.5 s: zero velocity
      when the caller has not commanded for that long (a stalled planner or a dead navigator).
    - ``max_speed``, ``max_yaw_rate``: the Jackal's limits, ``controllers.skid_steer.JACKAL``'s
      (2.0 m/s, 4.0 rad/s): a command beyond them is treated as a fault and replaced by zero,
      never clipped into something plausible.
    - ``key_file``: MAVLink 2 signing key; with ``require_signing`` the bridge refuses to start
      without one and accepts nothing unsigned from the vehicle.
    """

    connect: str
    system_id: int = 255
    component_id: int = M.MAV_COMP_ID_MISSIONPLANNER
    target_system: int = 1
    target_component: int = M.MAV_COMP_ID_AUTOPILOT1
    setpoint_hz: float = 20.0
    heartbeat_hz: float = 1.0
    odometry_hz: float = 50.0
    odometry_timeout: float = 0.5
    camera_timeout: float = 0.5
    command_timeout: float = 0.5
    max_speed: float = JACKAL.max_speed
    max_yaw_rate: float = JACKAL.max_yaw_rate
    key_file: str | None = None
    require_signing: bool = False
    link_id: int = 2
    connect_timeout: float = 10.0
    # a stall: asked for at least stall_speed m/s (or stall_yaw_rate rad/s) and moving at less
    # than stall_fraction of it for stall_time s, the base is pressed against something
    stall_speed: float = 0.25
    stall_yaw_rate: float = 0.6
    stall_fraction: float = 0.25
    stall_time: float = 1.5
    ack_timeout: float = 0.4
    retries: int = 10

    def __post_init__(self) -> None:
        if not isinstance(self.connect, str) or not self.connect:
            raise ValueError(f"connect must be a pymavlink connection string, got {self.connect!r}")
        for name in ("system_id", "target_system"):
            v = getattr(self, name)
            if not isinstance(v, int) or not 1 <= v <= 255:
                raise ValueError(f"{name} must be an integer in [1, 255], got {v!r}")
        for name in ("setpoint_hz", "heartbeat_hz", "odometry_hz", "odometry_timeout", "camera_timeout",
                     "command_timeout", "max_speed", "max_yaw_rate", "connect_timeout", "ack_timeout",
                     "stall_speed", "stall_yaw_rate", "stall_fraction", "stall_time"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise ValueError(f"{name} must be a positive number, got {v!r}")
        if self.setpoint_hz < 10:
            raise ValueError(f"setpoint_hz must be at least 10 (ArduPilot's guided minimum), got {self.setpoint_hz}")
        if self.require_signing and not self.key_file:
            raise ValueError("key_file is required when require_signing is set: refusing to run unsigned")
        if not isinstance(self.retries, int) or self.retries < 1:
            raise ValueError(f"retries must be a positive integer, got {self.retries!r}")


class CommandRejected(RuntimeError):
    """The vehicle answered a command with something other than MAV_RESULT_ACCEPTED."""


class MavlinkBase:
    """RobotBase over MAVLink. Construction connects and waits for the vehicle's HEARTBEAT;
    nothing moves until ``arm()`` and ``set_mode(GUIDED)`` are asked for explicitly."""

    def __init__(self, config: BridgeConfig, camera: CameraConfig | None = None):
        self.config = config
        key = link.load_key(config.key_file) if config.key_file else None
        self.counters = collections.Counter()
        self._lock = threading.RLock()  # guards state shared with the I/O thread
        self._send_lock = threading.Lock()
        self._acks: dict[int, tuple[int, float]] = {}
        self._params: dict[str, tuple[float, float]] = {}  # name: (value, arrival)
        self._clock = link.VehicleClock()
        self.collision: str | None = None  # what ended the run against an obstacle, latched
        self._stall_since: float | None = None
        self._ack_cond = threading.Condition(self._lock)
        self._events: collections.deque = collections.deque(maxlen=200)
        self.latencies: collections.deque = collections.deque(maxlen=2000)  # (image, command, sent)
        self._timesync: dict[int, float] = {}
        self.rtts: collections.deque = collections.deque(maxlen=200)
        self.sent: collections.deque = collections.deque(maxlen=4000)  # (t, v, omega, zero reasons)
        self.vehicle = {"heartbeat": -math.inf, "armed": False, "mode": None, "type": None}
        self._odom = None  # (arrival, pose ENU, twist FLU, vehicle time s)
        self._lpn = self._att = None
        self._command = (0.0, 0.0)
        self._command_time = -math.inf
        self._command_image = math.nan
        self._command_pending = False
        self._invalid = False
        self._estop = False
        self._mute = {"heartbeat": 0.0, "setpoints": 0.0}
        self._observed_image = math.nan
        self._deadline = -math.inf
        self.reasons: tuple[str, ...] = ("starting",)
        self._camera = None
        self._depth: DepthSource | None = None
        self._running = True
        self._wake_r, self._wake_w = os.pipe()
        os.set_blocking(self._wake_r, False)
        self.conn = link.open_connection(config.connect, config.system_id, config.component_id, key,
                                         config.link_id, on_unsigned=self._count_unsigned,
                                         allow_unsigned=not config.require_signing, autoreconnect=True)
        self._thread = threading.Thread(target=self._loop, name="mavlink-io", daemon=True)
        self._thread.start()
        try:
            self._wait(lambda: self.vehicle["heartbeat"] > -math.inf, config.connect_timeout,
                       lambda: f"no HEARTBEAT from system {config.target_system} on {config.connect!r} "
                               f"within {config.connect_timeout} s" + self._signing_hint())
            self._request_rates()
            if camera is not None:
                self._camera = open_camera(camera)
                if camera.depth is not None:
                    self._depth = DepthSource(camera.depth, camera.width, camera.height,
                                              camera.latency, camera.open_timeout)
        except BaseException:
            self.close()
            raise

    # -- RobotBase ---------------------------------------------------------------------------
    def reset(self, pose: tuple[float, float, float] | None = None) -> Observation:
        """Wait for fresh odometry (and a frame); a real base cannot be placed, so ``pose`` must be None."""
        if pose is not None:
            raise ValueError("pose must be None: a MAVLink base starts wherever the robot stands")
        with self._lock:
            self.collision, self._stall_since = None, None  # a new run
        timeout = self.config.connect_timeout
        self._wait(lambda: self._odometry() is not None, timeout,
                   lambda: f"no ODOMETRY or LOCAL_POSITION_NED + ATTITUDE within {timeout} s")
        if self._camera is not None:
            self._camera.wait_first(timeout)
        if self._depth is not None:
            self._depth.wait_first(timeout)
        return self.observe()

    def observe(self) -> Observation:
        odom = self._odometry()
        image, image_stamp = self._camera.latest() if self._camera is not None else (None, math.nan)
        with self._lock:
            self._observed_image = image_stamp
            extras = {"armed": self.vehicle["armed"], "mode": self.vehicle["mode"],
                      "failsafe": self.reasons,
                      "vehicle_time": odom[3] if odom else math.nan}
        if self._depth is not None:  # the navigator hands it to the methods that read depth
            extras["depth"], extras["depth_stamp"] = self._depth.latest()
        collided = self.collision is not None
        if odom is None:
            nan = np.full(3, math.nan)
            return Observation(math.nan, nan, nan[:2], image, image_stamp, collided=collided,
                               extras=extras)
        arrival, pose, twist, _ = odom
        return Observation(stamp=arrival, pose=pose, velocity=np.array([twist[0], twist[2]]),
                           image=image, image_stamp=image_stamp, collided=collided, extras=extras)

    def command(self, v: float, omega: float) -> None:
        """Hold (v, omega). NaN, infinity or values beyond the limits become zero and are logged."""
        now = time.monotonic()
        try:
            v, omega = float(v), float(omega)
        except (TypeError, ValueError):
            v = omega = math.nan
        c = self.config
        ok = math.isfinite(v) and math.isfinite(omega) and abs(v) <= c.max_speed and abs(omega) <= c.max_yaw_rate
        with self._lock:
            if not ok:
                self.counters["invalid_commands"] += 1
                if not self._invalid:
                    log.warning("invalid command (v=%r, omega=%r): commanding zero", v, omega)
                v = omega = 0.0
            self._invalid = not ok
            self._command, self._command_time = (v, omega), now
            self._command_image = self._observed_image
            self._command_pending = True
        self._poke()

    def advance(self, seconds: float) -> None:
        """Wait until ``seconds`` after the previous deadline, so a loop that calls this once per
        period keeps its rate whatever its own work costs. A caller more than one period late
        (a slow plan, a pause between episodes) starts a fresh schedule from now rather than
        rushing through the ticks it missed."""
        try:
            seconds = float(seconds)
        except (TypeError, ValueError):
            seconds = math.nan
        if not (math.isfinite(seconds) and seconds >= 0):
            raise ValueError(f"seconds must be a non-negative number, got {seconds!r}")
        now = time.monotonic()
        deadline = self._deadline + seconds
        if deadline < now - seconds:
            if seconds > 0 and self._deadline > -math.inf:
                self.counters["advance_overruns"] += 1
            deadline = now + seconds
        self._deadline = deadline
        wait = deadline - now
        if wait > 0:
            time.sleep(wait)

    def stop(self) -> None:
        self.command(0.0, 0.0)

    # -- vehicle control ---------------------------------------------------------------------
    def set_mode(self, mode: int = link.MODE_GUIDED) -> None:
        self.command_long(M.MAV_CMD_DO_SET_MODE, M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, mode)
        with self._lock:
            self.vehicle["mode"] = mode

    def arm(self) -> None:
        self.command_long(M.MAV_CMD_COMPONENT_ARM_DISARM, 1)
        with self._lock:
            self.vehicle["armed"] = True

    def disarm(self, force: bool = False) -> None:
        self.command_long(M.MAV_CMD_COMPONENT_ARM_DISARM, 0, link.FORCE_DISARM if force else 0)
        with self._lock:
            self.vehicle["armed"] = False

    def emergency_stop(self) -> None:
        """Zero velocity at once, then a forced disarm (best effort if the link is down)."""
        with self._lock:
            self._estop = True
            self._command_pending = True
        self._poke()
        deadline = time.monotonic() + 0.2
        while time.monotonic() < deadline and not any("e-stop" in s[3] for s in list(self.sent)[-5:]):
            time.sleep(0.002)
        try:
            self.disarm(force=True)
        except (TimeoutError, CommandRejected) as exc:
            log.error("e-stop: disarm not confirmed: %s", exc)
            raise

    def command_long(self, command: int, *params: float, retries: int | None = None) -> int:
        """Send a COMMAND_LONG until it is acknowledged; raises unless the answer is ACCEPTED."""
        p = list(params) + [0.0] * (7 - len(params))
        c = self.config
        for attempt in range(retries or c.retries):
            sent = time.monotonic()
            with self._send_lock:
                self.conn.mav.command_long_send(c.target_system, c.target_component, command, attempt, *p)
            with self._ack_cond:
                got = self._ack_cond.wait_for(lambda: self._acks.get(command, (0, -1))[1] >= sent, c.ack_timeout)
                if got:
                    result = self._acks[command][0]
                    if result != M.MAV_RESULT_ACCEPTED:
                        name = M.enums["MAV_RESULT"][result].name if result in M.enums["MAV_RESULT"] else result
                        raise CommandRejected(f"command {command} answered {name}")
                    return result
        raise TimeoutError(f"command {command}: no COMMAND_ACK after {retries or c.retries} tries"
                           + self._signing_hint())

    def param_read(self, name: str, value: float | None = None) -> float:
        """The vehicle's parameter ``name`` (PARAM_REQUEST_READ, retried until a PARAM_VALUE
        answers); with ``value``, set it first (PARAM_SET) and return what the vehicle then
        holds, which is the old value where it refused the new one. TimeoutError where the
        vehicle never answers (it has no such parameter)."""
        c = self.config
        for _ in range(c.retries):
            sent = time.monotonic()
            with self._send_lock:
                if value is None:
                    self.conn.mav.param_request_read_send(c.target_system, c.target_component,
                                                          name.encode(), -1)
                else:
                    self.conn.mav.param_set_send(c.target_system, c.target_component, name.encode(),
                                                 float(value), M.MAV_PARAM_TYPE_REAL32)
            with self._ack_cond:
                if self._ack_cond.wait_for(lambda: self._params.get(name, (0, -1))[1] >= sent,
                                           c.ack_timeout):
                    return self._params[name][0]
        raise TimeoutError(f"parameter {name}: no PARAM_VALUE after {c.retries} tries"
                           + self._signing_hint())

    def round_trip(self, timeout: float = 1.0) -> float:
        """One TIMESYNC round trip in seconds (raises TimeoutError if the answer is lost)."""
        ts1 = time.monotonic_ns()
        with self._lock:
            self._timesync[ts1] = math.nan
        with self._send_lock:
            self.conn.mav.timesync_send(0, ts1)
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            with self._lock:
                if not math.isnan(self._timesync[ts1]):
                    return self._timesync.pop(ts1)
            time.sleep(0.0005)
        with self._lock:
            self._timesync.pop(ts1, None)
        raise TimeoutError(f"no TIMESYNC answer within {timeout} s")

    def command_latency(self, samples: int = 5, timeout: float = 1.0) -> float:
        """The link's one-way latency, s: half the median of ``samples`` TIMESYNC round trips.
        What the tracker compensates (a lower bound on the real base: the autopilot's own
        processing and the motors add to it)."""
        trips = []
        for _ in range(samples):
            try:
                trips.append(self.round_trip(timeout))
            except TimeoutError:
                continue
        if not trips:
            raise TimeoutError(f"no TIMESYNC answer in {samples} tries: the link's latency is "
                               f"unknown")
        return float(np.median(trips)) / 2.0

    def mute(self, heartbeat: bool = False, setpoints: bool = False, seconds: float = 0.0) -> None:
        """Withhold heartbeats and/or setpoints for ``seconds``: how the vehicle's failsafes are tested."""
        until = time.monotonic() + float(seconds)
        with self._lock:
            if heartbeat:
                self._mute["heartbeat"] = until
            if setpoints:
                self._mute["setpoints"] = until

    def events(self) -> list[tuple[float, str]]:
        with self._lock:
            return list(self._events)

    @property
    def camera(self) -> FrameSource | LosslessFrameSource | None:
        return self._camera

    def close(self) -> None:
        if self._running:
            self._running = False
            self._poke()
            if self._thread.is_alive() and threading.current_thread() is not self._thread:
                self._thread.join(timeout=2.0)
        if self._camera is not None:
            self._camera.close()
            self._camera = None
        if self._depth is not None:
            self._depth.close()
            self._depth = None
        try:
            self.conn.close()
        except OSError:
            pass
        for fd in (self._wake_r, self._wake_w):
            try:
                os.close(fd)
            except OSError:
                pass
        self._wake_r = self._wake_w = -1

    def __enter__(self) -> "MavlinkBase":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    # -- internals ---------------------------------------------------------------------------
    def _poke(self) -> None:
        try:
            os.write(self._wake_w, b"x")
        except OSError:
            pass

    def _wait(self, predicate, timeout: float, message) -> None:
        deadline = time.monotonic() + timeout
        while not predicate():
            if time.monotonic() > deadline:
                raise TimeoutError(message())
            time.sleep(0.005)

    def _signing_hint(self) -> str:
        s = self.conn.mav.signing
        if s.secret_key is None or not s.reject_count:
            return ""
        return (f" ({self.counters['rejected_unsigned']} unsigned and {s.badsig_count} wrongly signed "
                "packets rejected: is the vehicle signing with this key?)")

    def _count_unsigned(self, _msg_id: int) -> None:
        self.counters["rejected_unsigned"] += 1

    def _request_rates(self) -> None:
        interval = 1e6 / self.config.odometry_hz
        try:
            self.command_long(M.MAV_CMD_SET_MESSAGE_INTERVAL, M.MAVLINK_MSG_ID_ODOMETRY, interval)
        except CommandRejected:
            for msg_id in (M.MAVLINK_MSG_ID_LOCAL_POSITION_NED, M.MAVLINK_MSG_ID_ATTITUDE):
                self.command_long(M.MAV_CMD_SET_MESSAGE_INTERVAL, msg_id, interval)

    @property
    def state_source(self) -> str | None:
        """Where the base's pose and speed come from: ODOMETRY, or, from a vehicle that grants
        none, LOCAL_POSITION_NED with ATTITUDE; None before either arrived."""
        with self._lock:
            if self._odom is not None:
                return "ODOMETRY"
            return "LOCAL_POSITION_NED+ATTITUDE" if self._lpn and self._att else None

    def _odometry(self):
        with self._lock:
            if self._odom is not None:
                return self._odom
            if self._lpn is None or self._att is None:
                return None
            (t1, n, e, vn, ve), (t2, yaw, rate, vt) = self._lpn, self._att
            forward = vn * math.cos(yaw) + ve * math.sin(yaw)
            pose, twist = frames.ned_frd_to_enu_flu((n, e, yaw), (forward, 0.0, rate))
            return min(t1, t2), pose, twist, vt

    def _loop(self) -> None:
        c = self.config
        next_setpoint = next_heartbeat = time.monotonic()
        fd = getattr(self.conn, "fd", None)
        while self._running:
            try:
                self._receive()
                now = time.monotonic()
                link.resync_signing(self.conn.mav)  # before anything this pass signs
                target, reasons = self._judge(now)
                self._watch_stall(now, target)
                with self._lock:
                    pending, self._command_pending = self._command_pending, False
                    muted_sp = now < self._mute["setpoints"]
                    muted_hb = now < self._mute["heartbeat"]
                if (pending or now >= next_setpoint) and not muted_sp:
                    self._send_setpoint(now, target, reasons, fresh_command=pending)
                    next_setpoint = now + 1.0 / c.setpoint_hz
                if now >= next_heartbeat:
                    if not muted_hb:
                        self._send_heartbeat(reasons)
                    next_heartbeat = max(next_heartbeat + 1.0 / c.heartbeat_hz, now)
                wait = max(0.0, min(next_setpoint, next_heartbeat, now + 0.01) - time.monotonic())
                ready = select.select([fd, self._wake_r] if fd is not None else [self._wake_r], [], [], wait)[0]
                if self._wake_r in ready:
                    try:
                        os.read(self._wake_r, 4096)
                    except OSError:
                        pass
            except (OSError, ValueError) as exc:
                if not self._running:
                    return
                self.counters["io_errors"] += 1
                log.warning("link error: %s", exc)
                time.sleep(0.05)

    def _judge(self, now: float) -> tuple[tuple[float, float], tuple[str, ...]]:
        c = self.config
        odom = self._odometry()
        reasons = []
        with self._lock:
            if self._estop:
                reasons.append("e-stop")
            if odom is None or now - odom[0] > c.odometry_timeout:
                reasons.append("odometry stale")
            if self._camera is not None:
                stamp = self._camera.latest()[1]
                if not stamp <= now or now - stamp > c.camera_timeout:  # nan counts as stale
                    reasons.append("camera stale")
            if self._depth is not None:
                stamp = self._depth.latest()[1]
                if not stamp <= now or now - stamp > c.camera_timeout:
                    reasons.append("depth stale")
            if now - self._command_time > c.command_timeout:
                reasons.append("command stale")
            if self._invalid:
                reasons.append("invalid command")
            if not (self.vehicle["armed"] and self.vehicle["mode"] == link.MODE_GUIDED):
                reasons.append("vehicle not armed in GUIDED")
            reasons = tuple(reasons)
            if reasons != self.reasons:
                self._events.append((now, "zero: " + ", ".join(reasons) if reasons else "driving"))
                if reasons and not set(reasons) <= _IDLE_REASONS:
                    log.warning("commanding zero: %s", ", ".join(reasons))
                self.reasons = reasons
            return ((0.0, 0.0) if reasons else self._command), reasons

    def _watch_stall(self, now: float, target: tuple[float, float]) -> None:
        """A base that does not move while asked to, for ``stall_time``: the real base's
        collision, which no autopilot reports (the simulated one sends COLLISION)."""
        c = self.config
        odom = self._odometry()
        if odom is None or self.collision is not None:
            return
        measured = odom[2]
        # (asked, moving) of the speed and the turn rate that are asked for beyond their limits
        asked = [(abs(a), abs(m)) for a, m, limit in ((target[0], measured[0], c.stall_speed),
                                                      (target[1], measured[2], c.stall_yaw_rate))
                 if abs(a) >= limit]
        if not asked or any(m >= c.stall_fraction * a for a, m in asked):
            self._stall_since = None
            return
        if self._stall_since is None:
            self._stall_since = now
        elif now - self._stall_since >= c.stall_time:
            self._collided(now, f"stall: asked {target[0]:.2f} m/s, {target[1]:.2f} rad/s; "
                                f"moving {measured[0]:.2f} m/s, {measured[2]:.2f} rad/s for "
                                f"{now - self._stall_since:.1f} s")

    def _collided(self, now: float, what: str) -> None:
        with self._lock:
            if self.collision is None:
                self.collision = what
                self._events.append((now, "collision: " + what))
                log.error("collision: %s", what)

    def _send_setpoint(self, now: float, target, reasons, fresh_command: bool) -> None:
        c = self.config
        _, frd = frames.enu_flu_to_ned_frd(twist_flu=(target[0], 0.0, target[1]))
        with self._send_lock:
            link.velocity_setpoint_send(self.conn.mav, int(now * 1000) & 0xFFFFFFFF, c.target_system,
                                        c.target_component, frd[0], frd[1], frd[2])
        sent = time.monotonic()
        with self._lock:
            self.counters["setpoints"] += 1
            self.sent.append((sent, target[0], target[1], reasons))
            if fresh_command and not reasons:
                self.latencies.append((self._command_image, self._command_time, sent))

    def _send_heartbeat(self, reasons) -> None:
        hard = set(reasons) - _IDLE_REASONS
        status = (M.MAV_STATE_EMERGENCY if "e-stop" in reasons else
                  M.MAV_STATE_CRITICAL if hard else M.MAV_STATE_ACTIVE)
        with self._send_lock:
            self.conn.mav.heartbeat_send(M.MAV_TYPE_GCS, M.MAV_AUTOPILOT_INVALID, 0, 0, status)
        self.counters["heartbeats"] += 1

    def _receive(self) -> None:
        for _ in range(500):
            try:
                msg = self.conn.recv_msg()
            except (OSError, ValueError):
                raise
            except Exception as exc:  # noqa: BLE001 - a malformed packet must not end the loop
                self.counters["bad_packets"] += 1
                log.debug("receive: %s", exc)
                continue
            if msg is None:
                return
            self._handle(msg, time.monotonic())

    def _handle(self, msg, now: float) -> None:
        kind = msg.get_type()
        if kind == "BAD_DATA":
            self.counters["bad_packets"] += 1
            return
        c = self.config
        if msg.get_srcSystem() != c.target_system:
            return
        with self._lock:
            if kind == "HEARTBEAT" and msg.get_srcComponent() == c.target_component:
                v = self.vehicle
                v["heartbeat"] = now
                v["armed"] = bool(msg.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED)
                v["mode"], v["type"] = int(msg.custom_mode), int(msg.type)
            elif kind == "ODOMETRY":
                if msg.frame_id not in (M.MAV_FRAME_LOCAL_NED, M.MAV_FRAME_LOCAL_FRD) or not all(
                        math.isfinite(x) for x in (msg.x, msg.y, msg.vx, msg.vy, msg.yawspeed, *msg.q)):
                    self.counters["odometry_rejected"] += 1
                    return
                vt = msg.time_usec * 1e-6
                verdict = self._clock.accept(vt, now)
                if verdict == "old":
                    self.counters["odometry_out_of_order"] += 1
                    return
                if verdict == "jump":
                    self.counters["odometry_time_jumps"] += 1
                    return
                if verdict == "reset":
                    before = self._odom[3] if self._odom is not None else math.nan
                    self.counters["vehicle_restarts"] += 1
                    text = (f"vehicle time went from {before:.1f} s to {vt:.1f} s: "
                            + ("the vehicle restarted" if vt < before else "its clock jumped")
                            + "; odometry resumes")
                    self._events.append((now, text))
                    log.warning(text)
                yaw = frames.quaternion_yaw(msg.q)
                pose, twist = frames.ned_frd_to_enu_flu((msg.x, msg.y, yaw), (msg.vx, msg.vy, msg.yawspeed))
                self._odom = (now, pose, twist, vt)
            elif kind == "LOCAL_POSITION_NED":
                self._lpn = (now, msg.x, msg.y, msg.vx, msg.vy)
            elif kind == "ATTITUDE":
                self._att = (now, msg.yaw, msg.yawspeed, msg.time_boot_ms * 1e-3)
            elif kind == "COMMAND_ACK":
                self._acks[int(msg.command)] = (int(msg.result), now)
                self._ack_cond.notify_all()
            elif kind == "TIMESYNC":
                if msg.tc1 != 0 and msg.ts1 in self._timesync:
                    self._timesync[msg.ts1] = (time.monotonic_ns() - msg.ts1) * 1e-9
            elif kind == "COLLISION":
                self._collided(now, f"the vehicle reports COLLISION (threat level {msg.threat_level})")
            elif kind == "PARAM_VALUE":
                from hil.params import decode_id

                self._params[decode_id(msg.param_id)] = (float(msg.param_value), now)
                self._ack_cond.notify_all()
            elif kind == "STATUSTEXT":
                text = msg.text if isinstance(msg.text, str) else msg.text.decode(errors="replace")
                self._events.append((now, "vehicle: " + text.rstrip("\x00")))
                log.info("vehicle: %s", text)


def install_signal_stop(base: MavlinkBase) -> None:
    """SIGINT and SIGTERM: zero velocity and a disarm, then exit with 128 + the signal number."""

    def handler(signum, _frame):
        signal.signal(signum, signal.SIG_DFL)  # a second signal ends the process outright
        try:
            base.emergency_stop()
        except Exception as exc:  # noqa: BLE001 - exiting matters more than the report
            log.error("e-stop: %s", exc)
        raise SystemExit(128 + signum)

    signal.signal(signal.SIGINT, handler)
    signal.signal(signal.SIGTERM, handler)
