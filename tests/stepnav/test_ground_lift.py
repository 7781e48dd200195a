"""The field's ground lift: the camera's floor projection on real renders, a lift that reads
each cell at its own pixels, a warm start that changes nothing, and both runtimes alike."""

import dataclasses

import numpy as np
import pytest
import torch

from sim import world as worlds
from sim.base import SimBase, SimConfig
from sim.camera import CameraConfig
from stepnav.nets.ground import GroundLift
from stepnav.planning.depth_field import DepthFieldConfig, back_project, project_ground
from stepnav.planning.field_grid import FieldGrid
from test_runtime import _model, _observations
from stepnav.policy import StepNavPolicy


def test_the_floor_of_a_real_render_projects_back_to_its_own_pixels():
    """Floor pixels of the Jackal's camera (segmentation), back-projected by their rendered
    depth, lie on the ground, and ``project_ground`` puts each back on its pixel: the lift's
    camera is the simulator's, image rows top down."""
    cam = CameraConfig(depth=True, segmentation=True)
    base = SimBase(worlds.from_xml(camera=cam), SimConfig(camera=cam))
    try:
        base.reset((0.0, 0.0, 0.0))
        for _ in range(25):  # settled on its wheels
            base.step()
        obs = base.observe()
        floor = obs.extras["segmentation"] == base.world.model.geom("floor").id
        points = back_project(obs.extras["depth"])[floor]
    finally:
        base.close()
    points = points[np.isfinite(points).all(axis=1)]  # within the depth's range
    assert len(points) > 3000
    assert np.abs(points[:, 2]).max() < 0.005  # on the floor, to the millimetre
    uv, inside = project_ground(points[:, :2], 96, 96)
    rows, cols = np.nonzero(floor)
    keep = np.isfinite(back_project(obs.extras["depth"])[floor]).all(axis=1)
    rows, cols = rows[keep], cols[keep]
    assert inside.mean() > 0.99
    np.testing.assert_allclose((uv[inside, 0] + 1) * 48 - 0.5, cols[inside], atol=0.1)
    np.testing.assert_allclose((uv[inside, 1] + 1) * 48 - 0.5, rows[inside], atol=0.2)
    # behind the camera, or beside it out of the field of view: not seen
    _, seen = project_ground(np.array([[-0.5, 0.0], [0.5, 3.0], [3.0, 0.0]]), 96, 96)
    assert seen.tolist() == [False, False, True]


def test_each_cell_reads_its_own_floor_pixels():
    grid = FieldGrid(rows=32, cols=32)
    torch.manual_seed(0)
    lift = GroundLift(grid, 96, coarse=1).eval()
    frame = torch.rand(1, 3, 96, 96)
    where = lift.where[0].numpy()  # (rows, cols, 2) in grid_sample's units
    px = (where + 1) * 48 - 0.5
    inside = lift.inside[0, 0].numpy() > 0
    cell = (14, 16)  # 2.5 m ahead, on the centre line
    assert inside[cell]
    c, r = px[cell]
    patched = frame.clone()
    rr, cc = int(round(r)), int(round(c))
    patched[..., rr - 1:rr + 2, cc - 1:cc + 2] = 1.0 - patched[..., rr - 1:rr + 2, cc - 1:cc + 2]
    with torch.no_grad():
        change = (lift.lifted(patched) - lift.lifted(frame)).abs().sum(1)[0].numpy()
    assert change[cell] > 0
    far = np.hypot(px[..., 0] - c, px[..., 1] - r) > 12  # beyond the two convolutions' reach
    assert far[inside].sum() > 100 and change[far].max() == 0
    assert change[~inside].max() == 0  # cells the camera does not see read nothing
    with pytest.raises(ValueError, match="divisible by coarse=3"):
        GroundLift(grid, 96, coarse=3)


def test_a_warm_started_lift_begins_with_the_field_it_had_without_it():
    plain = _model(frame_mlp=True)
    lifted = _model(frame_mlp=True, field_lift=True)
    missing = lifted.load_state_dict(plain.state_dict(), strict=False)
    assert missing.unexpected_keys == [] and all(k.startswith("ground.") for k in missing.missing_keys)
    with torch.no_grad():  # the ground head's last layer starts at zero
        lifted.ground.head[-1].weight.zero_()
        lifted.ground.head[-1].bias.zero_()
    obs = _observations()
    a = StepNavPolicy(plain, device="cpu").plan_batch(obs, 2)
    b = StepNavPolicy(lifted, device="cpu").plan_batch(obs, 2)
    for x, y in zip(a, b):
        np.testing.assert_array_equal(x.field, y.field)
        np.testing.assert_array_equal(x.waypoints, y.waypoints)


def test_the_current_frame_moves_the_field_where_the_floor_is_seen():
    """(Both runtimes plan a lifted model alike: tests/stepnav/test_runtime.py.)"""
    model = _model(frame_mlp=True, field_lift=True)  # every weight perturbed, the head's too
    obs = _observations()
    policy = StepNavPolicy(model, device="cpu")
    plans = policy.plan_batch(obs, 2)
    other = [dataclasses.replace(o, context=np.concatenate([o.context[:-1], o.context[:1]]))
             for o in obs]
    fields = np.stack([p.field for p in policy.plan_batch(other, 2)])
    assert model.ground(torch.zeros(1, 3, 32, 32)).shape == (1,) + model.cfg.grid.shape
    changed = np.abs(fields - np.stack([p.field for p in plans])).max(axis=0) > 1e-4
    assert changed.mean() > 0.2


def test_a_frozen_encoders_cached_features_are_refused():
    model = _model(frame_mlp=True, field_lift=True).train()
    batch = {"features": torch.zeros(2, 5, 16)}
    with pytest.raises(ValueError, match="field_lift reads the current frame"):
        model.features(batch)
    with pytest.raises(ValueError, match="field_lift corrects a learned field"):
        _model(field_lift=True, field_kind="regress")


def test_the_lift_camera_is_the_simulated_one():
    """The lift's mounting (DepthFieldConfig) is the simulator's camera and the Jackal's."""
    cam, depth = CameraConfig(), DepthFieldConfig()
    assert (cam.fov_deg, cam.pitch_deg) == (depth.fov_deg, depth.pitch_deg)
    w = worlds.from_xml(camera=cam)
    import mujoco
    mujoco.mj_forward(w.model, w.data)
    body = w.model.cam(worlds.CAMERA).bodyid[0]
    offset = w.model.cam(worlds.CAMERA).pos
    assert offset[0] == pytest.approx(depth.camera_x)
    assert offset[2] + w.data.xpos[body][2] == pytest.approx(depth.camera_z, abs=0.002)
