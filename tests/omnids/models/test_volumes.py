"""The restructured similarity-volume pieces (issue 24) compute what the plain formulations compute, values
and gradients: the batched-matmul blend MLP, the fused camera sums, the consensus statistics, the oneDNN
3-D convolution."""

from __future__ import annotations

import pytest
import torch
from torch import nn

from omnids.models.seam import ErpConv3d, _use_onednn
from omnids.models.volumes import SweepVolume, camera_sums, consensus_signals, pointwise_conv3d, pointwise_mlp


def _gen(seed: int = 0) -> torch.Generator:
    return torch.Generator().manual_seed(seed)


@pytest.mark.parametrize("bias", [True, False])
def test_pointwise_conv3d_is_the_1x1x1_convolution(bias):
    torch.manual_seed(0)
    conv = nn.Conv3d(5, 3, 1, bias=bias).double()
    x = torch.randn(2, 5, 4, 3, 6, generator=_gen(), dtype=torch.float64, requires_grad=True)
    out, ref = pointwise_conv3d(conv, x), conv(x)
    assert out.shape == (2, 3, 4, 3, 6)
    torch.testing.assert_close(out, ref, rtol=1e-12, atol=1e-12)
    w = torch.randn(out.shape, generator=_gen(1), dtype=torch.float64)
    got = torch.autograd.grad((out * w).sum(), [x, *conv.parameters()])
    expected = torch.autograd.grad((ref * w).sum(), [x, *conv.parameters()])
    for a, b in zip(got, expected):
        torch.testing.assert_close(a, b, rtol=1e-12, atol=1e-12)


def test_pointwise_mlp_runs_every_layer():
    torch.manual_seed(0)
    mlp = nn.Sequential(nn.Conv3d(4, 8, 1), nn.ReLU(inplace=True), nn.Conv3d(8, 2, 1)).double()
    x = torch.randn(1, 4, 3, 2, 5, generator=_gen(), dtype=torch.float64)
    torch.testing.assert_close(pointwise_mlp(mlp, x), mlp(x), rtol=1e-12, atol=1e-12)


@pytest.mark.parametrize("n", [1, 2, 4])
def test_camera_sums_values_and_fused_backward(n):
    vols = [torch.randn(2, 3, 2, 2, 3, generator=_gen(k), dtype=torch.float64, requires_grad=True) for k in range(n)]
    s1, s2 = camera_sums(vols)
    torch.testing.assert_close(s1, sum(vols))
    torch.testing.assert_close(s2, sum(v * v for v in vols))
    assert torch.autograd.gradcheck(lambda *v: camera_sums(v), vols)
    (g,) = torch.autograd.grad(camera_sums(vols)[1].sum(), vols[0])  # only s2 used: ds1 is None
    torch.testing.assert_close(g, 2 * vols[0])
    (g,) = torch.autograd.grad(camera_sums(vols)[0].sum(), vols[-1])  # only s1 used: ds2 is None
    torch.testing.assert_close(g, torch.ones_like(vols[-1]))


def _consensus_before(stacked, valid, groups, variance):
    """consensus_signals as it was written before the fused sums (one stacked tensor, plain autograd)."""
    b, n, c, d, h, w = stacked.shape
    count = valid.sum(1).to(stacked.dtype)
    s1, s2 = stacked.sum(1), (stacked * stacked).sum(1)
    enough = count >= 2
    pairs = (count * (count - 1) / 2).clamp(min=1)
    pair_sum = 0.5 * (s1 * s1 - s2).view(b, groups, c // groups, d, h, w).sum(2)
    gwc = pair_sum / (pairs[:, None] * (c // groups)) * enough[:, None]
    n_safe = count.clamp(min=1)[:, None]
    var = (s2 / n_safe - (s1 / n_safe) ** 2).clamp(min=0) * enough[:, None]
    if variance == "group":
        var = var.view(b, groups, c // groups, d, h, w).mean(2)
    return torch.cat([gwc, var, (count / n)[:, None]], 1)


@pytest.mark.parametrize("variance", ["group", "channel"])
def test_consensus_signals_values_and_gradients_as_before(variance):
    b, n, c, d, h, w = 2, 4, 8, 3, 2, 5
    valid = torch.rand(b, n, d, h, w, generator=_gen(1)) > 0.3
    stacked = torch.randn(b, n, c, d, h, w, generator=_gen(2), dtype=torch.float64) * valid[:, :, None]
    stacked.requires_grad_(True)
    sweep = SweepVolume.from_stacked(stacked, valid, torch.zeros(n, d, h, w, 2))
    assert len(sweep.volumes) == n and sweep.volumes[0].shape == (b, c, d, h, w)
    got = consensus_signals(sweep, 4, variance)
    ref = _consensus_before(stacked, valid, 4, variance)
    assert got.shape == ref.shape == (b, 4 + (4 if variance == "group" else c) + 1, d, h, w)
    torch.testing.assert_close(got, ref, rtol=1e-10, atol=1e-12)
    wt = torch.randn(got.shape, generator=_gen(3), dtype=torch.float64)
    (g_got,) = torch.autograd.grad((got * wt).sum(), stacked)
    (g_ref,) = torch.autograd.grad((ref * wt).sum(), stacked)
    torch.testing.assert_close(g_got, g_ref, rtol=1e-10, atol=1e-12)


@pytest.mark.parametrize("seam", ["circular", "zeros"])
def test_onednn_3d_convolution_equals_the_standard_one(seam):
    """ErpConv3d on CPU float32 runs oneDNN; a batch-1 volume this small is one PyTorch's own dispatch sends to
    its slow path. Same values and gradients to float rounding."""
    torch.manual_seed(0)
    conv = ErpConv3d(4, 3, 3, 1, 1, seam=seam)
    x = torch.randn(1, 4, 6, 5, 8, generator=_gen(), requires_grad=True)
    assert _use_onednn(x, conv.weight)
    out = conv(x)
    padded = torch.cat([x[..., -1:], x, x[..., :1]], -1) if seam == "circular" else x
    ref = nn.functional.conv3d(padded, conv.weight, conv.bias, 1, conv.padding)
    assert out.shape == ref.shape == (1, 3, 6, 5, 8)
    torch.testing.assert_close(out, ref, rtol=1e-5, atol=1e-5)
    wt = torch.randn(out.shape, generator=_gen(1))
    for a, b in zip(
        torch.autograd.grad((out * wt).sum(), [x, conv.weight, conv.bias]),
        torch.autograd.grad((ref * wt).sum(), [x, conv.weight, conv.bias]),
    ):
        torch.testing.assert_close(a, b, rtol=1e-4, atol=1e-4)
