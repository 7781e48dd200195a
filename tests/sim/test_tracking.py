"""The tracker driving the simulated Jackal: tracking accuracy, command limits, replanning,
stale plans and stopping at a goal, on an empty floor."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np
import pytest

from controllers.limits import braking_distance
from controllers.tracker import Mode, Tracker, TrackerConfig
from scenarios.randomize import Dynamics
from sim.base import SimBase, SimConfig
from sim.camera import CameraConfig
from sim.randomize import PerturbedBase, shift_dynamics
from sim.world import compose, flat_arena

CONFIG = TrackerConfig()
LIMITS = CONFIG.limits
DT = CONFIG.control_period
REPLAN_PERIOD = 0.25  # s, the navigator's planning rate
SPACING = 0.25  # m between plan waypoints (stepnav.plan.PlanSpec)
WAYPOINTS = 8


def s_curve() -> np.ndarray:
    """y = sin(2 pi x / 8) over 1.5 periods: 13.6 m, tightest radius 1.6 m."""
    x = np.linspace(0.0, 12.0, 6001)
    return np.column_stack([x, np.sin(2 * np.pi * x / 8.0)])


def figure_eight() -> np.ndarray:
    """A stretched lemniscate of Gerono, 10 m x 3 m, one loop from the crossing: 25 m, radius >= 1.26 m."""
    t = np.linspace(0.0, 2 * np.pi, 12001)
    return np.column_stack([5.0 * np.sin(t), 3.0 * np.sin(t) * np.cos(t)])


def straight() -> np.ndarray:
    x = np.linspace(0.0, 20.0, 2001)
    return np.column_stack([x, np.zeros_like(x)])


class Route:
    """A dense world-frame path and the plans a navigator would cut from it."""

    def __init__(self, xy: np.ndarray):
        self.xy = xy
        self.s = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(xy, axis=0), axis=1))])
        self.index = 0

    @property
    def start_pose(self) -> tuple[float, float, float]:
        d = self.xy[1] - self.xy[0]
        return float(self.xy[0, 0]), float(self.xy[0, 1]), float(np.arctan2(d[1], d[0]))

    def nearest(self, point: np.ndarray) -> int:
        """Nearest sample, searched forward from the last one so a crossing cannot confuse it."""
        lo, hi = max(self.index - 200, 0), min(self.index + 800, len(self.xy))
        self.index = lo + int(np.argmin(np.linalg.norm(self.xy[lo:hi] - point, axis=1)))
        return self.index

    def cross_track(self, point: np.ndarray) -> float:
        i = self.nearest(point)
        lo, hi = max(i - 2, 0), min(i + 3, len(self.xy))
        a, b = self.xy[lo:hi - 1], self.xy[lo + 1:hi]
        d = b - a
        t = np.clip(np.einsum("ij,ij->i", point - a, d) / np.einsum("ij,ij->i", d, d), 0, 1)
        return float(np.min(np.linalg.norm(point - (a + t[:, None] * d), axis=1)))

    def plan(self, pose: np.ndarray, offset: float = 0.0) -> tuple[np.ndarray, bool]:
        """K waypoints ahead of the robot's nearest point, robot frame; shifted left by ``offset``."""
        s0 = self.s[self.nearest(pose[:2])]
        s = s0 + SPACING * np.arange(1, WAYPOINTS + 1)
        final = s[-1] >= self.s[-1]
        s = np.append(s[s < self.s[-1]], self.s[-1]) if final else s
        pts = np.column_stack([np.interp(s, self.s, self.xy[:, 0]), np.interp(s, self.s, self.xy[:, 1])])
        c, sn = np.cos(pose[2]), np.sin(pose[2])
        d = pts - pose[:2]
        local = np.column_stack([c * d[:, 0] + sn * d[:, 1], -sn * d[:, 0] + c * d[:, 1]])
        local[:, 1] += offset
        return local, bool(final)


@dataclass
class Run:
    t: np.ndarray
    pose: np.ndarray  # robot pose at each command
    command: np.ndarray  # (v, omega) sent at each step
    ref_v: np.ndarray  # reference speed and acceleration at each step (nan when none)
    ref_a: np.ndarray
    cross_track: np.ndarray
    mode: list
    plan_stamps: list
    route: Route
    tracker: Tracker


def make_sim() -> SimBase:
    config = SimConfig(camera=CameraConfig(rate_hz=0.1))  # no frames needed: skip rendering
    return SimBase(world=compose(flat_arena(size=30), camera=config.camera), config=config)


@pytest.fixture(scope="module")
def sim():
    base = make_sim()
    yield base
    base.close()


def drive(sim: SimBase, xy: np.ndarray, duration: float = 40.0, offsets=None,
          plans_until: float = np.inf, settle: float = 1.0, config: TrackerConfig = CONFIG) -> Run:
    """Replan every 0.25 s from the route; stop when the robot rests after arriving or braking."""
    route = Route(xy)
    tracker = Tracker(config)
    obs = sim.reset(route.start_pose)
    next_plan, plans = 0.0, 0
    log = {k: [] for k in ("t", "pose", "command", "ref_v", "ref_a", "cross", "mode",
                                "plans")}
    rest_since = None
    for k in range(int(duration / DT)):
        obs = sim.observe()
        t = obs.stamp
        if t >= next_plan - 1e-9 and t < plans_until and tracker.mode is not Mode.ARRIVED:
            offset = 0.0 if offsets is None else offsets[plans % len(offsets)]
            plan, final = route.plan(obs.pose, offset)
            tracker.set_plan(plan, obs.pose, t, final)
            log["plans"].append(t)
            next_plan, plans = next_plan + REPLAN_PERIOD, plans + 1
        v, omega = tracker.update(obs.pose, obs.velocity, t)
        sim.command(v, omega)
        sim.step()
        ref = tracker.reference_point if tracker.mode is Mode.TRACKING else None
        log["t"].append(t)
        log["pose"].append(obs.pose)
        log["command"].append((v, omega))
        log["ref_v"].append(ref.v if ref else np.nan)
        log["ref_a"].append(ref.a if ref else np.nan)
        log["cross"].append(route.cross_track(obs.pose[:2]))
        log["mode"].append(tracker.mode)
        resting = tracker.mode in (Mode.ARRIVED, Mode.STALE) and abs(v) < 1e-6 \
            and np.all(np.abs(obs.velocity) < 0.01)
        rest_since = (rest_since if rest_since is not None else t) if resting else None
        if rest_since is not None and t - rest_since >= settle:
            break
    arr = {k: np.asarray(v) for k, v in log.items() if k != "mode"}
    return Run(arr["t"], arr["pose"], arr["command"], arr["ref_v"], arr["ref_a"], arr["cross"],
               log["mode"], log["plans"], route, tracker)


@pytest.fixture(scope="module")
def runs(sim):
    return {"s_curve": drive(sim, s_curve()), "figure_eight": drive(sim, figure_eight())}


def rates(command: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    accel = np.diff(command, axis=0) / DT
    return accel, np.diff(accel, axis=0) / DT


@pytest.mark.parametrize("name", ["s_curve", "figure_eight"])
def test_tracks_at_one_metre_per_second(runs, name):
    run = runs[name]
    moving = np.array([m is Mode.TRACKING for m in run.mode])
    rms = float(np.sqrt(np.mean(run.cross_track[moving] ** 2)))
    worst = float(run.cross_track.max())
    print(f"{name}: RMS cross-track {rms * 100:.2f} cm, max {worst * 100:.2f} cm")
    assert rms <= 0.05
    assert worst <= 0.15
    cruising = run.ref_v[moving] >= 0.999 * CONFIG.speed.cruise_speed
    assert cruising.mean() > 0.7, "the reference should run at 1.0 m/s for most of the path"
    speed = np.median(run.command[moving][cruising, 0])
    assert speed == pytest.approx(1.0, abs=0.03)


@pytest.mark.parametrize("name", ["s_curve", "figure_eight"])
def test_command_stream_within_limits(runs, name):
    command = runs[name].command
    accel, jerk = rates(command)
    tol = 1e-6
    assert np.abs(command[:, 0]).max() <= LIMITS.max_speed + tol
    assert np.abs(command[:, 1]).max() <= LIMITS.max_yaw_rate + tol
    assert accel[:, 0].max() <= LIMITS.max_accel + tol
    assert accel[:, 0].min() >= -LIMITS.max_decel - tol
    assert np.abs(accel[:, 1]).max() <= LIMITS.max_yaw_accel + tol
    assert np.abs(jerk[:, 0]).max() <= LIMITS.max_jerk + tol
    assert np.abs(jerk[:, 1]).max() <= LIMITS.max_yaw_jerk + tol


@pytest.mark.parametrize("name", ["s_curve", "figure_eight"])
def test_stops_at_the_goal(runs, name):
    run = runs[name]
    assert run.mode[-1] is Mode.ARRIVED
    error = float(np.linalg.norm(run.pose[-1, :2] - run.route.xy[-1]))
    print(f"{name}: stopped {error * 100:.2f} cm from the goal")
    assert error <= 0.05
    assert np.abs(run.command[-1]).max() == 0.0


def test_replanning_with_a_shifted_path_keeps_commands_continuous(sim):
    # Every new plan is the route shifted sideways by up to 5 cm, a different way each time.
    offsets = np.random.default_rng(4).uniform(-0.05, 0.05, size=64)
    run = drive(sim, s_curve(), offsets=offsets)
    accel, jerk = rates(run.command)
    budget_v, budget_w = LIMITS.max_jerk * DT, LIMITS.max_yaw_jerk * DT
    # One period's jerk budget bounds every change of acceleration between two periods...
    assert np.abs(np.diff(accel[:, 0])).max() <= budget_v + 1e-6
    assert np.abs(np.diff(accel[:, 1])).max() <= budget_w + 1e-6
    # ... and the reference itself carries speed and acceleration across every replan.
    tracking = np.array([m is Mode.TRACKING for m in run.mode])
    ref_v, ref_a = run.ref_v[tracking], run.ref_a[tracking]
    reference_jerk = CONFIG.reference_headroom * LIMITS.max_jerk
    assert np.abs(np.diff(ref_a)).max() <= reference_jerk * DT + 1e-6
    assert np.abs(np.diff(ref_v)).max() <= CONFIG.reference_headroom * LIMITS.max_decel * DT + 1e-6
    assert np.sqrt(np.mean(run.cross_track[tracking] ** 2)) <= 0.05
    assert run.mode[-1] is Mode.ARRIVED


def test_stale_plan_brakes_to_rest_within_braking_distance(sim):
    cutoff = 5.0
    run = drive(sim, straight(), plans_until=cutoff, duration=12.0)
    stale_at = run.plan_stamps[-1] + CONFIG.plan_timeout
    before = run.t <= stale_at
    # Until the timeout the robot cruises on the last plan.
    assert run.mode[int(np.flatnonzero(before)[-1])] is Mode.TRACKING
    k = int(np.flatnonzero(~before)[0])
    assert run.mode[k] is Mode.STALE
    v0 = float(run.command[k - 1, 0])
    assert v0 == pytest.approx(1.0, abs=0.02)
    bound = braking_distance(v0, LIMITS.max_decel, LIMITS.max_jerk)
    travelled = float(np.linalg.norm(run.pose[-1, :2] - run.pose[k, :2]))
    commanded = float(np.sum(run.command[k:, 0]) * DT)
    print(f"stale stop: {travelled:.3f} m travelled, {commanded:.3f} m commanded, bound {bound:.3f} m")
    assert commanded <= bound + 1e-3
    assert travelled <= bound + 0.02
    assert abs(run.command[-1, 0]) == 0.0
    accel, jerk = rates(run.command[k - 2:])
    assert accel[:, 0].min() >= -LIMITS.max_decel - 1e-6
    assert np.abs(jerk[:, 0]).max() <= LIMITS.max_jerk + 1e-6


@pytest.mark.parametrize("goal", [(2.0, 0.0), (1.5, 1.0), (0.6, -0.4), (-0.5, 0.3)])
def test_final_plan_stops_on_the_goal(sim, goal):
    """From rest to a goal ahead, ahead-left, close on the right and behind; every plan is the
    straight line from where the robot is to the goal, as a navigator would replan it."""
    start = (1.0, -2.0, 0.3)
    obs = sim.reset(start)
    c, s = np.cos(start[2]), np.sin(start[2])
    world_goal = np.asarray(start[:2]) + np.array([[c, -s], [s, c]]) @ goal
    fractions = np.arange(1, WAYPOINTS + 1)[:, None] / WAYPOINTS
    tracker = Tracker(CONFIG)
    next_plan = 0.0
    for _ in range(int(10.0 / DT)):
        obs = sim.observe()
        if obs.stamp >= next_plan - 1e-9 and tracker.mode is not Mode.ARRIVED:
            c, s = np.cos(obs.pose[2]), np.sin(obs.pose[2])
            local = (world_goal - obs.pose[:2]) @ np.array([[c, -s], [s, c]])
            tracker.set_plan(fractions * local, obs.pose, obs.stamp, is_goal_final=True)
            next_plan += REPLAN_PERIOD
        sim.command(*tracker.update(obs.pose, obs.velocity, obs.stamp))
        sim.step()
        if tracker.mode is Mode.ARRIVED and np.all(np.abs(obs.velocity) < 1e-3):
            break
    sim.advance(0.5)
    error = float(np.linalg.norm(sim.observe().pose[:2] - world_goal))
    print(f"goal {goal}: stopped {error * 100:.2f} cm from it")
    assert tracker.mode is Mode.ARRIVED
    assert error <= 0.05


def s_bend() -> np.ndarray:
    """0.8 m straight, a jog whose curvature swings +-1.3 /m within 1.2 m (dkappa/ds up to
    6.8 /m^2, as on the relaxed paths of the indoor scenes), then straight: 9 m."""
    ds = 0.005
    s = np.arange(0.0, 9.0, ds)
    kappa = np.where((s > 0.8) & (s < 2.0), 1.3 * np.sin(2 * np.pi * (s - 0.8) / 1.2), 0.0)
    heading = np.concatenate([[0.0], np.cumsum(kappa[:-1] * ds)])
    step = np.column_stack([np.cos(heading[:-1]), np.sin(heading[:-1])]) * ds
    return np.vstack([[0.0, 0.0], np.cumsum(step, axis=0)])


def follow_s_bend(base, tracker: Tracker, lateral: float, heading: float) -> tuple[Mode, float]:
    """Drive the S-bend from ``lateral`` m left of its start and ``heading`` degrees off it;
    (the tracker's last mode, the largest cross-track error after the first metre)."""
    route = Route(s_bend())  # a route remembers where it was last near: one per drive
    x0, y0, h0 = route.start_pose
    start = (x0 - lateral * np.sin(h0), y0 + lateral * np.cos(h0), h0 + np.radians(heading))
    obs = base.reset(start)
    next_plan, travelled, worst = 0.0, 0.0, 0.0
    previous = obs.pose[:2].copy()
    for _ in range(int(20.0 / DT)):
        obs = base.observe()
        if obs.stamp >= next_plan - 1e-9:
            plan, final = route.plan(obs.pose)
            tracker.set_plan(plan, obs.pose, obs.stamp, final)
            next_plan += REPLAN_PERIOD
        base.command(*tracker.update(obs.pose, obs.velocity, obs.stamp))
        base.step()
        travelled += float(np.linalg.norm(obs.pose[:2] - previous))
        previous = obs.pose[:2].copy()
        if travelled > 1.0:
            worst = max(worst, route.cross_track(obs.pose[:2]))
        if tracker.mode is Mode.ARRIVED:
            break
    return tracker.mode, worst


@pytest.mark.parametrize("lateral, heading", [(0.4, 30.0), (0.3, -30.0)])
def test_tracks_a_tight_s_bend_from_a_misaligned_start(sim, lateral, heading):
    # The start is off the path by ``lateral`` m to the left and ``heading`` degrees, as the
    # expert's first plan finds the robot; every plan is 8 x 0.25 m on the path ahead of the
    # robot's nearest point. Feedforward yaw acceleration beyond what the smoother passes made
    # the heading loop saturate and oscillate here, 0.5 to 0.7 m off the path, for ever.
    mode, worst = follow_s_bend(sim, Tracker(CONFIG), lateral, heading)
    print(f"s-bend from {lateral} m, {heading} deg: max cross-track {worst * 100:.1f} cm after 1 m")
    assert mode is Mode.ARRIVED
    assert worst <= 0.15


# The dynamics task's far end (scenarios/randomize.py): 150 ms of command latency, tyres at
# friction 0.3 and a motor 30% weaker, on a real base that the tracker is told the latency of.
SHIFT = Dynamics(tyre_friction=0.3, mass_scale=1.0, motor_gain=0.7, latency_s=0.15)


def shifted_base(dyn: Dynamics = SHIFT) -> PerturbedBase:
    config = SimConfig(camera=CameraConfig(rate_hz=0.1))
    world = compose(flat_arena(size=30), camera=config.camera)
    shift_dynamics(world, dyn)
    return PerturbedBase(SimBase(world=world, config=config), latency=dyn.latency_s)


@pytest.fixture(scope="module")
def shifted_runs():
    config = dataclasses.replace(CONFIG, command_latency=SHIFT.latency_s)
    out = {}
    for name, xy in (("s_curve", s_curve()), ("figure_eight", figure_eight())):
        base = shifted_base()
        out[name] = drive(base, xy, config=config)
        base.close()
    return out


@pytest.mark.parametrize("name", ["s_curve", "figure_eight"])
def test_tracks_under_latency_low_friction_and_a_weak_motor(shifted_runs, name):
    run = shifted_runs[name]
    moving = np.array([m is Mode.TRACKING for m in run.mode])
    rms = float(np.sqrt(np.mean(run.cross_track[moving] ** 2)))
    worst = float(run.cross_track.max())
    print(f"{name} under the dynamics shift: RMS cross-track {rms * 100:.2f} cm, "
          f"max {worst * 100:.2f} cm")
    assert run.mode[-1] is Mode.ARRIVED
    assert rms <= 0.05 and worst <= 0.2  # inside a 0.2 m corridor around the path throughout
    assert float(np.linalg.norm(run.pose[-1, :2] - run.route.xy[-1])) <= 0.05


def test_latency_compensation_is_what_keeps_a_misaligned_start_on_the_path():
    # From 0.3 m and -30 degrees off a tight S-bend, uncompensated feedback on a 150 ms late,
    # slipping base swings about the path (without the restart at rest, it wound up and lost
    # the path for good, 2.7 m off; with the yaw-rate correction unbounded it swung 33 cm off);
    # the predictor keeps it within the bend, at a third of that or less.
    worst = {}
    for latency in (0.0, SHIFT.latency_s):
        base = shifted_base()
        tracker = Tracker(dataclasses.replace(CONFIG, command_latency=latency))
        mode, worst[latency] = follow_s_bend(base, tracker, 0.3, -30.0)
        base.close()
        if latency:
            assert mode is Mode.ARRIVED
    print(f"s-bend under the shift: max cross-track {worst[0.0] * 100:.0f} cm uncompensated, "
          f"{worst[SHIFT.latency_s] * 100:.1f} cm compensated")
    assert worst[SHIFT.latency_s] <= 0.1 and worst[0.0] > 3 * worst[SHIFT.latency_s]


def sharp_corner(turn: float = 1.25, radius: float = 0.3) -> np.ndarray:
    """3 m straight, a ``turn`` rad left turn of ``radius`` m (a relaxed indoor path's tightest
    corners), then 4 m straight."""
    ds = 0.005
    lengths = (3.0, turn * radius, 4.0)
    kappa = np.concatenate([np.zeros(int(lengths[0] / ds)), np.full(int(lengths[1] / ds), 1 / radius),
                            np.zeros(int(lengths[2] / ds))])
    heading = np.concatenate([[0.0], np.cumsum(kappa[:-1] * ds)])
    step = np.column_stack([np.cos(heading), np.sin(heading)]) * ds
    return np.vstack([[0.0, 0.0], np.cumsum(step, axis=0)])


def test_curvature_limits_shrink_with_latency_and_keep_a_sharp_corner():
    # At full curvature limits a base 120 ms late on slippery tyres overshot such a corner (the
    # predictor's error grows with the heading change inside one latency; val dynamics 304, at
    # these dynamics); the limits scaled to the latency budget keep it nearer the path.
    dyn = Dynamics(tyre_friction=0.34, mass_scale=0.88, motor_gain=0.73, latency_s=0.12)
    worst = {}
    for budget in (CONFIG.latency_budget, 1.0):  # 1 s: the full limits at any latency here
        config = dataclasses.replace(CONFIG, command_latency=dyn.latency_s, latency_budget=budget)
        base = shifted_base(dyn)
        run = drive(base, sharp_corner(), config=config)
        base.close()
        assert run.mode[-1] is Mode.ARRIVED
        worst[budget] = float(run.cross_track.max())
    print(f"sharp corner at {dyn.latency_s * 1e3:.0f} ms: max cross-track "
          f"{worst[CONFIG.latency_budget] * 100:.1f} cm scaled, {worst[1.0] * 100:.1f} cm at full limits")
    assert worst[CONFIG.latency_budget] <= 0.75 * worst[1.0]


def test_reference_speed_scales_the_curvature_limits_beyond_the_latency_budget():
    for latency, k in ((0.0, 1.0), (0.05, 1.0), (0.1, 0.5), (0.15, 1 / 3)):
        speed = dataclasses.replace(CONFIG, command_latency=latency).reference_speed()
        assert speed.max_lateral_accel == pytest.approx(k * CONFIG.speed.max_lateral_accel)
        assert speed.yaw_rate_fraction == pytest.approx(k * CONFIG.speed.yaw_rate_fraction)
        assert speed.cruise_speed == CONFIG.speed.cruise_speed
        assert speed.yaw_accel_fraction == CONFIG.speed.yaw_accel_fraction
