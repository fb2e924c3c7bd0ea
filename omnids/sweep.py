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

Speed. The sampling positions depend on the rig, the ERP grid and the hypotheses only, so they are
projected once per `SphericalSweep` and kept (up to `SweepConfig.cache_mb`; beyond that they are
projected again for every frame, chunk by chunk). The camera-usable look-up is kept while the invalid
masks stay the same. Per frame the work is then bilinear sampling, the ZNCC box sums (OpenCV's box filter
on CPU, torch elsewhere) and the SGM passes (the two directions of each axis run together), so the time
is proportional to ERP pixels x hypotheses x cameras (measured in docs/performance.md).

Everything else runs in torch, on CPU or GPU, in chunks of hypotheses so that memory stays bounded:
peak memory is about (N_cam * 6 + 4) * chunk * h * w * 4 bytes for the sampling and ZNCC, plus the
N * h * w float32 cost volume and the kept sampling positions (N_cam * N * h * w * 10 bytes).
"""

from __future__ import annotations

import itertools
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from typing import Any, Literal

import numpy as np
import torch
import torch.nn.functional as F

from omnicore import typed
from omnicore.errors import UserError
from rigsim import ErpGrid, InverseDepthIndex, Rig


class SweepConfigError(UserError, ValueError):
    """Sweep parameters that do not fit (names the key and what was expected)."""


@dataclass(frozen=True)
class SweepConfig:
    """Parameters of the sweep baseline (the defaults are the `sweep` method of `omnids predict`).

    Built from a mapping with `SweepConfig.from_mapping` (every value checked against its type), written
    back with `to_plain`; the two are inverse."""

    window: int = 5  # ZNCC window in ERP pixels (odd)
    hypothesis_stride: int = 2  # 2 = the 96 sweep spheres (spec 6.2), sub-index refined; 1 = all N
    aggregation: Literal["none", "box", "sgm"] = "sgm"
    box_size: int = 5  # box aggregation window (ERP pixels, odd)
    sgm_p1: float = 0.05  # SGM penalty for a change of one hypothesis (cost units: 1 - ZNCC in [0, 2])
    sgm_p2: float = 0.4  # SGM penalty for larger jumps
    consistency: bool = False  # check two disjoint camera subsets against each other
    consistency_tol: float = 4.0  # index units
    min_cameras: int = 2
    chunk: int = 16  # hypotheses per chunk
    min_texture_std: float = 1e-3  # windows flatter than this (normalised intensity) give no ZNCC
    cache_mb: int = 512  # keep the sampling positions across frames while they need at most this many MiB
    # torch CPU threads while the sweep runs (restored after): its operations are small, and with more threads
    # than idle cores they wait on each other (measured 10x slower with 2 threads on a busy 2-core machine)
    threads: int = 1

    def __post_init__(self) -> None:
        for name in ("window", "box_size"):
            v = getattr(self, name)
            if v < 1 or v % 2 != 1:
                raise SweepConfigError(f"SweepConfig.{name}: expected a positive odd number of ERP pixels, got {v}")
        if self.aggregation not in ("none", "box", "sgm"):
            raise SweepConfigError(f"SweepConfig.aggregation: expected none, box or sgm, got {self.aggregation!r}")
        for name in ("hypothesis_stride", "chunk", "min_cameras", "threads"):
            if getattr(self, name) < 1:
                raise SweepConfigError(f"SweepConfig.{name}: expected an integer >= 1, got {getattr(self, name)}")
        if self.cache_mb < 0:
            raise SweepConfigError(f"SweepConfig.cache_mb: expected MiB >= 0, got {self.cache_mb}")

    @classmethod
    def from_mapping(cls, data: Any, source: str = "sweep options") -> SweepConfig:
        """The config from a (partial) mapping, e.g. `{"window": 7}`; missing keys keep their defaults."""
        return typed.from_mapping(cls, data, source=source, error=SweepConfigError)

    def to_plain(self) -> dict[str, Any]:
        """Plain values (YAML/JSON), the inverse of `from_mapping`."""
        return typed.to_plain(self)


@dataclass
class SweepResult:
    inv_index: torch.Tensor  # (h, w) float32 continuous inverse index over N (spec 6.2)
    valid: torch.Tensor  # (h, w) bool: at least `min_cameras` cameras saw the pixel at its best hypothesis
    confidence: torch.Tensor  # (h, w) float32 in [0, 1]: (second best - best) / second best aggregated cost
    consistent: torch.Tensor | None  # (h, w) bool, when SweepConfig.consistency


@contextmanager
def _torch_threads(n: int) -> Iterator[None]:
    """torch's CPU thread count set to `n` for the block, restored after."""
    before = torch.get_num_threads()
    torch.set_num_threads(n)
    try:
        yield
    finally:
        torch.set_num_threads(before)


def _box_cv2(x: torch.Tensor, k: int) -> torch.Tensor:
    """`_box` on CPU float32 with OpenCV's box filter, one (h, w) slice at a time (the same numbers up to
    float rounding of the running sums)."""
    import cv2

    r = k // 2
    a = x.detach().contiguous().numpy().reshape(-1, *x.shape[-2:])
    out = np.empty_like(a)
    for i in range(a.shape[0]):
        # columns wrap around (ERP seam): pad them circularly; rows replicate at the image border
        p = cv2.copyMakeBorder(a[i], 0, 0, r, r, cv2.BORDER_WRAP)
        out[i] = cv2.blur(p, (k, k), borderType=cv2.BORDER_REPLICATE)[:, r : r + a.shape[-1]]
    return torch.from_numpy(out).reshape(x.shape)


def _box(x: torch.Tensor, k: int) -> torch.Tensor:
    """Mean over a k x k window of (..., h, w), circular along the ERP columns, replicate along rows."""
    if k == 1:
        return x.clone()
    if x.device.type == "cpu" and x.dtype == torch.float32 and k // 2 <= x.shape[-1]:
        return _box_cv2(x, k)
    lead = x.shape[:-2]
    y = x.reshape(-1, 1, *x.shape[-2:])
    r = k // 2
    y = F.pad(y, (r, r, 0, 0), mode="circular")
    y = F.pad(y, (0, 0, r, r), mode="replicate")
    y = F.avg_pool2d(y, k, stride=1)
    return y.reshape(*lead, *x.shape[-2:])


def camera_grids(rig: Rig, points_rig: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Where every camera sees rig-frame points (..., 3): `grid_sample` positions (N_cam, P, 2) float32
    (spec 3.2 normalisation, align_corners=True; P = the points flattened) and in-view (N_cam, ...) bool =
    inside the camera's max_fov and inside its image. Depends on geometry only, never on a frame."""
    grids, in_view = [], []
    for k, cam in enumerate(rig.cameras):
        pix, in_fov = rig.project(points_rig, k)  # (..., 2) as (col, row)
        H, W = cam.height, cam.width
        gx = pix[..., 0] / (W - 1) * 2 - 1
        gy = pix[..., 1] / (H - 1) * 2 - 1
        grids.append(torch.stack([gx, gy], -1).reshape(-1, 2).to(torch.float32))
        inside = (pix[..., 0] >= 0) & (pix[..., 0] <= W - 1) & (pix[..., 1] >= 0) & (pix[..., 1] <= H - 1)
        in_view.append(in_fov & inside)
    return torch.stack(grids), torch.stack(in_view)


def _grid_lookup(plane: torch.Tensor, grid: torch.Tensor, mode: str) -> torch.Tensor:
    """Sample one (H, W) float image at grid positions (P, 2) -> (P,)."""
    return F.grid_sample(
        plane[None, None], grid[None, None], mode=mode, padding_mode="zeros", align_corners=True
    ).reshape(-1)


def sample_cameras(
    images: torch.Tensor, usable: torch.Tensor, rig: Rig, points_rig: torch.Tensor
) -> tuple[torch.Tensor, torch.Tensor]:
    """Sample every camera at rig-frame points.

    images: (N_cam, H, W) float; usable: (N_cam, H, W) bool (valid pixels); points_rig: (..., 3).
    Returns values (N_cam, ...) and visibility (N_cam, ...) = inside FOV, inside the image, on a usable
    pixel (nearest-neighbour look-up of `usable`).
    """
    grids, in_view = camera_grids(rig, points_rig)
    shape = points_rig.shape[:-1]
    values = torch.stack([_grid_lookup(images[k], grids[k].to(images.dtype), "bilinear") for k in range(len(grids))])
    ok = torch.stack(
        [_grid_lookup(usable[k].to(images.dtype), grids[k].to(images.dtype), "nearest") for k in range(len(grids))]
    )
    return values.reshape(-1, *shape), in_view & (ok.reshape(-1, *shape) > 0.5)


def zncc_cost(
    samples: torch.Tensor, seen: torch.Tensor, window: int, pairs: list[tuple[int, int]], min_std: float
) -> tuple[torch.Tensor, torch.Tensor]:
    """Per-pixel photometric cost over camera pairs.

    samples, seen: (N_cam, D, h, w). Returns cost (D, h, w) = mean over usable pairs of 1 - ZNCC (in [0, 2]),
    and the number of usable pairs (D, h, w). A pair is usable where both cameras see the window centre
    and both windows have texture; window pixels a camera does not see enter as zeros (a bias near the
    edge of a camera's field of view).
    """
    x = samples * seen.to(samples.dtype)
    mu = _box(x, window)
    var = _box(x * x, window).sub_(mu * mu).clamp_min_(0)
    std = var.sqrt_()
    textured = seen & (std > min_std)  # (N_cam, D, h, w)
    inv_std = torch.where(textured, 1.0 / std.clamp_min(1e-12), torch.zeros_like(std))
    cost_sum = torch.zeros_like(samples[0])
    n_pairs = torch.zeros_like(samples[0])
    for a, b in pairs:
        ok = textured[a] & textured[b]
        cross = _box(x[a] * x[b], window).sub_(mu[a] * mu[b])
        zncc = cross.mul_(inv_std[a]).mul_(inv_std[b]).clamp_(-1, 1)  # 0 where not ok (inv_std 0)
        cost_sum += torch.where(ok, 1 - zncc, torch.zeros_like(zncc))
        n_pairs += ok.to(samples.dtype)
    cost = torch.where(n_pairs > 0, cost_sum / n_pairs.clamp_min(1), torch.full_like(cost_sum, 2.0))
    return cost, n_pairs


def _sgm_paths(c: torch.Tensor, p1: float, p2: float) -> torch.Tensor:
    """SGM path costs along the first axis of c (n, B, D, L): step i sees step i-1 only."""
    n, B, D, L = c.shape
    out = torch.empty_like(c)
    buf = torch.full((B, D + 2, L), float("inf"), dtype=c.dtype, device=c.device)  # D padded with +inf
    prev = buf[:, 1:-1]
    prev.copy_(c[0])
    out[0] = c[0]
    for i in range(1, n):
        pmin = prev.amin(1, keepdim=True)
        neighbour = torch.minimum(buf[:, 2:], buf[:, :-2]).add_(p1)  # hypothesis d+1 or d-1, + P1
        best = torch.minimum(torch.minimum(prev, pmin + p2), neighbour)
        step = out[i]
        torch.add(c[i], best, out=step)
        step.sub_(pmin)
        prev.copy_(step)
    return out


def sgm_aggregate(cost: torch.Tensor, p1: float, p2: float) -> torch.Tensor:
    """Semi-global matching along the 4 ERP row/column directions (columns wrap around once).

    cost: (D, h, w) -> aggregated (D, h, w), the sum of the 4 path costs (Hirschmueller 2008), each
    normalised by subtracting its minimum over D at every step so values stay bounded. The two directions
    of an axis run as one batch.
    """
    D, h, w = cost.shape
    # along rows (left->right and right->left): the row is circular, so each path starts half a turn early
    ext = torch.cat([cost[..., w // 2 :], cost, cost[..., : w // 2]], -1)  # (D, h, L)
    L = ext.shape[-1]
    o = w - w // 2  # where the original columns start in `ext` (also for odd widths)
    n = max(o + w, L - o)  # steps a path needs to pass every original column
    rows = torch.stack([ext[..., :n], ext.flip(-1)[..., :n]]).permute(3, 0, 1, 2).contiguous()  # (n, 2, D, h)
    paths = _sgm_paths(rows, p1, p2)
    total = paths[o : o + w, 0].permute(1, 2, 0) + paths[L - o - w : L - o, 1].flip(0).permute(1, 2, 0)
    # along columns (top->bottom and bottom->top): no wrap across the poles
    cols = torch.stack([cost, cost.flip(1)]).permute(2, 0, 1, 3).contiguous()  # (h, 2, D, w)
    paths = _sgm_paths(cols, p1, p2)
    total += paths[:, 0].permute(1, 0, 2) + paths[:, 1].flip(0).permute(1, 0, 2)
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
    positions are projected once (see the module doc); `pairs`: the overlapping camera pairs; `pair_sets`:
    two disjoint halves of them for the consistency check (None with fewer than two pairs, e.g. a
    two-camera rig)."""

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
        h, w = erp.shape
        cache_bytes = rig.num_cameras * len(self.hyp_index) * h * w * 10  # grid float32 x 2 + 2 masks
        self.keeps_geometry = cache_bytes <= self.cfg.cache_mb * 2**20
        self._geometry: dict[int, tuple[torch.Tensor, torch.Tensor]] = {}  # chunk start -> grids, in-view
        self._seen: dict[int, torch.Tensor] = {}  # chunk start -> seen, for the invalid masks `_seen_key`
        self._seen_key: torch.Tensor | None = None

    def _chunk_geometry(self, start: int) -> tuple[torch.Tensor, torch.Tensor]:
        """Sampling positions (N_cam, d*h*w, 2) and in-view (N_cam, d, h, w) of the chunk at `start`."""
        if start in self._geometry:
            return self._geometry[start]
        inv = self.hyp_invdepth[start : start + self.cfg.chunk]  # (d,) 1/m
        # point at inverse depth inv along each ray; index 0 (EPS) is "at infinity": 1/EPS m away
        points = self.dirs[None] / inv[:, None, None, None]  # (d, h, w, 3) float64, metres
        geo = camera_grids(self.rig, points)
        if self.keeps_geometry:
            self._geometry[start] = geo
        return geo

    def _chunk_seen(self, start: int, grids: torch.Tensor, in_view: torch.Tensor, usable: torch.Tensor):
        """in-view and on a usable pixel (nearest look-up), kept while the invalid masks stay the same."""
        if start in self._seen:
            return self._seen[start]
        ok = torch.stack([_grid_lookup(usable[k], grids[k], "nearest") for k in range(len(grids))])
        seen = in_view & (ok.reshape(in_view.shape) > 0.5)
        if self.keeps_geometry:
            self._seen[start] = seen
        return seen

    def cost_volume(
        self, images: torch.Tensor, invalid: torch.Tensor, pairs: list[tuple[int, int]] | None = None
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """images (N_cam, H, W) float (grey), invalid (N_cam, H, W) bool ->
        cost (D, h, w) float32 and camera-pair count (D, h, w)."""
        with _torch_threads(self.cfg.threads):
            return self._cost_volume(images, invalid, pairs or self.pairs)

    def _cost_volume(self, images, invalid, pairs):
        h, w = self.erp.shape
        D = len(self.hyp_index)
        images = images.to(self.device, torch.float32)
        invalid = invalid.to(self.device)
        if self._seen_key is None or self._seen_key.shape != invalid.shape or not torch.equal(self._seen_key, invalid):
            self._seen.clear()
            self._seen_key = invalid.clone()
        usable = (~invalid).to(torch.float32)
        cost = torch.empty(D, h, w, dtype=torch.float32, device=self.device)
        npairs = torch.empty(D, h, w, dtype=torch.float32, device=self.device)
        with torch.no_grad():
            for s in range(0, D, self.cfg.chunk):
                grids, in_view = self._chunk_geometry(s)
                seen = self._chunk_seen(s, grids, in_view, usable)
                vals = torch.stack([_grid_lookup(images[k], grids[k], "bilinear") for k in range(len(grids))])
                c, n = zncc_cost(vals.reshape(in_view.shape), seen, self.cfg.window, pairs, self.cfg.min_texture_std)
                cost[s : s + len(c)] = c
                npairs[s : s + len(c)] = n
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
        with _torch_threads(self.cfg.threads):
            return self._run(images, invalid)

    def _run(self, images: torch.Tensor, invalid: torch.Tensor) -> SweepResult:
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
