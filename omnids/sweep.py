"""A classical, non-learned baseline: spherical plane sweep over the N inverse-depth hypotheses.

For every ERP pixel and hypothesis k, the 3-D point at inverse depth `hypotheses[k]` along the pixel's
ray (from the rig origin, spec 5.2) is projected into every camera through the rig contract and the
images are sampled there (bilinear, align_corners=True, spec 3.2). A camera takes part only where the
point is inside its max_fov, inside the image and not masked. The photometric cost is 1 - ZNCC over a
small ERP window, averaged over the pairs of participating cameras (at least two are needed). Any rig of
N >= 2 cameras works: the camera pairs are every pair whose views share a point of the sweep spheres
(`overlapping_pairs`; all 6 on the four-camera OmniMVS rig, a pair that never overlaps adds only cost). Costs are
aggregated (box filter or semi-global matching along ERP rows and columns), then winner-take-all with a
parabola fit gives a sub-index estimate, a confidence map, and (optionally) a consistency check between
the estimates of two disjoint sets of camera pairs (the pairs share cameras, so the evidence is only
partly independent).

Everything runs in torch, on CPU or GPU, in chunks of hypotheses so that memory stays bounded:
peak memory is about (N_cam * 6 + 4) * chunk * h * w * 4 bytes for the sampling and ZNCC, plus the
N * h * w float32 cost volume.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass

import numpy as np
import torch
import torch.nn.functional as F

from rigsim import ErpGrid, InverseDepthIndex, Rig


@dataclass
class SweepConfig:
    """Parameters of the sweep baseline (the defaults are the `sweep` method of `omnids predict`)."""

    window: int = 5  # ZNCC window in ERP pixels (odd)
    hypothesis_stride: int = 2  # 2 = the 96 sweep spheres (spec 6.2), sub-index refined; 1 = all N
    aggregation: str = "sgm"  # "none" | "box" | "sgm"
    box_size: int = 5  # box aggregation window (ERP pixels)
    sgm_p1: float = 0.05  # SGM penalty for a change of one hypothesis (cost units: 1 - ZNCC in [0, 2])
    sgm_p2: float = 0.4  # SGM penalty for larger jumps
    consistency: bool = False  # check two disjoint camera subsets against each other
    consistency_tol: float = 4.0  # index units
    min_cameras: int = 2
    chunk: int = 16  # hypotheses per chunk
    min_texture_std: float = 1e-3  # windows flatter than this (normalised intensity) give no ZNCC


@dataclass
class SweepResult:
    inv_index: torch.Tensor  # (h, w) float32 continuous inverse index over N (spec 6.2)
    valid: torch.Tensor  # (h, w) bool: at least `min_cameras` cameras saw the pixel at its best hypothesis
    confidence: torch.Tensor  # (h, w) float32 in [0, 1]: (second best - best) / second best aggregated cost
    consistent: torch.Tensor | None  # (h, w) bool, when SweepConfig.consistency


def _box(x: torch.Tensor, k: int) -> torch.Tensor:
    """Mean over a k x k window of (..., h, w), circular along the ERP columns, replicate along rows."""
    lead = x.shape[:-2]
    y = x.reshape(-1, 1, *x.shape[-2:])
    r = k // 2
    y = F.pad(y, (r, r, 0, 0), mode="circular")
    y = F.pad(y, (0, 0, r, r), mode="replicate")
    y = F.avg_pool2d(y, k, stride=1)
    return y.reshape(*lead, *x.shape[-2:])


def sample_cameras(
    images: torch.Tensor, usable: torch.Tensor, rig: Rig, points_rig: torch.Tensor
) -> tuple[torch.Tensor, torch.Tensor]:
    """Sample every camera at rig-frame points.

    images: (N_cam, H, W) float; usable: (N_cam, H, W) bool (valid pixels); points_rig: (..., 3).
    Returns values (N_cam, ...) and visibility (N_cam, ...) = inside FOV, inside the image, on a usable
    pixel (nearest-neighbour look-up of `usable`).
    """
    values, seen = [], []
    for k, cam in enumerate(rig.cameras):
        pix, in_fov = rig.project(points_rig, k)  # (..., 2) as (col, row)
        H, W = cam.height, cam.width
        gx = pix[..., 0] / (W - 1) * 2 - 1  # spec 3.2 normalisation (align_corners=True)
        gy = pix[..., 1] / (H - 1) * 2 - 1
        grid = torch.stack([gx, gy], -1).reshape(1, 1, -1, 2).to(images.dtype)
        v = F.grid_sample(images[k][None, None], grid, mode="bilinear", padding_mode="zeros", align_corners=True)
        u = F.grid_sample(
            usable[k][None, None].to(images.dtype), grid, mode="nearest", padding_mode="zeros", align_corners=True
        )
        inside = (pix[..., 0] >= 0) & (pix[..., 0] <= W - 1) & (pix[..., 1] >= 0) & (pix[..., 1] <= H - 1)
        values.append(v.reshape(points_rig.shape[:-1]))
        seen.append(in_fov & inside & (u.reshape(points_rig.shape[:-1]) > 0.5))
    return torch.stack(values), torch.stack(seen)


def zncc_cost(
    samples: torch.Tensor, seen: torch.Tensor, window: int, pairs: list[tuple[int, int]], min_std: float
) -> tuple[torch.Tensor, torch.Tensor]:
    """Per-pixel photometric cost over camera pairs.

    samples, seen: (N_cam, D, h, w). Returns cost (D, h, w) = mean over usable pairs of 1 - ZNCC (in [0, 2]),
    and the number of usable pairs (D, h, w). A pair is usable where both cameras see the window centre
    and both windows have texture; window pixels a camera does not see enter as zeros (a bias near the
    edge of a camera's field of view).
    """
    seen_f = seen.to(samples.dtype)
    x = samples * seen_f
    mu = _box(x, window)
    sq = _box(x * x, window)
    var = (sq - mu * mu).clamp_min(0)
    std = var.sqrt()
    cov_sum = torch.zeros_like(samples[0])
    n_pairs = torch.zeros_like(samples[0])
    for a, b in pairs:
        cross = _box(x[a] * x[b], window) - mu[a] * mu[b]
        ok = seen[a] & seen[b] & (std[a] > min_std) & (std[b] > min_std)
        zncc = cross / (std[a] * std[b]).clamp_min(1e-12)
        cov_sum = cov_sum + torch.where(ok, 1 - zncc.clamp(-1, 1), torch.zeros_like(zncc))
        n_pairs = n_pairs + ok.to(samples.dtype)
    cost = torch.where(n_pairs > 0, cov_sum / n_pairs.clamp_min(1), torch.full_like(cov_sum, 2.0))
    return cost, n_pairs


def sgm_aggregate(cost: torch.Tensor, p1: float, p2: float) -> torch.Tensor:
    """Semi-global matching along the 4 ERP row/column directions (columns wrap around once).

    cost: (D, h, w) -> aggregated (D, h, w), the sum of the 4 path costs (Hirschmueller 2008), each
    normalised by subtracting its minimum over D at every step so values stay bounded.
    """
    D, h, w = cost.shape
    total = torch.zeros_like(cost)

    def run(c: torch.Tensor) -> torch.Tensor:  # c: (D, L, n) -> path cost along n
        out = torch.empty_like(c)
        prev = c[..., 0]
        out[..., 0] = prev
        for i in range(1, c.shape[-1]):
            pmin = prev.min(0, keepdim=True).values
            up = F.pad(prev[1:], (0, 0, 0, 1), value=float("inf"))
            down = F.pad(prev[:-1], (0, 0, 1, 0), value=float("inf"))
            best = torch.minimum(torch.minimum(prev, pmin + p2), torch.minimum(up, down) + p1)
            prev = c[..., i] + best - pmin
            out[..., i] = prev
        return out

    # along rows (left->right and right->left): the row is circular, so start half a turn early
    ext = torch.cat([cost[..., w // 2 :], cost, cost[..., : w // 2]], -1)
    o = w - w // 2  # where the original columns start in `ext` (also for odd widths)
    total += run(ext)[..., o : o + w]
    total += run(ext.flip(-1)).flip(-1)[..., o : o + w]
    # along columns (top->bottom and bottom->top): no wrap across the poles
    ct = cost.transpose(1, 2)  # (D, w, h)
    total += run(ct).transpose(1, 2)
    total += run(ct.flip(-1)).flip(-1).transpose(1, 2)
    return total


def _wta(cost: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Winner-take-all over D with a parabola through the best and its neighbours.
    Returns sub-bin position (h, w) in [0, D-1] and confidence (h, w)."""
    D = cost.shape[0]
    best = cost.argmin(0)
    c0 = cost.gather(0, best[None])[0]
    cm = cost.gather(0, (best - 1).clamp_min(0)[None])[0]
    cp = cost.gather(0, (best + 1).clamp_max(D - 1)[None])[0]
    denom = cm - 2 * c0 + cp
    interior = (best > 0) & (best < D - 1) & (denom > 1e-12)
    offset = torch.where(interior, 0.5 * (cm - cp) / denom.clamp_min(1e-12), torch.zeros_like(c0)).clamp(-0.5, 0.5)
    # confidence: gap to the best cost outside the +-1 neighbourhood of the winner
    masked = cost.clone()
    for d in (-1, 0, 1):
        masked.scatter_(0, (best + d).clamp(0, D - 1)[None], float("inf"))
    second = masked.min(0).values
    conf = ((second - c0) / second.abs().clamp_min(1e-6)).clamp(0, 1)
    conf = torch.where(torch.isfinite(conf), conf, torch.zeros_like(conf))
    return best.to(cost.dtype) + offset, conf


def overlapping_pairs(rig: Rig, erp: ErpGrid, invdepths_per_m: np.ndarray) -> list[tuple[int, int]]:
    """The camera pairs (a < b) that both see some ERP point on some of the given spheres (inverse depths
    in 1/m): inside both max_fov and both images (rigsim.Rig.project_all)."""
    dirs = erp.directions(np.float64)
    points = dirs[None] / np.asarray(invdepths_per_m, np.float64)[:, None, None, None]  # (d, h, w, 3) m
    pix, valid = rig.project_all(points)  # (N, d, h, w, 2), (N, d, h, w)
    for k, cam in enumerate(rig.cameras):
        p = pix[k]
        valid[k] &= (
            np.isfinite(p).all(-1)
            & (p[..., 0] >= 0)
            & (p[..., 0] <= cam.width - 1)
            & (p[..., 1] >= 0)
            & (p[..., 1] <= cam.height - 1)
        )
    n = rig.num_cameras
    return [(a, b) for a, b in itertools.combinations(range(n), 2) if (valid[a] & valid[b]).any()]


class SphericalSweep:
    """The photometric sweep baseline for one rig of N >= 2 cameras, ERP grid and index scale. Sampling
    points are built once. `pairs`: the overlapping camera pairs; `pair_sets`: two disjoint halves of
    them for the consistency check (None with fewer than two pairs, e.g. a two-camera rig)."""

    def __init__(
        self,
        rig: Rig,
        erp: ErpGrid,
        index: InverseDepthIndex,
        config: SweepConfig | None = None,
        device: str | torch.device = "cpu",
    ) -> None:
        self.rig, self.erp, self.index = rig, erp, index
        self.cfg = config or SweepConfig()
        if self.cfg.window % 2 != 1 or self.cfg.box_size % 2 != 1:
            raise ValueError("SweepConfig.window and box_size must be odd")
        if self.cfg.aggregation not in ("none", "box", "sgm"):
            raise ValueError(f"SweepConfig.aggregation must be none, box or sgm, got {self.cfg.aggregation!r}")
        self.device = torch.device(device)
        self.dirs = torch.from_numpy(erp.directions()).to(self.device)  # (h, w, 3) float64 unit rays
        self.hyp_index = np.arange(0, index.num_invdepth, self.cfg.hypothesis_stride)
        self.hyp_invdepth = torch.from_numpy(index.hypotheses[self.hyp_index]).to(self.device)  # (D,) 1/m
        probe = self.hyp_invdepth.cpu().numpy()
        probe = probe[np.unique(np.linspace(0, len(probe) - 1, 5).round().astype(int))]  # near .. far spheres
        self.pairs = overlapping_pairs(rig, erp, probe)
        if not self.pairs:
            raise ValueError(
                f"SphericalSweep: no two of the rig's {rig.num_cameras} cameras see a common point "
                f"of the {erp.height}x{erp.width} ERP grid"
            )
        # Consistency check (the omnidirectional analogue of a left-right check): the estimates from two
        # disjoint sets of camera pairs (sharing cameras, so only partly independent) must agree.
        self.pair_sets = (self.pairs[0::2], self.pairs[1::2]) if len(self.pairs) >= 2 else None
        if self.cfg.consistency and self.pair_sets is None:
            raise ValueError(
                f"SweepConfig.consistency needs two disjoint sets of camera pairs; this rig has "
                f"{len(self.pairs)} overlapping pair(s): {self.pairs}"
            )

    def cost_volume(
        self, images: torch.Tensor, invalid: torch.Tensor, pairs: list[tuple[int, int]] | None = None
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """images (N_cam, H, W) float (grey), invalid (N_cam, H, W) bool ->
        cost (D, h, w) float32 and camera-pair count (D, h, w)."""
        pairs = pairs or self.pairs
        h, w = self.erp.shape
        D = len(self.hyp_index)
        images = images.to(self.device, torch.float32)
        usable = ~invalid.to(self.device)
        cost = torch.empty(D, h, w, dtype=torch.float32, device=self.device)
        npairs = torch.empty(D, h, w, dtype=torch.float32, device=self.device)
        with torch.no_grad():
            for s in range(0, D, self.cfg.chunk):
                inv = self.hyp_invdepth[s : s + self.cfg.chunk]  # (d,)
                # point at inverse depth inv along each ray; index 0 (EPS) is "at infinity": 1/EPS m away
                points = self.dirs[None] / inv[:, None, None, None]  # (d, h, w, 3) float64, metres
                vals, seen = sample_cameras(images, usable, self.rig, points)
                c, n = zncc_cost(vals, seen, self.cfg.window, pairs, self.cfg.min_texture_std)
                cost[s : s + len(inv)] = c
                npairs[s : s + len(inv)] = n
        return cost, npairs

    def aggregate(self, cost: torch.Tensor) -> torch.Tensor:
        if self.cfg.aggregation == "box":
            return _box(cost, self.cfg.box_size)
        if self.cfg.aggregation == "sgm":
            return sgm_aggregate(_box(cost, 3), self.cfg.sgm_p1, self.cfg.sgm_p2)
        return cost

    def _estimate(self, images, invalid, pairs=None):
        cost, npairs = self.cost_volume(images, invalid, pairs)
        agg = self.aggregate(cost)
        pos, conf = _wta(agg)
        best = pos.round().long().clamp(0, len(self.hyp_index) - 1)
        min_pairs = self.cfg.min_cameras * (self.cfg.min_cameras - 1) / 2
        valid = npairs.gather(0, best[None])[0] >= min_pairs
        inv_index = pos * self.cfg.hypothesis_stride  # back to the 0..N-1 index scale
        return inv_index, valid, conf

    def __call__(self, images: torch.Tensor, invalid: torch.Tensor) -> SweepResult:
        """images (N_cam, H, W) grey (any affine intensity scale; ZNCC is invariant), invalid (N_cam, H, W)."""
        inv_index, valid, conf = self._estimate(images, invalid)
        consistent = None
        if self.cfg.consistency and self.pair_sets is not None:
            ia, va, _ = self._estimate(images, invalid, self.pair_sets[0])
            ib, vb, _ = self._estimate(images, invalid, self.pair_sets[1])
            consistent = va & vb & ((ia - ib).abs() <= self.cfg.consistency_tol)
            valid = valid & consistent
        return SweepResult(
            inv_index.float().cpu(), valid.cpu(), conf.float().cpu(), None if consistent is None else consistent.cpu()
        )
