"""Closed-loop evaluation: any registered method, in procedural scenes, with the paper's metrics.

A cell is (method, steps, task, kind); each holds the same seeds for every method (the test
split's; the val split's to tune a setting), so the comparison is paired. Episode i of a cell
belongs to seed group i mod ``groups``; a metric is reported as the mean +- std of its
per-group means. Every finished episode is one line of
``episodes.jsonl``; a rerun skips those, and since an episode depends on its seed alone, the
results do not depend on the number of workers or on interruptions. They do depend on the
machine (sim/pipelines/provenance.py): every row records its own, and a resumed folder warns of rows
from another.
"""

from __future__ import annotations

import warnings
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from sim.pipelines.jobs import read_jsonl, run_logged
from sim.pipelines.metrics import EpisodeRecord, evaluate
from sim.pipelines.provenance import machine
from stepnav.arguments import PUBLISHED  # in EvalSpec.steps: each method at its paper's count
from stepnav.navigator import plan_weight

# task -> randomisation (scenarios/randomize.py): the paper's two, each other shift alone,
# and all at once
TASKS = {name: name for name in ("basic", "adaptation", "dynamics", "crowd", "stress")}
KINDS = ("indoor", "urban")
EPISODES = "episodes.jsonl"
# Plan latency in sim time under ``latency="fixed"``: the medians of bench/policy.py on the
# 2-core CPU, rounded up, so that a slow method pays for its slowness deterministically.
FIXED_LATENCY_S = {"expert": 0.0}
# The paper's limit of planning steps per episode, and the multiple of a route's shortest drive
# at cruise speed that a longer route gets instead (plan_budget).
PAPER_PLANS = 500
ROUTE_TIME_FACTOR = 3.0
DEFAULT_LATENCY_S = 0.05


def fixed_latency(method: str) -> float:
    """Seconds from a ``method``'s view to its plan taking effect under ``latency="fixed"``: the
    one home of that figure, in process and over MAVLink (``hil eval``) alike."""
    return FIXED_LATENCY_S.get(method, DEFAULT_LATENCY_S)


@dataclass(frozen=True)
class EvalSpec:
    methods: tuple[str, ...] = ("stepnav", "flownav")
    tasks: tuple[str, ...] = ("basic", "adaptation")
    kinds: tuple[str, ...] = KINDS
    episodes: int = 3  # per cell
    groups: int = 3  # disjoint seed groups
    steps: tuple[int, ...] = (5,)
    latency: str = "fixed"
    checkpoints: str = "checkpoints"
    device: str = "cpu"
    first_seed: int = 0
    max_plans: int | None = None  # planning steps per episode; None: plan_budget of the route
    plan_weight: float | None = None  # learned methods' NavigatorConfig.plan_weight (None: its default)
    split: str = "test"  # "val" to tune a setting without looking at the test seeds
    threads: int = 1  # torch intra-op threads of a learned policy, wherever its episode runs
    # the camera frames through JPEG at this quality, as over hil eval's camera side channel
    # (None: the rendered frames as they are)
    camera_jpeg: int | None = None
    runtime: str = "torch"  # where a learned StepNav's networks run (stepnav.runtime)

    def __post_init__(self) -> None:
        import scenarios

        if not self.methods:
            raise ValueError("methods must name at least one method")
        for task in self.tasks:
            if task not in TASKS:
                raise ValueError(f"tasks must be among {sorted(TASKS)}, got {task!r}")
        for kind in self.kinds:
            scenarios.check_kind(kind)
        for name in ("episodes", "groups", "max_plans", "threads"):
            value = getattr(self, name)
            if name == "max_plans" and value is None:
                continue
            if isinstance(value, bool) or not isinstance(value, int) or value < 1:
                raise ValueError(f"{name} must be a positive integer, got {value!r}")
        if any(s != PUBLISHED and (isinstance(s, bool) or not isinstance(s, int) or s < 1)
               for s in self.steps):
            raise ValueError(f"steps must be positive integers or {PUBLISHED!r}, got "
                             f"{self.steps!r}")
        if self.latency not in ("fixed", "measured"):
            raise ValueError(f"latency must be fixed or measured, got {self.latency!r}")
        if self.split not in ("val", "test"):
            raise ValueError(f"split must be val or test (train seeds are for training), got "
                             f"{self.split!r}")
        plan_weight(self.plan_weight)
        if self.camera_jpeg is not None and (isinstance(self.camera_jpeg, bool) or not isinstance(
                self.camera_jpeg, int) or not 1 <= self.camera_jpeg <= 100):
            raise ValueError(f"camera_jpeg must be a JPEG quality in [1, 100], got {self.camera_jpeg!r}")
        from stepnav.methods import check_runtime

        check_runtime(self.runtime, self.methods)


@dataclass(frozen=True)
class Job:
    method: str
    steps: int
    task: str
    kind: str
    seed: int
    group: int
    latency: str = "fixed"
    checkpoints: str = "checkpoints"
    device: str = "cpu"
    max_plans: int | None = None
    plan_weight: float = 1.0
    rerun: str | None = None
    threads: int = 1
    camera_jpeg: int | None = None
    runtime: str = "torch"

    @property
    def key(self) -> str:
        # plans executed as they come, on one thread, from the rendered frames, keep the key
        # they had before these settings existed
        weight = "" if self.plan_weight == 1 else f"|w{self.plan_weight:g}"
        threads = "" if self.threads == 1 else f"|t{self.threads}"
        jpeg = "" if self.camera_jpeg is None else f"|jpeg{self.camera_jpeg}"
        runtime = "" if self.runtime == "torch" or self.method == "expert" else f"|{self.runtime}"
        return (f"{self.method}|{self.steps}|{self.task}|{self.kind}|{self.seed}{weight}{threads}"
                f"{jpeg}{runtime}")


def steps_of(method: str, steps) -> list[int]:
    """The step counts ``method`` runs at: ``steps``, with ``PUBLISHED`` its paper's count
    (``stepnav.methods.published_steps``); a method without one (the expert, a regression)
    takes the first number given, or 5. Each count once, in order."""
    from stepnav import methods

    numbers = [s for s in steps if s != PUBLISHED]
    own = None if method == "expert" else methods.published_steps(method)
    out = [(own if own is not None else (numbers[0] if numbers else 5)) if s == PUBLISHED
           else s for s in steps]
    return list(dict.fromkeys(out))


def jobs_of(spec: EvalSpec) -> list[Job]:
    from scenarios.splits import seeds

    chosen = seeds(spec.split, spec.episodes, spec.first_seed)
    return [Job(m, s, task, kind, seed, i % spec.groups, spec.latency, spec.checkpoints,
                spec.device, spec.max_plans, plan_weight(spec.plan_weight, exact_plans(m)),
                threads=spec.threads, camera_jpeg=spec.camera_jpeg, runtime=spec.runtime)
            for m in spec.methods for s in steps_of(m, spec.steps) for task in spec.tasks
            for kind in spec.kinds for i, seed in enumerate(chosen)]


def exact_plans(method: str) -> bool:
    """Whether ``method`` plans exactly (the expert, on the map), so that the navigator runs its
    plans as they come (``stepnav.navigator.plan_weight``)."""
    if method != "expert":
        return False
    from sim.privileged.expert import ExpertPolicy

    return ExpertPolicy.exact_plans


# per worker process: a policy is loaded once per (method, steps, checkpoint folder, device)
_POLICIES: dict = {}


def learned_policy(job: Job):
    from stepnav.methods import load_policy

    import torch

    # One setting decides the threads, in process, in a pool worker and in a Ray task alike:
    # a plan's floating-point sums, and so the episode, depend on how they are split (set
    # first: an onnxruntime session takes its thread count when it is made).
    torch.set_num_threads(job.threads)
    key = (job.method, job.steps, job.checkpoints, job.device, job.runtime)
    if key not in _POLICIES:
        options = {} if job.runtime == "torch" else {"runtime": job.runtime}
        _POLICIES[key] = load_policy(job.method, checkpoints=job.checkpoints, steps=job.steps,
                                     device=job.device, **options)
    policy = _POLICIES[key]
    if hasattr(policy, "reseed"):
        policy.reseed(job.seed)  # the same episode plans the same, whatever ran before it
    return policy


def run_job(job: Job) -> dict:
    from sim.camera import CameraConfig
    from sim.episode import build
    from sim.privileged.expert import ExpertPolicy
    from sim.privileged.map_field import base_for
    from sim.randomize import tracker_config
    from stepnav.navigator import Navigator, NavigatorConfig

    policy = None if job.method == "expert" else learned_policy(job)
    # a method on a depth field gets the depth image too, rendered with the same camera
    camera = CameraConfig(depth=bool(getattr(policy, "needs_depth", False)))
    episode = build(job.kind, job.seed, TASKS[job.task], camera=camera)
    if job.camera_jpeg is not None:
        through_jpeg(episode.base, job.camera_jpeg)
    if policy is None:
        policy = ExpertPolicy(episode.layout, pose=episode.sim.pose, agents=episode.agents.circles)
    cfg = NavigatorConfig(latency=job.latency,
                          max_plans=episode_plans(job.max_plans, episode.layout.shortest_path_length),
                          tracker=tracker_config(episode.layout),
                          fixed_latency=fixed_latency(job.method),
                          plan_weight=job.plan_weight)
    recorder = None
    if job.rerun:
        from sim.pipelines.record import EpisodeRecorder

        recorder = EpisodeRecorder(job.rerun, episode)
    trace = Navigator(base_for(episode, policy), policy, cfg).run(
        episode.route, on_tick=recorder.tick if recorder else None)
    row, metrics = episode_row(job, trace, episode.layout, trace.positions,
                               1.0 / cfg.tracker.control_period, episode.sim.contacts[:2],
                               trace.stamps[-1])
    if recorder:
        recorder.close(metrics)
    episode.close()
    return row


def plan_budget(shortest_m: float) -> int:
    """The planning steps an episode gets: the paper's 500 (125 s at 4 Hz), or, on a route whose
    shortest drive at cruise speed takes more than a third of that, three times that drive.

    Routes here reach 90 m, and 125 s is less than the expert needs for one of 50 m or more
    through a crowd that it waits for (it timed out at 99% of such a route): a fixed budget
    would make the length of a route, not the policy, decide the outcome."""
    from stepnav.navigator import NavigatorConfig

    cfg = NavigatorConfig()
    drive = ROUTE_TIME_FACTOR * float(shortest_m) / cfg.tracker.speed.cruise_speed
    return max(PAPER_PLANS, int(np.ceil(cfg.plan_hz * drive)))


def episode_plans(max_plans: int | None, shortest_m: float) -> int:
    """``max_plans`` when one is set (a short check), else the route's ``plan_budget``."""
    return plan_budget(shortest_m) if max_plans is None else max_plans


def through_jpeg(base, quality: int) -> None:
    """``base``'s frames (a PerturbedBase's, after its sensor model) encoded as JPEG at
    ``quality`` and decoded, as the simulated vehicle's MJPEG camera delivers them."""
    import cv2

    def codec(rgb):
        ok, jpeg = cv2.imencode(".jpg", cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR),
                                [cv2.IMWRITE_JPEG_QUALITY, quality])
        return cv2.cvtColor(cv2.imdecode(jpeg, cv2.IMREAD_COLOR), cv2.COLOR_BGR2RGB)

    base.then(codec)


def episode_row(job: Job, trace, layout, positions, sample_hz: float, contacts,
                seconds: float) -> tuple[dict, dict]:
    """A finished episode's line of ``episodes.jsonl`` and its metrics, from its trace and the
    base positions sampled at ``sample_hz`` (in process and over MAVLink alike)."""
    record = EpisodeRecord(positions, sample_hz, np.array(layout.goal.as_tuple()[:2]),
                           layout.shortest_path_length, collided=trace.outcome == "collision",
                           reached=trace.outcome == "success")
    metrics = evaluate(record)
    row = {"key": job.key, **{k: v for k, v in asdict(job).items()
                              if k in ("method", "steps", "task", "kind", "seed", "group",
                                       "plan_weight")},
           "threads": None if exact_plans(job.method) else job.threads,
           "outcome": trace.outcome, **metrics, "path_length": record.path_length,
           "shortest_path_length": layout.shortest_path_length,
           "sim_seconds": seconds, "plans": len(trace.compute_ms),
           "plan_ms_median": float(np.median(trace.compute_ms)) if trace.compute_ms else None,
           "rejected_plans": len(trace.rejected), "contacts": contacts, "machine": machine()}
    return row, metrics


def read_episodes(out: Path) -> dict[str, dict]:
    return read_jsonl(Path(out) / EPISODES, "key")


def _warn_of_foreign_rows(records: list[dict], out: Path) -> None:
    here = machine()
    foreign = sum(r.get("machine") != here for r in records)
    if foreign:
        warnings.warn(f"{out}: {foreign} of the {len(records)} finished episodes ran on another "
                      f"machine or library set than this one ({here}); an episode repeats "
                      f"exactly only on the same one, so delete those rows of {EPISODES} to "
                      f"rerun them here", stacklevel=3)


def run(spec: EvalSpec, out: Path | str, workers: int = 1, progress: bool = True,
        rerun: str | None = None, backend: str = "local", address: str | None = None) -> dict:
    """Every episode of ``spec`` not yet in ``out``, then the reports; ``backend`` and
    ``address`` say where the episodes run (sim.pipelines.jobs.run_logged)."""
    from sim.pipelines.report import write_reports

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    jobs = jobs_of(spec)
    done = read_episodes(out)
    todo = [j for j in jobs if j.key not in done]
    _warn_of_foreign_rows([done[j.key] for j in jobs if j.key in done], out)
    if rerun and todo:  # the first episode still to run is the one recorded
        todo[0] = Job(**{**asdict(todo[0]), "rerun": str(rerun)})
    for rec in run_logged(run_job, todo, out / EPISODES, workers, len(jobs), "evaluate",
                          progress, backend, address):
        done[rec["key"]] = rec
    records = [done[j.key] for j in jobs]
    return write_reports(records, spec, out)
