"""Static similarity volumes (paper 3.4): spherical sweep, correlation profile, multi-view consensus
volume, and their depth pyramids with the radius-r lookup.

Layout: volumes are (B, C, D, h, w) with D sweep spheres (96) over the inner ERP grid (h, w); validity
masks are explicit bool tensors (B, N_cam, D, h, w); a feature sampled at an invalid position is 0.
"""

from __future__ import annotations

from typing import NamedTuple

import torch
import torch.nn.functional as F
from torch import Tensor, nn

from rigsim import ErpGrid, InverseDepthIndex, Rig

from .geometry import FeatureGrid, mask_lookup, sweep_pixels


class SweepVolume(NamedTuple):
    features: Tensor
    """(B, N_cam, C, D, h, w) features of each camera on each sphere; 0 where invalid."""
    valid: Tensor
    """(B, N_cam, D, h, w) bool: inside the camera's FOV and image, and not in its invalid mask."""
    grid: Tensor
    """(N_cam, D, h, w, 2) grid_sample coordinates used (0 where invalid)."""


class SphericalSweep(nn.Module):
    """Samples per-camera feature maps onto D concentric spheres around the rig origin (spec 8.1).

    The sampling grids are computed once from the contract at construction (rigsim projection in
    float64, `sweep_pixels`) and registered as non-persistent buffers (they follow from the rig, so
    checkpoints need not carry them): grid (N, D, h, w, 2) in the feature map's grid_sample coordinates
    and FOV/image validity (N, D, h, w).
    """

    def __init__(self, *, rig: Rig, erp: ErpGrid, index: InverseDepthIndex, stride: int,
                 feature_grid: FeatureGrid) -> None:
        super().__init__()
        pix, valid = sweep_pixels(rig, erp, index, stride)  # (N, D, h, w, 2), (N, D, h, w)
        image_hw = feature_grid.image_hw
        h, w = image_hw
        inside = (pix[..., 0] >= 0) & (pix[..., 0] <= w - 1) & (pix[..., 1] >= 0) & (pix[..., 1] <= h - 1)
        valid = valid & inside
        pix_t = torch.from_numpy(pix).where(torch.from_numpy(valid)[..., None], torch.zeros(()).double())
        grid = feature_grid.pixel_to_grid(pix_t).float()
        grid = torch.where(torch.from_numpy(valid)[..., None], grid, torch.zeros_like(grid))
        self.register_buffer("grid", grid, persistent=False)
        self.register_buffer("fov_valid", torch.from_numpy(valid), persistent=False)
        self.num_spheres = int(grid.shape[1])
        self.erp_hw = erp.shape
        self.feature_grid = feature_grid

    def forward(self, features: Tensor, valid_image: Tensor) -> SweepVolume:
        """features (B, N, C, Hf, Wf), valid_image (B, N, H, W) bool -> SweepVolume."""
        b, n, c = features.shape[:3]
        d, (h, w) = self.num_spheres, self.erp_hw
        pixels = self.feature_grid.grid_to_pixel(self.grid)  # (N, D, h, w, 2); only rounded for the mask read
        valid = self.fov_valid[None] & mask_lookup(valid_image, pixels[None])  # (B, N, D, h, w)
        vols = []
        for k in range(n):
            grid = self.grid[k].reshape(1, d * h, w, 2).expand(b, -1, -1, -1)
            v = F.grid_sample(features[:, k], grid, mode="bilinear", padding_mode="zeros", align_corners=True)
            vols.append(v.view(b, c, d, h, w))  # (B, C, D*h, w) -> (B, C, D, h, w)
        vol = torch.stack(vols, 1)  # (B, N, C, D, h, w)
        del vols
        vol.mul_(valid[:, :, None])  # in place: the sweep is the largest tensor of the network
        return SweepVolume(vol, valid, self.grid)


class CameraBlend(nn.Module):
    """Blend one or two cameras' sweep volumes into one volume with learned per-voxel weights
    (RomniStereo's reference/target mapping): w = sigmoid(MLP([V_a; V_b; g_a; m_a; g_b; m_b])) from the two
    features, their sampling coordinates g and validity m; V = w V_a + (1 - w) V_b where both are valid,
    else the valid one, else 0. With one camera the volume is that camera's."""

    def __init__(self, *, cameras: tuple[int, ...], channels: int, hidden: int) -> None:
        super().__init__()
        self.cameras = tuple(cameras)
        if len(self.cameras) == 2:
            self.mlp = nn.Sequential(nn.Conv3d(2 * channels + 6, hidden, 1), nn.ReLU(inplace=True),
                                     nn.Conv3d(hidden, 1, 1))
        else:
            self.mlp = None

    def forward(self, sweep: SweepVolume) -> tuple[Tensor, Tensor]:
        """-> volume (B, C, D, h, w), valid (B, D, h, w)."""
        if self.mlp is None:
            k = self.cameras[0]
            return sweep.features[:, k], sweep.valid[:, k]
        a, b_ = self.cameras
        va, vb = sweep.features[:, a], sweep.features[:, b_]
        ma, mb = sweep.valid[:, a], sweep.valid[:, b_]
        bs = va.shape[0]

        def coords(k: int, m: Tensor) -> Tensor:  # (B, 3, D, h, w): grid coordinates (0 where invalid) + validity
            g = sweep.grid[k].permute(3, 0, 1, 2)[None].expand(bs, -1, -1, -1, -1)
            return torch.cat([g * m[:, None], m[:, None].to(g.dtype)], 1)

        logit = self.mlp(torch.cat([va, vb, coords(a, ma), coords(b_, mb)], 1))[:, 0]  # (B, D, h, w)
        wa = torch.where(ma & mb, torch.sigmoid(logit), ma.to(logit.dtype))
        wa = wa[:, None]
        return wa * va + (1 - wa) * vb, ma | mb


def correlation_profile(reference: Tensor, target: Tensor, valid: Tensor) -> Tensor:
    """S(h, w, d) = <V_ref, V_tgt> / sqrt(C) (paper eq. 6). (B, C, D, h, w) x2, valid (B, D, h, w) ->
    (B, D, h, w), 0 where either volume is invalid."""
    c = reference.shape[1]
    return (reference * target).sum(1) / c**0.5 * valid


class SpatialAggregator(nn.Module):
    """Several 3x3 convolutions over (h, w), shared by all depth slices, as a residual on S (paper 3.4):
    S + f(S), with f: 1 -> c -> ... -> 1 channels. (B, D, h, w) -> (B, D, h, w)."""

    def __init__(self, *, layers: int = 3, channels: int = 16) -> None:
        super().__init__()
        mods: list[nn.Module] = [nn.Conv2d(1, channels, 3, padding=1), nn.ReLU(inplace=True)]
        for _ in range(layers - 2):
            mods += [nn.Conv2d(channels, channels, 3, padding=1), nn.ReLU(inplace=True)]
        mods.append(nn.Conv2d(channels, 1, 3, padding=1))
        self.net = nn.Sequential(*mods)

    def forward(self, corr: Tensor) -> Tensor:
        b, d, h, w = corr.shape
        x = corr.reshape(b * d, 1, h, w)  # every depth slice is one image
        return corr + self.net(x).view(b, d, h, w)


class CorrelationVolume(nn.Module):
    """Reference/target blending + correlation profile + optional 2-D aggregation -> (B, 1, D, h, w)."""

    def __init__(self, *, reference: CameraBlend, target: CameraBlend, aggregator: SpatialAggregator | None) -> None:
        super().__init__()
        self.reference = reference
        self.target = target
        self.aggregator = aggregator

    def forward(self, sweep: SweepVolume) -> Tensor:
        ref, ref_valid = self.reference(sweep)
        tgt, tgt_valid = self.target(sweep)
        corr = correlation_profile(ref, tgt, ref_valid & tgt_valid)
        if self.aggregator is not None:
            corr = self.aggregator(corr)
        return corr[:, None]


def consensus_signals(sweep: SweepVolume, groups: int, variance: str = "group") -> Tensor:
    """The raw multi-view consensus volume (paper 3.4), for any number of cameras.

    * group-wise correlation: for each of `groups` channel groups, the mean over all pairs of valid
      cameras (i < j) of the channel-mean of V_i * V_j (GwcNet), computed in O(N) as
      (||sum_k V_k||^2 - sum_k ||V_k||^2) / 2 per group;
    * variance: the population variance across the valid cameras, per channel, averaged within each
      group ('group', G channels) or kept per channel ('channel', C channels);
    * the fraction of cameras that see the voxel.
    Voxels seen by fewer than two cameras have zero correlation and variance.
    Returns (B, G + G|C + 1, D, h, w).
    """
    vol, valid = sweep.features, sweep.valid  # (B, N, C, D, h, w), (B, N, D, h, w)
    b, n, c, d, h, w = vol.shape
    count = valid.sum(1).to(vol.dtype)  # (B, D, h, w)
    s1 = vol.sum(1)  # invalid entries are 0 already
    s2 = (vol * vol).sum(1)
    enough = count >= 2
    pairs = (count * (count - 1) / 2).clamp(min=1)
    g = groups
    pair_sum = 0.5 * (s1 * s1 - s2).view(b, g, c // g, d, h, w).sum(2)  # (B, G, D, h, w)
    gwc = pair_sum / (pairs[:, None] * (c // g)) * enough[:, None]
    n_safe = count.clamp(min=1)[:, None]
    var = (s2 / n_safe - (s1 / n_safe) ** 2).clamp(min=0) * enough[:, None]  # (B, C, D, h, w)
    if variance == "group":
        var = var.view(b, g, c // g, d, h, w).mean(2)
    return torch.cat([gwc, var, (count / n)[:, None]], 1)


def _norm3d(kind: str, ch: int) -> nn.Module:
    return {"batch": lambda: nn.BatchNorm3d(ch), "instance": lambda: nn.InstanceNorm3d(ch, affine=True),
            "none": nn.Identity}[kind]()


class _Conv3d(nn.Sequential):
    def __init__(self, cin: int, cout: int, stride: int = 1, norm: str = "batch") -> None:
        super().__init__(nn.Conv3d(cin, cout, 3, stride, 1, bias=norm == "none"), _norm3d(norm, cout),
                         nn.ReLU(inplace=True))


class UNet3D(nn.Module):
    """A 3-level 3-D U-Net over (D, h, w) (paper 3.4; IGEV-style hourglass). (B, C_in, D, h, w) -> (B, 1, D, h, w).

    Down: stride-2 3x3x3 convs; up: trilinear upsampling to the skip's size (any volume size works) +
    3x3x3 conv + skip addition.
    """

    def __init__(self, *, in_channels: int, channels: tuple[int, ...] = (16, 32, 48), norm: str = "batch") -> None:
        super().__init__()
        c0, c1, c2 = channels
        self.stem = nn.Sequential(_Conv3d(in_channels, c0, norm=norm), _Conv3d(c0, c0, norm=norm))
        self.down1 = nn.Sequential(_Conv3d(c0, c1, 2, norm), _Conv3d(c1, c1, norm=norm))
        self.down2 = nn.Sequential(_Conv3d(c1, c2, 2, norm), _Conv3d(c2, c2, norm=norm))
        self.up2 = _Conv3d(c2, c1, norm=norm)
        self.fuse1 = _Conv3d(c1, c1, norm=norm)
        self.up1 = _Conv3d(c1, c0, norm=norm)
        self.fuse0 = _Conv3d(c0, c0, norm=norm)
        self.head = nn.Conv3d(c0, 1, 3, padding=1)

    def forward(self, x: Tensor) -> Tensor:
        if x.device.type == "cpu":
            # oneDNN's 3-D convolution backward is ~20x faster in channels-last-3d layout on CPU (measured:
            # 0.16 s vs 3.9 s for 8 channels over 96x20x80); the values are the same.
            x = x.contiguous(memory_format=torch.channels_last_3d)
        x0 = self.stem(x)
        x1 = self.down1(x0)
        x2 = self.down2(x1)
        y1 = self.fuse1(self.up2(F.interpolate(x2, size=x1.shape[-3:], mode="trilinear", align_corners=False)) + x1)
        y0 = self.fuse0(self.up1(F.interpolate(y1, size=x0.shape[-3:], mode="trilinear", align_corners=False)) + x0)
        return self.head(y0)


class ConsensusVolume(nn.Module):
    """Multi-view consensus volume: group-wise correlation + variance (+ coverage), regularised by a
    3-D U-Net. SweepVolume -> (B, 1, D, h, w)."""

    def __init__(self, *, channels: int, groups: int, variance: str, unet: UNet3D) -> None:
        super().__init__()
        self.groups = groups
        self.variance = variance
        self.unet = unet
        self.in_channels = 2 * groups + 1 if variance == "group" else groups + channels + 1

    def forward(self, sweep: SweepVolume) -> Tensor:
        return self.unet(consensus_signals(sweep, self.groups, self.variance))


# -- depth pyramids (RAFT-Stereo's CorrBlock1D, along the sphere axis) -------------------------------
def build_depth_pyramid(volume: Tensor, levels: int) -> list[Tensor]:
    """(B, 1, D, h, w) -> `levels` tensors (B*h*w, 1, 1, D / 2^l): average pooling by 2 along depth."""
    b, _, d, h, w = volume.shape
    x = volume[:, 0].permute(0, 2, 3, 1).reshape(b * h * w, 1, 1, d)  # one depth profile per ERP pixel
    out = [x]
    for _ in range(levels - 1):
        x = F.avg_pool2d(x, (1, 2), stride=(1, 2))
        out.append(x)
    return out


def lookup_depth_pyramid(pyramid: list[Tensor], inv_index: Tensor, radius: int) -> Tensor:
    """Linear look-up of every level at the current estimate +- radius bins of that level.

    inv_index: (B, 1, h, w) in sweep-bin units (0..D-1). Level l bin j averages bins [2^l j, 2^l (j+1))
    and is centred at 2^l j + (2^l - 1) / 2, so the estimate x reads level-l position
    (x - (2^l - 1) / 2) / 2^l + k, k = -r..r. Positions outside the profile read 0.
    Returns (B, levels * (2r + 1), h, w).
    """
    b, _, h, w = inv_index.shape
    x = inv_index.permute(0, 2, 3, 1).reshape(b * h * w, 1, 1, 1)
    offsets = torch.arange(-radius, radius + 1, device=x.device, dtype=x.dtype).view(1, 1, -1, 1)
    outs = []
    for lvl, prof in enumerate(pyramid):
        n = prof.shape[-1]
        scale = 2.0**lvl
        pos = (x - (scale - 1) / 2) / scale + offsets  # (BHW, 1, 2r+1, 1)
        gx = pos * 2 / max(n - 1, 1) - 1
        grid = torch.cat([gx, torch.zeros_like(gx)], -1)  # (BHW, 1, 2r+1, 2)
        s = F.grid_sample(prof, grid, mode="bilinear", padding_mode="zeros", align_corners=True)
        outs.append(s.view(b, h, w, -1))
    return torch.cat(outs, -1).permute(0, 3, 1, 2).contiguous()
