"""Relabelling collected trajectories: the replayed agents give a fresh drive's own labels."""

import json
import pickle

import numpy as np
import pytest

import scenarios
from sim.pipelines.collect import LABEL_VERSION, collect, field_labels
from sim.pipelines.relabel import relabel


def _as_old_data(folder):
    """Rewrite a fresh sidecar as the data collected before: static channel 0, no version."""
    side = dict(np.load(folder / "sidecar.npz"))
    fresh = side.pop("field_labels").copy()
    traj = pickle.loads((folder / "traj_data.pkl").read_bytes())
    poses = np.c_[traj["position"], traj["yaw"]]
    static, _ = field_labels(scenarios.generate("indoor", int(side["scene_seed"])), poses)
    old = fresh.copy()
    old[:, 0] = static[:, 0]
    side.pop("label_version", None)
    np.savez_compressed(folder / "sidecar.npz", field_labels=old, **side)
    return fresh, old, side


@pytest.mark.parametrize("driver", ["expert", "stepnav"])
def test_relabelling_old_data_gives_the_drive_its_own_labels(tmp_path, driver):
    drive = dict(driver=driver, replicas=1, beta=0.3) if driver != "expert" else {}
    collect(["indoor"], "train", 1, tmp_path, start=8, progress=False, **drive)
    folder = next(p for p in tmp_path.iterdir() if (p / "sidecar.npz").is_file())
    fresh, old, rest = _as_old_data(folder)
    agents_matter = (fresh[:, 0] != old[:, 0]).any(axis=(1, 2))
    assert agents_matter.sum() >= 5  # walkers cross this scene's route

    totals = relabel(tmp_path, progress=False)
    assert totals["relabelled"] == 1 and totals["frames"] == len(fresh)
    side = np.load(folder / "sidecar.npz")
    new = side["field_labels"]
    assert int(side["label_version"]) == LABEL_VERSION
    # channel 0 as the drive itself labelled it, to within the replayed waits: at least the
    # 99.95% of cells the docs quote (measured 99.988% to 99.992%: 18 to 30 of about 240,000
    # cells differ, from one run to another)
    assert (new[:, 0] == fresh[:, 0]).mean() >= 0.9995
    assert (new[:, 0] == fresh[:, 0]).all(axis=(1, 2)).mean() > 0.85
    assert ((new[:, 0] != old[:, 0]).any(axis=(1, 2)) == agents_matter).mean() > 0.9
    # everything else is kept as it was
    assert np.array_equal(new[:, 1], old[:, 1])
    assert set(side.files) == set(rest) | {"field_labels", "label_version"}
    for key, value in rest.items():
        assert np.array_equal(side[key], value), key
    # a second run finds it current and writes nothing
    stamp = (folder / "sidecar.npz").stat().st_mtime_ns
    assert relabel(tmp_path, progress=False)["current"] == 1
    assert (folder / "sidecar.npz").stat().st_mtime_ns == stamp


def test_relabel_refuses_a_folder_that_is_no_dataset(tmp_path):
    with pytest.raises(ValueError, match=r"data_dir .* \(dataset.json\)"):
        relabel(tmp_path / "nowhere")
    (tmp_path / "dataset.json").write_text(json.dumps({"name": "sim"}))
    with pytest.raises(ValueError, match="frame_rate_hz, a positive number"):
        relabel(tmp_path)
    (tmp_path / "dataset.json").write_text(json.dumps({"frame_rate_hz": 4.0}))
    assert relabel(tmp_path, progress=False)["trajectories"] == 0
