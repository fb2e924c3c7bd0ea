"""Static similarity volumes (paper 3.4): spherical sweep, correlation profile, multi-view consensus
volume, and their depth pyramids with the radius-r lookup.

Layout: volumes are (B, C, D, h, w) with D sweep spheres (96) over the inner ERP grid (h, w); validity
masks are explicit bool tensors (B, N_cam, D, h, w); a feature sampled at an invalid position is 0.

Speed (docs/perf/model.md, "Training step"): the per-camera volumes are separate tensors (views of one
sweep output, `unbind`), never slices `stacked[:, k]` of a 6-D tensor, whose backward zero-fills the whole
(B, N, C, D, h, w) gradient once per slice; the blend MLP's 1x1x1 convolutions run as one batched matrix
product (`pointwise_conv3d`); the consensus statistics have a fused backward (`camera_sums`).
"""

from __future__ import annotations

import warnings
from typing import NamedTuple

import torch
import torch.nn.functional as F
from torch import Tensor, nn

from rigsim import ErpGrid, InverseDepthIndex, Rig

from .geometry import FeatureGrid, mask_lookup, masked_softmax, sweep_pixels
from .seam import ErpConv2d, ErpConv3d, erp_interpolate


class SweepVolume(NamedTuple):
    volumes: tuple[Tensor, ...]
    """N_cam tensors (B, C, D, h, w): the features of each camera on each sphere; 0 where invalid."""
    valid: Tensor
    """(B, N_cam, D, h, w) bool: inside the camera's FOV and image, and not in its invalid mask."""
    grid: Tensor
    """(N_cam, D, h, w, 2) grid_sample coordinates used (0 where invalid)."""

    @classmethod
    def from_stacked(cls, features: Tensor, valid: Tensor, grid: Tensor) -> SweepVolume:
        """From stacked features (B, N_cam, C, D, h, w) (tests, tools)."""
        return cls(tuple(features.unbind(1)), valid, grid)

    @property
    def features(self) -> Tensor:
        """The volumes stacked as (B, N_cam, C, D, h, w): a new tensor, for inspection (the network reads
        `volumes`)."""
        return torch.stack(self.volumes, 1)


class FeatureSweep(nn.Module):
    """Samples per-camera feature maps onto D concentric spheres around the rig origin (spec 8.1).

    (The classical photometric sweep baseline is `omnids.sweep.SphericalSweep`.) The sampling grids are
    computed once from the contract at construction (rigsim projection in float64, `sweep_pixels`) and
    registered as non-persistent buffers (they follow from the rig, so checkpoints need not carry them):
    grid (N, D, h, w, 2) in the feature map's grid_sample coordinates and FOV/image validity (N, D, h, w).
    Any number of cameras N >= 1.
    """

    def __init__(
        self, *, rig: Rig, erp: ErpGrid, index: InverseDepthIndex, stride: int, feature_grid: FeatureGrid
    ) -> None:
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
        self._adjoints: dict[tuple, tuple[Tensor, ...]] = {}

    def adjoints(self, feature_hw: tuple[int, int], device: torch.device) -> tuple[Tensor, ...]:
        """Per camera, the transpose of the sweep's sampling matrix, (Hf * Wf, D * h * w) sparse CSR: entry
        (feature cell, voxel) = the bilinear weight grid_sample gives that cell at that voxel (align_corners
        True, zero padding), over the voxels inside the camera's FOV (elsewhere the volume is masked to 0,
        so their gradient is 0). Built on first use per feature size and device, kept (not in checkpoints)."""
        key = (tuple(feature_hw), str(device))
        if key not in self._adjoints:
            self._adjoints[key] = tuple(
                bilinear_adjoint(g, fv, feature_hw).to(device) for g, fv in zip(self.grid, self.fov_valid)
            )
        return self._adjoints[key]

    @torch.compiler.disable
    def _sample_with_adjoint(self, per_camera: Tensor, grid: Tensor) -> Tensor:
        """`_SweepSample` of per_camera (N, M, Hf, Wf) on grid (N, P1, P2, 2). Eager under torch.compile, which
        traces no sparse tensors (the adjoints): one graph break there instead of a failed trace."""
        return _SweepSample.apply(per_camera, grid, self.adjoints(tuple(per_camera.shape[-2:]), per_camera.device))

    def forward(self, features: Tensor, valid_image: Tensor) -> SweepVolume:
        """features (B, N, C, Hf, Wf), valid_image (B, N, H, W) bool -> SweepVolume."""
        b, n, c, hf, wf = features.shape
        d, (h, w) = self.num_spheres, self.erp_hw
        pixels = self.feature_grid.grid_to_pixel(self.grid)  # (N, D, h, w, 2); only rounded for the mask read
        valid = self.fov_valid[None] & mask_lookup(valid_image, pixels[None])  # (B, N, D, h, w)
        # One grid_sample for every camera and batch element: camera k's grid reads its B * C channels
        # (the same bilinear weights for all of them); (N, B*C, D*h, w).
        per_camera = features.transpose(0, 1).reshape(n, b * c, hf, wf)
        grid = self.grid.view(n, d * h, w, 2)
        if per_camera.requires_grad and per_camera.device.type == "cpu" and not torch.compiler.is_exporting():
            # the same values; the features' gradient by the sparse adjoint (5-6x faster than grid_sample's
            # scatter-based backward on CPU, docs/perf/model.md)
            vol = self._sample_with_adjoint(per_camera, grid)
        else:
            vol = F.grid_sample(per_camera, grid, mode="bilinear", padding_mode="zeros", align_corners=True)
        vol = vol.view(n, b, c, d, h, w)
        vol.mul_(valid.transpose(0, 1)[:, :, None])  # in place: the sweep is the largest tensor of the network
        # unbind, not vol[k]: the backward of N slices would zero-fill N full-size gradients
        return SweepVolume(vol.unbind(0), valid, self.grid)


def bilinear_adjoint(grid: Tensor, valid: Tensor, feature_hw: tuple[int, int]) -> Tensor:
    """The transpose of the linear map grid_sample(bilinear, zero padding, align_corners=True) applies with
    `grid` (..., 2) (gx, gy) to a (Hf, Wf) map, restricted to the positions where `valid` (...) is True:
    a sparse CSR (Hf * Wf, P) matrix, P = the number of grid positions. The weights follow grid_sample's
    own float32 arithmetic (source index ((g + 1) / 2) * (size - 1), floor, fractional parts)."""
    hf, wf = feature_hw
    g = grid.reshape(-1, 2).float()
    keep = valid.reshape(-1)
    ix = (g[:, 0] + 1) / 2 * (wf - 1)
    iy = (g[:, 1] + 1) / 2 * (hf - 1)
    x0, y0 = ix.floor(), iy.floor()
    fx, fy = ix - x0, iy - y0
    position = torch.arange(g.shape[0])
    rows, cols, weights = [], [], []
    for dx, dy in ((0, 0), (1, 0), (0, 1), (1, 1)):
        x, y = x0 + dx, y0 + dy
        weight = (fx if dx else 1 - fx) * (fy if dy else 1 - fy)
        inside = keep & (x >= 0) & (x <= wf - 1) & (y >= 0) & (y <= hf - 1)
        rows.append((y[inside] * wf + x[inside]).long())
        cols.append(position[inside])
        weights.append(weight[inside])
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)  # "sparse CSR support is in beta"
        coo = torch.sparse_coo_tensor(
            torch.stack([torch.cat(rows), torch.cat(cols)]), torch.cat(weights), (hf * wf, g.shape[0])
        )
        return coo.coalesce().to_sparse_csr()


class _SweepSample(torch.autograd.Function):
    """grid_sample of every camera's features (N, M, Hf, Wf) on its grid (N, P1, P2, 2) -> (N, M, P1, P2), with
    the features' gradient computed as adjoint_k @ dV_k (sparse CSR x dense) instead of grid_sample's
    scatter. No gradient for the grid (a fixed buffer)."""

    @staticmethod
    def forward(ctx, features: Tensor, grid: Tensor, adjoints: tuple[Tensor, ...]) -> Tensor:
        ctx.adjoints, ctx.feature_shape = adjoints, features.shape
        return F.grid_sample(features, grid, mode="bilinear", padding_mode="zeros", align_corners=True)

    @staticmethod
    @torch.autograd.function.once_differentiable
    def backward(ctx, grad: Tensor) -> tuple[Tensor, None, None]:
        n, m, hf, wf = ctx.feature_shape
        grad = grad.reshape(n, m, -1)
        out = torch.stack([(a @ grad[k].t().to(a.dtype)).t() for k, a in enumerate(ctx.adjoints)])  # (N, M, Hf*Wf)
        return out.view(n, m, hf, wf).to(grad.dtype), None, None


def pointwise_conv3d(conv: nn.Conv3d, x: Tensor) -> Tensor:
    """A 1x1x1 `conv` applied to x (B, C_in, D, h, w) as one batched matrix product W (C_out, C_in) @ x
    (B, C_in, D*h*w) plus the bias: the values of conv(x), without the unfold-based slow path PyTorch
    takes for 1x1x1 3-D convolutions on CPU (and its backward, 10x slower than the product's)."""
    b, cin = x.shape[:2]
    cout = conv.out_channels
    x2 = x.reshape(b, cin, -1)
    weight = conv.weight.view(1, cout, cin).expand(b, -1, -1)
    if conv.bias is None:
        out = torch.bmm(weight, x2)
    else:
        out = torch.baddbmm(conv.bias.view(1, cout, 1).expand(b, -1, x2.shape[-1]), weight, x2)
    return out.view(b, cout, *x.shape[2:])


def pointwise_mlp(mlp: nn.Sequential, x: Tensor) -> Tensor:
    """`mlp` (1x1x1 Conv3d layers and activations) on x (B, C, D, h, w), every Conv3d as `pointwise_conv3d`."""
    for layer in mlp:
        x = pointwise_conv3d(layer, x) if isinstance(layer, nn.Conv3d) else layer(x)
    return x


BLEND_MODES = ("everywhere", "both_valid")


class CameraBlend(nn.Module):
    """Blend the sweep volumes of K >= 1 member cameras into one volume with learned per-voxel weights
    (RomniStereo's reference/target mapping, generalised to K members).

    Logits: l = MLP([V_1; ..; V_K; g_1; m_1; ..; g_K; m_K]) (features, sampling coordinates g, validity m
    of every member; 1x1x1 convolutions) gives K - 1 logits, the last member's logit is 0; weights
    w = softmax(l) over the members and V = sum_k w_k V_k (an invalid V_k is 0).
    * mode 'everywhere' (RomniStereo): the softmax runs over all members at every voxel;
    * mode 'both_valid' (version 1): only over the valid members, so a voxel that one member sees passes
      its feature through unchanged.
    For K = 2 the softmax of (l, 0) is sigmoid(l) and the code computes it as such: V = w V_a + (1 - w) V_b,
    exactly the two-camera blend of RomniStereo (and of version 1 in 'both_valid' mode). With K = 1 there
    is nothing to learn and the volume is that camera's. Valid: where any member is valid.
    """

    def __init__(self, *, cameras: tuple[int, ...], channels: int, hidden: int, mode: str = "everywhere") -> None:
        super().__init__()
        if mode not in BLEND_MODES:
            raise ValueError(f"CameraBlend: mode {mode!r}: expected one of {BLEND_MODES}")
        self.cameras = tuple(int(k) for k in cameras)
        if not self.cameras or len(set(self.cameras)) != len(self.cameras):
            raise ValueError(f"CameraBlend: expected distinct member cameras, got {cameras}")
        self.mode = mode
        k = len(self.cameras)
        if k >= 2:
            self.mlp = nn.Sequential(
                nn.Conv3d(k * channels + 3 * k, hidden, 1), nn.ReLU(inplace=True), nn.Conv3d(hidden, k - 1, 1)
            )
        else:
            self.mlp = None

    def weights(self, sweep: SweepVolume) -> Tensor:
        """Member weights (B, K, D, h, w) (they sum to 1 over K, or to 0 where no member is valid in mode
        'both_valid')."""
        cams = self.cameras
        m = sweep.valid[:, list(cams)]  # (B, K, D, h, w)
        if self.mlp is None:
            dtype = sweep.volumes[0].dtype
            return m.to(dtype) if self.mode == "both_valid" else torch.ones_like(m, dtype=dtype)
        bs = m.shape[0]

        def coords(k: int, mk: Tensor) -> Tensor:  # (B, 3, D, h, w): grid coordinates (0 where invalid) + validity
            g = sweep.grid[k].permute(3, 0, 1, 2)[None].expand(bs, -1, -1, -1, -1)
            return torch.cat([g * mk[:, None], mk[:, None].to(g.dtype)], 1)

        feats = [sweep.volumes[k] for k in cams]
        mlp_in = torch.cat(feats + [coords(k, m[:, i]) for i, k in enumerate(cams)], 1)
        logits = pointwise_mlp(self.mlp, mlp_in)  # (B, K-1, D, h, w)
        if len(cams) == 2:
            wa = torch.sigmoid(logits[:, 0])
            if self.mode == "both_valid":
                wa = torch.where(m[:, 0] & m[:, 1], wa, m[:, 0].to(wa.dtype))
            return torch.stack([wa, 1 - wa], 1)
        logits = torch.cat([logits, torch.zeros_like(logits[:, :1])], 1)  # (B, K, D, h, w)
        if self.mode == "both_valid":
            return masked_softmax(logits, m, dim=1)
        return torch.softmax(logits, dim=1)

    def forward(self, sweep: SweepVolume) -> tuple[Tensor, Tensor]:
        """-> volume (B, C, D, h, w), valid (B, D, h, w)."""
        cams = self.cameras
        valid = sweep.valid[:, list(cams)].any(1)
        vols = sweep.volumes
        if self.mlp is None:
            return vols[cams[0]], valid
        w = self.weights(sweep)
        if len(cams) == 2:  # the version-1 expression, kept for bit-identical results
            wa = w[:, :1]
            return wa * vols[cams[0]] + (1 - wa) * vols[cams[1]], valid
        out = w[:, 0, None] * vols[cams[0]]
        for i, k in enumerate(cams[1:], 1):
            out = out + w[:, i, None] * vols[k]
        return out, valid


def correlation_profile(reference: Tensor, target: Tensor, valid: Tensor) -> Tensor:
    """S(h, w, d) = <V_ref, V_tgt> / sqrt(C) (paper eq. 6). (B, C, D, h, w) x2, valid (B, D, h, w) ->
    (B, D, h, w), 0 where either volume is invalid."""
    c = reference.shape[1]
    return (reference * target).sum(1) / c**0.5 * valid


class SpatialAggregator(nn.Module):
    """Several 3x3 convolutions over (h, w), shared by all depth slices, as a residual on S (paper 3.4):
    S + f(S), with f: 1 -> c -> ... -> 1 channels; padding per `seam` (seam.py). (B, D, h, w) -> (B, D, h, w)."""

    def __init__(self, *, layers: int = 3, channels: int = 16, seam: str = "circular") -> None:
        super().__init__()
        mods: list[nn.Module] = [ErpConv2d(1, channels, 3, padding=1, seam=seam), nn.ReLU(inplace=True)]
        for _ in range(layers - 2):
            mods += [ErpConv2d(channels, channels, 3, padding=1, seam=seam), nn.ReLU(inplace=True)]
        mods.append(ErpConv2d(channels, 1, 3, padding=1, seam=seam))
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


class _CameraSums(torch.autograd.Function):
    """s1 = sum_k V_k and s2 = sum_k V_k^2 over the per-camera volumes, with the fused backward
    dV_k = ds1 + 2 V_k ds2 (one operation per camera instead of autograd's four)."""

    @staticmethod
    def forward(ctx, *vols: Tensor) -> tuple[Tensor, Tensor]:
        ctx.save_for_backward(*vols)
        s1 = vols[0].clone()
        s2 = vols[0] * vols[0]
        for v in vols[1:]:
            s1.add_(v)
            s2.addcmul_(v, v)
        return s1, s2

    @staticmethod
    @torch.autograd.function.once_differentiable
    def backward(ctx, ds1: Tensor | None, ds2: Tensor | None) -> tuple[Tensor, ...]:
        vols = ctx.saved_tensors
        if ds2 is None:
            return tuple(ds1 for _ in vols)
        if ds1 is None:
            return tuple(2 * v * ds2 for v in vols)
        return tuple(torch.addcmul(ds1, v, ds2, value=2) for v in vols)


def camera_sums(volumes: tuple[Tensor, ...] | list[Tensor]) -> tuple[Tensor, Tensor]:
    """(sum_k V_k, sum_k V_k^2) over N >= 1 volumes of one shape (differentiable)."""
    return _CameraSums.apply(*volumes)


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

    Both statistics come from the per-channel sums s1 = sum_k V_k and s2 = sum_k V_k^2 (invalid entries
    are 0 already), reduced over each group once: with S1sq_g, S2_g the group sums of s1^2 and s2, the
    correlation is (S1sq_g - S2_g) / 2 / (pairs * C/G) and the group variance
    max(S2_g / n - S1sq_g / n^2, 0) / (C/G); 'channel' keeps s2 / n - (s1 / n)^2 per channel.
    """
    vols, valid = sweep.volumes, sweep.valid  # N x (B, C, D, h, w), (B, N, D, h, w)
    n = len(vols)
    b, c, d, h, w = vols[0].shape
    g, cg = groups, c // groups
    count = valid.sum(1).to(vols[0].dtype)  # (B, D, h, w)
    s1, s2 = camera_sums(vols)
    enough = (count >= 2)[:, None]
    pairs = (count * (count - 1) / 2).clamp(min=1)[:, None]
    n_safe = count.clamp(min=1)[:, None]
    s1sq_g = (s1 * s1).view(b, g, cg, d, h, w).sum(2)  # (B, G, D, h, w)
    if variance == "group":
        s2_g = s2.view(b, g, cg, d, h, w).sum(2)
        gwc = (s1sq_g - s2_g) / (2 * cg * pairs) * enough
        var = (s2_g / n_safe - s1sq_g / (n_safe * n_safe)).clamp(min=0) * (enough / cg)
    else:
        gwc = (s1sq_g - s2.view(b, g, cg, d, h, w).sum(2)) / (2 * cg * pairs) * enough
        var = (s2 / n_safe - (s1 / n_safe) ** 2).clamp(min=0) * enough  # (B, C, D, h, w)
    return torch.cat([gwc, var, (count / n)[:, None]], 1)


def _norm3d(kind: str, ch: int) -> nn.Module:
    return {
        "batch": lambda: nn.BatchNorm3d(ch),
        "instance": lambda: nn.InstanceNorm3d(ch, affine=True),
        "none": nn.Identity,
    }[kind]()


class _Conv3d(nn.Sequential):
    def __init__(self, cin: int, cout: int, stride: int = 1, norm: str = "batch", seam: str = "circular") -> None:
        super().__init__(
            ErpConv3d(cin, cout, 3, stride, 1, bias=norm == "none", seam=seam),
            _norm3d(norm, cout),
            nn.ReLU(inplace=True),
        )


class UNet3D(nn.Module):
    """A 3-level 3-D U-Net over (D, h, w) (paper 3.4; IGEV-style hourglass). (B, C_in, D, h, w) -> (B, 1, D, h, w).

    Down: stride-2 3x3x3 convs; up: trilinear upsampling to the skip's size (any volume size works) +
    3x3x3 conv + skip addition. w is longitude: with seam 'circular' the convolutions and the upsampling
    wrap around it (seam.py).
    """

    def __init__(
        self, *, in_channels: int, channels: tuple[int, ...] = (16, 32, 48), norm: str = "batch", seam: str = "circular"
    ) -> None:
        super().__init__()
        c0, c1, c2 = channels
        kw = {"norm": norm, "seam": seam}
        self.stem = nn.Sequential(_Conv3d(in_channels, c0, **kw), _Conv3d(c0, c0, **kw))
        self.down1 = nn.Sequential(_Conv3d(c0, c1, 2, **kw), _Conv3d(c1, c1, **kw))
        self.down2 = nn.Sequential(_Conv3d(c1, c2, 2, **kw), _Conv3d(c2, c2, **kw))
        self.up2 = _Conv3d(c2, c1, **kw)
        self.fuse1 = _Conv3d(c1, c1, **kw)
        self.up1 = _Conv3d(c1, c0, **kw)
        self.fuse0 = _Conv3d(c0, c0, **kw)
        self.head = ErpConv3d(c0, 1, 3, padding=1, seam=seam)
        self.seam = seam

    def forward(self, x: Tensor) -> Tensor:
        if x.device.type == "cpu":
            # oneDNN's 3-D convolution backward is ~20x faster in channels-last-3d layout on CPU (measured:
            # 0.16 s vs 3.9 s for 8 channels over 96x20x80); the values are the same.
            x = x.contiguous(memory_format=torch.channels_last_3d)
        x0 = self.stem(x)
        x1 = self.down1(x0)
        x2 = self.down2(x1)
        y1 = self.fuse1(self.up2(erp_interpolate(x2, x1.shape[-3:], self.seam)) + x1)
        y0 = self.fuse0(self.up1(erp_interpolate(y1, x0.shape[-3:], self.seam)) + x0)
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


LOOKUP_POSITIONS = ("reference", "bin_centred")


def lookup_depth_pyramid(pyramid: list[Tensor], inv_index: Tensor, radius: int, positions: str = "reference") -> Tensor:
    """Linear look-up of every level at the current estimate +- radius bins of that level.

    inv_index: (B, 1, h, w) in sweep-bin units (0..D-1). Level l bin j averages bins [2^l j, 2^l (j+1)).
    positions 'reference' (RAFT-Stereo's CorrBlock1D, RomniStereo): the estimate x reads level-l
    positions x / 2^l + k, k = -r..r. 'bin_centred' (version 1): bin j is centred at 2^l j + (2^l - 1) / 2,
    so x reads (x - (2^l - 1) / 2) / 2^l + k, 0.25 to 0.44 coarse bins from the reference positions on
    levels 1-3. Positions outside the profile read 0. Returns (B, levels * (2r + 1), h, w).
    """
    if positions not in LOOKUP_POSITIONS:
        raise ValueError(f"lookup positions {positions!r}: expected one of {LOOKUP_POSITIONS}")
    b, _, h, w = inv_index.shape
    x = inv_index.permute(0, 2, 3, 1).reshape(b * h * w, 1, 1, 1)
    offsets = torch.arange(-radius, radius + 1, device=x.device, dtype=x.dtype).view(1, 1, -1, 1)
    outs = []
    for lvl, prof in enumerate(pyramid):
        n = prof.shape[-1]
        scale = 2.0**lvl
        centre = (scale - 1) / 2 if positions == "bin_centred" else 0.0
        pos = (x - centre) / scale + offsets  # (BHW, 1, 2r+1, 1)
        gx = pos * 2 / max(n - 1, 1) - 1
        grid = torch.cat([gx, torch.zeros_like(gx)], -1)  # (BHW, 1, 2r+1, 2)
        s = F.grid_sample(prof, grid, mode="bilinear", padding_mode="zeros", align_corners=True)
        outs.append(s.view(b, h, w, -1))
    return torch.cat(outs, -1).permute(0, 3, 1, 2).contiguous()
