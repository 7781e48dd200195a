"""Thousands of random and mutated packets into the vehicle's parser: counted, never a crash."""

import math
import os
import socket
import time

import numpy as np
import pytest

from hil import link
from hil.bridge import BridgeConfig, MavlinkBase
from hil.link import MODE_GUIDED
from hil.link import mavlink as M
from hil.params import lookup
from hil.vehicle import Vehicle, VehicleConfig
from sim import world as worlds
from sim.base import SimBase


class Wire:
    def __init__(self):
        self.packets = []

    def write(self, buf):
        self.packets.append(bytes(buf))


def valid_packets(rng: np.random.Generator, n: int, key: bytes | None = None) -> list[bytes]:
    """Well-formed packets from the GCS id with random (often absurd) field values."""
    wire = Wire()
    mav = M.MAVLink(wire, srcSystem=255, srcComponent=190)
    if key is not None:
        link.setup_signing(mav, key, link_id=5)
    odd = [math.nan, math.inf, -math.inf, 1e30, -1e30, 0.0, 1.0, -1.0]
    f = lambda: float(rng.choice(odd)) if rng.random() < 0.3 else float(rng.normal(0, 5))  # noqa: E731
    for _ in range(n):
        k = rng.integers(6)
        if k == 0:
            mav.set_position_target_local_ned_send(0, int(rng.choice([1, 1, 2])), 1, int(rng.integers(0, 22)),
                                                   int(rng.choice([link.VELOCITY_YAW_RATE_MASK, rng.integers(0, 65536)])),
                                                   f(), f(), f(), f(), f(), f(), f(), f(), f(), f(), f())
        elif k == 1:
            mav.command_long_send(int(rng.choice([0, 1, 3])), int(rng.integers(0, 3)),
                                  int(rng.choice([400, 176, 511, 512, 0, 65535])), 0, *(f() for _ in range(7)))
        elif k == 2:
            mav.set_mode_send(1, int(rng.integers(0, 256)), int(rng.integers(0, 2 ** 32)))
        elif k == 3:
            mav.timesync_send(int(rng.integers(0, 2 ** 62)), int(rng.integers(0, 2 ** 62)))
        elif k == 4:
            mav.heartbeat_send(int(rng.integers(0, 40)), int(rng.integers(0, 20)), 0, 0, 0)
        else:
            name = rng.choice([b"FS_GCS_TIMEOUT", b"FS_GCS_ENABLE", b"SPEED_MAX", b"NO_SUCH", b""])
            mav.param_set_send(1, 1, name, f(), 9)
    return wire.packets


def mutate(rng: np.random.Generator, packet: bytes) -> bytes:
    b = bytearray(packet)
    k = rng.integers(5)
    if k == 0 and b:  # bit flips
        for i in rng.integers(0, len(b), size=rng.integers(1, 4)):
            b[i] ^= 1 << int(rng.integers(8))
    elif k == 1:  # truncation
        b = b[: rng.integers(0, len(b) + 1)]
    elif k == 2 and len(b) > 1:  # a lying length byte
        b[1] = int(rng.integers(256))
    elif k == 3 and len(b) > 9:  # an unknown or different message id
        b[7], b[8], b[9] = (int(x) for x in rng.integers(0, 256, 3))
    else:  # junk glued on either side
        b = bytearray(rng.bytes(int(rng.integers(0, 20)))) + b + bytearray(rng.bytes(int(rng.integers(0, 20))))
    return bytes(b)


def corpus(seed: int, n: int, key: bytes | None = None) -> list[bytes]:
    rng = np.random.default_rng(seed)
    good = valid_packets(rng, n // 2, key)
    out = [mutate(rng, p) if rng.random() < 0.6 else p for p in good]
    out += [rng.bytes(int(rng.integers(0, 300))) for _ in range(n // 4)]
    out += [b"\xfd" + rng.bytes(int(rng.integers(0, 60))) for _ in range(n // 8)]  # v2 marker, then noise
    out += [b"\xfe" + rng.bytes(int(rng.integers(0, 60))) for _ in range(n // 8)]
    rng.shuffle(out)
    return out


def test_parser_survives_random_and_mutated_packets():
    sim = SimBase(worlds.compose(worlds.flat_arena(30)))
    vehicle = Vehicle(sim, VehicleConfig())
    try:
        packets = corpus(1, 12000)
        now = time.monotonic()
        for i, p in enumerate(packets):
            vehicle.receive(("127.0.0.1", 40000 + i % 12), p, now + i * 1e-4)
            if i % 50 == 0:
                vehicle.tick(now + i * 1e-4)
        c = vehicle.counters
        assert c.datagrams == len(packets)
        assert c.bad_data + c.unknown > 1000 and c.messages > 1000
        assert len(vehicle.peers.heard) <= VehicleConfig().max_peers
        v, omega = vehicle.guided_command()
        assert math.isfinite(v) and abs(v) <= 2.0 and math.isfinite(omega) and abs(omega) <= 4.0
        # every parameter a fuzzed PARAM_SET reached holds a value it accepts
        assert c.params_set > 0 and c.params_refused > 0
        for name, value in vehicle.params.values.items():
            assert lookup(name).check(value) == value
        assert np.all(np.isfinite(sim.pose())) and np.all(np.isfinite(sim.body_velocity()))
    finally:
        vehicle.peers.sock.close()
        sim.close()


def test_a_signing_vehicle_obeys_nothing_from_a_fuzzer_without_the_key():
    sim = SimBase(worlds.compose(worlds.flat_arena(30)))
    vehicle = Vehicle(sim, VehicleConfig(), key=os.urandom(32))
    try:
        now = time.monotonic()
        for i, p in enumerate(corpus(2, 4000, key=os.urandom(32)) + corpus(3, 2000)):
            vehicle.receive(("127.0.0.1", 40000 + i % 3), p, now)
        c = vehicle.counters
        assert c.messages == 0 and c.arms == 0 and c.setpoints_obeyed == 0 and c.commands == 0
        assert c.rejected_bad_signature > 750 and c.rejected_unsigned > 350
    finally:
        vehicle.peers.sock.close()
        sim.close()


@pytest.mark.wallclock
def test_the_vehicle_process_survives_a_udp_flood_and_still_drives(vehicle):
    veh = vehicle("--world", "flat")
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    for i, p in enumerate(corpus(4, 4000)):
        sock.sendto(p, ("127.0.0.1", veh.port))
        if i % 100 == 0:
            time.sleep(0.005)  # let the 50 Hz loop drain its socket buffer
    sock.close()
    with MavlinkBase(BridgeConfig(veh.connect)) as base:
        base.reset()
        base.set_mode(MODE_GUIDED)
        base.arm()
        t_end = time.monotonic() + 1.0
        while time.monotonic() < t_end:
            base.command(0.5, 0.0)
            base.advance(0.02)
        assert base.observe().velocity[0] > 0.4
        base.disarm()
    assert veh.proc.poll() is None
    s = veh.finish()
    # what the socket buffer drops depends on how often the loaded machine runs the vehicle:
    # a third of the flood is still over a thousand packets, hundreds malformed or unknown
    assert s["datagrams"] > 1300 and s["bad_data"] + s["unknown"] > 300


@pytest.mark.wallclock
def test_spoofed_peers_do_not_push_the_ground_station_out_of_the_vehicle_s_peer_table(vehicle, monitor):
    """Sixteen source ports heartbeating as system 254 fill the eight-place peer table over and
    over; the ground station (SYSID_MYGCS 255) keeps its place, and its ODOMETRY stream its rate."""
    veh = vehicle("--world", "flat", "--camera-port", "-1")
    gcs = monitor(veh.port, system_id=255)
    assert gcs.wait_for(lambda m: len(m.speeds) > 50, 5.0)
    wire = []

    class Wire:
        def write(self, buf):
            wire.append(bytes(buf))

    M.MAVLink(Wire(), srcSystem=254, srcComponent=1).heartbeat_send(M.MAV_TYPE_GCS, M.MAV_AUTOPILOT_INVALID,
                                                                     0, 0, 0)
    spoofers = [socket.socket(socket.AF_INET, socket.SOCK_DGRAM) for _ in range(16)]
    t0 = time.monotonic()
    n0 = len(gcs.speeds)
    while time.monotonic() - t0 < 3.0:
        for s in spoofers:
            s.sendto(wire[0], ("127.0.0.1", veh.port))
        time.sleep(0.02)
    rate = (len(gcs.speeds) - n0) / (time.monotonic() - t0)
    for s in spoofers:
        s.close()
    print(f"\nground station's ODOMETRY under 16 spoofed peers: {rate:.1f} Hz")
    assert rate > 40  # of 50 Hz: before, 1.2 Hz
    assert veh.finish()["messages"] > 16 * 100
