"""The bridge's failsafes, e-stop and signing, against the vehicle process over UDP loopback."""

import math
import signal
import threading
import time

import numpy as np
import pytest

from hil import link
from hil.bridge import BridgeConfig, MavlinkBase
from hil.camera import CameraConfig, MjpegServer
from hil.link import MODE_GUIDED
from hil.link import mavlink as M


def drive(base, v, seconds, omega=0.0):
    t_end = time.monotonic() + seconds
    while time.monotonic() < t_end:
        base.command(v, omega)
        base.advance(0.02)


def first_zero_after(setpoints, t):
    return next((ts - t for ts, vx, _ in setpoints if ts > t and vx == 0.0), math.inf)


@pytest.mark.wallclock
def test_stale_odometry_commands_zero_within_0_6s(vehicle, proxy):
    veh = vehicle("--world", "flat")
    relay = proxy(veh.port)
    with MavlinkBase(BridgeConfig(f"udpout:127.0.0.1:{relay.port}")) as base:
        base.reset()
        base.set_mode(MODE_GUIDED)
        base.arm()
        drive(base, 0.5, 1.0)
        assert relay.setpoints[-1][1] == pytest.approx(0.5)
        relay.drop_ids = set(link.STATE_IDS)
        t_cut = time.monotonic()
        drive(base, 0.5, 1.0)
        delay = first_zero_after(relay.setpoints, t_cut)
        print(f"\nodometry cut -> zero setpoint after {delay:.3f} s")
        assert delay < 0.6
        assert all(vx == 0.0 for ts, vx, _ in relay.setpoints if ts > t_cut + 0.6)
        assert "odometry stale" in base.observe().extras["failsafe"]
        relay.drop_ids = set()  # fresh odometry again: driving resumes
        drive(base, 0.5, 0.5)
        assert relay.setpoints[-1][1] == pytest.approx(0.5)
        base.disarm()


@pytest.mark.wallclock
def test_invalid_stale_commands_and_stale_camera_give_zero(vehicle, proxy):
    veh = vehicle("--world", "flat")
    relay = proxy(veh.port)
    cam = MjpegServer()
    publishing = threading.Event()
    publishing.set()
    done = threading.Event()

    def publish():
        while not done.is_set():
            if publishing.is_set():
                cam.publish(np.full((96, 96, 3), 90, np.uint8), time.time())
            time.sleep(0.05)

    th = threading.Thread(target=publish, daemon=True)
    th.start()
    try:
        with MavlinkBase(BridgeConfig(f"udpout:127.0.0.1:{relay.port}"), CameraConfig(cam.url)) as base:
            base.reset()
            base.set_mode(MODE_GUIDED)
            base.arm()
            for bad in ((math.nan, 0.0), (0.3, math.inf), (2.5, 0.0), (0.3, -4.5)):
                drive(base, 0.3, 0.3)
                assert relay.setpoints[-1][1] == pytest.approx(0.3)
                t = time.monotonic()
                base.command(*bad)
                time.sleep(0.05)
                assert first_zero_after(relay.setpoints, t) < 0.03
                assert "invalid command" in base.reasons
            drive(base, 0.3, 0.3)
            t = time.monotonic()  # the caller falls silent: zero after the command timeout
            time.sleep(0.8)
            assert 0.45 < first_zero_after(relay.setpoints, t) < 0.6
            drive(base, 0.3, 0.3)
            publishing.clear()
            t = time.monotonic()
            drive(base, 0.3, 0.9)
            assert first_zero_after(relay.setpoints, t) < 0.6
            assert "camera stale" in base.reasons
            assert base.counters["invalid_commands"] == 4
            base.disarm()
    finally:
        done.set()
        th.join()
        cam.close()


@pytest.mark.wallclock
def test_sigterm_to_the_bridge_zeroes_then_disarms(vehicle, proxy, monitor, bridge_process):
    veh = vehicle("--world", "flat")
    relay = proxy(veh.port)
    mon = monitor(veh.port)
    bridge = bridge_process(f"udpout:127.0.0.1:{relay.port}", 0.8)
    assert mon.wait_for(lambda m: m.speeds and m.speeds[-1][1] > 0.7, 5.0)
    t = time.monotonic()
    bridge.send_signal(signal.SIGTERM)
    assert bridge.wait(5) == 128 + signal.SIGTERM
    zero = first_zero_after(relay.setpoints, t)
    arm_cmd = next(ts - t for ts, mid in relay.up_log if ts > t and mid == M.MAVLINK_MSG_ID_COMMAND_LONG)
    assert zero < arm_cmd < 0.5  # zero first, then the disarm
    assert mon.wait_for(lambda m: m.states and m.states[-1][0] > t and not m.states[-1][1], 2.0)
    assert mon.wait_for(lambda m: m.speeds[-1][1] < 0.05, 1.0)
    stopped = next(ts for ts, v in mon.speed_since(t) if v < 0.05)
    print(f"\nSIGTERM -> zero sent after {zero * 1e3:.1f} ms, disarm after {arm_cmd * 1e3:.1f} ms, "
          f"stopped after {stopped:.3f} s")
    assert stopped < 0.8  # well before the vehicle's own 3 s setpoint timeout could act
    assert veh.finish()["disarms"] == 1


@pytest.mark.wallclock
def test_stepnav_hil_stop_halts_and_disarms(vehicle, monitor, bridge_process, cli):
    veh = vehicle("--world", "flat")
    mon = monitor(veh.port)
    bridge_process(veh.connect, 0.8)  # keeps streaming 0.8 m/s throughout
    assert mon.wait_for(lambda m: m.speeds and m.speeds[-1][1] > 0.7, 5.0)
    t = time.monotonic()
    r = cli("hil", "stop", "--connect", veh.connect)
    assert r.returncode == 0 and "disarmed" in r.stdout, r.stderr
    assert mon.wait_for(lambda m: m.speeds[-1][1] < 0.05 and m.speeds[-1][0] > t, 2.0)
    time.sleep(0.5)
    assert max(v for _, v in mon.speed_since(time.monotonic() - 0.3)) < 0.05
    assert veh.finish()["armed"] is False


@pytest.mark.wallclock
def test_stepnav_hil_stop_signs_with_the_key_a_signing_vehicle_demands(vehicle, monitor, bridge_process, cli,
                                                                        key_file):
    veh = vehicle("--world", "flat", "--key", str(key_file))
    mon = monitor(veh.port, link.load_key(key_file))
    bridge_process(veh.connect, 0.8, key=key_file)  # signed, and streaming 0.8 m/s throughout
    assert mon.wait_for(lambda m: m.speeds and m.speeds[-1][1] > 0.7, 5.0)
    r = cli("hil", "stop", "--connect", veh.connect, "--retries", "2")
    assert r.returncode == 1 and "no disarm acknowledgement after 2 tries" in r.stdout, r.stdout + r.stderr
    assert mon.speeds[-1][1] > 0.7  # an unsigned stop is ignored like any other unsigned command
    t = time.monotonic()
    r = cli("hil", "stop", "--connect", veh.connect, "--key", str(key_file))
    assert r.returncode == 0 and "disarmed" in r.stdout, r.stderr
    assert mon.wait_for(lambda m: m.speeds[-1][1] < 0.05 and m.speeds[-1][0] > t, 2.0)
    s = veh.finish()
    assert s["armed"] is False and s["disarms"] == 1
    assert s["rejected_unsigned"] >= 8 and s["setpoints_obeyed_unsigned"] == 0  # 2 x (3 zeros + 1 disarm)


@pytest.mark.wallclock
def test_the_bridge_refuses_commands_beyond_the_jackal_limits_of_controllers(vehicle, proxy):
    from controllers.skid_steer import JACKAL

    veh = vehicle("--world", "flat")
    relay = proxy(veh.port)
    config = BridgeConfig(f"udpout:127.0.0.1:{relay.port}")
    assert (config.max_speed, config.max_yaw_rate) == (JACKAL.max_speed, JACKAL.max_yaw_rate)
    v_max, w_max = JACKAL.max_speed, JACKAL.max_yaw_rate
    with MavlinkBase(config) as base:
        base.reset()
        base.set_mode(MODE_GUIDED)
        base.arm()
        for (v, omega), beyond in (((v_max, 0.0), (math.nextafter(v_max, math.inf), 0.0)),
                                   ((0.0, -w_max), (0.0, math.nextafter(-w_max, -math.inf)))):
            drive(base, v, 0.1, omega)  # exactly at the limit: sent as it is
            assert relay.setpoints[-1][1:] == pytest.approx((v, -omega))  # FRD: the yaw rate flips
            assert "invalid command" not in base.reasons
            t = time.monotonic()
            base.command(*beyond)
            time.sleep(0.05)
            zero = next((ts - t for ts, vx, rate in relay.setpoints if ts > t and vx == rate == 0.0), math.inf)
            assert zero < 0.03 and "invalid command" in base.reasons
        base.disarm()
    assert base.counters["invalid_commands"] == 2


def test_signing_rejects_and_counts_every_unsigned_or_wrong_command(vehicle, monitor, key_file, tmp_path):
    key = link.load_key(key_file)
    veh = vehicle("--world", "flat", "--key", str(key_file))
    with pytest.raises(ValueError, match="refusing to run unsigned"):
        BridgeConfig(veh.connect, require_signing=True)
    with MavlinkBase(BridgeConfig(veh.connect, key_file=str(key_file), require_signing=True)) as base:
        base.reset()
        base.set_mode(MODE_GUIDED)
        base.arm()
        drive(base, 0.0, 0.3)
        # an unsigned GCS with the right system id, and one signing with the wrong key
        wrong = tmp_path / "wrong.key"
        link.write_key(wrong)
        attackers = [monitor(veh.port, system_id=255), monitor(veh.port, link.load_key(wrong), system_id=255)]
        sent = 0
        t_end = time.monotonic() + 1.5
        while time.monotonic() < t_end:
            base.command(0.0, 0.0)
            for a in attackers:
                a.conn.mav.set_position_target_local_ned_send(
                    0, 1, 1, M.MAV_FRAME_BODY_NED, link.VELOCITY_YAW_RATE_MASK, 0, 0, 0, 1.5, 0, 0, 0, 0, 0, 0, -1.0)
                a.conn.mav.command_long_send(1, 1, M.MAV_CMD_COMPONENT_ARM_DISARM, 0, 0, link.FORCE_DISARM,
                                             0, 0, 0, 0, 0)
            sent += 2
            time.sleep(0.02)
        obs = base.observe()
        assert abs(obs.velocity[0]) < 0.02 and abs(obs.velocity[1]) < 0.02 and obs.extras["armed"]
        base.disarm()
    s = veh.finish()
    assert s["setpoints_obeyed_unsigned"] == 0 and s["disarms"] == 1
    assert s["rejected_unsigned"] >= sent and s["rejected_bad_signature"] >= sent
    print(f"\nsigning: {s['rejected_unsigned']} unsigned and {s['rejected_bad_signature']} wrongly signed "
          f"packets rejected, 0 obeyed; {s['setpoints_obeyed']} signed setpoints obeyed")


@pytest.mark.wallclock
def test_bridge_requiring_signing_refuses_an_unsigned_vehicle(vehicle, key_file):
    veh = vehicle("--world", "flat")
    with pytest.raises(TimeoutError, match="unsigned"):
        MavlinkBase(BridgeConfig(veh.connect, key_file=str(key_file), require_signing=True, connect_timeout=2.0))
    # and an unsigned bridge is not even answered by a signing vehicle
    signed = vehicle("--world", "flat", "--key", str(key_file))
    with pytest.raises(TimeoutError, match="no HEARTBEAT"):
        MavlinkBase(BridgeConfig(signed.connect, connect_timeout=2.0))
    s = signed.finish()
    assert s["arms"] == 0 and s["rejected_unsigned"] >= 2 and s["messages"] == 0


@pytest.mark.wallclock
def test_advance_keeps_a_fixed_rate_and_does_not_rush_after_a_stall(vehicle):
    veh = vehicle("--world", "flat")
    with MavlinkBase(BridgeConfig(veh.connect)) as base:
        base.advance(0.02)  # anchors the schedule
        t0 = time.monotonic()
        for _ in range(50):
            time.sleep(0.008)  # a caller's own work each tick: a plain sleep would add it up
            base.advance(0.02)
        steady = time.monotonic() - t0
        time.sleep(0.2)  # ten periods lost: the next tick starts a fresh schedule
        t1 = time.monotonic()
        for _ in range(5):
            base.advance(0.02)
        after_stall = time.monotonic() - t1
        with pytest.raises(ValueError, match="seconds"):
            base.advance(math.nan)
    print(f"\n50 ticks of 20 ms with 8 ms of work each: {steady:.3f} s; 5 after a stall {after_stall:.3f} s")
    assert abs(steady - 1.0) < 0.05
    assert 0.095 < after_stall < 0.13
    assert base.counters["advance_overruns"] == 1


class SerialRadio:
    """A serial link to the vehicle, as a telemetry radio gives one: a pseudo-terminal whose
    far end is relayed byte for byte to the vehicle's UDP port. The bridge opens the terminal
    as a serial device (``/dev/pts/N,BAUD``), through pyserial, as it opens /dev/ttyTHS0."""

    def __init__(self, port: int):
        import os
        import socket
        import tty

        self.master, self._slave = os.openpty()
        tty.setraw(self._slave)  # no echo or line editing before pyserial configures it
        self.device = os.ttyname(self._slave)
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.connect(("127.0.0.1", port))
        self.sock.setblocking(False)
        self.bytes_up = self.bytes_down = 0
        self._running = True
        self._thread = threading.Thread(target=self._relay, daemon=True)
        self._thread.start()

    def _relay(self) -> None:
        import os
        import select

        while self._running:
            ready, _, _ = select.select([self.master, self.sock], [], [], 0.05)
            if self.master in ready:
                try:
                    data = os.read(self.master, 4096)
                except OSError:  # nobody holds the terminal open for a moment
                    continue
                self.bytes_up += len(data)
                self.sock.send(data)
            if self.sock in ready:
                try:
                    data = self.sock.recv(65536)
                except OSError:
                    continue
                self.bytes_down += len(data)
                os.write(self.master, data)

    def close(self) -> None:
        import os

        self._running = False
        self._thread.join(2)
        self.sock.close()
        os.close(self.master)
        os.close(self._slave)


@pytest.mark.wallclock
def test_the_bridge_drives_the_vehicle_over_a_serial_link(vehicle):
    """``--connect DEVICE,BAUD``: heartbeats, odometry, mode, arming and setpoints all pass over
    a serial device (a pseudo-terminal relayed to the vehicle process), read by pyserial."""
    veh = vehicle("--world", "flat")
    radio = SerialRadio(veh.port)
    try:
        with MavlinkBase(BridgeConfig(f"{radio.device},115200", connect_timeout=5.0)) as base:
            assert base.conn.__class__.__name__ == "mavserial"
            start = base.reset().pose.copy()
            base.set_mode(MODE_GUIDED)
            base.arm()
            drive(base, 0.4, 1.5)
            obs = base.observe()
            assert obs.velocity[0] > 0.3  # from ODOMETRY that came back over the serial link
            assert np.hypot(*(obs.pose[:2] - start[:2])) > 0.3
            base.stop()
            base.advance(0.5)
            base.disarm()
    finally:
        radio.close()
    s = veh.finish()
    assert s["arms"] == 1 and s["disarms"] == 1 and s["setpoints_obeyed"] > 20
    assert radio.bytes_up > 1000 and radio.bytes_down > 10_000


@pytest.mark.wallclock
def test_a_wall_ends_the_run_as_a_collision_the_vehicle_reports(vehicle):
    """Driven straight at the wall 2.5 m ahead of indoor seed 9's start, the vehicle reports the
    contact with COLLISION; the bridge latches it and its observation says collided, which ends
    a Navigator's run with the outcome 'collision'."""
    veh = vehicle("--scene", "indoor", "--seed", "9", "--camera-port", "-1")
    with MavlinkBase(BridgeConfig(veh.connect)) as base:
        start = base.reset()
        assert not start.collided and base.collision is None
        base.set_mode(MODE_GUIDED)
        base.arm()
        t_end = time.monotonic() + 15.0
        while time.monotonic() < t_end and not base.observe().collided:
            base.command(0.4, 0.0)
            base.advance(0.02)
        obs = base.observe()
        assert obs.collided and "COLLISION" in base.collision
        assert 1.8 < np.hypot(*(obs.pose[:2] - start.pose[:2])) < 2.8
        assert any("collision" in e for _, e in base.events())
        base.stop()
        base.advance(0.3)
        base.disarm()
    s = veh.finish()
    assert s["collisions"] == 1 and s["collided"]
    assert any(e.startswith("collision: ") and "wall" in e for _, e in s["events"])


@pytest.mark.wallclock
def test_a_base_that_does_not_move_when_asked_is_a_stall(vehicle):
    """The real base reports no contact: a base asked for 0.5 m/s that moves at a tenth of it
    for 1.5 s (here SPEED_MAX holds it to 0.05) is pressed against something, and the bridge
    latches a collision naming the stall. A base that follows its commands raises none."""
    veh = vehicle("--world", "flat", "--camera-port", "-1", "--param", "SPEED_MAX=0.05")
    with MavlinkBase(BridgeConfig(veh.connect)) as base:
        base.reset()
        base.set_mode(MODE_GUIDED)
        base.arm()
        drive(base, 0.04, 2.5)  # below stall_speed: not a stall, however slow
        assert base.collision is None
        t0 = time.monotonic()
        while time.monotonic() - t0 < 4.0 and not base.observe().collided:
            base.command(0.5, 0.0)
            base.advance(0.02)
        waited = time.monotonic() - t0
        assert base.observe().collided and base.collision.startswith("stall: asked 0.50 m/s")
        assert 1.5 <= waited < 2.5
        base.stop()
        base.advance(0.3)
        base.disarm()
    assert veh.finish()["collisions"] == 0  # nothing touched: the bridge judged it


def _free_udp_port() -> int:
    import socket

    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    s.close()
    return port


def _wait_fresh(base, seconds: float, since: float):
    """The first observation with odometry that arrived after ``since``, or None."""
    t_end = time.monotonic() + seconds
    while time.monotonic() < t_end:
        obs = base.observe()
        if obs.stamp > since:
            return obs
        time.sleep(0.02)
    return None


@pytest.mark.wallclock
@pytest.mark.parametrize("signed", [False, True], ids=["unsigned", "signed"])
def test_the_bridge_resumes_when_the_vehicle_restarts(vehicle, key_file, signed):
    """The vehicle process killed (-9) and started again on its port, as an autopilot reboots:
    its time starts again from zero, and, signed, its stream is new to the bridge. The bridge
    says so in its log, and odometry resumes within 2 s of the new vehicle's start, driving
    included."""
    port = _free_udp_port()
    key = ("--key", str(key_file)) if signed else ()
    config = BridgeConfig(f"udpout:127.0.0.1:{port}", key_file=str(key_file) if signed else None,
                          require_signing=signed)
    first = vehicle("--world", "flat", "--camera-port", "-1", "--listen", f"udpin:127.0.0.1:{port}", *key)
    with MavlinkBase(config) as base:
        base.reset()
        time.sleep(5.0)  # the old vehicle's clock is seconds ahead of the new one's
        uptime = base.observe().extras["vehicle_time"]
        assert uptime > 5.0
        # the outgoing signing timestamp follows the clock, not one unit a packet
        if signed:
            assert abs(base.conn.mav.signing.timestamp - link.signing_timestamp()) < 100_000
        first.kill()
        t_kill = time.monotonic()
        second = vehicle("--world", "flat", "--camera-port", "-1", "--listen", f"udpin:127.0.0.1:{port}",
                         "--pose", "0", "0", "1.0", *key)
        # within 2 s: before the new vehicle's time passes the old one's, which is what
        # ordering by time alone would wait for
        obs = _wait_fresh(base, 2.0, time.monotonic())
        assert obs is not None, base.counters
        assert obs.extras["vehicle_time"] < uptime and obs.pose[2] == pytest.approx(1.0, abs=0.01)
        assert base.counters["vehicle_restarts"] == 1
        assert any("the vehicle restarted; odometry resumes" in e for _, e in base.events())
        print(f"\nrestart: fresh odometry {obs.stamp - t_kill:.2f} s after the kill")
        base.set_mode(MODE_GUIDED)
        base.arm()
        drive(base, 0.4, 1.5)
        assert base.observe().velocity[0] > 0.3
        base.stop()
        base.advance(0.3)
        base.disarm()
    s = second.finish()
    assert s["arms"] == 1 and s["setpoints_obeyed"] > 20
    if signed:
        assert s["setpoints_obeyed_unsigned"] == 0 and s["rejected_bad_signature"] == 0


@pytest.mark.wallclock
def test_one_forged_odometry_from_the_future_does_not_blind_the_bridge(vehicle):
    """On an unsigned link anyone can send the bridge an ODOMETRY: one stamped 2^62 us is
    held back, and the genuine stream goes on being used."""
    import socket

    veh = vehicle("--world", "flat", "--camera-port", "-1")
    with MavlinkBase(BridgeConfig(veh.connect)) as base:
        base.reset()
        bridge_port = base.conn.port.getsockname()[1]
        wire = []

        class Wire:
            def write(self, buf):
                wire.append(bytes(buf))

        forger = M.MAVLink(Wire(), srcSystem=1, srcComponent=1)
        nan21 = [math.nan] * 21
        forger.odometry_send(2**62, M.MAV_FRAME_LOCAL_NED, M.MAV_FRAME_BODY_FRD, 50.0, 50.0, 0.0,
                             [1.0, 0.0, 0.0, 0.0], 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, nan21, nan21, 0, 0, 100)
        sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        sock.sendto(wire[0], ("127.0.0.1", bridge_port))
        sock.close()
        time.sleep(0.2)
        since = time.monotonic()
        obs = _wait_fresh(base, 1.0, since)
        assert obs is not None and np.hypot(*obs.pose[:2]) < 0.01  # not the forged (50, 50)
        assert base.counters["odometry_time_jumps"] == 1 and base.counters["vehicle_restarts"] == 0
