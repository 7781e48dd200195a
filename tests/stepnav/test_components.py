"""Encoders, DIFP, the field's energy and the Reg-CFM pieces, each against its mathematics."""

import dataclasses

import numpy as np
import pytest
import scipy.sparse as sp
import scipy.sparse.linalg as spla
import torch

from stepnav.nets.cfm import CFMConfig, VelocityNet, barrier, integrate, jerk_penalty
from stepnav.nets.difp import DIFP, difp_objective
from stepnav.nets.encoders import CNNEncoder, EncoderConfig, VJEPA2Encoder, load_vjepa2
from stepnav.nets.field import FieldDecoder, derivative_penalties, field_energy, field_loss


def test_cnn_encoder_shapes_and_frame_independence():
    enc = CNNEncoder(EncoderConfig(dim=32, image_size=32)).eval()
    x = torch.rand(2, 5, 3, 32, 32)
    z = enc(x)
    assert z.shape == (2, 5, 32)
    assert torch.allclose(enc(x[:, 2:3])[:, 0], z[:, 2], atol=1e-5)


def test_difp_output_zeroes_the_objective_gradient():
    torch.manual_seed(0)
    d = DIFP(dim=6, context=5).double()
    z = torch.randn(3, 5, 6, dtype=torch.float64)
    refined, zc = d(z)
    for b in range(3):
        zr = refined[b].clone().requires_grad_(True)
        (g,) = torch.autograd.grad(difp_objective(zr, z[b], zc[b]), zr)
        assert g.abs().max() < 1e-5
        # and it is the minimum: any perturbation raises the objective
        base = difp_objective(refined[b], z[b], zc[b])
        assert difp_objective(refined[b] + 1e-2 * torch.randn(5, 6, dtype=torch.float64),
                              z[b], zc[b]) > base
    off = DIFP(dim=6, context=5, enabled=False).double()
    same, zc2 = off(z)
    assert torch.equal(same, z) and zc2.shape == (3, 6)


def _span_residual(on: torch.Tensor, off: torch.Tensor) -> float:
    """Relative residual of the least-squares fit of ``on`` (n, p) by a linear map of ``off``
    (n, q): 0 when a Linear layer fed ``off`` could give what it gives fed ``on``."""
    sol = torch.linalg.lstsq(off, on).solution
    return float((off @ sol - on).norm() / on.norm())


def test_difp_acts_only_before_a_nonlinearity():
    """DIFP fed straight into the fusion's Linear is absorbed by it (the no-DIFP model spans
    the same functions); with the per-frame MLP between them (``StepNavConfig.frame_mlp``), no
    Linear layer after the MLP recovers what DIFP did."""
    from stepnav.nets.model import StepNavConfig, StepNavModel

    torch.manual_seed(0)
    cfg = StepNavConfig(encoder=EncoderConfig(dim=8, image_size=32), frame_mlp=True)
    model = StepNavModel(cfg).double().eval()
    z = 2.0 * torch.randn(600, cfg.context, 8, dtype=torch.float64)
    with torch.no_grad():
        refined, zc = model.difp(z)
        model.difp.enabled = False
        plain, _ = model.difp(z)
        model.difp.enabled = True
        ones = torch.ones(len(z), 1, dtype=torch.float64)
        # the fusion also sees z_c, so the regressors hold it
        linear_on, linear_off = refined.flatten(1), torch.cat([plain.flatten(1), zc, ones], 1)
        mlp_on = model.frame_mlp(refined).flatten(1)
        mlp_off = torch.cat([model.frame_mlp(plain).flatten(1), zc, ones], 1)
    assert _span_residual(linear_on, linear_off) < 1e-9
    assert _span_residual(mlp_on, mlp_off) > 0.05
    assert model.frame_mlp is not None and StepNavModel(StepNavConfig()).frame_mlp is None


def _difference_operators(h, w):
    def d1(n):
        return sp.diags([-np.ones(n - 1), np.ones(n - 1)], [0, 1], shape=(n - 1, n))

    def d2(n):
        return sp.diags([np.ones(n - 2), -2 * np.ones(n - 2), np.ones(n - 2)], [0, 1, 2],
                        shape=(n - 2, n))

    ih, iw = sp.identity(h), sp.identity(w)
    dx, dy = sp.kron(d1(h), iw), sp.kron(ih, d1(w))
    dxx, dyy, dxy = sp.kron(d2(h), iw), sp.kron(ih, d2(w)), sp.kron(d1(h), d1(w))
    return sp.vstack([dx, dy]), sp.vstack([dxx, dyy, np.sqrt(2) * dxy])


def test_field_energy_minimum_solves_the_euler_lagrange_system():
    h, w, mu, nu = 12, 10, 0.5, 0.2
    rng = np.random.default_rng(0)
    y = (rng.random((h, w)) > 0.5).astype(np.float64)
    D, H = _difference_operators(h, w)
    A = sp.identity(h * w) + mu * (D.T @ D) + nu * (H.T @ H)
    direct = spla.spsolve(A.tocsc(), y.ravel()).reshape(h, w)
    # the penalties are exactly the quadratic forms of these operators
    f = torch.tensor(rng.random((1, h, w)))
    g, hs = derivative_penalties(f)
    fv = f[0].numpy().ravel()
    assert np.isclose(g.item(), fv @ (D.T @ D) @ fv) and np.isclose(hs.item(), fv @ (H.T @ H) @ fv)
    # minimising the discrete energy reaches the direct solve
    x = torch.zeros(1, h, w, dtype=torch.float64, requires_grad=True)
    opt = torch.optim.LBFGS([x], max_iter=500, tolerance_grad=1e-12, tolerance_change=1e-14,
                            line_search_fn="strong_wolfe")
    yt = torch.tensor(y)[None]

    def closure():
        opt.zero_grad()
        e = field_energy(x, yt, mu, nu).sum()
        e.backward()
        return e

    opt.step(closure)
    assert np.abs(x.detach()[0].numpy() - direct).max() < 1e-6


def test_field_loss_and_decoder_shapes():
    dec = FieldDecoder(16, (64, 64))
    logits = dec(torch.randn(2, 16), torch.zeros(2, 64, 64))
    assert logits.shape == (2, 64, 64)
    label = torch.zeros(2, 64, 64)
    flat = field_loss(torch.zeros(2, 64, 64), label, 0.01, 0.001)
    assert np.isclose(flat.item(), np.log(2))  # BCE at p = 0.5, no derivative penalty
    rough = torch.zeros(2, 64, 64)
    rough[:, ::2] = 4.0
    smooth = torch.full((2, 64, 64), 2.0)  # roughly the same mean probability, no derivatives
    assert field_loss(rough, label, 1.0, 1.0) > field_loss(rough, label, 0.0, 0.0)
    assert field_loss(smooth, label, 1.0, 1.0) == field_loss(smooth, label, 0.0, 0.0)


def test_the_field_decoders_widths_are_configured_and_checked():
    """``field_widths``: the seed grid's channels, then each stage's; the default is the
    shipped models' decoder, so their checkpoints (which name no widths) load as before."""
    from stepnav.nets.model import StepNavConfig, StepNavModel
    from stepnav.nets.normalisation import Normalisation

    norm = Normalisation(scale=(1.0, 1.0))
    base = StepNavModel(StepNavConfig(), norm)
    wide = StepNavModel(StepNavConfig(field_widths=(128, 64, 32, 16)), norm)
    assert [b.out_channels for b in base.field.blocks] == [32, 16, 8]
    assert [b.out_channels for b in wide.field.blocks] == [64, 32, 16]
    assert wide.field.stem.out_features == 128 * 8 * 8 and wide.field.out.in_channels == 16
    two = FieldDecoder(16, (64, 64), (32, 16, 8, 8, 8))  # a 4 x 4 seed, four stages
    assert two(torch.randn(1, 16), torch.zeros(1, 64, 64)).shape == (1, 64, 64)
    for bad in ((64,), (64, 0, 8), (64, 32.5, 8)):
        with pytest.raises(ValueError, match="field_widths must be 2 or more positive"):
            StepNavConfig(field_widths=bad)
    with pytest.raises(ValueError, match="must be divisible by 128"):  # seven stages
        FieldDecoder(16, (64, 64), (8,) * 8)


def test_jerk_barrier_and_euler_integration():
    line = torch.linspace(0.25, 2.0, 8)[None, :, None] * torch.tensor([1.0, 0.0])
    assert jerk_penalty(line).item() < 1e-10  # constant velocity: no jerk
    quad = torch.stack([torch.arange(1, 9.0) ** 2 * 0.01, torch.zeros(8)], -1)[None]
    assert jerk_penalty(quad).item() < 1e-10  # constant acceleration: no jerk either
    cubic = torch.stack([torch.arange(1, 9.0) ** 3 * 0.01, torch.zeros(8)], -1)[None]
    assert np.isclose(jerk_penalty(cubic).item(), 6 * (0.06 ** 2))  # 6 triples, jerk 6*0.01
    d = torch.tensor([0.0, 0.1, 0.14, 0.15, 0.5, 1.0], requires_grad=True)
    phi = barrier(d, eps=0.1, floor=0.05)
    assert torch.isfinite(phi).all()
    assert np.isclose(phi[3].item(), -np.log(0.05)) and np.isclose(phi[5].item(), -np.log(0.9))
    (g,) = torch.autograd.grad(phi.sum(), d)
    assert (g < 0).all()  # more clearance always lowers the barrier, also below the floor
    assert np.all(np.diff(phi.detach().numpy()) < 0)
    # a constant velocity field moves tau0 by exactly v in any number of steps
    net = VelocityNet(4, CFMConfig(width=8))
    torch.nn.init.constant_(net.out.bias, 0.3)
    tau0 = torch.zeros(2, 8, 2)
    for n in (1, 3, 10):
        assert torch.allclose(integrate(net, tau0, torch.zeros(2, 4), n), tau0 + 0.3, atol=1e-6)
    with pytest.raises(ValueError, match="steps"):
        integrate(net, tau0, torch.zeros(2, 4), 0)


def test_vjepa2_adapter_refuses_a_missing_directory(tmp_path):
    with pytest.raises(FileNotFoundError, match="vjepa2_path"):
        load_vjepa2(tmp_path / "nowhere")
    with pytest.raises(FileNotFoundError, match="vjepa2_path"):
        load_vjepa2("")


def _tiny_vjepa2(path):
    import transformers

    conf = transformers.VJEPA2Config(
        crop_size=32, patch_size=8, frames_per_clip=2, tubelet_size=2, hidden_size=32,
        num_hidden_layers=1, num_attention_heads=2, mlp_ratio=2.0, pred_hidden_size=16,
        pred_num_hidden_layers=1, pred_num_attention_heads=2, pred_num_mask_tokens=2)
    torch.manual_seed(0)
    transformers.VJEPA2Model(conf).save_pretrained(path)
    return EncoderConfig(kind="vjepa2", dim=8, image_size=32, vjepa2_path=str(path))


def test_vjepa2_adapter_sees_clips_and_keeps_the_token_grid(tmp_path):
    enc = VJEPA2Encoder(_tiny_vjepa2(tmp_path / "vjepa2")).double()
    assert not any(p.requires_grad for p in enc.backbone.parameters())
    assert all(p.requires_grad for p in enc.proj.parameters())
    # a 4 x 4 patch grid pooled to 2 x 2, flattened: 4 cells of 32 channels
    assert enc.proj.in_features == 4 * 32 and enc.clip == 2
    frames = torch.rand(2, 4, 3, 32, 32, dtype=torch.float64)
    z = enc(frames, sequence=3)  # three context frames, then a goal image
    assert z.shape == (2, 4, 8) and torch.isfinite(z).all()
    moved = frames.clone()
    moved[:, 1] = torch.rand(2, 3, 32, 32, dtype=torch.float64)
    z2 = enc(moved, sequence=3)
    # frame 1 changes its own feature and frame 2's (its clip holds frame 1), not 0's or the goal's
    assert torch.equal(z2[:, 0], z[:, 0]) and torch.equal(z2[:, 3], z[:, 3])
    assert (z2[:, 1] - z[:, 1]).abs().max() > 1e-6 and (z2[:, 2] - z[:, 2]).abs().max() > 1e-6
    # standing alone (no sequence), every frame is a static clip: frame 2 no longer sees frame 1
    alone = enc(frames, sequence=None)
    assert torch.allclose(enc(moved, sequence=None)[:, 2], alone[:, 2])
    assert torch.allclose(alone[:, 0], z[:, 0])  # the first frame's clip repeats it either way
    enc.train()
    assert not enc.backbone.training


def test_stepnav_on_a_tiny_vjepa2_trains_and_plans_as_it_trained(tmp_path):
    """One loss step through the clip adapter, and the inference frame cache gives the
    features the training pass gives (windows of clip frames, the first repeated)."""
    from stepnav.frame_cache import FrameEncoder
    from stepnav.nets.model import StepNavConfig, StepNavModel
    from stepnav.plan import PolicyObservation

    model = StepNavModel(StepNavConfig(encoder=_tiny_vjepa2(tmp_path / "vjepa2"), context=3))
    rng = np.random.default_rng(0)
    context = rng.integers(0, 255, (3, 32, 32, 3), dtype=np.uint8)
    goal = rng.integers(0, 255, (32, 32, 3), dtype=np.uint8)
    batch = {"context": torch.from_numpy(context)[None], "goal_image": torch.from_numpy(goal)[None]}
    model.eval()
    with torch.no_grad():
        trained = model.features(batch)
        cache = FrameEncoder(model.encoder, 32, torch.device("cpu"))
        ob = PolicyObservation(context, goal_image=goal, goal_position=np.array([2.0, 0.0]))
        served = cache.features([ob])
        assert torch.allclose(served, trained, atol=1e-5)
        cache.features([ob])
        assert cache.hits == 4 and cache.misses == 4
    model.train()
    full = {**batch, "has_image": torch.ones(1, dtype=torch.bool),
            "has_position": torch.ones(1, dtype=torch.bool), "goal_position": torch.tensor([[2.0, 0.0]]),
            "goal_heatmap": torch.rand(1, 64, 64), "speed": torch.zeros(1),
            "waypoints": torch.rand(1, 8, 2), "field_label": torch.ones(1, 2, 64, 64, dtype=torch.uint8),
            "prior": torch.rand(1, 5, 8, 2), "prior_weights": torch.full((1, 5), 0.2),
            "clearance": torch.ones(1, 64, 64), "signed_distance": torch.ones(1, 64, 64)}
    loss = model.loss(full, torch.Generator().manual_seed(0))["loss"]
    loss.backward()
    assert torch.isfinite(loss) and model.encoder.proj.weight.grad.abs().sum() > 0
    assert all(p.grad is None for p in model.encoder.backbone.parameters())


def test_the_distance_barrier_pushes_plans_everywhere_the_field_barrier_is_flat():
    """The safety term's gradient on the waypoints, for a wall at y = 0.5 m ahead: read off the
    box-filtered label ("field") it vanishes in free space and deep in the wall; read off the
    signed distance ("distance") it pushes away from the wall at every point."""
    from stepnav.planning.field_grid import FieldGrid
    from stepnav.planning.prior import label_distance, label_field

    grid = FieldGrid()
    free = grid.centres()[..., 1] < 0.5
    maps = {"field": torch.from_numpy(label_field(free)),
            "distance": torch.from_numpy(label_distance(free, grid))}
    cfg = CFMConfig()
    points = torch.tensor([[[1.0, -1.5], [1.0, 0.0], [1.0, 1.2]]], requires_grad=True)
    grads = {}
    for kind, layer in maps.items():
        eps, floor = ((cfg.barrier_eps, cfg.barrier_floor) if kind == "field"
                      else (cfg.distance_eps, cfg.distance_floor))
        d = grid.sample_torch(layer[None], points)
        (g,) = torch.autograd.grad(barrier(d, eps, floor).sum(), points)
        grads[kind] = g[0, :, 1]  # along y, towards the wall
    assert torch.allclose(grads["field"][[0, 2]], torch.zeros(2))  # free space, deep inside
    assert (grads["distance"] > 0).all()  # lower y, away from the wall, lowers it everywhere
    with pytest.raises(ValueError, match="barrier_input"):
        CFMConfig(barrier_input="mask")


def test_augmentation_draws_once_per_sample_and_never_runs_at_inference():
    from stepnav.nets.images import AugmentConfig, augment

    frames = torch.rand(3, 5, 3, 16, 16, generator=torch.Generator().manual_seed(0))
    assert augment(frames, AugmentConfig()) is frames  # off by default
    cfg = AugmentConfig(brightness=0.3, contrast=0.3, saturation=0.3)
    a = augment(frames, cfg, torch.Generator().manual_seed(1))
    b = augment(frames, cfg, torch.Generator().manual_seed(1))
    assert torch.equal(a, b) and a.min() >= 0 and a.max() <= 1 and not torch.equal(a, frames)
    # one brightness for all of a sample's frames: a dark scene stays one scene
    flat = torch.full((2, 4, 3, 8, 8), 0.5)
    out = augment(flat, AugmentConfig(brightness=0.4), torch.Generator().manual_seed(2))
    assert torch.allclose(out, out[:, :1].expand_as(out)) and not torch.allclose(out[0], out[1])
    # a shift moves the picture by whole pixels, the same for every frame of a sample
    ramp = torch.arange(8.0).view(1, 1, 1, 1, 8).expand(1, 2, 3, 8, 8) / 8
    moved = augment(ramp, AugmentConfig(shift=2), torch.Generator().manual_seed(3))
    step = (moved - ramp)[0, :, :, 4, 4]
    assert torch.allclose(step, step[0, 0].expand_as(step))
    assert float(step[0, 0] * 8) in (-2.0, -1.0, 0.0, 1.0, 2.0)
    with pytest.raises(ValueError, match="shift"):
        AugmentConfig(shift=-1)
    with pytest.raises(ValueError, match="brightness"):
        AugmentConfig(brightness=1.5)

    from stepnav.nets.encoders import EncoderConfig
    from stepnav.nets.model import StepNavConfig, StepNavModel

    model = StepNavModel(StepNavConfig(encoder=EncoderConfig(dim=16, image_size=16,
                                                             channels=(8, 8, 8, 8)),
                                       augment=AugmentConfig(brightness=0.5, noise=0.1)))
    batch = {"context": torch.randint(0, 255, (2, 4, 16, 16, 3), dtype=torch.uint8),
             "goal_image": torch.randint(0, 255, (2, 16, 16, 3), dtype=torch.uint8)}
    model.eval()
    assert torch.equal(model.features(batch, torch.Generator().manual_seed(4)),
                       model.features(batch, torch.Generator().manual_seed(5)))
    model.train()
    assert not torch.equal(model.features(batch, torch.Generator().manual_seed(4)),
                           model.features(batch, torch.Generator().manual_seed(5)))


def test_augmentation_is_its_definition_applied_step_by_step():
    """Brightness, then contrast about the frame's mean, then saturation about the grey level,
    then noise and the shift, each on the last one's output, for the same draws: the fused
    affine map gives the same frames but for rounding."""
    import torch.nn.functional as F

    from stepnav.nets.images import AugmentConfig, augment

    def step_by_step(frames, cfg, generator):
        b = frames.shape[0]

        def factor(spread):
            return (1 + spread * (torch.rand(b, generator=generator) * 2 - 1)).view(b, 1, 1, 1, 1)

        out = frames * factor(cfg.brightness)
        mean = out.mean(dim=(2, 3, 4), keepdim=True)
        out = mean + (out - mean) * factor(cfg.contrast)
        grey = out.mean(dim=2, keepdim=True)
        out = grey + (out - grey) * factor(cfg.saturation)
        out = out + cfg.noise * torch.randn(out.shape, generator=generator)
        s, (h, w) = cfg.shift, out.shape[-2:]
        padded = F.pad(out.flatten(0, 1), (s,) * 4, mode="replicate").view(
            *out.shape[:3], h + 2 * s, w + 2 * s)
        dy = torch.randint(0, 2 * s + 1, (b,), generator=generator)
        dx = torch.randint(0, 2 * s + 1, (b,), generator=generator)
        out = torch.stack([padded[i, ..., dy[i]:dy[i] + h, dx[i]:dx[i] + w] for i in range(b)])
        return out.clamp(0.0, 1.0)

    cfg = AugmentConfig(brightness=0.2, contrast=0.3, saturation=0.4, noise=0.02, shift=3)
    frames = torch.rand(6, 5, 3, 24, 24, generator=torch.Generator().manual_seed(0))
    want = step_by_step(frames, cfg, torch.Generator().manual_seed(1))
    got = augment(frames, cfg, torch.Generator().manual_seed(1))
    assert got.shape == frames.shape and float((got - want).abs().max()) < 1e-6
    assert float((got - frames).abs().mean()) > 0.01


@pytest.mark.parametrize("method", ["vint", "nomad", "navibridger", "flownav"])
def test_baselines_train_on_frames_augmented_as_stepnavs_are(method):
    """The comparison trains every method on the same augmented frames: a baseline's training
    batch carries StepNav's augmentation of the same frames for the same draws, and its
    conditioning at inference ignores the draws."""
    from stepnav import methods
    from stepnav.nets.encoders import EncoderConfig
    from stepnav.nets.images import AugmentConfig, batch_frames
    from stepnav.nets.normalisation import Normalisation

    aug = AugmentConfig(brightness=0.3, saturation=0.2, noise=0.05, shift=2)
    spec = methods.get(method)
    cfg = dataclasses.replace(spec.default_config(), augment=aug,
                              encoder=EncoderConfig(dim=16, image_size=16, channels=(8, 8, 8, 8)))
    model = spec.build_model(cfg, Normalisation())
    g = torch.Generator().manual_seed(0)
    batch = {"context": torch.randint(0, 255, (2, 4, 16, 16, 3), dtype=torch.uint8, generator=g),
             "goal_image": torch.randint(0, 255, (2, 16, 16, 3), dtype=torch.uint8, generator=g),
             "waypoints": torch.zeros(2, cfg.plan.waypoints, 2),
             "goal_position": torch.zeros(2, 2), "has_position": torch.ones(2, dtype=torch.bool),
             "has_image": torch.ones(2, dtype=torch.bool), "speed": torch.zeros(2)}
    model.train()
    model.cfg = dataclasses.replace(cfg, goal_dropout=0.0)  # the draws for the frames alone
    seen, _ = model.training_batch(batch, torch.Generator().manual_seed(7))
    expected = batch_frames(batch, aug, torch.Generator().manual_seed(7))
    assert torch.equal(torch.cat([seen["context"], seen["goal_image"][:, None]], 1), expected)
    assert not torch.equal(expected, batch_frames(batch))
    model.eval()
    clean, _ = model.training_batch(batch, torch.Generator().manual_seed(7))
    assert clean["context"] is batch["context"]  # never at inference


def test_the_field_loss_can_weigh_unseen_cells_down():
    logits = torch.full((1, 8, 8), -2.0)
    label = torch.zeros(1, 8, 8)
    other = label.clone()
    other[0, 4:] = 1.0  # the labels differ only in the unseen half
    seen = torch.ones(1, 8, 8)
    seen[0, 4:] = 0.0
    ignore = seen + 0.0 * (1 - seen)
    assert torch.isclose(field_loss(logits, label, 0.0, 0.0, ignore),
                         field_loss(logits, other, 0.0, 0.0, ignore))
    assert not torch.isclose(field_loss(logits, label, 0.0, 0.0),
                             field_loss(logits, other, 0.0, 0.0))
    from stepnav.nets.model import StepNavConfig

    with pytest.raises(ValueError, match="field_unseen_weight"):
        StepNavConfig(field_unseen_weight=1.5)
