"""Training samples from datasets in the GNM trajectory format, with or without a sidecar.

Layout (as written by our simulator collector)::

    DATA/
      <traj_name>/0.jpg .. <N-1>.jpg      frames, sampled at a fixed rate (4 Hz)
      <traj_name>/traj_data.pkl           {"position": (N, 2) float m, "yaw": (N,) float rad}
      <traj_name>/sidecar.npz             optional privileged extras (below)
      data_splits/<name>/train/traj_names.txt   one trajectory name a line
      data_splits/<name>/test/traj_names.txt
      dataset.json                        optional {"name": ..., "metric_waypoint_spacing": m}

The public layout (visualnav-transformer's processing and ``data_split.py``) keeps each
dataset's trajectories in a folder of its own, ``ROOT/<name>/<traj_name>/``, beside
``ROOT/data_splits/<name>/``: read as it comes, with ``name`` one dataset or several, mixed as
the public trainer concatenates them.

``metric_waypoint_spacing`` (metres between consecutive frames) turns the goal distance range,
given in metres, into frame offsets; positions themselves are already metric. It is the given
value (one per dataset when several), else ``dataset.json``'s, else the public data config's
(``PUBLIC_SPACING``).

Sidecar (``sidecar.npz``, one per trajectory, all arrays indexed by frame):

* ``field_labels`` (N, 2, H, W) uint8 on the FieldGrid at that frame's pose: channel 0 is 1 on
  cells of the inflated free space, less the moving agents' discs at that frame, connected to
  the robot's cell (``sim.privileged.map_field.connected_free``), channel 1 is 1 on the expert's future
  path; 0 elsewhere.
* ``label_version`` () int64, optional (absent: 1): the definition channel 0 follows
  (``sim.pipelines.collect.LABEL_VERSION``; version 1 is the static map only). ``stepnav relabel``
  brings older data up to date.
* ``grid`` (6,) float64: x_min, x_max, y_min, y_max, rows, cols of that FieldGrid (checked
  against the loader's).
* ``goal_poses`` (N, 3) float64: the episode goal (x, y, yaw) in the world frame.
* ``scene_seed`` () int64: the seed of the generated scene.
* ``occupancy`` (N, H, W) uint8, optional: ground-truth occupancy on the same grid (1 occupied),
  for offline collision metrics.

On-policy trajectories (driven by a learned method while the expert labels every plan, see
sim/collect.py) add, all optional together: ``expert_waypoints`` (N, K, 2) float32, the expert's
plan from each frame's pose (the sample's target instead of the driven future);
``goal_position`` (N, 2) float32 and ``speed`` (N,) float32, exactly what the driver was given;
``goal_index`` (N,) int, the route subgoal each frame was driving to; ``goal_images``
(S, H, W, 3) uint8, the subgoals' images. Each frame is then one sample, with its own subgoal as
the goal, as in closed loop.

Without a sidecar, labels come from the expert's future path up to the sampled goal frame:
channel 1 is the path splatted on the grid, channel 0 the path inflated by ``label_radius``, a
stand-in for the success field that the loader warns of (``path_labels`` counts them) and the
model card names.

Near a trajectory's end its future is shorter than the plan's horizon, and the waypoint labels
collapse onto the last pose. Our trajectories end on the goal, where that is the stop the robot
should make; public ones end anywhere, often in a collision, so for a trajectory without a
sidecar a frame is a sample only while its future covers the horizon (the public trainer's
``len_traj_pred`` bound).

A sample (numpy, collated by torch's default collate) holds ``context`` (T, S, S, 3) uint8,
oldest first; ``goal_image`` (S, S, 3); ``has_image``/``has_position`` (True);
``goal_position`` (2,) m in the robot frame; ``goal_heatmap`` (H, W); ``speed`` m/s;
``waypoints`` (K, 2) m, the expert's future at the plan's arc-length spacing;
``field_label`` (2, H, W) uint8, channel 0 the free space above or, with
``DataConfig.field_target`` "success", the goal's success field; ``clearance`` (H, W),
channel 0 lightly smoothed (the field from which training priors are drawn, and the barrier's
clearance under ``barrier_input`` "field"); ``signed_distance`` (H, W) m, the free space's
signed distance (the barrier's clearance under "distance",
``stepnav.planning.prior.label_distance``); ``prior`` (M, K, 2) m and
``prior_weights`` (M,); ``visible`` (H, W) uint8, the cells the context frames see (all ones
unless ``DataConfig.visibility``); with ``DataConfig.islands``, ``islands`` (H, W) uint8, the
label's blocked islands (``stepnav.planning.islands``). Everything is in metres: normalisation
happens only inside the model (``stepnav.nets.normalisation``).

Bad trajectories (no folder, no or unreadable ``traj_data.pkl``, poses and frames of different
lengths, NaN poses, a missing or corrupt JPEG, a sidecar of the wrong shape) are skipped with a
warning that names them; ``skipped`` lists them with the reason.
"""

from __future__ import annotations

import hashlib
import json
import pickle
import warnings
from dataclasses import dataclass, field as _default
from pathlib import Path

import numpy as np

from stepnav.nets.images import resize_frames
from stepnav.plan import GOAL_RANGE_M, PlanSpec
from stepnav.planning.field_grid import FieldGrid
from stepnav.planning.visibility import visible_cells
from stepnav.planning.geometry import resample_arclength, to_robot_frame
from stepnav.planning.islands import blocked_islands
from stepnav.planning.prior import PriorConfig, PriorExtractor, label_distance, label_field
from stepnav.planning.success_field import FIELD_TARGETS, SuccessField, SuccessFieldConfig

# metres between frames, from visualnav-transformer's data_config.yaml
PUBLIC_SPACING = {"recon": 0.25, "scand": 0.38, "go_stanford": 0.12, "sacson": 0.255}
SIDECAR = "sidecar.npz"
TRAJ_DATA = "traj_data.pkl"
ON_POLICY = ("expert_waypoints", "goal_position", "speed", "goal_index", "goal_images")


def _on_policy(traj: dict) -> bool:
    return traj["sidecar"] is not None and "expert_waypoints" in traj["sidecar"]


@dataclass(frozen=True)
class DataConfig:
    grid: FieldGrid = _default(default_factory=FieldGrid)
    plan: PlanSpec = _default(default_factory=PlanSpec)
    prior: PriorConfig = _default(default_factory=PriorConfig)
    context: int = 4  # frames
    context_spacing: int = 1  # frames between context frames (1 at 4 Hz: 0.25 s)
    image_size: int = 96
    frame_rate: float = 4.0  # Hz, for the speed estimate
    goal_min_m: float = 0.5  # m of expected travel to the sampled goal frame
    goal_max_m: float = GOAL_RANGE_M  # covers the subgoal spacing of evaluation routes (urban: 8 m)
    goal_sigma: float = 0.5  # m, goal heatmap width
    label_radius: float = 0.3  # m, inflation of the path for labels without a sidecar
    seed: int = 0  # the goal-frame draw
    visibility: bool = False  # compute ``visible``, the cells the context frames see
    fov_deg: float = 90.0  # the camera's horizontal field of view, for ``visible``
    islands: bool = False  # compute ``islands``, the label's blocked islands (planning.islands)
    # what ``field_label`` channel 0 holds: "free", the reachable free space (the shipped
    # models'), or "success", the goal-conditioned success field of
    # ``stepnav.planning.success_field`` (the barrier's signed distance stays the free space's)
    field_target: str = "free"
    success: SuccessFieldConfig = _default(default_factory=SuccessFieldConfig)

    def __post_init__(self):
        if self.field_target not in FIELD_TARGETS:
            raise ValueError(f"field_target must be one of {FIELD_TARGETS}, got {self.field_target!r}")


def read_dataset_info(data_dir: Path) -> dict:
    info_path = Path(data_dir) / "dataset.json"
    if info_path.is_file():
        return json.loads(info_path.read_text())
    return {}


def split_names(data_dir: Path, split: str, name: str | None = None) -> tuple[str, list[str]]:
    """The dataset name and the trajectory names of ``split`` from ``data_splits/``."""
    root = Path(data_dir) / "data_splits"
    if not root.is_dir():
        raise FileNotFoundError(f"data {str(data_dir)!r} has no data_splits/ folder")
    if name is None:
        names = sorted(p.name for p in root.iterdir() if p.is_dir())
        if len(names) != 1:
            raise ValueError(f"data_splits/ holds {names}: name the dataset to use (--dataset)")
        name = names[0]
    f = root / name / split / "traj_names.txt"
    if not f.is_file():
        held = sorted(p.name for p in root.iterdir() if p.is_dir())
        raise FileNotFoundError(f"split file {str(f)!r} does not exist (data_splits/ holds "
                                f"{held})")
    return name, [ln.strip() for ln in f.read_text().splitlines() if ln.strip()]


def trajectory_root(data_dir: Path, name: str) -> Path:
    """Where dataset ``name``'s trajectories lie: ``data_dir/name`` in the public layout,
    ``data_dir`` itself in ours."""
    public = Path(data_dir) / name
    return public if public.is_dir() and not (public / TRAJ_DATA).is_file() else Path(data_dir)


def dataset_list(name) -> list[str] | None:
    """``name`` as a list of dataset names: None, one name, "a,b", or a sequence."""
    if name is None:
        return None
    names = [n.strip() for n in name.split(",")] if isinstance(name, str) else list(name)
    if not names or not all(names) or len(set(names)) != len(names):
        raise ValueError(f"dataset must name one dataset or several, each once, got {name!r}")
    return names


def waypoint_spacing(name: str, given, info: dict, several: bool) -> float:
    """Dataset ``name``'s metric_waypoint_spacing (see the module docstring)."""
    if isinstance(given, dict):
        given = given.get(name)
    elif given is not None and several:
        raise ValueError("metric_waypoint_spacing: give one per dataset (NAME=M) when mixing "
                         "several")
    spacing = given or (info.get("metric_waypoint_spacing") if info.get("name") in (None, name)
                        else None) or PUBLIC_SPACING.get(name)
    if spacing is None:
        raise ValueError(f"metric_waypoint_spacing of dataset {name!r} is not given, and "
                         "neither dataset.json nor the public data config has one")
    if not spacing > 0:
        raise ValueError(f"metric_waypoint_spacing must be positive, got {spacing}")
    return float(spacing)


def _last_full_horizon(position: np.ndarray, horizon: float) -> int:
    """The number of leading frames from which the path ahead is at least ``horizon`` long."""
    along = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(position, axis=0), axis=1))])
    return min(len(position) - 1, int(np.searchsorted(along, along[-1] - horizon + 1e-9, side="right")))


class TrajectoryDataset:
    """Map-style dataset over every valid sample of one split."""

    def __init__(self, data_dir: Path | str, split: str = "train", cfg: DataConfig = DataConfig(),
                 name=None, metric_waypoint_spacing: float | dict | None = None,
                 max_samples: int = 0, warn_labels: bool = True):
        """``name``: the dataset, or several ("a,b" or a list) mixed; None: ``dataset.json``'s
        or the only one in ``data_splits/``. ``metric_waypoint_spacing``: m, or {name: m}.
        ``warn_labels``: warn of trajectories without a sidecar here (else the caller says
        it once for its splits, ``path_label_warning``)."""
        self.data_dir = Path(data_dir)
        if not self.data_dir.is_dir():
            raise FileNotFoundError(f"data directory {str(self.data_dir)!r} does not exist")
        self.cfg = cfg
        info = read_dataset_info(self.data_dir)
        wanted = dataset_list(name) or [info.get("name")]
        several = len(wanted) > 1
        self.skipped: list[tuple[str, str]] = []
        self.trajs: list[dict] = []
        self.spacings: dict[str, float] = {}
        digest = hashlib.sha256()
        for want in wanted:
            dataset, names = split_names(self.data_dir, split, want)
            spacing = self.spacings[dataset] = waypoint_spacing(
                dataset, metric_waypoint_spacing, info, several)
            root = trajectory_root(self.data_dir, dataset)
            digest.update(f"{dataset}/{split}/{spacing}".encode())
            for n in names:
                label = f"{dataset}/{n}" if several else n
                traj, reason = self._load(root, n, digest)
                if traj is None:
                    self.skipped.append((label, reason))
                    warnings.warn(f"skipping trajectory {label!r}: {reason}", stacklevel=2)
                else:
                    self.trajs.append(traj | {"spacing": spacing})
        self.name = "+".join(self.spacings)
        # one dataset keeps its float (its fingerprint is as before); several, their table
        self.metric_waypoint_spacing = (next(iter(self.spacings.values())) if not several
                                        else dict(self.spacings))
        self.split = split
        self.path_labels = sum(tr["sidecar"] is None for tr in self.trajs)
        if warn_labels and self.path_labels:
            warnings.warn(path_label_warning(self), stacklevel=2)
        self.fingerprint = digest.hexdigest()[:16]
        self._index = self._build_index(max_samples)
        self._extractor = PriorExtractor(cfg.grid, cfg.plan, cfg.prior)
        self._success = SuccessField(cfg.grid, cfg.success) if cfg.field_target == "success" else None
        self._prior_cache: dict[int, tuple[np.ndarray, np.ndarray]] = {}

    # -- scanning ------------------------------------------------------------------------------
    def _load(self, root: Path, name: str, digest) -> tuple[dict | None, str]:
        import cv2

        folder = root / name
        if not folder.is_dir():
            return None, "no such folder"
        pkl = folder / TRAJ_DATA
        if not pkl.is_file():
            return None, f"missing {TRAJ_DATA}"
        raw = pkl.read_bytes()
        try:
            data = pickle.loads(raw)
            pos = np.asarray(data["position"], dtype=np.float64)
            yaw = np.asarray(data["yaw"], dtype=np.float64).reshape(-1)
        except Exception as exc:  # a pickle can fail in many ways; all mean "unusable"
            return None, f"unreadable {TRAJ_DATA} ({type(exc).__name__}: {exc})"
        if pos.ndim != 2 or pos.shape[1] != 2:
            return None, f"position has shape {pos.shape}, expected (N, 2)"
        if len(yaw) != len(pos):
            return None, f"mismatched lengths: {len(pos)} positions, {len(yaw)} yaws"
        if not (np.isfinite(pos).all() and np.isfinite(yaw).all()):
            return None, "NaN or infinite poses"
        n = len(pos)
        need = 2
        if n < need:
            return None, f"only {n} frames, at least {need} needed"
        frames = []
        sizes = []
        for i in range(n):
            f = folder / f"{i}.jpg"
            if not f.is_file():
                return None, f"mismatched lengths: {n} poses but no frame {i}.jpg"
            buf = np.frombuffer(f.read_bytes(), np.uint8)
            im = cv2.imdecode(buf, cv2.IMREAD_COLOR) if len(buf) else None
            if im is None:
                return None, f"corrupt JPEG {i}.jpg"
            frames.append(resize_frames(cv2.cvtColor(im, cv2.COLOR_BGR2RGB), self.cfg.image_size))
            sizes.append(len(buf))
        extra = sorted(int(p.stem) for p in folder.glob("*.jpg") if p.stem.isdigit())
        if extra and extra[-1] >= n:
            return None, f"mismatched lengths: {n} poses but frames up to {extra[-1]}.jpg"
        side = None
        sc = folder / SIDECAR
        if sc.is_file():
            side, reason = self._load_sidecar(sc, n)
            if side is None:
                return None, reason
            digest.update(sc.read_bytes())
        digest.update(name.encode() + raw + np.asarray(sizes, np.int64).tobytes())
        return {"name": name, "position": pos, "yaw": yaw, "frames": np.stack(frames),
                "sidecar": side}, ""

    def _load_sidecar(self, path: Path, n: int):
        g = self.cfg.grid
        present: list[str] = []  # the on-policy arrays the sidecar holds
        try:
            with np.load(path) as z:
                labels = np.asarray(z["field_labels"])
                grid = np.asarray(z["grid"], dtype=np.float64)
                side = {"field_labels": labels.astype(np.uint8),
                        "goal_poses": np.asarray(z["goal_poses"], np.float64) if "goal_poses" in z else None,
                        "scene_seed": int(z["scene_seed"]) if "scene_seed" in z else None,
                        "occupancy": np.asarray(z["occupancy"], np.uint8) if "occupancy" in z else None}
                present = [k for k in ON_POLICY if k in z]
                side.update({k: np.asarray(z[k]) for k in present})
        except Exception as exc:
            return None, f"unreadable {SIDECAR} ({type(exc).__name__}: {exc})"
        if present:
            reason = self._check_on_policy(side, present, n)
            if reason:
                return None, f"{SIDECAR} {reason}"
        want = (n, 2) + g.shape
        if labels.shape != want:
            return None, f"{SIDECAR} field_labels has shape {labels.shape}, expected {want}"
        mine = np.array([g.x_min, g.x_max, g.y_min, g.y_max, g.rows, g.cols], np.float64)
        if grid.shape != (6,) or not np.allclose(grid, mine):
            return None, f"{SIDECAR} grid {grid.tolist()} differs from the loader's {mine.tolist()}"
        return side, ""

    def _check_on_policy(self, side: dict, present: list[str], n: int) -> str:
        missing = [k for k in ON_POLICY if k not in present]
        if missing:
            return f"has {', '.join(present)} but lacks {', '.join(missing)}"
        k = self.cfg.plan.waypoints
        want = {"expert_waypoints": (n, k, 2), "goal_position": (n, 2), "speed": (n,),
                "goal_index": (n,)}
        for key, shape in want.items():
            if side[key].shape != shape:
                return f"{key} has shape {side[key].shape}, expected {shape}"
        images, index = side["goal_images"], side["goal_index"]
        if images.ndim != 4 or images.shape[-1] != 3 or len(images) == 0:
            return f"goal_images has shape {images.shape}, expected (S, H, W, 3)"
        if index.min() < 0 or index.max() >= len(images):
            return f"goal_index must lie in [0, {len(images)}), got {index.min()}..{index.max()}"
        if not all(np.isfinite(side[key]).all() for key in ("expert_waypoints", "goal_position",
                                                            "speed")):
            return "has NaN or infinite expert_waypoints, goal_position or speed"
        side["goal_images"] = resize_frames(images.astype(np.uint8), self.cfg.image_size)
        return ""

    def _build_index(self, max_samples: int) -> np.ndarray:
        cfg = self.cfg
        rng = np.random.default_rng(cfg.seed)
        rows = []
        for ti, tr in enumerate(self.trajs):
            n = len(tr["position"])
            if _on_policy(tr):  # every frame, towards its own subgoal (goal index -1)
                rows.extend((ti, t, -1) for t in range(n))
                continue
            lo = max(1, int(round(cfg.goal_min_m / tr["spacing"])))
            hi = max(lo, int(round(cfg.goal_max_m / tr["spacing"])))
            # From the first frame on: the context before it repeats the first frame, as the
            # Navigator pads it at the start of an episode. Without a sidecar, only frames whose
            # future covers the plan's horizon (see the module docstring).
            last = n - 1 if tr["sidecar"] is not None else _last_full_horizon(
                tr["position"], cfg.plan.horizon)
            for t in range(0, last):
                g = min(n - 1, t + int(rng.integers(lo, hi + 1)))
                rows.append((ti, t, g))
        idx = np.asarray(rows, dtype=np.int64).reshape(-1, 3)
        if max_samples and len(idx) > max_samples:
            idx = idx[np.sort(rng.choice(len(idx), max_samples, replace=False))]
        return idx

    # -- samples --------------------------------------------------------------------------------
    def __len__(self) -> int:
        return len(self._index)

    def waypoints(self, i: int) -> np.ndarray:
        ti, t, _ = self._index[i]
        tr = self.trajs[ti]
        if _on_policy(tr):
            return tr["sidecar"]["expert_waypoints"][t].astype(np.float32)
        pose = (*tr["position"][t], tr["yaw"][t])
        future = to_robot_frame(pose, tr["position"][t + 1:])
        return resample_arclength(future, self.cfg.plan.waypoints, self.cfg.plan.spacing,
                                  start=(0.0, 0.0)).astype(np.float32)

    def all_waypoints(self) -> np.ndarray:
        return np.stack([self.waypoints(i) for i in range(len(self))]) if len(self) else \
            np.zeros((0, self.cfg.plan.waypoints, 2), np.float32)

    def occupancy(self, i: int) -> np.ndarray | None:
        """(H, W) uint8 ground-truth occupancy on the grid at sample ``i``'s frame (1 occupied),
        from the sidecar; None when the trajectory has none."""
        ti, t, _ = self._index[i]
        side = self.trajs[ti]["sidecar"]
        if side is None or side.get("occupancy") is None:
            return None
        return side["occupancy"][t]

    def label(self, i: int) -> np.ndarray:
        ti, t, g = self._index[i]
        tr, cfg = self.trajs[ti], self.cfg
        if tr["sidecar"] is not None:
            return tr["sidecar"]["field_labels"][t]
        from scipy.ndimage import binary_dilation

        pose = (*tr["position"][t], tr["yaw"][t])
        path = to_robot_frame(pose, tr["position"][t:g + 1])
        path[0] = 0.0
        lab = np.zeros((2,) + cfg.grid.shape, np.uint8)
        lab[1] = cfg.grid.splat(path) > 0
        r = int(np.ceil(cfg.label_radius / min(cfg.grid.dx, cfg.grid.dy)))
        yy, xx = np.mgrid[-r:r + 1, -r:r + 1]
        disk = (yy * cfg.grid.dx) ** 2 + (xx * cfg.grid.dy) ** 2 <= cfg.label_radius ** 2 + 1e-9
        lab[0] = binary_dilation(lab[1] > 0, structure=disk)
        return lab

    def __getitem__(self, i: int) -> dict:
        if not 0 <= i < len(self):
            raise IndexError(i)
        ti, t, g = (int(v) for v in self._index[i])
        tr, cfg = self.trajs[ti], self.cfg
        ctx_idx = np.maximum(t - cfg.context_spacing * np.arange(cfg.context - 1, -1, -1), 0)
        if _on_policy(tr):
            side = tr["sidecar"]
            goal = side["goal_position"][t].astype(np.float32)
            goal_image, speed = side["goal_images"][side["goal_index"][t]], side["speed"][t]
        else:
            pose = (*tr["position"][t], tr["yaw"][t])
            goal = to_robot_frame(pose, tr["position"][g]).astype(np.float32)
            goal_image = tr["frames"][g]
            speed = (np.linalg.norm(tr["position"][t] - tr["position"][t - 1]) * cfg.frame_rate
                     if t > 0 else 0.0)
        lab = self.label(i)
        free = lab[0]
        if self._success is not None:
            lab = np.stack([self.success_label(i, free, goal), lab[1]])
        clearance = label_field(lab[0])
        if i not in self._prior_cache:
            res = self._extractor.extract(clearance, goal)
            self._prior_cache[i] = (res.priors, res.weights)
        prior, weights = self._prior_cache[i]
        images = {"context": tr["frames"][ctx_idx], "goal_image": goal_image}
        if "features" in tr:  # a frozen encoder's (``cache_features``)
            goal_feature = (side["goal_features"][side["goal_index"][t]] if _on_policy(tr)
                            else tr["features"][g])
            images = {"features": np.concatenate([tr["features"][ctx_idx], goal_feature[None]])}
        return {**images, "has_image": True, "has_position": True, "goal_position": goal,
                "goal_heatmap": cfg.grid.heatmap(goal, cfg.goal_sigma),
                "speed": np.float32(speed), "waypoints": self.waypoints(i),
                "field_label": lab, "clearance": clearance,
                "signed_distance": label_distance(free, cfg.grid), "prior": prior,
                "prior_weights": weights, "visible": self.visible(i, ctx_idx),
                **({"islands": self.islands(i, free)} if cfg.islands else {})}

    def success_label(self, i: int, free: np.ndarray, goal: np.ndarray) -> np.ndarray:
        """(H, W) uint8: sample ``i``'s success field towards ``goal`` (robot frame) on the
        free space ``free``; the demonstration is the drive from the frame to its goal frame,
        or on an on-policy trajectory (whose drive may have failed) the expert's plan."""
        ti, t, g = (int(v) for v in self._index[i])
        tr = self.trajs[ti]
        if _on_policy(tr):
            demo = tr["sidecar"]["expert_waypoints"][t]
        else:
            demo = to_robot_frame((*tr["position"][t], tr["yaw"][t]), tr["position"][t + 1:g + 1])
        return self._success.label(free, goal, demo)

    def cache_features(self, encode) -> int:
        """Encode every frame (and every on-policy goal image) once with ``encode``, uint8
        frames (N, S, S, 3) -> (N, D) float32, for training with a frozen encoder: samples
        then carry ``features`` (T+1, D), the context's then the goal's, instead of images.
        Returns the number of frames encoded."""
        count = 0
        for tr in self.trajs:
            tr["features"] = encode(tr["frames"])
            count += len(tr["frames"])
            side = tr["sidecar"]
            if side is not None and "goal_images" in side:
                side["goal_features"] = encode(side["goal_images"])
                count += len(side["goal_images"])
        return count

    def islands(self, i: int, free: np.ndarray) -> np.ndarray:
        """(H, W) uint8: the blocked islands of sample ``i``'s free-space label ``free``
        (``stepnav.planning.islands``); none without an occupancy in the sidecar."""
        occ = self.occupancy(i)
        if occ is None:
            return np.zeros(self.cfg.grid.shape, np.uint8)
        return blocked_islands(free, occ, self.cfg.grid).astype(np.uint8)

    def visible(self, i: int, ctx_idx: np.ndarray) -> np.ndarray:
        """(H, W) uint8: the cells that some context frame's camera sees, on the occupancy at
        the sample's frame (``stepnav.planning.visibility.visible_cells``); all ones without
        ``visibility`` or without an occupancy in the sidecar."""
        cfg = self.cfg
        occ = self.occupancy(i) if cfg.visibility else None
        if occ is None:
            return np.ones(cfg.grid.shape, np.uint8)
        ti, t, _ = self._index[i]
        tr = self.trajs[ti]
        pose = (*tr["position"][t], tr["yaw"][t])
        views = np.c_[to_robot_frame(pose, tr["position"][ctx_idx]),
                      tr["yaw"][ctx_idx] - tr["yaw"][t]]
        return visible_cells(occ > 0, cfg.grid, views, cfg.fov_deg).astype(np.uint8)

    def label_source(self) -> str:
        """What the field labels are, for the model card."""
        n = len(self.trajs)
        what = ("the goal-conditioned success field (stepnav.planning.success_field) on the "
                "sidecars' free space" if self.cfg.field_target == "success"
                else "the sidecars' reachable free space")
        if not self.path_labels:
            return what
        return (f"the path inflated by {self.cfg.label_radius} m (no sidecar) for "
                f"{self.path_labels} of {n} trajectories")

    def report(self) -> str:
        s = (f"{self.name}: {len(self.trajs)} trajectories, {len(self)} samples, "
             f"{len(self.skipped)} skipped")
        if self.skipped:
            s += " (" + "; ".join(f"{n}: {r}" for n, r in self.skipped) + ")"
        return s


def path_label_warning(*datasets: TrajectoryDataset) -> str | None:
    """One sentence for the trajectories of ``datasets`` (splits of one run) that have no
    sidecar, whose field labels fall back to the inflated path; None when every one has it."""
    short = [d for d in datasets if d.path_labels]
    if not short:
        return None
    counts = " and ".join(f"{d.path_labels} of {len(d.trajs)} {d.split}" for d in short)
    return (f"{counts} trajectories of {short[0].name} have no {SIDECAR}: their field labels are "
            f"the path inflated by {short[0].cfg.label_radius} m, not the success field")
