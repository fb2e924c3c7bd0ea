"""Dynamic context fusion (paper 3.3), recomputed at every iteration at the current estimate.

Each ERP pixel's 3-D point at the current inverse depth is projected into every view with the rig
contract (`ErpProjector`). CNN features are grid-sampled there and fused with learned view weights
(eq. 1-2); DINO features are gathered by deformable cross-attention with a distortion bias (eq. 3-4) or,
as an ablation, grid-sampled and view-weighted like the CNN; the two are fused as
F_context = F_dino + Fuse([F_dino; F_cnn]) (eq. 5). Invalid views (outside the FOV, the image or the
invalid mask) are excluded from every softmax.
"""

from __future__ import annotations

from typing import NamedTuple

import torch
import torch.nn.functional as F
from torch import Tensor, nn

from rigsim import ErpGrid, InverseDepthIndex, Rig

from .geometry import (
    FeatureGrid,
    RigFrames,
    erp_points,
    mask_lookup,
    masked_softmax,
    project_points,
    radial_distance,
    sinusoidal_encoding,
)


class ViewProjection(NamedTuple):
    pixels: Tensor
    """(B, N, h, w, 2) (col, row) in each camera image (0 where invalid)."""
    valid: Tensor
    """(B, N, h, w) bool."""


class ErpProjector(nn.Module):
    """Current estimate (sweep-bin index) -> fisheye pixels of the ERP points in every camera.

    index (B, 1, h, w) in sweep-bin units -> full index = stride * index (spec 6.2) -> inverse depth
    (rigsim.InverseDepthIndex.index_to_invdepth) -> point = ERP ray / invdepth (rigsim.ErpGrid rays) ->
    rigsim.Rig.project per camera; validity = FOV & image & invalid mask. The poses are read once
    (`RigFrames`): the projection at every iteration is torch operations only.
    """

    def __init__(
        self, *, rig: Rig, erp: ErpGrid, index: InverseDepthIndex, stride: int, image_hw: tuple[int, int]
    ) -> None:
        super().__init__()
        self.rig = rig
        self.frames = RigFrames.of(rig)
        self.index = index
        self.stride = stride
        self.num_spheres = len(index.sweep_indices(stride))
        self.image_hw = tuple(image_hw)
        self.register_buffer("erp_dirs", torch.from_numpy(erp.directions()).float(), persistent=False)
        # index 0's inverse depth (EPS = 2.2e-16 1/m) as a float32 tensor: onnxruntime computes the exported
        # `index_to_invdepth(0)` as 0 (points at infinity, NaN pixels); docs/model.md "Parity, measured"
        self.register_buffer("min_invdepth", torch.tensor(float(index.min_invdepth)), persistent=False)

    def forward(self, inv_index: Tensor, valid_image: Tensor) -> ViewProjection:
        # Geometry in float32 even under autocast: the rig transform is a matmul, which autocast would run
        # in 16 bits (pixel errors of several px, and the far points overflow float16).
        with torch.autocast(inv_index.device.type, enabled=False):
            idx = inv_index[:, 0].float().clamp(0, self.num_spheres - 1)  # (B, h, w) sweep-bin units
            invdepth = self.index.index_to_invdepth(idx * self.stride)  # 1/m, > 0
            invdepth = torch.maximum(invdepth, self.min_invdepth)  # the identity in PyTorch (idx >= 0)
            points = erp_points(self.erp_dirs, invdepth)  # (B, h, w, 3) metres
            pix, valid = project_points(self.rig, points, self.image_hw, self.frames)  # (B, N, h, w, 2), (B, N, h, w)
        valid = valid & mask_lookup(valid_image, pix)
        return ViewProjection(pix, valid)


def sample_views(features: Tensor, grid: Tensor, valid: Tensor) -> Tensor:
    """features (B, N, C, Hf, Wf), grid (B, N, h, w, 2) -> (B, N, C, h, w), 0 where not valid."""
    b, n = features.shape[:2]
    out = F.grid_sample(
        features.flatten(0, 1), grid.flatten(0, 1), mode="bilinear", padding_mode="zeros", align_corners=True
    )
    return out.unflatten(0, (b, n)) * valid[:, :, None]


class ViewWeighting(nn.Module):
    """Learned view weights w_{i,k} = Softmax_k(Cam_weight(...)) over the valid views (paper eq. 1).

    mode 'concat': Cam_weight sees [F_1; m_1; ...; F_N; m_N] (features and validity of all views) and
    emits N logits; its first layer depends on N. mode 'pooled': one scorer shared by the views sees
    [F_k; m_k; mean over valid views of F] and emits one logit per view: the same weights serve any N.
    """

    def __init__(self, *, channels: int, num_views: int, hidden: int, mode: str) -> None:
        super().__init__()
        self.mode = mode
        self.num_views = num_views
        if mode == "concat":
            self.net = nn.Sequential(
                nn.Conv2d(num_views * (channels + 1), hidden, 1), nn.ReLU(inplace=True), nn.Conv2d(hidden, num_views, 1)
            )
        elif mode == "pooled":
            self.net = nn.Sequential(
                nn.Conv2d(2 * channels + 1, hidden, 1), nn.ReLU(inplace=True), nn.Conv2d(hidden, 1, 1)
            )
        else:
            raise ValueError(f"context.view_weight_mode {mode!r}: expected 'concat' or 'pooled'")

    def forward(self, views: Tensor, valid: Tensor) -> tuple[Tensor, Tensor]:
        """views (B, N, C, h, w), valid (B, N, h, w) -> fused (B, C, h, w), weights (B, N, h, w)."""
        b, n, c, h, w = views.shape
        m = valid[:, :, None].to(views.dtype)
        if self.mode == "concat":
            logits = self.net(torch.cat([views, m], 2).reshape(b, n * (c + 1), h, w))  # (B, N, h, w)
        else:
            mean = views.sum(1) / m.sum(1).clamp(min=1)  # (B, C, h, w)
            x = torch.cat([views, m, mean[:, None].expand(-1, n, -1, -1, -1)], 2)  # (B, N, 2C+1, h, w)
            logits = self.net(x.flatten(0, 1)).view(b, n, h, w)
        weights = masked_softmax(logits, valid, dim=1)
        return (weights[:, :, None] * views).sum(1), weights


class DeformableViewAttention(nn.Module):
    """Deformable cross-attention from ERP queries to every view's DINO features (paper eq. 3-4).

    Query q_i = learnable ERP embedding + encoding of the current depth. For view k the reference point
    p_ik is the projection of the ERP point; each of H heads samples P points p_ik + dp_ikj (offsets in
    DINO feature cells, predicted from q_i) of W_v F_k and combines them with weights A = softmax over
    (views, points) of [linear(q_i) + b(r_ik)], b = MLP(min(||2p - 1||, 1)) the distortion bias.
    Views where p_ik is invalid get no weight. Output: (B, C, h, w).
    """

    def __init__(
        self,
        *,
        channels: int,
        num_views: int,
        erp_hw: tuple[int, int],
        heads: int,
        points: int,
        depth_frequencies: int,
        bias_hidden: int,
        offset_init_px: float,
    ) -> None:
        super().__init__()
        if channels % heads:
            raise ValueError(f"DeformableViewAttention: channels {channels} not divisible by heads {heads}")
        self.channels, self.views, self.heads, self.points = channels, num_views, heads, points
        self.depth_frequencies = depth_frequencies
        self.query_embed = nn.Parameter(torch.zeros(1, channels, *erp_hw))
        nn.init.trunc_normal_(self.query_embed, std=0.02)
        self.depth_proj = nn.Conv2d(2 * depth_frequencies, channels, 1)
        self.offsets = nn.Conv2d(channels, heads * num_views * points * 2, 1)
        self.logits = nn.Conv2d(channels, heads * num_views * points, 1)
        self.bias_mlp = nn.Sequential(nn.Linear(1, bias_hidden), nn.ReLU(inplace=True), nn.Linear(bias_hidden, heads))
        self.value_proj = nn.Conv2d(channels, channels, 1)
        self.out_proj = nn.Conv2d(channels, channels, 1)
        self._init_offsets(offset_init_px)

    def _init_offsets(self, radius: float) -> None:
        # Deformable DETR: zero weights, biases on a ring (one direction per head, growing per point).
        nn.init.zeros_(self.offsets.weight)
        angles = torch.arange(self.heads, dtype=torch.float32) * (2 * torch.pi / self.heads)
        ring = torch.stack([angles.cos(), angles.sin()], -1)  # (H, 2)
        scale = torch.arange(1, self.points + 1, dtype=torch.float32).view(1, 1, -1, 1)
        bias = ring.view(self.heads, 1, 1, 2) * scale * radius  # (H, 1, P, 2)
        bias = bias.expand(self.heads, self.views, self.points, 2)
        with torch.no_grad():
            self.offsets.bias.copy_(bias.reshape(-1))
        # Deformable DETR zeroes the attention-logit weights too; a small random init keeps the attention
        # near uniform at the start while letting the query (embedding + depth encoding) get a gradient
        # from the first step (with both layers at zero it would receive none).
        nn.init.normal_(self.logits.weight, std=0.01)
        nn.init.zeros_(self.logits.bias)

    def sampling(
        self, grid: FeatureGrid, proj: ViewProjection, inv_index: Tensor, num_spheres: int
    ) -> tuple[Tensor, Tensor]:
        """Sampling locations (B, N, H, h, w, P, 2) in grid coordinates and attention weights
        (B, H, N, P, h, w), which sum to 1 over (views, points) wherever some view is valid, else 0."""
        b, n = proj.valid.shape[:2]
        h, w = inv_index.shape[-2:]
        nh, p = self.heads, self.points
        depth = sinusoidal_encoding(
            inv_index.clamp(0, num_spheres - 1) / max(num_spheres - 1, 1), self.depth_frequencies
        )
        query = self.query_embed + self.depth_proj(depth)  # (B, C, h, w)

        ref = grid.pixel_to_grid(proj.pixels)  # (B, N, h, w, 2)
        offsets = self.offsets(query).view(b, nh, n, p, 2, h, w).permute(0, 2, 1, 5, 6, 3, 4)  # (B,N,H,h,w,P,2)
        loc = ref[:, :, None, :, :, None, :] + grid.cells_to_grid_delta(offsets)  # (B, N, H, h, w, P, 2)

        radial = radial_distance(proj.pixels, grid.image_hw)  # (B, N, h, w)
        bias = self.bias_mlp(radial[..., None])  # (B, N, h, w, H): the distortion bias b(r_ik), eq. 4
        logits = self.logits(query).view(b, nh, n, p, h, w) + bias.permute(0, 4, 1, 2, 3)[:, :, :, None]
        valid = proj.valid[:, None, :, None].expand(b, nh, n, p, h, w)
        attn = masked_softmax(logits.flatten(2, 3), valid.flatten(2, 3), dim=2).view(b, nh, n, p, h, w)
        return loc, attn

    def forward(
        self, dino: Tensor, grid: FeatureGrid, proj: ViewProjection, inv_index: Tensor, num_spheres: int
    ) -> Tensor:
        """dino (B, N, C, Hd, Wd); proj: reference points; inv_index (B, 1, h, w) sweep bins."""
        b, n, c, hd, wd = dino.shape
        h, w = inv_index.shape[-2:]
        nh, p = self.heads, self.points
        ch = c // nh
        loc, attn = self.sampling(grid, proj, inv_index, num_spheres)

        values = self.value_proj(dino.flatten(0, 1)).view(b * n * nh, ch, hd, wd)  # (B*N*H, ch, Hd, Wd)
        sampled = F.grid_sample(
            values, loc.reshape(b * n * nh, h, w * p, 2), mode="bilinear", padding_mode="zeros", align_corners=True
        )  # (B*N*H, ch, h, w*P)
        sampled = sampled.view(b, n, nh, ch, h, w, p)
        weights = attn.permute(0, 2, 1, 4, 5, 3)[:, :, :, None]  # (B, N, H, 1, h, w, P)
        out = (sampled * weights).sum((1, 6))  # sum over views and points -> (B, H, ch, h, w)
        return self.out_proj(out.reshape(b, c, h, w))


class ContextFusion(nn.Module):
    """F_context at the current estimate (paper 3.3). Modules set to None are ablated (Table 3):

    cnn_weighting: CNN stream on (grid sampling + view weights), dino_attention: deformable DINO
    projection, dino_weighting: plain DINO projection (grid sampling + view weights, 'Def.' off),
    fuse: the residual pointwise fusion (only when both streams are on).
    """

    def __init__(
        self,
        *,
        projector: ErpProjector,
        cnn_grid: FeatureGrid | None,
        dino_grid: FeatureGrid | None,
        cnn_weighting: ViewWeighting | None,
        dino_attention: DeformableViewAttention | None,
        dino_weighting: ViewWeighting | None,
        fuse: nn.Conv2d | None,
    ) -> None:
        super().__init__()
        if cnn_weighting is None and dino_attention is None and dino_weighting is None:
            raise ValueError("ContextFusion: at least one context stream is required")
        if dino_attention is not None and dino_weighting is not None:
            raise ValueError("ContextFusion: give dino_attention (deformable) or dino_weighting, not both")
        has_dino = dino_attention is not None or dino_weighting is not None
        if (fuse is not None) != (has_dino and cnn_weighting is not None):
            raise ValueError("ContextFusion: `fuse` is required exactly when both CNN and DINO context are on")
        self.projector = projector
        self.cnn_grid, self.dino_grid = cnn_grid, dino_grid
        self.cnn_weighting = cnn_weighting
        self.dino_attention = dino_attention
        self.dino_weighting = dino_weighting
        self.fuse = fuse

    def forward(self, inv_index: Tensor, cnn: Tensor | None, dino: Tensor | None, valid_image: Tensor) -> Tensor:
        """inv_index (B, 1, h, w) sweep bins (detached), features (B, N, C, ., .) -> (B, C, h, w)."""
        proj = self.projector(inv_index, valid_image)
        f_cnn = f_dino = None
        if self.cnn_weighting is not None:
            views = sample_views(cnn, self.cnn_grid.pixel_to_grid(proj.pixels), proj.valid)
            f_cnn, _ = self.cnn_weighting(views, proj.valid)
        if self.dino_attention is not None:
            f_dino = self.dino_attention(dino, self.dino_grid, proj, inv_index, self.projector.num_spheres)
        elif self.dino_weighting is not None:
            views = sample_views(dino, self.dino_grid.pixel_to_grid(proj.pixels), proj.valid)
            f_dino, _ = self.dino_weighting(views, proj.valid)
        if f_cnn is None:
            return f_dino
        if f_dino is None:
            return f_cnn
        return f_dino + self.fuse(torch.cat([f_dino, f_cnn], 1))
