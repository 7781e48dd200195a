"""Expert demonstrations in the GNM trajectory format, with a privileged sidecar.

Each episode is one scene seed: the expert drives it through the Navigator and the tracker, and
every camera frame (4 Hz) is kept with the pose it was taken at. A successful episode becomes a
trajectory folder ``<kind>_<seed>/`` (``0.jpg..``, ``traj_data.pkl``, ``sidecar.npz``, see
stepnav/data.py). It is written to a temporary folder and renamed, so an interrupted run leaves
no half-written trajectory, and a rerun skips what is there. ``collect_log.jsonl`` records every
episode's outcome, failures included, so that a resumed run does not retry them either.

With a learned driver (``--driver METHOD``), the trained policy drives instead and the expert
labels every plan from the state reached (DAgger); such a drive is kept whatever its outcome,
as ``<kind>_<seed>_d<r>/`` with the on-policy sidecar arrays (stepnav/training/data.py).

Success-field labels on the FieldGrid at each frame's pose: channel 0 is the inflated free space
(the scene's traversability map, less the moving agents' discs at that frame grown by the
robot's radius) connected (8-neighbour) to the robot's cell, channel 1 the expert's executed
future path. The loader and the offline metrics read these same arrays. Data collected before
the current definition of channel 0 (``LABEL_VERSION``) is brought up to date by sim.pipelines.relabel.
"""

from __future__ import annotations

import json
import os
import pickle
import shutil
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from controllers.plan import to_world
from sim.pipelines.jobs import read_jsonl, run_logged
from sim.privileged.map_field import base_for, connected_free
from sim.randomize import tracker_config
from stepnav import atomic
from stepnav.navigator import NavigatorConfig
from stepnav.navigator import plan_weight as resolve_plan_weight
from stepnav.planning.field_grid import FieldGrid
from stepnav.planning.geometry import resample_arclength, to_robot_frame

LOG = "collect_log.jsonl"
SPLIT_DIRS = {"train": "train", "val": "test"}  # the GNM format knows train and test only
JPEG_QUALITY = 95
# What channel 0 of the field labels holds, in the sidecar as ``label_version`` (none: 1).
# 1: the static map, empty where the robot's own cell is not free; 2: less the agents' discs,
# and the nearest free component there (sim.privileged.map_field.connected_free). sim.pipelines.relabel brings
# older data up to date.
LABEL_VERSION = 2


@dataclass(frozen=True)
class CollectJob:
    kind: str
    seed: int
    out: str
    randomization: str = "basic"
    replica: int = 0  # 0: the clean demonstration; r > 0: a replay with command noise, or drive r
    # of a learned driver
    noise: float = 0.0  # rad/s, std of the turn-rate noise of replicas (sim.pipelines.noise.CommandNoise)
    driver: str = "expert"  # or a registered method, which drives while the expert labels
    beta: float = 0.0  # driven runs: the share of plan slots where the expert's plan is executed
    checkpoints: str = "checkpoints"
    plan_weight: float | None = None  # driven runs: NavigatorConfig.plan_weight, as in closed loop

    @property
    def name(self) -> str:
        base = f"{self.kind}_{self.seed:06d}"
        if self.driver != "expert":
            return f"{base}_d{self.replica}"
        return base if self.replica == 0 else f"{base}_n{self.replica}"


def field_labels(layout, poses: np.ndarray, grid: FieldGrid = FieldGrid(),
                 agents=None) -> tuple[np.ndarray, np.ndarray]:
    """(N, 2, H, W) labels and (N, H, W) occupancy for frames at ``poses`` (N, 3); ``agents``,
    when given, holds each frame's agent discs ((M, 3) world x, y, radius), which channel 0
    leaves out as the map field does (sim.privileged.map_field.connected_free)."""
    centres = grid.centres().reshape(-1, 2)
    n = len(poses)
    labels = np.zeros((n, 2) + grid.shape, np.uint8)
    occupancy = np.zeros((n,) + grid.shape, np.uint8)
    for i, pose in enumerate(poses):
        occupancy[i] = layout.grid.is_occupied(to_world(centres, pose)).reshape(grid.shape)
        labels[i, 0] = connected_free(layout, pose, grid, None if agents is None else agents[i])
        labels[i, 1] = grid.splat(to_robot_frame(pose, poses[i:, :2])) > 0
    return labels, occupancy


def run_job(job: CollectJob) -> dict:
    """Drive one episode and write its trajectory; returns its log record."""
    final = Path(job.out) / job.name
    if final.is_dir():
        return {"name": job.name, "outcome": "exists"}
    return _run_expert(job) if job.driver == "expert" else _run_driven(job)


def _run_expert(job: CollectJob) -> dict:
    from sim.episode import build
    from sim.privileged.expert import ExpertPolicy
    from stepnav.navigator import Navigator

    episode = build(job.kind, job.seed, job.randomization, goal_images=False)
    sim = episode.sim
    policy = ExpertPolicy(episode.layout, pose=sim.pose, agents=episode.agents.circles)
    frames: list[tuple[float, np.ndarray, np.ndarray]] = []

    def record(obs, trace):
        if not frames or frames[-1][0] != obs.image_stamp:
            frames.append((obs.image_stamp, obs.image, sim.pose(), episode.agents.circles()))

    base = episode.base
    if job.replica > 0 and job.noise > 0:
        from sim.pipelines.noise import CommandNoise

        base = CommandNoise(base, job.noise, seed=job.seed * 1000 + job.replica)
    config = NavigatorConfig(tracker=tracker_config(episode.layout))
    trace = Navigator(base, policy, config).run(episode.route, on_tick=record)
    episode.close()
    record_ = {"name": job.name, "kind": job.kind, "seed": job.seed, "outcome": trace.outcome,
               "frames": len(frames), "sim_seconds": round(trace.stamps[-1], 3)}
    if trace.outcome != "success":
        return record_
    poses = np.array([p for _, _, p, _ in frames])
    labels, occupancy = field_labels(episode.layout, poses, agents=[a for *_, a in frames])
    _write_trajectory(Path(job.out) / job.name, [im for _, im, _, _ in frames], poses,
                      field_labels=labels, occupancy=occupancy,
                      goal_poses=_goal_poses(episode.layout, len(poses)),
                      scene_seed=np.int64(job.seed))
    record_["spacing_m"] = float(np.linalg.norm(np.diff(poses[:, :2], axis=0), axis=1).mean())
    return record_


_DRIVERS: dict = {}  # per worker process: the learned driver, loaded once


def _run_driven(job: CollectJob) -> dict:
    """The learned ``job.driver`` drives (or, at a ``job.beta`` share of plan slots, the
    expert); the expert plans from every state the driver reaches, and that plan is the label.
    This is DAgger's data: the states a learned policy visits, with the expert's correction.
    Every plan's frame is kept, a drive that collides included (its last frames are the most
    telling): the failures are what the demonstrations lack."""
    from sim.episode import build
    from sim.privileged.expert import ExpertPolicy
    from stepnav import methods
    from stepnav.methods import load_policy
    from stepnav.navigator import Navigator
    from stepnav.plan import PlanSpec

    episode = build(job.kind, job.seed, job.randomization)
    sim = episode.sim
    expert = ExpertPolicy(episode.layout, pose=sim.pose, agents=episode.agents.circles)
    if job.driver not in _DRIVERS:
        _DRIVERS[job.driver] = load_policy(job.driver, checkpoints=job.checkpoints, device="cpu")
    driver = _DRIVERS[job.driver]
    if hasattr(driver, "reseed"):
        driver.reseed(job.seed * 1000 + job.replica)
    rng = np.random.default_rng([job.seed, job.replica])
    spec = PlanSpec()
    goals = [w.image for w in episode.route]
    rows: list[tuple] = []

    class Labelled:
        def plan(self, obs):
            label = expert.plan(obs)
            mine = driver.plan(obs)
            target = next(i for i, im in enumerate(goals) if im is obs.goal_image
                          or np.array_equal(im, obs.goal_image))
            waypoints = resample_arclength(np.asarray(label.waypoints, float), spec.waypoints,
                                           spec.spacing, start=(0.0, 0.0))
            rows.append((obs.context[-1].copy(), np.asarray(sim.pose(), float), waypoints,
                         np.asarray(obs.goal_position, float), float(obs.speed), target,
                         episode.agents.circles()))
            return label if rng.random() < job.beta else mine

    config = NavigatorConfig(plan_weight=job.plan_weight, tracker=tracker_config(episode.layout))
    trace = Navigator(base_for(episode, driver), Labelled(), config).run(episode.route)
    episode.close()
    record_ = {"name": job.name, "kind": job.kind, "seed": job.seed, "outcome": trace.outcome,
               "frames": len(rows), "sim_seconds": round(trace.stamps[-1], 3),
               "driver": job.driver, "beta": job.beta, "plan_weight": job.plan_weight,
               "checkpoint": str(Path(job.checkpoints) / f"{methods.get(job.driver).base}-sim.pt")}
    if len(rows) < 2:
        return record_
    images, poses, waypoints, goal_pos, speed, target, agents = (list(c) for c in zip(*rows))
    poses, waypoints = np.array(poses), np.array(waypoints, np.float32)
    labels, occupancy = field_labels(episode.layout, poses, agents=agents)
    grid = FieldGrid()
    labels[:, 1] = [grid.splat(w) > 0 for w in waypoints]  # the expert's plan, not the drive
    _write_trajectory(Path(job.out) / job.name, images, poses, field_labels=labels,
                      occupancy=occupancy, goal_poses=_goal_poses(episode.layout, len(poses)),
                      scene_seed=np.int64(job.seed), expert_waypoints=waypoints,
                      goal_position=np.array(goal_pos, np.float32),
                      speed=np.array(speed, np.float32), goal_index=np.array(target, np.int16),
                      goal_images=np.stack(goals).astype(np.uint8))
    return record_


def _goal_poses(layout, n: int) -> np.ndarray:
    return np.repeat(np.array(layout.goal.as_tuple(), np.float64)[None], n, axis=0)


def _write_trajectory(final: Path, images, poses: np.ndarray, **sidecar) -> None:
    """One trajectory folder, written beside its place and renamed into it: a killed run leaves
    no half-written trajectory."""
    tmp = final.parent / f".{final.name}.tmp-{os.getpid()}"
    shutil.rmtree(tmp, ignore_errors=True)
    tmp.mkdir(parents=True)
    for i, image in enumerate(images):
        ok, jpg = cv2.imencode(".jpg", cv2.cvtColor(image, cv2.COLOR_RGB2BGR),
                               [cv2.IMWRITE_JPEG_QUALITY, JPEG_QUALITY])
        if not ok:
            raise RuntimeError(f"JPEG encoding of frame {i} of {final.name} failed")
        (tmp / f"{i}.jpg").write_bytes(jpg.tobytes())
    with open(tmp / "traj_data.pkl", "wb") as f:
        pickle.dump({"position": poses[:, :2].astype(np.float64),
                     "yaw": poses[:, 2].astype(np.float64)}, f)
    g = FieldGrid()
    np.savez_compressed(tmp / "sidecar.npz",
                        grid=np.array([g.x_min, g.x_max, g.y_min, g.y_max, g.rows, g.cols], float),
                        label_version=np.int64(LABEL_VERSION), **sidecar)
    os.replace(tmp, final)


def _read_log(out: Path) -> dict[str, dict]:
    return read_jsonl(out / LOG, "name")


def collect(kinds: list[str], split: str, episodes: int, out: Path | str, workers: int = 1,
            randomization: str = "basic", start: int = 0, progress: bool = True,
            replicas: int = 0, noise: float = 0.3, backend: str = "local",
            address: str | None = None, driver: str = "expert", beta: float = 0.0,
            checkpoints: str = "checkpoints", plan_weight: float | None = None) -> dict:
    """Collect ``episodes`` seeds of ``split`` per kind (seeds in order, from ``start``), and
    ``replicas`` more drives of each seed with ``noise`` rad/s of turn-rate noise.
    With a learned ``driver`` (a registered method, loaded from ``checkpoints``), ``replicas``
    drives of each seed by it instead, labelled by the expert, which drives a ``beta`` share of
    the plan slots, its plans averaged with ``plan_weight`` as in closed loop (the navigator's
    ``blend`` and default), so that the states labelled are those an evaluation reaches.
    ``backend``/``address``: where the episodes run (sim.pipelines.jobs.run_logged)."""
    import scenarios
    from scenarios.splits import check_split, seeds

    for kind in kinds:
        scenarios.check_kind(kind)
    check_split(split)
    if split == "test":
        raise ValueError("split must be train or val: test seeds are for evaluation only")
    if isinstance(replicas, bool) or not isinstance(replicas, int) or replicas < 0:
        raise ValueError(f"replicas must be a non-negative integer, got {replicas!r}")
    if replicas and not (np.isfinite(noise) and noise > 0):
        raise ValueError(f"noise must be a positive turn rate in rad/s, got {noise!r}")
    # the expert's plans run as they come; a weight outside (0, 1] is refused, by name
    plan_weight = resolve_plan_weight(plan_weight, exact=driver == "expert")
    if driver == "expert":
        jobs_of = [(r, noise if r else 0.0) for r in range(replicas + 1)]
    else:
        from stepnav import methods

        methods.get(driver)  # an unknown name is refused here, naming the registered ones
        if replicas < 1:
            raise ValueError(f"replicas must be at least 1 with driver {driver!r}, got {replicas}")
        if not (isinstance(beta, (int, float)) and 0.0 <= beta <= 1.0):
            raise ValueError(f"beta must be a share in [0, 1], got {beta!r}")
        jobs_of = [(r, 0.0) for r in range(1, replicas + 1)]
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    _remove_orphaned_tmp(out)
    log = _read_log(out)
    jobs = [CollectJob(kind, seed, str(out), randomization, r, n, driver, float(beta),
                       str(checkpoints), float(plan_weight))
            for kind in kinds for seed in seeds(split, episodes, start) for r, n in jobs_of]
    todo = [j for j in jobs if j.name not in log and not (out / j.name).is_dir()]
    for rec in run_logged(run_job, todo, out / LOG, workers, len(jobs), f"collect {split}",
                          progress, backend, address):
        log[rec["name"]] = rec
    _write_index(out, split, [j.name for j in jobs])
    # The folders are the truth: a worker that outlived a killed run renamed its trajectory
    # into place without a log line.
    present = {j.name for j in jobs if (out / j.name).is_dir()}
    return {"episodes": len(jobs), "trajectories": len(present),
            "failed": {j.name: log[j.name]["outcome"] for j in jobs
                       if j.name in log and j.name not in present}}


def _remove_orphaned_tmp(out: Path) -> None:
    """Remove the half-written trajectory folders (``.NAME.tmp-PID``) of workers that are no
    longer running: a killed worker never renames, nor removes, its own."""
    for tmp in out.glob(".*.tmp-*"):
        pid = tmp.name.rpartition(".tmp-")[2]
        if tmp.is_dir() and pid.isdigit() and not _alive(int(pid)):
            shutil.rmtree(tmp, ignore_errors=True)


def _alive(pid: int) -> bool:
    """Whether process ``pid`` runs: a zombie does not (a worker killed with its parent waits
    as one until whoever inherits it reaps it, which in a container may be never)."""
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # someone else's process
        return True
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except (OSError, IndexError):
        return True  # no /proc to ask: it answered the signal, so it exists
    return state not in ("Z", "X")


def _spacing(folder: Path) -> float | None:
    """Mean metres between consecutive frames of a trajectory folder, from its traj_data.pkl."""
    try:
        with open(folder / "traj_data.pkl", "rb") as f:
            position = np.asarray(pickle.load(f)["position"], float)
    except (OSError, KeyError, pickle.UnpicklingError, EOFError):
        return None
    return float(np.linalg.norm(np.diff(position, axis=0), axis=1).mean()) \
        if len(position) > 1 else None


def _write_index(out: Path, split: str, names: list[str]) -> None:
    """The split file lists every trajectory folder of this split, in seed order; the dataset
    config gives the mean spacing between consecutive frames over all trajectories."""
    present = sorted(n for n in names if (out / n).is_dir())
    split_file = out / "data_splits" / "sim" / SPLIT_DIRS[split] / "traj_names.txt"
    previous = set(split_file.read_text().split()) if split_file.is_file() else set()
    atomic.write_text(split_file, "\n".join(sorted(previous | set(present))) + "\n")
    # from every trajectory folder, logged or not (see collect)
    spacings = [s for s in (_spacing(p) for p in sorted(out.iterdir()) if p.is_dir()
                            and not p.name.startswith(".")) if s is not None]
    info = {"name": "sim", "metric_waypoint_spacing": round(float(np.mean(spacings)), 4)
            if spacings else 0.25, "frame_rate_hz": 4.0}
    atomic.write_text(out / "dataset.json", json.dumps(info, indent=2) + "\n")
