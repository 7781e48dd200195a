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
        time.sleep(0.5)  # well inside the 3 s setpoint timeout: the stop is the NaN's doing
        assert abs(base.observe().velocity[0]) < 0.05
    assert veh.finish()["setpoints_invalid"] == 1


@pytest.mark.wallclock
def test_killed_bridge_stops_the_vehicle_within_2s(vehicle, monitor, bridge_process):
    veh = vehicle("--world", "flat", "--setpoint-timeout", "1", "--param", "FS_GCS_ENABLE=1", "--param", "FS_GCS_TIMEOUT=2")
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
    assert mon.wait_for(lambda m: m.states and m.states[-1][2] == MODE_HOLD and m.states[-1][0] > t_kill + 2.0, 4.0)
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


def _ground_station(port: int, system: int = 255):
    conn = link.open_connection(f"udpout:127.0.0.1:{port}", system, M.MAV_COMP_ID_MISSIONPLANNER)
    conn.mav.heartbeat_send(M.MAV_TYPE_GCS, M.MAV_AUTOPILOT_INVALID, 0, 0, 0)
    assert conn.recv_match(type="HEARTBEAT", blocking=True, timeout=3) is not None
    return conn


def _param_values(conn, seconds: float = 1.0) -> list:
    got, t_end = [], time.monotonic() + seconds
    while time.monotonic() < t_end:
        msg = conn.recv_match(type="PARAM_VALUE", blocking=True, timeout=0.1)
        if msg is not None:
            got.append(msg)
    return got


@pytest.mark.wallclock
def test_parameters_and_mission_list_as_a_ground_station_fetches_them(vehicle):
    """PARAM_REQUEST_LIST, PARAM_REQUEST_READ (by name and by index), PARAM_SET (in range: set
    and echoed; out of range: refused, the value in force echoed; unknown: unanswered), as
    MAVProxy's ``param fetch`` and ``param set`` use them; an empty mission list."""
    from hil.params import ROVER_PARAMS

    veh = vehicle("--world", "flat", "--camera-port", "-1", "--param", "FS_GCS_TIMEOUT=7")
    gcs = _ground_station(veh.port)
    gcs.mav.param_request_list_send(1, 0)
    values = {m.param_id: m for m in _param_values(gcs)}
    assert sorted(values) == sorted(p.name for p in ROVER_PARAMS)
    assert {m.param_count for m in values.values()} == {len(ROVER_PARAMS)}
    assert sorted(m.param_index for m in values.values()) == list(range(len(ROVER_PARAMS)))
    # ArduPilot's defaults, but for the one set at start
    assert values["FS_GCS_ENABLE"].param_value == 0 and values["FS_ACTION"].param_value == 2
    assert values["SYSID_MYGCS"].param_value == 255 and values["FS_GCS_TIMEOUT"].param_value == 7
    gcs.mav.param_request_read_send(1, 1, b"FS_GCS_TIMEOUT", -1)
    assert [m.param_value for m in _param_values(gcs, 0.5)] == [7]
    gcs.mav.param_request_read_send(1, 1, b"", values["FS_ACTION"].param_index)
    assert [m.param_id for m in _param_values(gcs, 0.5)] == ["FS_ACTION"]
    for value, held in ((1, 1), (3, 1), (0, 0), (2, 2)):  # FS_GCS_ENABLE 3 is out of range
        gcs.mav.param_set_send(1, 1, b"FS_GCS_ENABLE", value, M.MAV_PARAM_TYPE_REAL32)
        assert [m.param_value for m in _param_values(gcs, 0.5)] == [held]
    gcs.mav.param_set_send(1, 1, b"FS_ACTION", 1, M.MAV_PARAM_TYPE_REAL32)  # RTL: not simulated
    assert [m.param_value for m in _param_values(gcs, 0.5)] == [2]
    gcs.mav.param_set_send(1, 1, b"NO_SUCH_PARAM", 1, M.MAV_PARAM_TYPE_REAL32)
    assert _param_values(gcs, 0.5) == []
    # another system may read, never set
    other = _ground_station(veh.port, system=254)
    other.mav.param_set_send(1, 1, b"FS_GCS_TIMEOUT", 30, M.MAV_PARAM_TYPE_REAL32)
    other.mav.param_request_read_send(1, 1, b"FS_GCS_TIMEOUT", -1)
    assert [m.param_value for m in _param_values(other, 0.5)] == [7]
    gcs.mav.mission_request_list_send(1, 1)
    count = gcs.recv_match(type="MISSION_COUNT", blocking=True, timeout=2)
    assert count is not None and count.count == 0 and count.target_system == 255
    # MAVProxy asks for the parameters over MAVLink FTP first: refused at once, it falls back
    request = [7, 0, 3, 4, 0, 0, 0, 0, 0, 0, 0, 0] + [0] * 239  # seq 7, session 3, OpenFileRO
    gcs.mav.file_transfer_protocol_send(0, 1, 1, request)
    nak = gcs.recv_match(type="FILE_TRANSFER_PROTOCOL", blocking=True, timeout=2)
    assert nak is not None and list(nak.payload[:6]) == [8, 0, 3, 129, 1, 4] and nak.payload[12] == 10
    gcs.close()
    other.close()
    s = veh.finish()
    assert s["params_set"] == 3 and s["params_refused"] == 3 and s["wrong_source"] == 1


@pytest.mark.wallclock
def test_parameters_decide_who_drives_how_fast_and_the_gcs_failsafe(vehicle, monitor):
    """SYSID_MYGCS set to 200: the bridge as 255 no longer drives it; SPEED_MAX 0.3 clamps a
    0.6 m/s setpoint; ArduPilot's default FS_GCS_ENABLE 0 leaves it in GUIDED when the ground
    station falls silent, and it stops only on its 3 s GUIDED timeout."""
    veh = vehicle("--world", "flat", "--camera-port", "-1", "--param", "SPEED_MAX=0.3")
    mon = monitor(veh.port)
    with MavlinkBase(BridgeConfig(veh.connect)) as base:
        base.reset()
        assert base.param_read("FS_GCS_ENABLE") == 0 and base.param_read("SPEED_MAX") == pytest.approx(0.3)
        base.set_mode(MODE_GUIDED)
        base.arm()
        for _ in range(75):
            base.command(0.6, 0.0)
            base.advance(0.02)
        assert base.observe().velocity[0] == pytest.approx(0.3, abs=0.04)
        t_cut = time.monotonic()
        base.mute(heartbeat=True, setpoints=True, seconds=5.0)
        assert mon.wait_for(lambda m: m.speeds[-1][1] < 0.05 and m.speeds[-1][0] > t_cut, 5.0)
        stopped = next(t for t, v in mon.speed_since(t_cut) if v < 0.05)
        assert 2.9 < stopped < 4.0  # the GUIDED timeout's doing: the GCS failsafe is off
        assert mon.states[-1][2] == MODE_GUIDED
        time.sleep(max(0.0, t_cut + 5.2 - time.monotonic()))
        assert base.param_read("SYSID_MYGCS", 200) == 200
        with pytest.raises(TimeoutError):
            base.set_mode(MODE_GUIDED)  # from 255, ignored now
    s = veh.finish()
    assert s["gcs_failsafes"] == 0 and s["setpoints_clamped"] > 40 and s["wrong_source"] > 0


def test_the_check_fails_a_vehicle_whose_gcs_failsafe_is_off_without_driving(vehicle):
    from hil.check import CheckConfig, check_heartbeat_loss

    veh = vehicle("--world", "flat", "--camera-port", "-1")
    with MavlinkBase(BridgeConfig(veh.connect)) as base:
        base.reset()
        result = check_heartbeat_loss(base, CheckConfig(), [], time.monotonic())
    assert result["passed"] is False and result["figures"] == {"fs_gcs_enable": 0, "fs_gcs_timeout_s": 5}
    assert "FS_GCS_ENABLE is 0" in result["detail"] and "set FS_GCS_ENABLE=1" in result["detail"]
    assert veh.finish()["setpoints_obeyed"] == 0


@pytest.mark.wallclock
def test_the_setpoints_mavproxy_sends_move_the_rover_as_on_ardupilot(vehicle, monitor):
    """MAVProxy's ``velocity 0.5 0 0`` (mask 4039, body frame) drives straight at 0.5 m/s;
    ``position 1.5 0 0`` (mask 3576, an offset in the body frame) drives 1.5 m and stops within
    WP_RADIUS; a velocity with a heading turns to that heading; an acceleration is ignored."""
    veh = vehicle("--world", "flat", "--camera-port", "-1", "--param", "WP_RADIUS=0.1",
                  "--param", "CRUISE_SPEED=0.5")
    mon = monitor(veh.port)
    with MavlinkBase(BridgeConfig(veh.connect)) as base:
        base.reset()
        base.set_mode(MODE_GUIDED)
        base.arm()
        base.mute(setpoints=True, seconds=60.0)  # the bridge's own zero stream stays off the link

        def send(frame, mask, pos=(0, 0), vel=(0, 0), yaw=0.0, yaw_rate=0.0, seconds=0.0):
            t_end = time.monotonic() + seconds
            while True:
                with base._send_lock:
                    base.conn.mav.set_position_target_local_ned_send(
                        0, 1, 1, frame, mask, pos[0], pos[1], 0, vel[0], vel[1], 0, 0, 0, 0, yaw, yaw_rate)
                if time.monotonic() >= t_end:
                    return
                time.sleep(0.1)

        send(M.MAV_FRAME_BODY_NED, 4039, vel=(0.5, 0.0), seconds=2.0)
        obs = base.observe()
        assert obs.velocity[0] == pytest.approx(0.5, abs=0.05) and abs(obs.pose[2]) < 0.05
        send(M.MAV_FRAME_BODY_NED, 4039, vel=(0.0, 0.0), seconds=1.0)
        start = base.observe().pose.copy()
        send(M.MAV_FRAME_BODY_NED, 3576, pos=(1.5, 0.0))  # once, as MAVProxy does
        time.sleep(5.0)
        obs = base.observe()
        assert abs(obs.velocity[0]) < 0.02  # stopped on it
        assert np.hypot(*(obs.pose[:2] - start[:2])) == pytest.approx(1.5, abs=0.12)
        # north (NED yaw 0) is ENU +y: a heading of pi/2 in the stack's frame
        send(M.MAV_FRAME_LOCAL_NED, 4039 & ~1024, vel=(0.3, 0.0), yaw=0.0, seconds=3.0)
        assert frames_wrap(base.observe().pose[2] - math.pi / 2) == pytest.approx(0.0, abs=0.1)
        send(M.MAV_FRAME_LOCAL_NED, 3135, vel=(0.3, 0.0), seconds=0.5)  # an acceleration target
        base.mute(setpoints=True, seconds=0.0)
        base.stop()
        time.sleep(0.3)
        base.disarm()
    s = veh.finish()
    assert s["setpoints_unsupported"] >= 5 and s["setpoints_obeyed"] > 50
    assert mon.speeds  # the monitor heard odometry throughout


def frames_wrap(angle: float) -> float:
    from hil.frames import wrap

    return wrap(angle)


@pytest.mark.wallclock
def test_streams_a_ground_station_asks_for_on_connecting(vehicle):
    """REQUEST_DATA_STREAM (MAVProxy's ``streamrate``): SYS_STATUS, GLOBAL_POSITION_INT from
    the configured origin, VFR_HUD and ATTITUDE at the rate asked; HOME_POSITION and
    AUTOPILOT_VERSION on request; a stream asked off goes quiet."""
    from hil.frames import EARTH_RADIUS

    veh = vehicle("--world", "flat", "--camera-port", "-1", "--origin", "47.3977,8.5456,488",
                  "--pose", "10", "20", "0")
    gcs = _ground_station(veh.port)
    gcs.mav.request_data_stream_send(1, 1, M.MAV_DATA_STREAM_ALL, 4, 1)
    seen: dict[str, list] = {}
    t0 = time.monotonic()
    while time.monotonic() - t0 < 2.0:
        msg = gcs.recv_match(blocking=True, timeout=0.1)
        if msg is not None:
            seen.setdefault(msg.get_type(), []).append(msg)
    for kind in ("SYS_STATUS", "GLOBAL_POSITION_INT", "VFR_HUD", "ATTITUDE", "LOCAL_POSITION_NED"):
        assert 5 <= len(seen.get(kind, [])) <= 11, (kind, len(seen.get(kind, [])))  # 4 Hz for 2 s
    fix = seen["GLOBAL_POSITION_INT"][-1]
    north = math.radians(fix.lat * 1e-7 - 47.3977) * EARTH_RADIUS
    east = math.radians(fix.lon * 1e-7 - 8.5456) * EARTH_RADIUS * math.cos(math.radians(47.3977))
    assert north == pytest.approx(20.0, abs=0.02) and east == pytest.approx(10.0, abs=0.02)
    assert fix.alt == 488_000 and fix.hdg == 9000  # facing east: ENU yaw 0 is NED heading 90
    assert seen["VFR_HUD"][-1].heading == 90
    gcs.mav.command_long_send(1, 1, M.MAV_CMD_REQUEST_MESSAGE, 0, M.MAVLINK_MSG_ID_HOME_POSITION,
                              0, 0, 0, 0, 0, 0)
    home = gcs.recv_match(type="HOME_POSITION", blocking=True, timeout=2)
    assert home is not None and (home.latitude, home.longitude) == (473977000, 85456000)
    gcs.mav.command_long_send(1, 1, M.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES, 0, 1, 0, 0, 0, 0, 0, 0)
    version = gcs.recv_match(type="AUTOPILOT_VERSION", blocking=True, timeout=2)
    assert version is not None and version.capabilities & M.MAV_PROTOCOL_CAPABILITY_MAVLINK2
    gcs.mav.request_data_stream_send(1, 1, M.MAV_DATA_STREAM_ALL, 4, 0)
    time.sleep(0.5)
    while gcs.recv_match(blocking=False) is not None:
        pass
    quiet = []
    t0 = time.monotonic()
    while time.monotonic() - t0 < 1.5:
        msg = gcs.recv_match(blocking=True, timeout=0.1)
        if msg is not None:
            quiet.append(msg.get_type())
    assert not {"SYS_STATUS", "GLOBAL_POSITION_INT", "VFR_HUD"} & set(quiet)
    assert "ODOMETRY" in quiet and "HEARTBEAT" in quiet  # not part of the groups: they go on
    gcs.close()


@pytest.mark.wallclock
def test_the_bridge_drives_on_position_and_attitude_from_a_vehicle_without_odometry(vehicle, monitor):
    """A vehicle that grants no ODOMETRY answers its SET_MESSAGE_INTERVAL UNSUPPORTED; the
    bridge then asks for LOCAL_POSITION_NED and ATTITUDE and drives on them: pose, speed and
    turn rate agree with what the vehicle does."""
    veh = vehicle("--world", "flat", "--camera-port", "-1", "--no-odometry", "--pose", "1", "2", "0.5")
    mon = monitor(veh.port)
    with MavlinkBase(BridgeConfig(veh.connect)) as base:
        start = base.reset()
        assert base.state_source == "LOCAL_POSITION_NED+ATTITUDE"
        assert start.pose == pytest.approx([1.0, 2.0, 0.5], abs=1e-3)
        base.set_mode(MODE_GUIDED)
        base.arm()
        for _ in range(75):
            base.command(0.5, 0.3)
            base.advance(0.02)
        obs = base.observe()
        assert obs.velocity == pytest.approx([0.5, 0.3], abs=0.05)
        assert obs.pose[2] - 0.5 == pytest.approx(0.3 * 1.5, abs=0.15)
        base.stop()
        base.advance(1.0)
        base.disarm()
        final = base.observe().pose
    s = veh.finish()
    # at rest, where the vehicle says it stopped, 0.6 m and more from the start
    assert np.hypot(*(final[:2] - start.pose[:2])) > 0.6
    assert final == pytest.approx(s["pose"], abs=0.02)
    assert not mon.speeds  # the monitor, listening for ODOMETRY, heard none
