"""Inference-time shortcuts compute the functions they replace."""

import torch
import torch.nn.functional as F

from stepnav.baselines.unet1d import UNet1D, UNet1DConfig
from stepnav.nets.cfm import VelocityNet, integrate
from stepnav.nets.field import FieldDecoder


def perturbed(module, seed=0):
    torch.manual_seed(seed)
    with torch.no_grad():
        for p in module.parameters():  # the zero-initialised output layer would hide errors
            p.add_(0.05 * torch.randn_like(p))
    return module.eval()


def reference_integrate(net, tau, cond, steps):
    dt = 1.0 / steps
    for n in range(steps):
        tau = tau + dt * net(tau, torch.full((tau.shape[0],), n * dt), cond)
    return tau


def test_euler_with_precomputed_film_matches_per_step_calls():
    net = perturbed(VelocityNet(32))
    tau, cond = torch.randn(3, 8, 2), torch.randn(3, 32)
    with torch.inference_mode():
        for steps in (1, 2, 5, 10):
            fast, ref = integrate(net, tau, cond, steps), reference_integrate(net, tau, cond, steps)
            assert torch.allclose(fast, ref, atol=1e-6, rtol=0)
            assert (fast - tau).abs().max() > 1e-2  # the flow moved the plan


def test_field_decoder_pooled_coordinates_are_those_pooled_with_the_heatmap():
    dec = perturbed(FieldDecoder(16, (32, 32)))
    cond, heat = torch.randn(2, 16), torch.rand(2, 32, 32)
    b = cond.shape[0]
    x = F.relu(dec.stem(cond)).view(b, dec.widths[0], dec.h0, dec.w0)
    full = torch.cat([dec.coords.expand(b, -1, -1, -1), heat[:, None]], dim=1)
    for i, conv in enumerate(dec.blocks):  # the decoder as it was, pooling all aux channels
        x = F.interpolate(x, scale_factor=2, mode="nearest")
        k = 2 ** (dec.stages - 1 - i)
        x = F.relu(conv(torch.cat([x, F.avg_pool2d(full, k) if k > 1 else full], dim=1)))
    with torch.inference_mode():
        assert torch.equal(dec(cond, heat), dec.out(x)[:, 0])
    assert not any(k.startswith("coords_") for k in dec.state_dict())  # checkpoints unchanged


def test_nomad_unet_has_the_public_widths_and_keeps_the_shape():
    net = UNet1D(128)
    convs = [m for m in net.modules() if isinstance(m, torch.nn.Conv1d) and m.kernel_size[0] == 5]
    assert sorted({m.out_channels for m in convs}) == [64, 128, 256]
    assert net.time[0].in_features == 256 and net.time[0].out_features == 1024
    assert sum(p.numel() for p in net.parameters()) == 5_037_634
    small = UNet1D(8, UNet1DConfig(down_dims=(8, 16, 16), time_dim=8))
    for k in (8, 5, 1):  # odd lengths too
        assert small(torch.randn(2, k, 2), torch.rand(2), torch.randn(2, 8)).shape == (2, k, 2)
