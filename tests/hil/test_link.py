"""Signing keys and MAVLink 2 signing, parser to parser and over UDP loopback."""

import os
import time

import pytest

from hil import link
from hil.link import mavlink as M


class Wire:
    def __init__(self):
        self.packets = []

    def write(self, buf):
        self.packets.append(bytes(buf))


def endpoint(key=None, system=1, link_id=1):
    wire = Wire()
    mav = M.MAVLink(wire, srcSystem=system, srcComponent=1)
    mav.robust_parsing = True
    if key is not None:
        link.setup_signing(mav, key, link_id)
    return mav, wire


def deliver(receiver, packets):
    out = []
    for p in packets:
        out += [m for m in receiver.parse_buffer(p) or [] if m.get_type() != "BAD_DATA"]
    return out


def test_keys_load_from_raw_or_hex_and_must_be_private(tmp_path):
    raw = tmp_path / "raw.key"
    raw.write_bytes(os.urandom(32))
    raw.chmod(0o600)
    assert link.load_key(raw) == raw.read_bytes()
    hexed = tmp_path / "hex.key"
    key = link.write_key(hexed)
    assert link.load_key(hexed) == key and (hexed.stat().st_mode & 0o777) == 0o600
    hexed.chmod(0o644)
    with pytest.raises(ValueError, match="chmod 600"):
        link.load_key(hexed)
    short = tmp_path / "short.key"
    short.write_text("abcd")
    short.chmod(0o600)
    with pytest.raises(ValueError, match="32 raw bytes or 64 hex"):
        link.load_key(short)
    with pytest.raises(FileNotFoundError, match="missing"):
        link.load_key(tmp_path / "missing")


def test_signed_accepted_unsigned_and_wrong_key_rejected_and_counted():
    key = os.urandom(32)
    vehicle, _ = endpoint(key)
    good, good_wire = endpoint(key, system=255, link_id=2)
    plain, plain_wire = endpoint(None, system=255)
    wrong, wrong_wire = endpoint(os.urandom(32), system=255, link_id=3)
    for mav in (good, plain, wrong):
        mav.heartbeat_send(M.MAV_TYPE_GCS, M.MAV_AUTOPILOT_INVALID, 0, 0, 0)
        mav.command_long_send(1, 1, M.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0)
    assert len(deliver(vehicle, good_wire.packets)) == 2
    assert deliver(vehicle, plain_wire.packets) == []
    assert deliver(vehicle, wrong_wire.packets) == []
    s = vehicle.signing
    assert s.badsig_count == 2 and s.reject_count == 4 and s.goodsig_count == 2
    # a replayed packet is refused too
    assert deliver(vehicle, good_wire.packets[:1]) == []


def test_a_forged_future_timestamp_does_not_lock_out_the_genuine_sender():
    key = os.urandom(32)
    vehicle, _ = endpoint(key)
    good, good_wire = endpoint(key, system=255, link_id=2)
    forger, forged_wire = endpoint(os.urandom(32), system=255, link_id=2)  # same stream, wrong key
    forger.signing.timestamp += 10 ** 12
    forger.heartbeat_send(M.MAV_TYPE_GCS, M.MAV_AUTOPILOT_INVALID, 0, 0, 0)
    assert deliver(vehicle, forged_wire.packets) == []
    good.heartbeat_send(M.MAV_TYPE_GCS, M.MAV_AUTOPILOT_INVALID, 0, 0, 0)
    assert [m.get_type() for m in deliver(vehicle, good_wire.packets)] == ["HEARTBEAT"]


@pytest.mark.wallclock
def test_open_connection_signs_and_rejects_or_admits_unsigned_over_udp():
    """The one way the bridge and ``stepnav hil stop`` open a link: real sockets on loopback."""
    key = os.urandom(32)

    def heartbeats(conn, seconds=0.5):
        got, deadline = [], time.monotonic() + seconds
        while time.monotonic() < deadline:
            m = conn.recv_match(type="HEARTBEAT", blocking=True, timeout=0.05)
            if m is not None:
                got.append((m.get_srcSystem(), m.get_signed()))
        return got

    rejected = []
    strict = link.open_connection("udpin:127.0.0.1:0", 1, 1, key, link_id=1, on_unsigned=rejected.append)
    lenient = link.open_connection("udpin:127.0.0.1:0", 1, 1, key, link_id=1, allow_unsigned=True)
    opened, got = [strict, lenient], {}
    try:
        for name, server in (("strict", strict), ("lenient", lenient)):
            port = server.port.getsockname()[1]
            senders = [link.open_connection(f"udpout:127.0.0.1:{port}", 255, 190, key, link_id=2),
                       link.open_connection(f"udpout:127.0.0.1:{port}", 254, 190),
                       link.open_connection(f"udpout:127.0.0.1:{port}", 253, 190, os.urandom(32), link_id=2)]
            opened += senders
            for s in senders:
                assert not s.first_byte  # stays MAVLink 2, whatever it hears first
                s.mav.heartbeat_send(M.MAV_TYPE_GCS, M.MAV_AUTOPILOT_INVALID, 0, 0, 0)
            got[name] = sorted(heartbeats(server))
        assert got["strict"] == [(255, True)]  # the unsigned and the wrongly signed one are dropped
        # pymavlink asks the unsigned callback about a wrongly signed packet too, so both count,
        assert rejected == [M.MAVLINK_MSG_ID_HEARTBEAT] * 2
        # and admitting unsigned packets admits wrongly signed ones as well
        assert got["lenient"] == [(253, False), (254, False), (255, True)]  # pymavlink: signed = verified
        assert strict.mav.signing.badsig_count == 1 and lenient.mav.signing.badsig_count == 1
    finally:
        for conn in opened:
            conn.close()


def test_the_vehicle_clock_holds_back_a_forged_stamp_and_re_anchors_on_a_restart():
    clock = link.VehicleClock(tolerance=0.5, confirm=5)
    arrival = 100.0
    for k in range(10):  # a vehicle 20 s up, at 50 Hz
        assert clock.accept(20.0 + 0.02 * k, arrival + 0.02 * k) == "ok"
    assert clock.accept(20.1, arrival + 0.21) == "old"  # a duplicate, or reordered
    # one forged ODOMETRY with time_usec 2^62 does not lock the genuine stream out
    assert clock.accept(2.0**62 * 1e-6, arrival + 0.22) == "jump"
    assert clock.accept(20.22, arrival + 0.22) == "ok"
    # the vehicle restarts: its time starts again near zero; five stamps in a row re-anchor
    verdicts = [clock.accept(0.5 + 0.02 * k, arrival + 3.0 + 0.02 * k) for k in range(6)]
    assert verdicts == ["jump"] * 4 + ["reset", "ok"]
    assert clock.accept(20.3, arrival + 3.2) == "jump"  # the old stream's time is the odd one now


def test_resync_brings_the_signing_timestamp_up_to_the_clock_and_never_back():
    mav, _ = endpoint(key=os.urandom(32))
    mav.signing.timestamp -= 100_000 * 3600  # an hour behind, as an hour of +1 a packet leaves it
    link.resync_signing(mav)
    assert abs(mav.signing.timestamp - link.signing_timestamp()) < 100_000
    ahead = link.signing_timestamp() + 500_000
    mav.signing.timestamp = ahead
    link.resync_signing(mav)
    assert mav.signing.timestamp == ahead  # a timestamp never goes back: that is a replay
