"""The simulator served as a MAVLink vehicle with ArduPilot Rover's conventions.

One process: ``SimBase`` paced at real time (one control period per tick), a UDP endpoint that
talks to every peer it hears (as an autopilot's UDP port does), telemetry streams at requested
rates, and the front camera published as MJPEG over HTTP, never over MAVLink.

Control is accepted only from SYSID_MYGCS and only when addressed to this vehicle; setpoints
move the robot only when it is armed and in GUIDED, read as ArduPilot Rover reads them
(``hil.guided``). Its parameters (``hil.params``) are served as ArduPilot serves its own, and
anyone may read them and the (empty) mission. Every packet goes through a robust parser and a
handler that counts and logs what it rejects rather than raising.
"""

from __future__ import annotations

import json
import logging
import math
import select
import socket
import sys
import time
from dataclasses import asdict, dataclass, field

import numpy as np

from hil import frames, guided, link
from hil.camera import MjpegServer
from hil.link import mavlink as M
from hil.params import BY_NAME, FS_ACTION_HOLD, ParamStore, decode_id
from sim.base import SimBase

log = logging.getLogger("hil.vehicle")

MAV_RESULT = M.enums["MAV_RESULT"]


@dataclass(frozen=True)
class VehicleConfig:
    """Identity, failsafes and rates of the simulated vehicle.

    - ``params``: ArduPilot Rover parameters set at start (``hil.params``; the rest keep
      ArduPilot's defaults). The GCS failsafe is theirs: with FS_GCS_ENABLE set and no
      HEARTBEAT from SYSID_MYGCS for FS_GCS_TIMEOUT s while armed in GUIDED, the vehicle does
      FS_ACTION (Hold, and stays there); only that system id's heartbeats count. Off by default,
      as on a fresh ArduPilot.
    - ``setpoint_timeout`` (3.0 s): with no speed setpoint for this long the vehicle stops but
      stays in GUIDED, as ArduPilot Rover does ("target not received last 3secs, stopping",
      fixed in its code); a position target holds until reached. The bridge's own 0.5 s
      stale-command stop acts long before.
    - ``odometry_hz`` (50): ODOMETRY stream rate until a SET_MESSAGE_INTERVAL changes it.
    - ``peer_timeout`` (5 s): telemetry goes to every address that sent an accepted message
      within this time.
    - ``max_peers`` (8): at most this many such addresses; the stalest is dropped beyond it.
    - ``start_on_arm``: the simulation stands still (no physics, the walkers waiting, the
      camera repeating its first view at its rate) until the vehicle is first armed in
      GUIDED, so that an episode starts at its time 0 whenever the navigator arms it, as it
      does in process (``stepnav hil eval``).
    """

    system_id: int = 1
    component_id: int = M.MAV_COMP_ID_AUTOPILOT1
    setpoint_timeout: float = 3.0
    odometry_hz: float = 50.0
    heartbeat_hz: float = 1.0
    peer_timeout: float = 5.0
    max_peers: int = 8
    link_id: int = 1
    params: tuple[tuple[str, float], ...] = ()
    odometry: bool = True  # False: no ODOMETRY at all, as an autopilot that does not send it
    # where the odometry frame's origin lies on Earth (latitude, longitude in degrees, altitude
    # in m), for GLOBAL_POSITION_INT and HOME_POSITION: ArduPilot SITL's default home
    origin: tuple[float, float, float] = (-35.363261, 149.165230, 584.0)
    start_on_arm: bool = False

    def __post_init__(self) -> None:
        if not isinstance(self.system_id, int) or not 1 <= self.system_id <= 255:
            raise ValueError(f"system_id must be an integer in [1, 255], got {self.system_id!r}")
        ParamStore(dict(self.params))  # each name known and each value in range
        lat, lon, alt = (float(v) for v in self.origin)
        if not (-90 < lat < 90 and -180 <= lon <= 180 and math.isfinite(alt)):
            raise ValueError(f"origin must be LAT,LON,ALT with latitude in (-90, 90) and "
                             f"longitude in [-180, 180], got {self.origin!r}")
        for name in ("setpoint_timeout", "odometry_hz", "heartbeat_hz", "peer_timeout"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise ValueError(f"{name} must be a positive number, got {v!r}")
        if not isinstance(self.max_peers, int) or self.max_peers < 1:
            raise ValueError(f"max_peers must be a positive integer, got {self.max_peers!r}")


@dataclass
class Counters:
    """What the vehicle received and what it did with it (printed as JSON on exit)."""

    datagrams: int = 0
    messages: int = 0
    bad_data: int = 0
    parser_errors: int = 0
    unknown: int = 0
    unhandled: int = 0
    rejected_unsigned: int = 0
    rejected_bad_signature: int = 0
    wrong_target: int = 0
    wrong_source: int = 0
    gcs_heartbeats: int = 0
    setpoints_obeyed: int = 0
    setpoints_obeyed_unsigned: int = 0
    setpoints_not_guided: int = 0
    setpoints_invalid: int = 0
    setpoints_clamped: int = 0
    setpoints_unsupported: int = 0
    commands: int = 0
    commands_unsupported: int = 0
    arms: int = 0
    disarms: int = 0
    setpoint_timeouts: int = 0
    gcs_failsafes: int = 0
    overruns: int = 0
    frames_published: int = 0
    params_set: int = 0
    collisions: int = 0
    params_refused: int = 0
    events: list = field(default_factory=list)


class _Peers:
    """A UDP server socket that replies to every recently heard address (at most ``max_peers``).

    An address that sent a message from SYSID_MYGCS (on a signing vehicle, any message that
    passed the signature) is trusted: others never evict it. Sixteen spoofed source ports with
    valid heartbeats took the ground station's telemetry from 47 Hz to 1.2 Hz by pushing it out
    of an eight-place table."""

    def __init__(self, host: str, port: int, config: VehicleConfig):
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind((host, port))
        self.sock.setblocking(False)
        self.address = self.sock.getsockname()[:2]
        self._config = config
        self.heard: dict = {}
        self.trusted: set = set()

    def hear(self, addr, now: float, trusted: bool = False) -> None:
        if trusted:
            self.trusted.add(addr)
        if addr not in self.heard and len(self.heard) >= self._config.max_peers:
            others = [a for a in self.heard if a not in self.trusted]
            if not others and addr not in self.trusted:
                return  # a full table of trusted peers takes no stranger
            del self.heard[min(others or self.heard, key=self.heard.get)]
        self.heard[addr] = now

    def write(self, buf: bytes) -> None:
        now = time.monotonic()
        for addr, t in list(self.heard.items()):
            if now - t > self._config.peer_timeout:
                del self.heard[addr]
                self.trusted.discard(addr)
                continue
            try:
                self.sock.sendto(buf, addr)
            except OSError as exc:  # an unreachable peer must not stop the vehicle
                log.debug("send to %s failed: %s", addr, exc)


class Vehicle:
    def __init__(self, sim: SimBase, config: VehicleConfig = VehicleConfig(), *, host: str = "127.0.0.1",
                 port: int = 0, key: bytes | None = None, camera: MjpegServer | None = None,
                 peers: _Peers | None = None, agents=None):
        """Serves on ``host``:``port``, or on ``peers``, a socket bound already. ``agents`` (a
        scene's sim.scene.AgentDriver) puts its moving agents on the camera server's
        ``/agents`` every tick, for a privileged planner in rehearsal."""
        self.sim, self.config, self.key, self.camera = sim, config, key, camera
        self.agents = agents
        self.counters = Counters()
        self.params = ParamStore(dict(config.params))
        self.peers = peers if peers is not None else _Peers(host, port, config)
        self.out = M.MAVLink(self.peers, srcSystem=config.system_id, srcComponent=config.component_id)
        self.parser = M.MAVLink(None, srcSystem=config.system_id, srcComponent=config.component_id)
        self.parser.robust_parsing = True
        if key is not None:
            link.setup_signing(self.out, key, config.link_id)
            link.setup_signing(self.parser, key, config.link_id)
            self.parser.signing = self.out.signing  # one replay window for sending and receiving
        self.boot = time.monotonic()
        self.armed = False
        self.mode = link.MODE_HOLD
        self.last_gcs_heartbeat = -math.inf
        self._gcs_lost = False  # the failsafe has acted on this silence already
        self._collision_reported = False
        self.target = guided.Target("twist")  # the last guided target obeyed
        self.last_setpoint = -math.inf
        self._timed_out = True
        # streamed messages and their periods (None: off until asked for)
        self.intervals = {M.MAVLINK_MSG_ID_ODOMETRY: 1.0 / config.odometry_hz,
                          M.MAVLINK_MSG_ID_HEARTBEAT: 1.0 / config.heartbeat_hz,
                          **{i: None for i in _ON_REQUEST}}
        if not config.odometry:  # not streamed, and SET_MESSAGE_INTERVAL for it is UNSUPPORTED
            del self.intervals[M.MAVLINK_MSG_ID_ODOMETRY]
        self._due = {k: 0.0 for k in self.intervals}
        self._frame_stamp = -math.inf
        self.started = not config.start_on_arm  # the simulation's clock runs
        self._held_frame = -math.inf  # when the still view was last sent, standing still
        self._frame_index = 0

    # -- receiving -------------------------------------------------------------------------
    def receive(self, addr, data: bytes, now: float) -> None:
        """Parse one datagram and act on it. Never raises: bad input is counted and dropped."""
        c = self.counters
        c.datagrams += 1
        parser = self.parser
        s = parser.signing
        before = (s.reject_count, s.badsig_count)
        try:
            msgs = parser.parse_buffer(data) or []
        except Exception as exc:  # noqa: BLE001 - malformed bytes must never stop the vehicle
            c.parser_errors += 1
            log.debug("parser error from %s: %s", addr, exc)
            msgs = []
        # A datagram holds whole frames: a truncated tail is dropped here rather than allowed to
        # swallow the start of the next datagram, which may come from someone else.
        parser.buf, parser.buf_index = bytearray(), 0
        parser.expected_length = M.HEADER_LEN_V1 + 2
        if s.secret_key is not None:
            bad = s.badsig_count - before[1]
            c.rejected_bad_signature += bad
            c.rejected_unsigned += s.reject_count - before[0] - bad
        for msg in msgs:
            try:
                self._dispatch(addr, msg, now)
            except Exception as exc:  # noqa: BLE001
                c.parser_errors += 1
                log.warning("dropped a %s that could not be handled: %s", msg.get_type(), exc)

    def _dispatch(self, addr, msg, now: float) -> None:
        c = self.counters
        kind = msg.get_type()
        if kind == "BAD_DATA":
            c.bad_data += 1
            return
        if kind == "UNKNOWN" or kind.startswith("UNKNOWN_"):
            c.unknown += 1
            return
        c.messages += 1
        src = msg.get_srcSystem()
        handler = getattr(self, f"_on_{kind.lower()}", None)
        gcs = int(self.params["SYSID_MYGCS"])
        self.peers.hear(addr, now, trusted=src == gcs or (self.key is not None and msg.get_signed()))
        if kind == "HEARTBEAT":
            if src == gcs:
                self.last_gcs_heartbeat = now
                c.gcs_heartbeats += 1
            return
        if kind == "TIMESYNC":
            if msg.tc1 == 0:  # a request; answer with our clock
                self.out.timesync_send(int((now - self.boot) * 1e9), msg.ts1)
            return
        if handler is None:
            c.unhandled += 1
            return
        if src != gcs and kind not in _ANYONE_MAY_ASK:
            c.wrong_source += 1
            log.info("ignored %s from system %d (GCS is %d)", kind, src, gcs)
            return
        if msg.target_system != self.config.system_id or getattr(
                msg, "target_component", 0) not in (0, self.config.component_id):
            c.wrong_target += 1
            return
        handler(msg, now)

    # -- parameters and missions (what a ground station asks for on connecting) ------------
    def _send_param(self, name: str) -> None:
        self.out.param_value_send(name.encode(), float(self.params[name]), BY_NAME[name].kind,
                                  len(self.params), self.params.index(name))

    def _on_param_request_list(self, msg, now: float) -> None:
        for name in self.params.values:
            self._send_param(name)

    def _on_param_request_read(self, msg, now: float) -> None:
        name = decode_id(msg.param_id) if msg.param_index < 0 else self.params.at(msg.param_index)
        if name in self.params.values:
            self._send_param(name)  # an unknown one goes unanswered, as on ArduPilot

    def _on_param_set(self, msg, now: float) -> None:
        name = decode_id(msg.param_id)
        if name not in self.params.values:
            self.counters.params_refused += 1
            return  # ArduPilot ignores a name it does not have
        try:
            value = self.params.set(name, msg.param_value)
        except ValueError as exc:
            self.counters.params_refused += 1
            self._event(f"refused: {exc}", now)
        else:
            self.counters.params_set += 1
            self._event(f"{name} = {value:g}", now)
        self._send_param(name)  # the value now in force, refused or not

    def _on_file_transfer_protocol(self, msg, now: float) -> None:
        """MAVLink FTP, which MAVProxy tries first for the parameters: refused at once (NAK),
        so that it falls back to PARAM_REQUEST_LIST instead of waiting out its timeouts."""
        payload = bytes(msg.payload)
        seq, session, opcode = payload[0] | payload[1] << 8, payload[2], payload[3]
        error = _FTP_FILE_NOT_FOUND if opcode == _FTP_OPEN_FILE_RO else _FTP_UNKNOWN_COMMAND
        reply = bytes([(seq + 1) & 0xFF, (seq + 1) >> 8 & 0xFF, session, _FTP_NAK, 1, opcode, 0, 0,
                       0, 0, 0, 0, error])
        self.out.file_transfer_protocol_send(0, msg.get_srcSystem(), msg.get_srcComponent(),
                                             list(reply.ljust(251, b"\0")))

    def _on_mission_request_list(self, msg, now: float) -> None:
        self.out.mission_count_send(msg.get_srcSystem(), msg.get_srcComponent(), 0,
                                    getattr(msg, "mission_type", 0))

    def _event(self, text: str, now: float) -> None:
        log.info(text)
        self.counters.events.append((round(now - self.boot, 3), text))
        del self.counters.events[:-50]
        self.out.statustext_send(M.MAV_SEVERITY_INFO, text.encode()[:50])

    def _ack(self, command: int, result: int) -> None:
        self.out.command_ack_send(command, result)

    def _set_mode(self, mode: int, now: float) -> bool:
        if mode not in link.MODE_NAMES:
            return False
        if mode != self.mode:
            self.mode = mode
            self.target = guided.Target("twist")  # a new mode starts at rest, as on ArduPilot
            self._event(f"mode {link.MODE_NAMES[mode]}", now)
        return True

    def _on_set_mode(self, msg, now: float) -> None:
        ok = bool(msg.base_mode & M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED) and self._set_mode(int(msg.custom_mode), now)
        self._ack(M.MAV_CMD_DO_SET_MODE, M.MAV_RESULT_ACCEPTED if ok else M.MAV_RESULT_UNSUPPORTED)

    def _on_command_long(self, msg, now: float) -> None:
        c = self.counters
        if msg.target_component not in (0, self.config.component_id):
            c.wrong_target += 1
            return
        c.commands += 1
        cmd, p = msg.command, (msg.param1, msg.param2, msg.param3)
        result = M.MAV_RESULT_ACCEPTED
        if not all(math.isfinite(x) for x in p):
            result = M.MAV_RESULT_DENIED
        elif cmd == M.MAV_CMD_COMPONENT_ARM_DISARM:
            if p[0] == 1.0:
                if not self.armed:
                    self.armed, c.arms = True, c.arms + 1
                    self.last_gcs_heartbeat = max(self.last_gcs_heartbeat, now)
                    self._event("armed", now)
            elif p[0] == 0.0:
                if self.armed:
                    self.armed, c.disarms = False, c.disarms + 1
                    self._event("disarmed", now)
            else:
                result = M.MAV_RESULT_DENIED
        elif cmd == M.MAV_CMD_DO_SET_MODE:
            ok = int(p[0]) & M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED and self._set_mode(int(p[1]), now)
            result = M.MAV_RESULT_ACCEPTED if ok else M.MAV_RESULT_UNSUPPORTED
        elif cmd in (M.MAV_CMD_REQUEST_MESSAGE, M.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES,
                     M.MAV_CMD_GET_HOME_POSITION):
            msg_id = {M.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES: M.MAVLINK_MSG_ID_AUTOPILOT_VERSION,
                      M.MAV_CMD_GET_HOME_POSITION: M.MAVLINK_MSG_ID_HOME_POSITION}.get(cmd, int(p[0]))
            if msg_id not in self.intervals and msg_id not in _ONCE:
                result = M.MAV_RESULT_UNSUPPORTED
            else:  # answered after the ACK, as ArduPilot does
                self._ack(cmd, result)
                self._send(msg_id, self.sim.observe(), int((now - self.boot) * 1000))
                return
        elif cmd == M.MAV_CMD_SET_MESSAGE_INTERVAL:
            msg_id, interval = int(p[0]), p[1]
            if msg_id not in self.intervals:
                result = M.MAV_RESULT_UNSUPPORTED
            elif interval == -1:
                self.intervals[msg_id] = None
            elif interval == 0:
                self.intervals[msg_id] = self._default_interval(msg_id)
            elif interval >= 1000:  # at most 1 kHz; ArduPilot clamps the same way
                self.intervals[msg_id] = interval * 1e-6
            else:
                result = M.MAV_RESULT_DENIED
        else:
            c.commands_unsupported += 1
            result = M.MAV_RESULT_UNSUPPORTED
        self._ack(cmd, result)

    def _on_request_data_stream(self, msg, now: float) -> None:
        """The older stream request MAVProxy and Mission Planner send on connecting: a rate in
        Hz (0, or start_stop 0: off) for each message of ArduPilot's stream group."""
        ids = _STREAMS.get(msg.req_stream_id)
        if ids is None:
            self.counters.unhandled += 1
            return
        for msg_id in ids:
            on = msg.start_stop and msg.req_message_rate > 0
            self.intervals[msg_id] = 1.0 / min(msg.req_message_rate, 50) if on else None

    def _default_interval(self, msg_id: int) -> float | None:
        return {M.MAVLINK_MSG_ID_ODOMETRY: 1.0 / self.config.odometry_hz,
                M.MAVLINK_MSG_ID_HEARTBEAT: 1.0 / self.config.heartbeat_hz}.get(msg_id)

    def _on_set_position_target_local_ned(self, msg, now: float) -> None:
        """A guided target, read as ArduPilot Rover reads it (``hil.guided``)."""
        c = self.counters
        fields = (msg.x, msg.y, msg.vx, msg.vy, msg.yaw, msg.yaw_rate)
        finite = all(math.isfinite(v) for v in fields)
        target = guided.target_of(msg.coordinate_frame, msg.type_mask, (msg.x, msg.y),
                                  (msg.vx, msg.vy), msg.yaw, msg.yaw_rate,
                                  self.sim.pose()) if finite else None
        if finite and target is None:
            c.setpoints_unsupported += 1
            return
        if not (self.armed and self.mode == link.MODE_GUIDED):
            c.setpoints_not_guided += 1
            return
        if target is None:
            # A corrupt command is no reason to keep driving on the last good one.
            c.setpoints_invalid += 1
            self.target, self.last_setpoint = guided.Target("twist"), now
            log.warning("non-finite setpoint: stopping")
            return
        if target.kind == "twist":
            speed, turn = self._limits()
            if abs(target.v) > speed or abs(target.omega) > turn:
                c.setpoints_clamped += 1
        c.setpoints_obeyed += 1
        if self.key is not None and not msg.get_signed():
            c.setpoints_obeyed_unsigned += 1
        self.target, self.last_setpoint = target, now
        self._timed_out = False

    def guided_command(self) -> tuple[float, float]:
        """This tick's (v, omega) for the target, within SPEED_MAX and ATC_STR_RAT_MAX."""
        v, omega = guided.command(self.target, self.sim.pose(), self.params["CRUISE_SPEED"],
                                  self.params["WP_RADIUS"])
        speed, turn = self._limits()
        return float(np.clip(v, -speed, speed)), float(np.clip(omega, -turn, turn))

    def _limits(self) -> tuple[float, float]:
        """The fastest speed (m/s) and turn rate (rad/s) obeyed: SPEED_MAX and ATC_STR_RAT_MAX,
        0 for the drive's own limits."""
        drive = self.sim.config.drive
        speed, turn = self.params["SPEED_MAX"], math.radians(self.params["ATC_STR_RAT_MAX"])
        return (speed if speed > 0 else drive.max_speed), (turn if turn > 0 else drive.max_yaw_rate)

    # -- the control tick ------------------------------------------------------------------
    def tick(self, now: float) -> None:
        c = self.counters
        cfg, p = self.config, self.params
        if p["FS_GCS_ENABLE"] and self.armed and self.mode == link.MODE_GUIDED \
                and now - self.last_gcs_heartbeat > p["FS_GCS_TIMEOUT"] and not self._gcs_lost:
            self._gcs_lost = True
            c.gcs_failsafes += 1
            if p["FS_ACTION"] == FS_ACTION_HOLD:
                self._set_mode(link.MODE_HOLD, now)
                self._event("GCS failsafe: HOLD", now)
            else:
                self._event("GCS failsafe: FS_ACTION 0, no action", now)
        if now - self.last_gcs_heartbeat <= p["FS_GCS_TIMEOUT"]:
            self._gcs_lost = False
        # as on ArduPilot, a position target holds until reached; speeds and turn rates time out
        fresh = now - self.last_setpoint <= cfg.setpoint_timeout or self.target.kind == "position"
        if not fresh and not self._timed_out:
            self._timed_out = True
            c.setpoint_timeouts += 1
            self._event("setpoint timeout: stop", now)
        if self.armed and self.mode == link.MODE_GUIDED and fresh:
            self.sim.command(*self.guided_command())
        else:
            self.sim.stop()
        if not self.started and self.armed and self.mode == link.MODE_GUIDED:
            self.started = True
            self._event("armed in GUIDED: the simulation starts", now)
        if self.started:
            self.sim.step()
        elif self.camera is not None and now - self._held_frame >= 1.0 / self.sim.config.camera.rate_hz:
            self._frame_stamp, self._held_frame = -math.inf, now  # the still view, fresh
        link.resync_signing(self.out)  # before this tick's telemetry is signed
        if self.sim.collided and not self._collision_reported:
            self._report_collision(now)
        self._stream(now)

    def _report_collision(self, now: float) -> None:
        """A contact with an obstacle, told the ground station once: MAVLink's COLLISION (src
        0, id 0, action REPORT, threat HIGH, every distance 0: a contact now, not a predicted
        encounter), and a STATUSTEXT naming what touched what. The simulator latches it until
        the next reset, as a real crash ends a run."""
        self._collision_reported = True
        self.counters.collisions += 1
        self.out.collision_send(0, 0, M.MAV_COLLISION_ACTION_REPORT,
                                M.MAV_COLLISION_THREAT_LEVEL_HIGH, 0.0, 0.0, 0.0)
        first = self.sim.contacts[0] if self.sim.contacts else ("robot", "obstacle")
        self._event(f"collision: {first[0].split('/')[-1]} {first[1]}", now)

    def _stream(self, now: float) -> None:
        obs = self.sim.observe()
        t_ms = int((now - self.boot) * 1000)
        for msg_id, interval in self.intervals.items():
            if interval is None or now < self._due[msg_id]:
                continue
            self._due[msg_id] = max(self._due[msg_id] + interval, now - interval)
            self._send(msg_id, obs, t_ms)
        if self.camera is not None and obs.image is not None and obs.image_stamp > self._frame_stamp:
            self._frame_stamp = obs.image_stamp
            captured = time.time()
            self.camera.publish(obs.image, captured)
            if isinstance(obs.extras.get("depth"), np.ndarray):  # rendered with the same frame
                self.camera.publish_depth(obs.extras["depth"], captured)
            self._frame_index += 1
            self.counters.frames_published += 1
        if self.camera is not None and self.agents is not None:
            self.camera.publish_agents(self.agents.moving_circles(), time.time())

    def _send(self, msg_id: int, obs, t_ms: int) -> None:
        pose, twist = frames.enu_flu_to_ned_frd(obs.pose, (obs.velocity[0], 0.0, obs.velocity[1]))
        q = frames.yaw_quaternion(pose[2])
        if msg_id == M.MAVLINK_MSG_ID_HEARTBEAT:
            base = M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | (M.MAV_MODE_FLAG_SAFETY_ARMED if self.armed else 0)
            if self.mode == link.MODE_GUIDED:
                base |= M.MAV_MODE_FLAG_GUIDED_ENABLED
            status = M.MAV_STATE_ACTIVE if self.armed else M.MAV_STATE_STANDBY
            self.out.heartbeat_send(M.MAV_TYPE_GROUND_ROVER, M.MAV_AUTOPILOT_ARDUPILOTMEGA, base,
                                    self.mode, status)
        elif msg_id == M.MAVLINK_MSG_ID_ODOMETRY:
            nan21 = [math.nan] * 21  # unknown covariance, as the message defines it
            self.out.odometry_send(t_ms * 1000, M.MAV_FRAME_LOCAL_NED, M.MAV_FRAME_BODY_FRD,
                                   pose[0], pose[1], 0.0, q, twist[0], twist[1], 0.0,
                                   0.0, 0.0, twist[2], nan21, nan21, 0, M.MAV_ESTIMATOR_TYPE_NAIVE, 100)
        elif msg_id == M.MAVLINK_MSG_ID_LOCAL_POSITION_NED:
            c, s = math.cos(pose[2]), math.sin(pose[2])
            self.out.local_position_ned_send(t_ms, pose[0], pose[1], 0.0, twist[0] * c, twist[0] * s, 0.0)
        elif msg_id == M.MAVLINK_MSG_ID_ATTITUDE:
            self.out.attitude_send(t_ms, 0.0, 0.0, pose[2], 0.0, 0.0, twist[2])
        elif msg_id == M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT:
            lat, lon = frames.enu_to_geodetic(self.config.origin, obs.pose[0], obs.pose[1])
            c, s = math.cos(pose[2]), math.sin(pose[2])
            self.out.global_position_int_send(
                t_ms, round(lat * 1e7), round(lon * 1e7), round(self.config.origin[2] * 1e3), 0,
                round(100 * twist[0] * c), round(100 * twist[0] * s), 0,
                round(math.degrees(pose[2]) % 360 * 100) % 36000)
        elif msg_id == M.MAVLINK_MSG_ID_HOME_POSITION:
            lat, lon, alt = self.config.origin  # home is where the odometry frame starts
            self.out.home_position_send(round(lat * 1e7), round(lon * 1e7), round(alt * 1e3),
                                        0.0, 0.0, 0.0, [1.0, 0.0, 0.0, 0.0], 0.0, 0.0, 0.0)
        elif msg_id == M.MAVLINK_MSG_ID_VFR_HUD:
            self.out.vfr_hud_send(0.0, abs(float(obs.velocity[0])),
                                  round(math.degrees(pose[2])) % 360, 0, self.config.origin[2], 0.0)
        elif msg_id == M.MAVLINK_MSG_ID_SYS_STATUS:
            # no sensors or battery are simulated: what it says is that the link is healthy
            self.out.sys_status_send(0, 0, 0, 0, 0, -1, -1, 0, 0, 0, 0, 0, 0)
        elif msg_id == M.MAVLINK_MSG_ID_AUTOPILOT_VERSION:
            caps = (M.MAV_PROTOCOL_CAPABILITY_MAVLINK2 | M.MAV_PROTOCOL_CAPABILITY_PARAM_FLOAT
                    | M.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_LOCAL_NED)
            self.out.autopilot_version_send(caps, 0, 0, 0, 0, [0] * 8, [0] * 8, [0] * 8, 0, 0,
                                            self.config.system_id)

    def run(self, should_stop) -> None:
        """Real-time loop until ``should_stop()``: receive until the tick is due, then tick."""
        period = self.sim.control_period
        next_tick = time.monotonic()
        sock = self.peers.sock
        while not should_stop():
            while True:
                wait = next_tick - time.monotonic()
                if wait <= 0:
                    break
                ready, _, _ = select.select([sock], [], [], wait)
                if ready:
                    self._drain(sock)
            now = time.monotonic()
            self.tick(now)
            next_tick += period
            if time.monotonic() - next_tick > 5 * period:  # fell behind: do not try to catch up
                self.counters.overruns += 1
                next_tick = time.monotonic()

    def _drain(self, sock: socket.socket) -> None:
        for _ in range(256):
            try:
                data, addr = sock.recvfrom(65536)
            except (BlockingIOError, InterruptedError):
                return
            except OSError as exc:  # e.g. an ICMP port-unreachable from a departed peer
                log.debug("recv: %s", exc)
                continue
            self.receive(addr, data, time.monotonic())

    def summary(self) -> dict:
        out = asdict(self.counters)
        out.update(pose=[round(float(x), 4) for x in self.sim.pose()], armed=self.armed,
                   mode=link.MODE_NAMES.get(self.mode, str(self.mode)),
                   collided=bool(self.sim.collided), contacts=[list(c) for c in self.sim.contacts[:4]],
                   sim_time=round(self.sim.time, 3))
        return out


# Streamed only once asked for (SET_MESSAGE_INTERVAL, REQUEST_DATA_STREAM), and sent once on
# MAV_CMD_REQUEST_MESSAGE; ArduPilot's stream groups of them
_ON_REQUEST = (M.MAVLINK_MSG_ID_LOCAL_POSITION_NED, M.MAVLINK_MSG_ID_ATTITUDE,
               M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT, M.MAVLINK_MSG_ID_SYS_STATUS,
               M.MAVLINK_MSG_ID_VFR_HUD, M.MAVLINK_MSG_ID_HOME_POSITION)
_ONCE = (M.MAVLINK_MSG_ID_AUTOPILOT_VERSION,)
_STREAMS = {
    M.MAV_DATA_STREAM_EXTENDED_STATUS: (M.MAVLINK_MSG_ID_SYS_STATUS,),
    M.MAV_DATA_STREAM_POSITION: (M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT,
                                 M.MAVLINK_MSG_ID_LOCAL_POSITION_NED),
    M.MAV_DATA_STREAM_EXTRA1: (M.MAVLINK_MSG_ID_ATTITUDE,),
    M.MAV_DATA_STREAM_EXTRA2: (M.MAVLINK_MSG_ID_VFR_HUD,),
}
_STREAMS[M.MAV_DATA_STREAM_ALL] = tuple(i for ids in _STREAMS.values() for i in ids)
for _unsent in (M.MAV_DATA_STREAM_RAW_SENSORS, M.MAV_DATA_STREAM_RC_CHANNELS,
                M.MAV_DATA_STREAM_RAW_CONTROLLER, M.MAV_DATA_STREAM_EXTRA3):
    _STREAMS[_unsent] = ()  # nothing this vehicle simulates belongs to them

# What any ground station may ask for, not only SYSID_MYGCS (ArduPilot answers them all): the
# parameters and the mission, read only
_ANYONE_MAY_ASK = frozenset({"PARAM_REQUEST_LIST", "PARAM_REQUEST_READ", "MISSION_REQUEST_LIST",
                             "REQUEST_DATA_STREAM", "FILE_TRANSFER_PROTOCOL"})
# MAVLink FTP (its payload: seq u16, session, opcode, size, req_opcode, burst_complete, padding,
# offset u32, data): the opcodes and errors a NAK needs
_FTP_OPEN_FILE_RO, _FTP_NAK, _FTP_UNKNOWN_COMMAND, _FTP_FILE_NOT_FOUND = 4, 129, 7, 10


def serve(listen: str, camera_port: int | None, config: VehicleConfig, key: bytes | None,
          world: str = "default", pose=None, camera_hz: float | None = None,
          should_stop=lambda: False, announce=print, scene: str | None = None, seed: int = 0,
          randomization: str = "basic", depth: bool = False, camera_quality: int = 90) -> dict:
    """Build the simulator and serve it until ``should_stop()``; returns the counters.

    ``scene`` ("indoor" or "urban") serves the procedural scene of ``seed`` under
    ``randomization``, with its moving agents, command latency and image sensor, from the
    scene's start pose unless ``pose`` is given; otherwise ``world`` picks
    robots/jackal/scene.xml or an empty arena, from the origin.
    ``depth`` renders the camera's depth too and serves it beside the colour frames;
    ``camera_quality`` is the MJPEG stream's JPEG quality.
    """
    from hil.addresses import bind_error, check_listen, check_port
    from stepnav.arguments import jpeg_quality

    host, port = check_listen(listen)
    if camera_port is not None:
        check_port(camera_port, "--camera-port", allow_zero=True)
    jpeg_quality(camera_quality, "camera-quality")
    if scene is not None:
        from scenarios import check_kind, check_seed
        from scenarios.randomize import distribution

        try:
            check_kind(scene)
        except ValueError as exc:  # the scenarios check calls it the kind; here it is the scene
            raise ValueError(f"scene: {exc}") from None
        seed = check_seed(seed)
        distribution(randomization)
    elif world not in ("default", "flat"):
        raise ValueError(f"world must be 'default' or 'flat', got {world!r}")
    # Both sockets are bound before the simulator is built: a port in use, or an address that
    # is not this machine's, is one line at once.
    try:
        peers = _Peers(host, port, config)
    except OSError as exc:
        raise bind_error(exc, "--listen", host, port) from None
    server = None
    if camera_port is not None:
        try:
            server = MjpegServer(host, camera_port, quality=camera_quality)
        except OSError as exc:
            peers.sock.close()
            raise bind_error(exc, "--camera-port", host, camera_port) from None
    from sim.camera import CameraConfig

    cam = CameraConfig(depth=depth) if camera_hz is None else CameraConfig(rate_hz=camera_hz,
                                                                          depth=depth)
    info: dict = {}
    if scene is not None:
        from sim.episode import build

        # Goal images are the navigator's to bring; a vehicle only knows where it stands. It
        # drives the episode's base, as the navigator does in process: the scene's command
        # latency and image sensor are the vehicle's own, as a real base's are.
        episode = build(scene, seed, randomization, camera=cam, goal_images=False)
        sim = episode.base
        layout = episode.layout
        info = {"scene": scene, "seed": seed, "randomization": randomization,
                "start": [round(v, 4) for v in layout.start.as_tuple()],
                "goal": [round(v, 4) for v in layout.goal.as_tuple()]}
        start = None if pose is None else tuple(pose)  # built at the scene's start already
    else:
        from sim import world as worlds
        from sim.base import SimConfig

        w = worlds.compose(worlds.flat_arena(30), camera=cam) if world == "flat" \
            else worlds.from_xml(camera=cam)
        sim = SimBase(w, SimConfig(camera=cam))
        start = (0.0, 0.0, 0.0) if pose is None else tuple(pose)
    if start is not None:  # a second reset would draw the sensor noise of frame 0 again
        sim.reset(start)
    vehicle = Vehicle(sim, config, key=key, camera=server, peers=peers,
                      agents=episode.agents if scene is not None else None)
    announce(json.dumps({"mavlink": f"udpin:{vehicle.peers.address[0]}:{vehicle.peers.address[1]}",
                         "camera": server.url if server else None,
                         "lossless": server.lossless_url if server else None,
                         "depth": server.depth_url if server and depth else None,
                         "agents": server.agents_url if server and scene is not None else None,
                         "signing": key is not None,
                         **info}))
    sys.stdout.flush()
    try:
        vehicle.run(should_stop)
    finally:
        if server is not None:
            server.close()
        sim.close()
    return vehicle.summary()
