"""MAVLink 2 plumbing shared by the bridge and the simulated vehicle: constants, keys, signing."""

from __future__ import annotations

import hashlib
import hmac
import os
import stat
import time
from pathlib import Path

# pymavlink picks its wire version when mavutil is first imported; signing and ODOMETRY need v2.
os.environ["MAVLINK20"] = "1"

from pymavlink import mavutil  # noqa: E402
from pymavlink.dialects.v20 import ardupilotmega as mavlink  # noqa: E402

# ArduPilot Rover custom modes (Rover/mode.h).
MODE_MANUAL, MODE_HOLD, MODE_GUIDED = 0, 4, 15
MODE_NAMES = {MODE_MANUAL: "MANUAL", MODE_HOLD: "HOLD", MODE_GUIDED: "GUIDED"}

# SET_POSITION_TARGET_LOCAL_NED: ignore position, acceleration and yaw; use velocity and yaw rate.
M = mavlink
VELOCITY_YAW_RATE_MASK = (
    M.POSITION_TARGET_TYPEMASK_X_IGNORE | M.POSITION_TARGET_TYPEMASK_Y_IGNORE
    | M.POSITION_TARGET_TYPEMASK_Z_IGNORE | M.POSITION_TARGET_TYPEMASK_AX_IGNORE
    | M.POSITION_TARGET_TYPEMASK_AY_IGNORE | M.POSITION_TARGET_TYPEMASK_AZ_IGNORE
    | M.POSITION_TARGET_TYPEMASK_YAW_IGNORE
)
FORCE_DISARM = 21196  # MAV_CMD_COMPONENT_ARM_DISARM param2 that disarms whatever the state

STATE_MESSAGES = ("ODOMETRY", "LOCAL_POSITION_NED", "ATTITUDE")
STATE_IDS = (M.MAVLINK_MSG_ID_ODOMETRY, M.MAVLINK_MSG_ID_LOCAL_POSITION_NED, M.MAVLINK_MSG_ID_ATTITUDE)

KEY_BYTES = 32


def load_key(path: Path | str) -> bytes:
    """A 32-byte signing key from a file: 32 raw bytes, or 64 hex digits (whitespace ignored).

    The file must not be readable by group or others, the way ssh treats private keys.
    """
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"key file {str(path)!r} does not exist")
    if path.stat().st_mode & (stat.S_IRWXG | stat.S_IRWXO):
        raise ValueError(f"key file {str(path)!r} is accessible by group or others; chmod 600 it")
    raw = path.read_bytes()
    if len(raw) == KEY_BYTES:
        return raw
    text = raw.decode("ascii", errors="replace").strip()
    try:
        key = bytes.fromhex(text)
    except ValueError:
        key = b""
    if len(key) != KEY_BYTES:
        raise ValueError(f"key file {str(path)!r} must hold 32 raw bytes or 64 hex digits, "
                         f"got {len(raw)} bytes")
    return key


def write_key(path: Path | str, key: bytes | None = None) -> bytes:
    """Write a fresh (or the given) key as hex, readable by the owner only."""
    key = os.urandom(KEY_BYTES) if key is None else key
    if len(key) != KEY_BYTES:
        raise ValueError(f"key must be {KEY_BYTES} bytes, got {len(key)}")
    path = Path(path)
    fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
    with os.fdopen(fd, "w") as f:
        f.write(key.hex() + "\n")
    os.chmod(path, 0o600)
    return key


def _check_signature(self: mavlink.MAVLink, msgbuf: bytearray, src_system: int, src_component: int) -> bool:
    """pymavlink's check, reordered: the digest first, then the replay window.

    pymavlink records a stream's timestamp before it compares digests, so one forged packet
    with a far-future timestamp would lock the genuine sender out; here a packet must be
    authentic before its timestamp counts.
    """
    signing = self.signing
    digest = hashlib.sha256(signing.secret_key + bytes(msgbuf[:-6])).digest()[:6]
    if not hmac.compare_digest(digest, bytes(msgbuf[-6:])):
        return False
    tlow, thigh = self.mav_sign_unpacker.unpack(msgbuf[-12:-6])
    timestamp = tlow + (thigh << 32)
    key = (msgbuf[-13], src_system, src_component)
    last = signing.stream_timestamps.get(key)
    if last is not None and timestamp <= last:
        return False
    if last is None and timestamp + 6000 * 1000 < signing.timestamp:  # a new stream > 1 min old
        return False
    signing.stream_timestamps[key] = timestamp
    signing.timestamp = max(signing.timestamp, timestamp)
    return True


class _HardenedMAVLink(mavlink.MAVLink):
    check_signature = _check_signature


def harden(mav: mavlink.MAVLink) -> mavlink.MAVLink:
    """Give an existing parser the reordered signature check."""
    mav.__class__ = _HardenedMAVLink
    return mav


def signing_timestamp() -> int:
    """Now in MAVLink signing units: 10 us since 2015-01-01 UTC."""
    return int((time.time() - 1420070400) * 100_000)


def resync_signing(mav: mavlink.MAVLink) -> None:
    """Bring the outgoing signing timestamp up to the clock. pymavlink advances it by one unit
    (10 us) a packet, far slower than time: a link an hour old signs as if it were seconds old,
    and a peer that restarts (and so takes the stream as new) refuses a new stream more than a
    minute behind its clock. MAVProxy re-syncs the same way."""
    s = mav.signing
    if s.sign_outgoing:
        s.timestamp = max(s.timestamp, signing_timestamp())


class VehicleClock:
    """The vehicle's time base, read from the stamps of its messages, against the arrival clock.

    A stamp is accepted while its offset (stamp minus arrival) stays within ``tolerance`` of the
    stream's, and it is later than the last one. A stamp whose offset jumps is held back: one
    forged ODOMETRY with time_usec 2^62 would otherwise make every genuine one look out of
    order for ever. Only ``confirm`` stamps in a row that agree on the new offset re-anchor the
    stream: the vehicle's clock restarted (a reboot: it went back) or jumped, and the caller
    says so. Vehicle time is in seconds, arrival in monotonic seconds."""

    def __init__(self, tolerance: float = 0.5, confirm: int = 5):
        self.tolerance, self.confirm = tolerance, confirm
        self.offset: float | None = None
        self.last = -float("inf")
        self._candidate: tuple[float, float, int] | None = None  # (offset, last stamp, count)

    def accept(self, stamp: float, arrival: float) -> str:
        """"ok" (use it), "old" (not after the last), "jump" (held back), or "reset" (the
        stream re-anchored on it: use it)."""
        offset = stamp - arrival
        if self.offset is None or abs(offset - self.offset) <= self.tolerance:
            if self.offset is not None and stamp <= self.last:
                return "old"
            self.offset, self.last, self._candidate = offset, stamp, None
            return "ok"
        c = self._candidate
        if c is not None and abs(offset - c[0]) <= self.tolerance and stamp > c[1]:
            c = (offset, stamp, c[2] + 1)
        else:
            c = (offset, stamp, 1)
        self._candidate = c
        if c[2] < self.confirm:
            return "jump"
        self.offset, self.last, self._candidate = offset, stamp, None
        return "reset"


def setup_signing(mav: mavlink.MAVLink, key: bytes, link_id: int, on_unsigned=None) -> None:
    """Sign everything sent and reject every unsigned or wrongly signed packet received.

    ``on_unsigned(msg_id)`` is told about each rejected unsigned packet (for counting); it never
    lets one through.
    """
    harden(mav)
    s = mav.signing
    s.secret_key, s.sign_outgoing, s.link_id = key, True, int(link_id)
    s.timestamp = signing_timestamp()

    def reject(_mav, msg_id):
        if on_unsigned is not None:
            on_unsigned(msg_id)
        return False

    s.allow_unsigned_callback = reject


def open_connection(connect: str, system_id: int, component_id: int, key: bytes | None = None,
                    link_id: int = 1, *, on_unsigned=None, allow_unsigned: bool = False,
                    autoreconnect: bool = False):
    """A pymavlink connection that speaks MAVLink 2 as (``system_id``, ``component_id``).

    With ``key`` it signs everything it sends on ``link_id`` and rejects unsigned packets
    (``on_unsigned`` hears of each, as in ``setup_signing``), unless ``allow_unsigned``, which
    lets them through. pymavlink asks the same question of a wrongly signed packet, so
    ``on_unsigned`` hears of those too, and ``allow_unsigned`` admits them as well.
    """
    conn = mavutil.mavlink_connection(connect, source_system=system_id, source_component=component_id,
                                      dialect="ardupilotmega", autoreconnect=autoreconnect)
    conn.first_byte = False  # the parser is v2 already; a version switch would drop signing
    if key is not None:
        setup_signing(conn.mav, key, link_id, on_unsigned=on_unsigned)
        if allow_unsigned:
            conn.mav.signing.allow_unsigned_callback = lambda _m, _id: True
    return conn


def velocity_setpoint_send(mav: mavlink.MAVLink, time_boot_ms: int, target_system: int, target_component: int,
                           forward: float, right: float, yaw_rate: float) -> None:
    """SET_POSITION_TARGET_LOCAL_NED in the body frame (FRD) with only velocity and yaw rate set."""
    mav.set_position_target_local_ned_send(
        time_boot_ms, target_system, target_component, M.MAV_FRAME_BODY_NED, VELOCITY_YAW_RATE_MASK,
        0.0, 0.0, 0.0, forward, right, 0.0, 0.0, 0.0, 0.0, 0.0, yaw_rate)


__all__ = ["VehicleClock", "harden", "load_key", "mavlink", "mavutil", "open_connection", "resync_signing",
           "setup_signing", "velocity_setpoint_send", "write_key"]
