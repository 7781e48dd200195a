"""bench/offline.py: the table runs with untrained models and its collision metric is right."""

import importlib.util
import json
from pathlib import Path

import numpy as np

from stepnav.field_grid import FieldGrid

from fixture_data import write_dataset

_spec = importlib.util.spec_from_file_location(
    "bench_offline", Path(__file__).resolve().parents[2] / "bench" / "offline.py")
offline = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(offline)


def test_collision_fraction_counts_waypoints_in_occupied_cells():
    grid = FieldGrid()
    occ = np.zeros(grid.shape, np.uint8)
    cell = grid.to_cell(np.array([[2.0, 0.0]]))[0]
    occ[cell[0], cell[1]] = 1
    wp = np.array([[2.0, 0.0], [1.0, 0.0], [50.0, 0.0], [0.5, 0.5]])
    assert offline.collision_fraction(wp, occ, grid) == 0.25


def test_offline_table_with_untrained_models(tmp_path, capsys):
    write_dataset(tmp_path, n_traj=3, frames=12, test_names=1)
    assert offline.main(["--data", str(tmp_path), "--methods", "vint,stepnav-depthfield",
                         "--max-samples", "2", "--steps", "1,2", "--repeats", "1"]) == 0
    out = capsys.readouterr().out.strip().splitlines()
    assert out[2].startswith("| method |") and len([l for l in out if l.startswith("| vint")]) == 1
    rows = {r["method"]: r for r in json.loads(out[-1])["rows"]}
    assert rows["vint"]["ade_m"] > 0 and rows["vint"]["checkpoint"] == "untrained"
    assert rows["stepnav-depthfield"]["ade_m"] is None and rows["stepnav-depthfield"]["ms_2"] > 0
