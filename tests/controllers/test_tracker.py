"""The tracker in closed loop with an ideal unicycle: behaviour that needs no physics."""

import numpy as np
import pytest

from controllers.limits import JACKAL_LIMITS
from controllers.tracker import Mode, Tracker, TrackerConfig

DT = 0.02
L = JACKAL_LIMITS


class Unicycle:
    def __init__(self, pose=(0.0, 0.0, 0.0)):
        self.pose = np.array(pose, dtype=float)
        self.velocity = np.zeros(2)
        self.t = 0.0

    def step(self, v, w):
        x, y, th = self.pose
        self.pose = self.pose + DT * np.array([v * np.cos(th), v * np.sin(th), w])
        self.velocity = np.array([v, w])
        self.t += DT


def local(points, pose):
    c, s = np.cos(pose[2]), np.sin(pose[2])
    return (np.asarray(points) - pose[:2]) @ np.array([[c, -s], [s, c]])


def arc_route(radius=2.0, length=6.0, n=2000):
    phi = np.linspace(0, length / radius, n)
    return np.column_stack([radius * np.sin(phi), radius * (1 - np.cos(phi))])


def drive(route, seconds=12.0, replan=0.25, plans_until=np.inf, config=TrackerConfig()):
    robot, tracker = Unicycle(), Tracker(config)
    s = np.concatenate([[0], np.cumsum(np.linalg.norm(np.diff(route, axis=0), axis=1))])
    next_plan, log = 0.0, []
    for _ in range(int(seconds / DT)):
        if robot.t >= next_plan - 1e-9 and robot.t < plans_until and tracker.mode is not Mode.ARRIVED:
            i = int(np.argmin(np.linalg.norm(route - robot.pose[:2], axis=1)))
            ss = s[i] + 0.25 * np.arange(1, 9)
            final = ss[-1] >= s[-1]
            ss = np.append(ss[ss < s[-1]], s[-1]) if final else ss
            pts = np.column_stack([np.interp(ss, s, route[:, 0]), np.interp(ss, s, route[:, 1])])
            tracker.set_plan(local(pts, robot.pose), robot.pose, robot.t, bool(final))
            next_plan += replan
        cmd = tracker.update(robot.pose, robot.velocity, robot.t)
        log.append((robot.t, *robot.pose, *cmd, tracker.mode))
        robot.step(*cmd)
    return tracker, robot, log


def test_tracks_an_arc_and_stops_on_its_end():
    route = arc_route()
    tracker, robot, log = drive(route)
    xy = np.array([r[1:3] for r in log])
    cross = [np.min(np.linalg.norm(route - p, axis=1)) for p in xy]
    assert np.sqrt(np.mean(np.square(cross))) < 0.01
    assert tracker.mode is Mode.ARRIVED
    assert np.linalg.norm(robot.pose[:2] - route[-1]) < 0.03
    cmd = np.array([r[4:6] for r in log])
    assert cmd[:, 0].max() == pytest.approx(1.0, abs=0.05)
    assert cmd[:, 1].max() == pytest.approx(0.5, abs=0.05)  # v / R on the arc


def test_stale_plan_stops_within_the_braking_distance():
    route = np.column_stack([np.linspace(0, 30, 3001), np.zeros(3001)])
    tracker, robot, log = drive(route, seconds=8.0, plans_until=3.0)
    modes = [r[6] for r in log]
    k = modes.index(Mode.STALE)
    last_plan = max(t for t in np.arange(0, 3.0, 0.25))
    assert log[k][0] == pytest.approx(last_plan + 1.0, abs=DT + 1e-9)
    v0 = log[k - 1][4]
    travelled = robot.pose[0] - log[k][1]
    assert travelled <= L.braking_distance(v0) + 1e-3
    assert robot.velocity[0] == 0.0


def test_rejected_plan_keeps_the_previous_one():
    tracker = Tracker()
    tracker.set_plan([[0.25 * i, 0.0] for i in range(1, 9)], (0, 0, 0), 0.0)
    before = tracker.reference
    for bad in ([[np.nan, 0.0]], [], [[20.0, 0.0]], [[1.0, 2.0, 3.0]]):
        with pytest.raises(ValueError, match="plan"):
            tracker.set_plan(bad, (0, 0, 0), 0.1)
    assert tracker.reference is before and tracker.mode is Mode.TRACKING
    assert tracker.plan_stamp == 0.0
    with pytest.raises(ValueError, match="pose_at_plan_time"):
        tracker.set_plan([[1.0, 0.0]], (0, 0), 0.1)
    with pytest.raises(ValueError, match="stamp"):
        tracker.set_plan([[1.0, 0.0]], (0, 0, 0), np.nan)


def test_first_update_starts_from_the_measured_velocity():
    tracker = Tracker()
    v, w = tracker.update((0, 0, 0), (0.8, 0.2), 5.0)  # no plan: brake, from where it is
    assert v == pytest.approx(0.8, abs=L.max_jerk * DT * DT)
    assert w == pytest.approx(0.2, abs=L.max_yaw_jerk * DT * DT)
    assert tracker.mode is Mode.IDLE


def test_stamps_must_not_go_back():
    tracker = Tracker()
    tracker.update((0, 0, 0), (0, 0), 1.0)
    with pytest.raises(ValueError, match="stamp"):
        tracker.update((0, 0, 0), (0, 0), 0.5)


def test_stay_here_plan_holds():
    tracker = Tracker()
    tracker.set_plan([[0.0, 0.0], [0.0005, 0.0]], (1, 1, 0), 0.0)
    assert tracker.mode is Mode.HOLD
    assert tracker.update((1, 1, 0), (0, 0), 0.0) == (0.0, 0.0)


def test_plan_behind_the_robot_turns_in_place_first():
    robot, tracker = Unicycle(), Tracker()
    goal = np.array([-1.0, 0.2])
    cmds = []
    for k in range(int(8.0 / DT)):
        if k % 12 == 0 and tracker.mode is not Mode.ARRIVED:
            pts = robot.pose[:2] + np.linspace(0, 1, 9)[1:, None] * (goal - robot.pose[:2])
            tracker.set_plan(local(pts, robot.pose), robot.pose, robot.t, True)
        cmds.append(tracker.update(robot.pose, robot.velocity, robot.t))
        robot.step(*cmds[-1])
    cmds = np.array(cmds)
    turning = cmds[:40]
    assert np.abs(turning[:, 0]).max() < 0.05 and np.abs(turning[:, 1]).max() > 0.5
    assert tracker.mode is Mode.ARRIVED
    assert np.linalg.norm(robot.pose[:2] - goal) < 0.03


def test_a_robot_at_rest_facing_away_from_a_bending_plan_starts_where_it_stands():
    """At rest and facing north, after stepping aside, a plan that runs east for 1.5 m and then
    turns north: the reference starts level with the robot, not on the bend, the one stretch
    that points the robot's way. Started there, the reference would lead the robot by 1.5 m and
    the heading feedback would cut the corner."""
    east = np.column_stack([np.arange(1, 7) * 0.25, np.zeros(6)])
    north = np.column_stack([np.full(4, 1.5), np.arange(1, 5) * 0.25])
    pose = np.array([0.0, 0.0, np.pi / 2])
    tracker = Tracker()
    tracker.set_plan(local(np.vstack([east, north]), pose), pose, 0.0)
    assert tracker.reference.point().s < 0.05
    robot = Unicycle(pose)
    worst = 0.0
    for _ in range(int(6.0 / DT)):
        robot.step(*tracker.update(robot.pose, robot.velocity, robot.t))
        if robot.pose[0] < 1.2:  # on the eastward stretch, before the bend
            worst = max(worst, abs(robot.pose[1]))
    assert worst < 0.1


@pytest.mark.parametrize("kick", [0.3, 0.6, 0.9])
def test_a_kick_at_cruise_speed_settles_instead_of_winding_up_into_a_weave(kick):
    """At 1 m/s along y = 0, the robot is knocked 0.15 m sideways and ``kick`` rad round (a
    bump, a slip, a swerve round an agent). Uncapped, the heading feedback asks for more yaw
    acceleration than the smoother passes, lags, and winds up into a weave that grows (0.36 m
    and 0.36 rad four seconds later after a 0.3 rad kick); with the correction capped at
    ``steer_accel`` (controllers.tracking.TrackingGains) it is back on the path within 4 s."""
    from controllers.latency import integrate_twist

    cfg = TrackerConfig()
    tracker = Tracker(cfg)
    pose, dt, t, command = np.zeros(3), cfg.control_period, 0.0, (0.0, 0.0)
    late = []
    for k in range(int(11.0 / dt)):
        if k == int(3.0 / dt):
            pose = pose + [0.0, 0.15, kick]
        if k % 12 == 0:  # the path y = 0 ahead of the robot, 2 m of it
            ahead = np.column_stack([pose[0] + np.arange(1, 9) * 0.25, np.zeros(8)])
            tracker.set_plan(local(ahead, pose), pose, t)
        command = tracker.update(pose, command, t)
        pose, t = integrate_twist(pose, *command, dt), t + dt
        if t > 7.0:
            late.append(pose.copy())
    late = np.array(late)
    assert np.abs(late[:, 1]).max() < 0.02 and np.abs(late[:, 2]).max() < 0.02


def test_config_validation():
    with pytest.raises(ValueError, match="plan_timeout"):
        TrackerConfig(plan_timeout=0.0)
    with pytest.raises(ValueError, match="reference_headroom"):
        TrackerConfig(reference_headroom=1.5)
    with pytest.raises(ValueError, match="cruise_speed"):
        from controllers.reference import SpeedPolicy
        TrackerConfig(speed=SpeedPolicy(cruise_speed=1.9), limits=L.__class__(max_speed=1.5))
    with pytest.raises(ValueError, match="max_waypoints"):
        TrackerConfig(max_waypoints=0)
    with pytest.raises(ValueError, match="align_angle"):
        TrackerConfig(align_angle=0.05)


def test_a_plan_far_off_the_heading_at_speed_is_met_by_braking_and_turning_in_place():
    """At 1 m/s eastwards, a new plan that leaves northwards from the robot (as after a late
    base ran past a corner): the reference restarts at rest, the base brakes and turns at the
    in-place rate instead of swinging round at speed, then drives off along the new path."""
    from controllers.latency import integrate_twist

    cfg = TrackerConfig()
    tracker = Tracker(cfg)
    pose, dt, t = np.zeros(3), cfg.control_period, 0.0
    east = np.column_stack([np.arange(1, 9) * 0.25, np.zeros(8)])
    commands = []
    for k in range(150):  # 3 s of replanning eastwards: at cruise speed
        if k % 12 == 0:
            tracker.set_plan(east, pose, t)
        v, w = tracker.update(pose, (0.0, 0.0) if k == 0 else commands[-1], t)
        commands.append((v, w))
        pose, t = integrate_twist(pose, v, w, dt), t + dt
    assert commands[-1][0] == pytest.approx(cfg.speed.cruise_speed, abs=0.05)
    def northwards(pose):  # 8 waypoints 0.25 m apart due north of the robot, in its frame
        d = np.arange(1, 9) * 0.25
        return np.column_stack([d * np.cos(np.pi / 2 - pose[2]), d * np.sin(np.pi / 2 - pose[2])])

    turned = []
    for k in range(200):
        if k % 12 == 0:
            tracker.set_plan(northwards(pose), pose, t)
        v, w = tracker.update(pose, commands[-1], t)
        commands.append((v, w))
        turned.append((v, w))
        pose, t = integrate_twist(pose, v, w, dt), t + dt
    turned = np.array(turned)
    assert np.abs(turned[:, 1]).max() <= cfg.gains.approach_yaw_rate + 1e-9  # no fast spin
    assert turned[:25, 0].max() <= cfg.speed.cruise_speed and turned[40, 0] < 0.2  # it brakes
    assert abs(np.angle(np.exp(1j * (pose[2] - np.pi / 2)))) < 0.15  # then heads north
    assert turned[-1, 0] > 0.5  # and drives off along the new path


def test_replans_while_turning_in_place_restart_the_reference_where_the_robot_stands():
    """Facing west, the robot turns in place towards plans that start where it stands, run
    north for 1 m and turn east. Carried from plan to plan, the resting reference point was
    re-projected with its own heading (east, from the first plan) onto the new path, 0.37 m
    up it; the robot then drove off behind a reference that led it. Restarted where the robot
    is, the reference stays level with it (the path's spline starts 6 cm off the robot)."""
    north = np.column_stack([np.zeros(4), np.arange(1, 5) * 0.25])
    east = np.column_stack([np.arange(1, 5) * 0.25, np.ones(4)])
    route = np.vstack([north, east])
    robot, tracker = Unicycle((0.0, 0.0, np.pi)), Tracker()
    east_only = np.column_stack([np.arange(1, 9) * 0.25, np.zeros(8)])
    tracker.set_plan(local(east_only, robot.pose), robot.pose, 0.0)  # turning to face east
    worst, turned = 0.0, 0
    for k in range(int(3.0 / DT)):
        if k and k % 12 == 0:
            tracker.set_plan(local(route, robot.pose), robot.pose, robot.t)
        v, w = tracker.update(robot.pose, robot.velocity, robot.t)
        if tracker.aligning:
            turned += 1
            point = tracker.reference.point()
            worst = max(worst, float(np.hypot(point.x - robot.pose[0], point.y - robot.pose[1])))
        robot.step(v, w)
    assert turned > 12  # replans did arrive mid-turn
    assert worst < 0.1
    assert robot.pose[1] > 0.3 and tracker.mode is Mode.TRACKING  # then it drove off north
