"""The samplers' mathematics: cosine schedule, DDIM against DDPM, bridge endpoints, and the
geometric fields of the peaks and depth ablations."""

import numpy as np
import pytest
import torch

from stepnav.baselines.navibridger import NaviBridgerConfig, NaviBridgerModel, bridge_point
from stepnav.planning.depth_field import DepthFieldConfig, back_project, depth_field, obstacle_field
from stepnav.nets.diffusion import Diffusion, DiffusionConfig, cosine_alpha_bar
from stepnav.planning.field_grid import FieldGrid
from stepnav.planning.peaks import find_peaks, peaks_prior
from stepnav.plan import PlanSpec

from tiny_methods import tiny_config


def test_cosine_schedule_runs_from_clean_to_noise():
    ab = cosine_alpha_bar(100)
    assert ab[0] == 1.0 and ab[-1] < 1e-4 and (ab[1:] < ab[:-1]).all()
    assert 0.99 < float(ab[1]) < 1.0
    # the squared cosine: half way, alpha_bar is about cos^2(pi/4) = 0.5
    assert abs(float(ab[50]) - 0.5) < 0.02


def _toy_eps(x, t, cond):  # a smooth fixed "network"
    return 0.3 * torch.tanh(x + cond[:, None, :2]) * (1 + t[:, None, None])


def test_ddim_with_eta_one_and_all_steps_is_ddpm():
    d = Diffusion(DiffusionConfig(train_steps=20, steps=20))
    cond = torch.randn(3, 4, generator=torch.Generator().manual_seed(1))
    xt = torch.randn(3, 8, 2, generator=torch.Generator().manual_seed(2))
    a = d.ddim(_toy_eps, xt, cond, 20, eta=1.0, generator=torch.Generator().manual_seed(3))
    b = d.ddpm(_toy_eps, xt, cond, generator=torch.Generator().manual_seed(3))
    assert torch.allclose(a, b, atol=1e-5)
    # eta 0 is deterministic whatever the generator, and any N <= T works
    c1 = d.ddim(_toy_eps, xt, cond, 5, eta=0.0, generator=torch.Generator().manual_seed(4))
    c2 = d.ddim(_toy_eps, xt, cond, 5, eta=0.0, generator=torch.Generator().manual_seed(5))
    assert torch.equal(c1, c2)
    with pytest.raises(ValueError, match="steps"):
        d.ddim(_toy_eps, xt, cond, 21)


def test_ddim_recovers_data_when_the_noise_prediction_is_exact():
    d = Diffusion(DiffusionConfig(train_steps=50, steps=10))
    x0 = torch.randn(2, 8, 2, generator=torch.Generator().manual_seed(0))
    eps = torch.randn(2, 8, 2, generator=torch.Generator().manual_seed(1))
    ab = float(d.alpha_bar[50])
    xt = ab ** 0.5 * x0 + (1 - ab) ** 0.5 * eps

    def oracle(x, t, cond):  # the noise that x holds relative to x0
        a = d.alpha_bar[(t * 50).round().long()].float()[:, None, None]
        return (x - a.sqrt() * x0) / (1 - a).sqrt()

    for n in (1, 2, 5, 10):
        assert torch.allclose(d.ddim(oracle, xt, None, n), x0, atol=1e-4)


def test_bridge_is_exact_at_both_ends_and_its_sampler_lands_on_the_denoiser():
    x0, x1 = torch.zeros(2, 8, 2), torch.ones(2, 8, 2)
    eps = torch.randn(2, 8, 2)
    assert torch.equal(bridge_point(x0, x1, torch.zeros(2), 0.5, eps), x0)
    assert torch.equal(bridge_point(x0, x1, torch.ones(2), 0.5, eps), x1)
    torch.manual_seed(0)
    model = NaviBridgerModel(tiny_config("navibridger")).eval()
    cond = torch.randn(2, 32)
    with torch.no_grad():
        one = model.bridge(x0, cond, 1)
        expect = x0 + model.denoiser(x0, torch.zeros(2), cond)
    assert torch.allclose(one, expect)


def _analytic_depth(w=64, h=48, wall_x=3.0, cfg=DepthFieldConfig()):
    """Depth of a flat floor with a wall across x = wall_x, for the camera of cfg."""
    rays = back_project(np.ones((h, w)), cfg) - np.array([cfg.camera_x, 0, cfg.camera_z])
    with np.errstate(divide="ignore", invalid="ignore"):
        s_floor = np.where(rays[..., 2] < 0, -cfg.camera_z / rays[..., 2], np.inf)
        s_wall = np.where(rays[..., 0] > 0, (wall_x - cfg.camera_x) / rays[..., 0], np.inf)
    return np.minimum(s_floor, s_wall)


def test_depth_field_is_free_before_a_wall_and_blocked_at_it():
    grid = FieldGrid()
    f = depth_field(_analytic_depth(), grid)
    assert f.shape == grid.shape and f.min() >= 0 and f.max() <= 1
    ahead = lambda x: float(grid.sample(f, np.array([x, 0.0])))
    assert ahead(1.0) == 1.0 and ahead(2.0) == 1.0
    assert ahead(3.0) < 0.3  # at the wall
    assert ahead(-0.8) == pytest.approx(DepthFieldConfig().unknown)  # behind: never seen
    with pytest.raises(ValueError, match="depth"):
        depth_field(np.zeros(5), grid)


def _pole_depth(w=96, h=48, at=(2.5, -0.6), radius=0.3, cfg=DepthFieldConfig()):
    """Depth of a flat floor with a vertical cylinder (a walker) standing at ``at``."""
    origin = np.array([cfg.camera_x, 0, cfg.camera_z])
    rays = back_project(np.ones((h, w)), cfg) - origin
    with np.errstate(divide="ignore", invalid="ignore"):
        s_floor = np.where(rays[..., 2] < 0, -cfg.camera_z / rays[..., 2], np.inf)
        # |origin_xy + s ray_xy - at| = radius, nearest root
        o, r = origin[:2] - np.asarray(at), rays[..., :2]
        a, b, c = (r * r).sum(-1), 2 * (r * o).sum(-1), (o * o).sum() - radius ** 2
        disc = b * b - 4 * a * c
        s_pole = np.where(disc >= 0, (-b - np.sqrt(np.maximum(disc, 0))) / (2 * a), np.inf)
    return np.minimum(s_floor, np.where(s_pole > 0, s_pole, np.inf))


def test_obstacle_field_inflates_what_depth_sees_on_every_side_and_leaves_the_rest_free():
    grid, cfg = FieldGrid(), DepthFieldConfig()
    at = np.array([2.5, -0.6])
    f = obstacle_field(_pole_depth(at=tuple(at)), grid, cfg)
    assert f.shape == grid.shape and f.dtype == np.float32 and 0 <= f.min() and f.max() <= 1
    c = grid.centres()
    d = np.linalg.norm(c - at, axis=-1)
    # the near face is seen, so F is 0 over the near half and within clearance of it...
    near_face = d < 0.3 + cfg.clearance - grid.dx
    assert f[near_face & (c[..., 0] < at[0])].max() == 0.0
    # ... beside it as well as in front of it: a plan passing 0.4 m off its side is pushed
    beside = grid.sample(f, np.array([at[0], at[1] + 0.3 + 0.4]))
    assert 0 < beside < 0.5
    # far from it, the floor, the space out of view and behind the robot are all free
    assert (f[d > 0.3 + cfg.clearance + cfg.margin + 2 * grid.dx] == 1.0).all()
    assert obstacle_field(_pole_depth(at=(30.0, 0.0)), grid).min() == 1.0  # beyond the grid
    with pytest.raises(ValueError, match="depth"):
        obstacle_field(np.zeros((3,)), grid)
    with pytest.raises(ValueError, match="DepthFieldConfig.clearance"):
        DepthFieldConfig(clearance=-0.1)


def test_peaks_prior_passes_through_the_peak_toward_the_goal():
    grid, plan = FieldGrid(), PlanSpec()
    c = grid.centres()
    field = np.exp(-((c - np.array([1.0, 0.8])) ** 2).sum(-1) / 0.1)
    peaks = find_peaks(field, grid)
    assert len(peaks) == 1 and np.linalg.norm(peaks[0] - [1.0, 0.8]) < 0.15
    p = peaks_prior(field, np.array([3.0, 0.0]), grid, plan)
    assert p.shape == (8, 2)
    assert np.linalg.norm(p - peaks[0], axis=1).min() < 0.15  # it visits the peak
    gaps = np.linalg.norm(np.diff(np.concatenate([[[0, 0]], p]), axis=0), axis=1)
    assert np.allclose(gaps[:5], 0.25, atol=0.01) and (gaps <= 0.25 + 1e-5).all()  # arc length
    straight = peaks_prior(np.zeros(grid.shape), None, grid, plan)
    assert np.allclose(straight[:, 1], 0) and np.isclose(straight[-1, 0], 2.0)
