"""Range, inverse depth and the continuous inverse-depth index (spec 6.1-6.3).

Quantities (all along the ray from the rig origin, spec 5.2):

* `range_m`: Euclidean distance, metres (not z-depth);
* `invdepth`: 1 / range_m, in 1/m;
* `inv_index`: continuous index over the N hypotheses: index 0 is infinity (invdepth = EPS) and
  index N-1 is `min_depth_m`. index = (invdepth - EPS) / step, step = (1/min_depth - EPS) / (N - 1).
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np
from scipy import ndimage

from ._xp import EPS, as_float, namespace

GT_FINITE_MIN_INVDEPTH = 1e-3
"""GT inverse depths below this (farther than 1000 m) are 'not finite' for hole removal (spec 6.3)."""


@dataclass(frozen=True)
class InverseDepthIndex:
    """The index scale of a dataset: N hypotheses between infinity and `min_depth_m` (the config's
    `omnimvs_sweep_min_depth`)."""

    min_depth_m: float
    num_invdepth: int = 192
    max_depth_m: float | None = None  # None: the reference default 1/EPS, so min_invdepth = EPS exactly

    def __post_init__(self) -> None:
        if not self.min_depth_m > 0:
            raise ValueError(f"min_depth_m must be > 0, got {self.min_depth_m}")
        if self.num_invdepth < 2:
            raise ValueError(f"num_invdepth must be >= 2, got {self.num_invdepth}")

    @property
    def min_invdepth(self) -> float:
        """1/max_depth: EPS exactly with the default max_depth = 1/EPS (spec 6.1)."""
        return EPS if self.max_depth_m is None else 1.0 / self.max_depth_m

    @property
    def max_invdepth(self) -> float:
        return 1.0 / self.min_depth_m

    @property
    def step(self) -> float:
        """Inverse depth (1/m) per index unit."""
        return (self.max_invdepth - self.min_invdepth) / (self.num_invdepth - 1)

    @cached_property
    def hypotheses(self) -> np.ndarray:
        """numpy.arange(EPS, max_invdepth + step, step), float64, exactly as the reference (192 or 193
        values, spec 6.1). Only the first N are meaningful."""
        return np.arange(self.min_invdepth, self.max_invdepth + self.step, self.step)

    def sweep_invdepths(self, stride: int = 2) -> np.ndarray:
        """Inverse depths (1/m) of the sweep spheres: hypotheses at indices 0, stride, ... < N (96 for
        N = 192, stride 2: spec 6.2)."""
        return self.hypotheses[0 : self.num_invdepth : stride].copy()

    def sweep_indices(self, stride: int = 2) -> np.ndarray:
        return np.arange(0, self.num_invdepth, stride)

    # -- conversions (numpy or torch; dtype kept: a float32 GT stays float32, as the reference) --------
    def invdepth_to_index(self, invdepth):
        """Inverse depth (1/m) -> continuous index: (invdepth - EPS) / step."""
        return (invdepth - self.min_invdepth) / self.step

    def index_to_invdepth(self, inv_index):
        """Continuous index -> inverse depth (1/m): EPS + index * step."""
        return self.min_invdepth + inv_index * self.step

    def index_to_range(self, inv_index):
        """Continuous index -> range along the ray in metres, and validity (positive inverse depth; index 0
        is EPS, i.e. about 4.5e15 m, and counts as valid)."""
        invd = self.index_to_invdepth(as_float(inv_index))
        return invdepth_to_range(invd)

    def range_to_index(self, range_m):
        """Range (m) -> continuous index, and validity (finite positive range)."""
        invd, valid = range_to_invdepth(range_m)
        return self.invdepth_to_index(invd), valid


def range_to_invdepth(range_m):
    """Range along the ray (m) -> inverse depth (1/m) and validity (range finite and > 0).

    Invalid entries get inverse depth 0 (the value written for sky); use the mask, not the value.
    """
    range_m = as_float(range_m)
    xp = namespace(range_m)
    valid = xp.isfinite(range_m) & (range_m > 0)
    safe = xp.where(valid, range_m, xp.ones_like(range_m))
    return xp.where(valid, 1.0 / safe, xp.zeros_like(range_m)), valid


def invdepth_to_range(invdepth):
    """Inverse depth (1/m) -> range (m) and validity (invdepth finite and > 0)."""
    invdepth = as_float(invdepth)
    xp = namespace(invdepth)
    valid = xp.isfinite(invdepth) & (invdepth > 0)
    safe = xp.where(valid, invdepth, xp.ones_like(invdepth))
    return xp.where(valid, 1.0 / safe, xp.zeros_like(invdepth)), valid


def crop_gt_rows(gt: np.ndarray, erp_height: int) -> np.ndarray:
    """Keep the central `erp_height` rows of a taller GT map (spec 5.3): start = round((H - h) / 2),
    Python's round (half to even)."""
    h_gt = gt.shape[0]
    if h_gt < erp_height:
        raise ValueError(f"GT has {h_gt} rows, fewer than the evaluation grid's {erp_height}")
    start = round((h_gt - erp_height) / 2)
    return gt[start : start + erp_height]


def gt_index_and_valid(
    gt_invdepth: np.ndarray,
    index: InverseDepthIndex,
    erp_height: int | None = None,
    remove_gt_noise: bool = True,
    morph_win_size: int = 5,
) -> tuple[np.ndarray, np.ndarray]:
    """GT inverse depth (H, W) float32 -> (GT index map float32, validity bool), exactly spec 6.3.

    1. crop to `erp_height` central rows (if given); 2. G = (GT - EPS) / step in float32;
    3. finite = GT >= 1e-3; 4. closing of `finite` with a 5x5 all-ones element; 5. holes (not finite but
    closed) get G = -1; 6. valid = 0 <= G <= N.
    """
    gt = np.asarray(gt_invdepth)
    if gt.ndim != 2:
        raise ValueError(f"GT inverse depth must be 2-D, got shape {gt.shape}")
    if gt.dtype != np.float32:
        raise ValueError(
            f"GT inverse depth must be float32 as stored in the TIFF (spec 6.3 computes in float32), got {gt.dtype}"
        )
    if erp_height is not None:
        gt = crop_gt_rows(gt, erp_height)
    g = index.invdepth_to_index(gt)
    if remove_gt_noise:
        with np.errstate(invalid="ignore"):
            finite = gt >= GT_FINITE_MIN_INVDEPTH
        closed = ndimage.binary_closing(finite, structure=np.ones((morph_win_size, morph_win_size), dtype=bool))
        hole = ~finite & closed
        g = g.copy()
        g[hole] = -1
    with np.errstate(invalid="ignore"):
        valid = (g >= 0) & (g <= index.num_invdepth)
    return g, valid
