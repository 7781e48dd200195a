"""The simulated vehicle as a separate process, spoken to over UDP loopback."""

import math
import time

import numpy as np
import pytest

from hil import link
from hil.bridge import BridgeConfig, MavlinkBase
from hil.link import MODE_GUIDED, MODE_HOLD
from hil.link import mavlink as M


@pytest.mark.wallclock
def test_conventions_arming_and_setpoint_rules(vehicle, monitor):
    veh = vehicle("--world", "flat")
    mon = monitor(veh.port)
    with MavlinkBase(BridgeConfig(veh.connect)) as base:
        base.reset()
        assert base.vehicle["type"] == M.MAV_TYPE_GROUND_ROVER
        assert base.vehicle["mode"] == MODE_HOLD and not base.vehicle["armed"]
        # odometry at 50 Hz, as requested
        n0, t0 = len(mon.speeds), time.monotonic()
        time.sleep(1.0)
        rate = (len(mon.speeds) - n0) / (time.monotonic() - t0)
        assert 45 <= rate <= 55
        # disarmed, a setpoint is ignored
        for _ in range(25):
            base.command(0.6, 0.0)
            base.advance(0.02)
        assert abs(base.observe().velocity[0]) < 0.02
        base.set_mode(MODE_GUIDED)
        with pytest.raises(Exception, match="UNSUPPORTED"):
            base.set_mode(99)
        base.arm()
        for _ in range(60):
            base.command(0.6, 0.0)
            base.advance(0.02)
        obs = base.observe()
        assert obs.velocity[0] == pytest.approx(0.6, abs=0.06)
        assert obs.extras["armed"] and obs.extras["mode"] == MODE_GUIDED
        # a setpoint far out of range is clamped by the vehicle (sent around the bridge's own check)
        with base._send_lock:
            for _ in range(40):
                base.conn.mav.set_position_target_local_ned_send(
                    0, 1, 1, M.MAV_FRAME_BODY_NED, link.VELOCITY_YAW_RATE_MASK, 0, 0, 0, 50.0, 0, 0,
                    0, 0, 0, 0, 0)
                time.sleep(0.02)
        base.mute(setpoints=True, seconds=0.2)  # so the bridge's own stream does not overwrite it
        time.sleep(0.05)
        base.disarm()
    s = veh.finish()
    assert s["setpoints_not_guided"] > 0 and s["setpoints_clamped"] >= 30
    assert s["arms"] == 1 and s["disarms"] == 1 and s["commands_unsupported"] == 0


@pytest.mark.wallclock
def test_setpoint_rate_request_and_wrong_ids(vehicle, monitor):
    veh = vehicle("--world", "flat", "--odometry-hz", "10")
    mon = monitor(veh.port)
    with MavlinkBase(BridgeConfig(veh.connect, odometry_hz=25.0)) as base:
        base.reset()
        n0, t0 = len(mon.speeds), time.monotonic()
        time.sleep(1.0)
        assert 20 <= (len(mon.speeds) - n0) / (time.monotonic() - t0) <= 30
    # commands from the wrong system, or to another vehicle, are ignored
    intruder = monitor(veh.port, system_id=77)
    intruder.conn.mav.command_long_send(1, 1, M.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0)
    gcs = monitor(veh.port, system_id=255)
    gcs.conn.mav.command_long_send(9, 1, M.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0)
    time.sleep(0.3)
    s = veh.finish()
    assert s["arms"] == 0 and s["wrong_source"] == 1 and s["wrong_target"] == 1


@pytest.mark.wallclock
def test_nan_setpoint_stops_the_vehicle(vehicle):
    veh = vehicle("--world", "flat")
    with MavlinkBase(BridgeConfig(veh.connect)) as base:
        base.reset()
        base.set_mode(MODE_GUIDED)
        base.arm()
        for _ in range(50):
            base.command(0.8, 0.0)
            base.advance(0.02)
        assert base.observe().velocity[0] > 0.6
        base.mute(setpoints=True, seconds=3.0)
        with base._send_lock:
            base.conn.mav.set_position_target_local_ned_send(
                0, 1, 1, M.MAV_FRAME_BODY_NED, link.VELOCITY_YAW_RATE_MASK, 0, 0, 0, math.nan, 0, 0,
                0, 0, 0, 0, math.inf)
        time.sleep(0.5)  # well inside the 1 s setpoint timeout: the stop is the NaN's doing
        assert abs(base.observe().velocity[0]) < 0.05
    assert veh.finish()["setpoints_invalid"] == 1


@pytest.mark.wallclock
def test_killed_bridge_stops_the_vehicle_within_2s(vehicle, monitor, bridge_process):
    veh = vehicle("--world", "flat")
    mon = monitor(veh.port)  # keeps heartbeating as system 254: that must not hold the failsafe off
    bridge = bridge_process(veh.connect, 0.8)
    assert mon.wait_for(lambda m: m.speeds and m.speeds[-1][1] > 0.7, 5.0)
    t_kill = time.monotonic()
    bridge.kill()
    assert mon.wait_for(lambda m: m.speeds[-1][1] < 0.05 and m.speeds[-1][0] > t_kill, 3.0)
    stopped = next(t for t, v in mon.speed_since(t_kill) if v < 0.05)
    assert stopped < 2.0
    print(f"\nkilled bridge -> vehicle stopped after {stopped:.3f} s")
    # the GCS failsafe follows: heartbeats from system 254 do not count
    assert mon.wait_for(lambda m: m.states and m.states[-1][2] == MODE_HOLD and m.states[-1][0] > t_kill + 1.5, 3.5)
    s = veh.finish()
    assert s["setpoint_timeouts"] >= 1 and s["gcs_failsafes"] == 1
    assert np.hypot(*s["pose"][:2]) > 0.5


def test_serve_refuses_a_bad_scene_seed_or_randomization_naming_the_argument():
    """The scenarios checks decide (scene kinds, seeds, randomisation names); refused before any
    socket is opened or simulator built."""
    from hil.vehicle import VehicleConfig, serve

    args = ("udpin:127.0.0.1:0", None, VehicleConfig(), None)
    with pytest.raises(ValueError, match=r"^scene: kind must be one of \['indoor', 'urban'\], got 'nope'$"):
        serve(*args, scene="nope")
    for seed in (-1, True, 1.5, "3"):
        with pytest.raises(ValueError, match=r"^seed must be a non-negative integer, got "):
            serve(*args, scene="indoor", seed=seed)
    with pytest.raises(ValueError, match=r"^randomization must be one of \['adaptation', 'basic', 'crowd', 'dynamics', 'stress'\], got 'nope'$"):
        serve(*args, scene="indoor", randomization="nope")
    with pytest.raises(ValueError, match=r"^--listen must be udpin:HOST:PORT \(port 0 picks a free one\)"):
        serve("udpout:127.0.0.1:0", None, VehicleConfig(), None, scene="nope")
