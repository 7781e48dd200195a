"""``stepnav hil eval``: the episodes of ``stepnav eval``, each driven over MAVLink.

A job is the in-process evaluation's (sim.pipelines.evaluate.Job, with its key). For each, a
simulated vehicle process serves that episode's scene as it runs in process (its dynamics,
command latency, image sensor and walkers), on the wall clock, and this process drives it as
``stepnav hil run`` drives a robot: the bridge over UDP loopback, the camera's frames over the
side channel (as rendered, PNG, or through the MJPEG stream's JPEG with ``camera_jpeg``; and
the depth, for a depth method), the policy planning in a thread beside the 50 Hz loop,
plans that take effect when they would in process (``latency="fixed"``, the default) or when
they are ready (``"measured"``, as on the robot), and the tracker told the scene's command
latency plus the link's, measured at the start. The expert is as privileged as in process: it
plans on the scene's map, from the bridge's odometry, and knows the moving agents from the
vehicle's ``/agents`` stream (a channel of the simulated vehicle only: a real base has none).

The records are the in-process ones (``sim.pipelines.evaluate.run_job``): the metrics from the
odometry the bridge drove on, resampled to the control rate; the collision is the vehicle's
COLLISION, its contacts the vehicle's own. The link's figures are added under ``link``.
``comparison-<folder>.md`` puts each outcome beside the in-process one of the same episode.
"""

from __future__ import annotations

import json
import tempfile
import time
from pathlib import Path

import numpy as np

from hil.camera import PartStream
from sim.pipelines.evaluate import (EPISODES, TASKS, EvalSpec, Job, episode_plans, episode_row,
                                    fixed_latency, jobs_of, learned_policy, read_episodes)
from sim.scene import circles_ahead



def comparison_path(out: Path, against: Path) -> Path:
    """Where the comparison with the ``stepnav eval`` folder ``against`` goes: one file per
    folder compared with, ``comparison-<its name>.md``."""
    return Path(out) / f"comparison-{Path(against).resolve().name}.md"
# What the vehicle of an episode is set to: the GCS failsafe on, as the Rover checklist has it
VEHICLE_PARAMS = ("FS_GCS_ENABLE=1",)


def spec(latency: str = "fixed", **fields) -> EvalSpec:
    """The evaluation of ``fields`` (sim.pipelines.evaluate.EvalSpec's) as it runs over the link.
    ``latency="fixed"``: a plan takes effect when it would in process (the method's fixed
    latency after its view), or when it is ready if that is later; ``"measured"``: when it is
    ready, as on the robot. Either way the policy plans beside the 50 Hz loop."""
    return EvalSpec(latency=latency, **fields)


def vehicle_args(job: Job, depth: bool) -> list[str]:
    # the episode's clock starts when the navigator arms, as it starts at 0 in process
    args = ["--scene", job.kind, "--seed", str(job.seed), "--randomization", TASKS[job.task],
            "--start-on-arm"]
    if job.camera_jpeg is not None:
        args += ["--camera-quality", str(job.camera_jpeg)]
    for p in VEHICLE_PARAMS:
        args += ["--param", p]
    return args + (["--depth"] if depth else [])


def on_control_grid(stamps, positions, period: float) -> np.ndarray:
    """``positions`` (N, 2) stamped by arrival, resampled every ``period`` s: the metrics read
    positions at the control rate, and over a real link the ticks come with jitter."""
    t = np.asarray(stamps, float)
    p = np.asarray(positions, float)
    if len(t) < 2:
        return p
    grid = np.arange(t[0], t[-1] + 1e-9, period)
    return np.column_stack([np.interp(grid, t, p[:, k]) for k in range(2)])


class AgentSource(PartStream):
    """The vehicle's ``/agents`` stream: (M, 7) moving circles and their capture time."""

    what = "agents"

    def decode(self, data: bytes, headers: dict[bytes, bytes]) -> tuple[np.ndarray, float]:
        return np.asarray(json.loads(data), float).reshape(-1, 7), float(headers[b"x-timestamp"])


class StreamedAgents:
    """The vehicle's moving agents as the expert's ``agents(dt)``: the newest snapshot moved on
    by its age and ``dt``, each circle at its agent's velocity."""

    def __init__(self, url: str):
        self.source = AgentSource(url)
        self.source.wait_first()

    def __call__(self, dt: float) -> np.ndarray:
        (moving, captured), _ = self.source.latest()
        return circles_ahead(moving, max(time.time() - captured, 0.0) + dt)

    def close(self) -> None:
        self.source.close()


def run_hil_job(job: Job, logs: Path | None = None) -> dict:
    """One episode of ``job`` over MAVLink against its own simulated vehicle process."""
    from controllers.tracker import TrackerConfig
    from hil.bridge import BridgeConfig, MavlinkBase
    from hil.camera import CameraConfig
    from hil.link import MODE_GUIDED
    from hil.process import SimVehicleProcess
    from sim.camera import CameraConfig as SimCameraConfig
    from sim.episode import build
    from sim.privileged.expert import ExpertPolicy
    from stepnav.navigator import Navigator, NavigatorConfig

    policy = None if job.method == "expert" else learned_policy(job)
    if getattr(policy, "needs_map_field", False):
        raise ValueError(f"methods: {job.method} plans on the simulator's map, which a MAVLink "
                         f"base does not give; evaluate it with stepnav eval")
    depth = bool(getattr(policy, "needs_depth", False))
    # The route and its goal images are the navigator's to bring, rendered here as in process.
    episode = build(job.kind, job.seed, TASKS[job.task], camera=SimCameraConfig(depth=depth))
    layout, route = episode.layout, episode.route
    episode.close()
    logs = Path(logs) if logs is not None else Path(tempfile.gettempdir())
    log = logs / f"vehicle-{job.kind}-{job.seed}.log"
    with SimVehicleProcess(*vehicle_args(job, depth), log=log) as veh:
        # the frames as rendered, as in process, or through the JPEG a real camera stream has
        camera = CameraConfig(veh.lossless if job.camera_jpeg is None else veh.camera,
                              depth=veh.depth)
        with MavlinkBase(BridgeConfig(veh.connect), camera) as base:
            start = base.reset()
            if not np.allclose(start.pose, layout.start.as_tuple(), atol=1e-3):
                raise RuntimeError(f"the vehicle of {job.kind} seed {job.seed} starts at "
                                   f"{np.round(start.pose, 3).tolist()}, not at the scene's start")
            agents = None
            if policy is None:  # privileged as in process: the map, and the agents streamed
                agents = StreamedAgents(veh.agents)
                policy = ExpertPolicy(layout, pose=lambda: base.observe().pose, agents=agents)
            link_latency = base.command_latency()
            latency = layout.params.dynamics.latency_s + link_latency
            config = NavigatorConfig(latency=job.latency, planning="thread",
                                     fixed_latency=fixed_latency(job.method),
                                     max_plans=episode_plans(job.max_plans,
                                                             layout.shortest_path_length),
                                     plan_weight=job.plan_weight,
                                     tracker=TrackerConfig(command_latency=latency))
            base.set_mode(MODE_GUIDED)
            base.arm()
            t0 = time.monotonic()
            try:
                trace = Navigator(base, policy, config).run(route)
            finally:
                base.stop()
                wall = time.monotonic() - t0
                base.advance(0.3)  # the zero lands before the disarm
                base.disarm()
                if agents is not None:
                    agents.close()
            counters = dict(base.counters)
        summary = veh.finish()
    period = config.tracker.control_period
    row, _ = episode_row(job, trace, layout, on_control_grid(trace.stamps, trace.positions, period),
                         1.0 / period, summary["contacts"][:2],
                         float(trace.stamps[-1] - trace.stamps[0]))
    row["link"] = {"via": "mavlink", "command_latency_s": round(latency, 4),
                   "link_latency_s": round(link_latency, 4), "wall_s": round(wall, 3),
                   "loop_hz": round(len(trace.stamps) / wall, 2) if wall > 0 else None,
                   "vehicle_collisions": summary["collisions"],
                   "vehicle_overruns": summary["overruns"],
                   "gcs_failsafes": summary["gcs_failsafes"], "frames": summary["frames_published"],
                   "advance_overruns": counters.get("advance_overruns", 0)}
    return row


def run(spec: EvalSpec, out: Path | str, against: Path | str | None = None,
        progress: bool = True) -> dict:
    """Every episode of ``spec`` not yet in ``out``, one at a time (each is real time and takes
    a vehicle process of its own), then the reports and, with ``against`` (a ``stepnav eval``
    folder), the comparison with it (``comparison_path``)."""
    from sim.pipelines.jobs import run_logged
    from sim.pipelines.report import write_reports

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    jobs = jobs_of(spec)
    done = read_episodes(out)
    todo = [j for j in jobs if j.key not in done]
    for job in {j.method: j for j in todo if j.method != "expert"}.values():
        learned_policy(job)  # a missing checkpoint fails before any vehicle starts
    logs = out / "vehicle-logs"
    logs.mkdir(exist_ok=True)
    for rec in run_logged(_Runner(logs), todo, out / EPISODES, 1, len(jobs), "hil eval", progress):
        done[rec["key"]] = rec
    records = [done[j.key] for j in jobs]
    summary = write_reports(records, spec, out)
    if against is not None:
        from stepnav.atomic import write_text

        write_text(comparison_path(out, against),
                   comparison(records, read_episodes(Path(against)), against))
    return summary


class _Runner:
    """``run_hil_job`` with the vehicle logs' folder (a picklable callable)."""

    def __init__(self, logs: Path):
        self.logs = logs

    def __call__(self, job: Job) -> dict:
        return run_hil_job(job, self.logs)


def _episode(row: dict) -> tuple:
    return tuple(row.get(k) for k in ("method", "steps", "task", "kind", "seed", "plan_weight"))


def _count(rows: list[dict], outcome: str) -> int:
    return sum(r["outcome"] == outcome for r in rows)


def comparison(records: list[dict], in_process: dict[str, dict], source) -> str:
    """Each cell's outcomes over MAVLink beside the in-process ones of the same keys: how many
    agree, goals and collisions each way, and every seed where they differ."""
    cells: dict[tuple, list] = {}
    for r in records:
        cells.setdefault((r["method"], r["steps"], r["task"], r["kind"]), []).append(r)
    lines = [f"# Over MAVLink against in process ({source})\n",
             ("Outcomes of the same episodes (method, task, kind, seed), driven over MAVLink by "
              "`stepnav hil eval` and in process by `stepnav eval`. Goals and collisions are "
              "counts of the episodes both ran.\n"),
             ("| method | task | kind | episodes | same outcome | goals in process | goals over "
              "MAVLink | collisions in process | collisions over MAVLink | differences (seed: in "
              "process -> MAVLink) |"),
             "|---|---|---|---|---|---|---|---|---|---|"]
    # by the episode, not the key: an in-process run with its frames through JPEG
    # (``stepnav eval --camera-jpeg``) keys its rows apart
    by_episode = {_episode(r): r for r in in_process.values()}
    for (method, steps, task, kind), rows in cells.items():
        pairs = [(r, by_episode[_episode(r)]) for r in rows if _episode(r) in by_episode]
        if not pairs:
            lines.append(f"| {method} | {task} | {kind} | 0 | - | - | - | - | - | not in {source} |")
            continue
        same = sum(h["outcome"] == p["outcome"] for h, p in pairs)
        diffs = ", ".join(f"{h['seed']}: {p['outcome']} -> {h['outcome']}"
                          for h, p in pairs if h["outcome"] != p["outcome"]) or "none"
        hil, proc = [h for h, _ in pairs], [p for _, p in pairs]
        lines.append(f"| {method} | {task} | {kind} | {len(pairs)} | {same} of {len(pairs)} | "
                     f"{_count(proc, 'success')} | {_count(hil, 'success')} | "
                     f"{_count(proc, 'collision')} | {_count(hil, 'collision')} | {diffs} |")
    return "\n".join(lines) + "\n"
