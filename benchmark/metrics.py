"""Depth metrics: pure math on arrays, no I/O.

Two families, both computed from a predicted and a GT map on the same ERP grid:

* the **inverse-index family** of the reference evaluation (spec shared/spec/omnimvs-format.md 6.4):
  error e = |P - G| / N * 100 (percent of the index range), and on it `>1`, `>3`, `>5` (percent of pixels
  with e above 1, 3, 5 percent), `MAE` and `RMS` (in percent of N). `legacy_metrics` reproduces the
  reference bit for bit, dtypes included (spec 6.6);
* the **metric-depth family** used by other omnidirectional work: AbsRel, RMSE in metres and
  delta < 1.25^k on the range along the ray (spec 5.2: radial distance, not z-depth).

Everything except `legacy_metrics` is built on additive sufficient statistics (`ErrorStats`), so the
same numbers can be computed per frame, pooled over frames, or per region label (`label_stats`, one
`np.bincount` per statistic), with pixel weights or solid-angle weights. Every result carries its pixel
count; the caller decides how to average (see `benchmark.aggregate`).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, fields

import numpy as np

from rigsim.refmath import ref_nanmean_f32

LEGACY_METRICS: tuple[str, ...] = (">1", ">3", ">5", "MAE", "RMS")
"""The five reference metrics in the papers' column order (OmniMVS, RomniStereo, OmniDS tables)."""

THRESHOLDS_PCT: tuple[float, ...] = (1.0, 3.0, 5.0)
"""Thresholds of `>1`, `>3`, `>5`: on the PERCENT error, i.e. |d index| > 1.92, 5.76, 9.6 for N = 192 (spec 6.4)."""

STRICT_ERROR_PCT = 100.0
"""Error given to an uncovered pixel (missing or non-finite prediction) in the strict variant: |d index| = N,
the largest error two indices in [0, N] can have."""

DELTA_BASE = 1.25
DELTA_POWERS: tuple[int, ...] = (1, 2, 3)

INDEX_METRICS: tuple[str, ...] = LEGACY_METRICS
METRIC_DEPTH_METRICS: tuple[str, ...] = ("AbsRel", "RMSE_m", "d1", "d2", "d3")
"""AbsRel (unitless), RMSE in metres, and the shares (percent) with max(d/d*, d*/d) < 1.25, 1.25^2, 1.25^3."""

HIGHER_IS_BETTER: frozenset[str] = frozenset({"coverage", "coverage_sa", "d1", "d2", "d3"})
"""Metrics where a larger value is better; every other metric is an error (smaller is better)."""


# ==================================================================================================
# The reference metrics, bit-exact (spec 6.4-6.6)
# ==================================================================================================
@dataclass(frozen=True)
class LegacyMetrics:
    """The five reference metrics of one frame and the number of scored pixels.

    `gt1_pct` .. `gt5_pct`: percent of scored pixels whose error exceeds 1/3/5 percent of N (float64);
    `mae_pct`, `rms_pct`: mean and root-mean-square error in percent of N (float32 values, as the reference).
    All five are None when `count` is 0: the reference divides by zero there (spec 6.4).
    """

    gt1_pct: float | None
    gt3_pct: float | None
    gt5_pct: float | None
    mae_pct: float | None
    rms_pct: float | None
    count: int

    def values(self) -> tuple[float | None, ...]:
        """The five values in `LEGACY_METRICS` order."""
        return (self.gt1_pct, self.gt3_pct, self.gt5_pct, self.mae_pct, self.rms_pct)

    def as_dict(self) -> dict[str, float | None]:
        return dict(zip(LEGACY_METRICS, self.values()))


def index_error_pct(pred_index: np.ndarray, gt_index: np.ndarray, num_invdepth: int) -> np.ndarray:
    """|P - G| / N * 100, the error in percent of the index range, with the reference's operation order
    (divide by N, then multiply by 100) and dtype (float32 inputs give float32)."""
    return np.abs(pred_index - gt_index) / num_invdepth * 100


def legacy_metrics(
    pred_index: np.ndarray, gt_index: np.ndarray, valid: np.ndarray, num_invdepth: int = 192
) -> LegacyMetrics:
    """Per-frame reference metrics (spec 6.4), bit-exact with the reference evaluation.

    pred_index: (h, w) predicted continuous inverse index, float32 (cast if not: the networks output float32);
    gt_index: (h, w) float32 GT index map and valid: (h, w) bool, as `rigsim.invdepth.gt_index_and_valid` gives.
    Scored pixels: valid and prediction not NaN. The error array is float32, the `>k` ratios float64
    (integer count / float count), MAE and RMS `np.nanmean` on float32 data (spec 6.6), summed as the
    reference's numpy (< 2.3) summed float32 (`rigsim.refmath`), so the bits do not depend on the installed numpy.
    """
    pred = np.asarray(pred_index, dtype=np.float32).ravel()
    gt = np.asarray(gt_index).ravel()
    if pred.shape != gt.shape:
        raise ValueError(f"prediction has {pred.size} pixels, GT has {gt.size}")
    mask = np.asarray(valid, dtype=bool).ravel() & ~np.isnan(pred)
    count = int(np.count_nonzero(mask))
    if count == 0:
        return LegacyMetrics(None, None, None, None, None, 0)
    n = float(count)
    err = index_error_pct(pred[mask], gt[mask], num_invdepth)
    ratios = [float(np.sum(err > t) / n * 100) for t in THRESHOLDS_PCT]
    mae = float(ref_nanmean_f32(err))
    rms = float(np.sqrt(ref_nanmean_f32(err**2)))
    return LegacyMetrics(ratios[0], ratios[1], ratios[2], mae, rms, count)


def mean_over_frames(per_frame: Sequence[LegacyMetrics]) -> dict[str, float] | None:
    """Unweighted mean over frames of the five metrics (spec 6.5): a float64 (frames, 5) array averaged
    along axis 0, as RomniStereo's eval.py. Frames with no scored pixel are left out (the reference would
    divide by zero on them); None when no frame is left."""
    rows = [m.values() for m in per_frame if m.count > 0]
    if not rows:
        return None
    mean = np.asarray(rows, dtype=np.float64).mean(axis=0)
    return {k: float(v) for k, v in zip(LEGACY_METRICS, mean)}


# ==================================================================================================
# Sufficient statistics (additive), for every other number
# ==================================================================================================
@dataclass
class ErrorStats:
    """Additive sums over a set of pixels, float64 arrays of one shape (scalars, or one entry per label).

    n_valid: valid GT pixels; n_scored: of those, with a finite prediction (covered);
    n_gt[k]: scored pixels with index error > THRESHOLDS_PCT[k]; sum_err, sum_err2: sum of e and e^2
    (percent of N); the same five with solid-angle weights (sr) as `w_*`;
    metric-depth sums over the scored pixels with a finite GT range (`n_md`): sum of |d - d*| / d*,
    of (d - d*)^2 in m^2, counts with ratio < 1.25^k.
    """

    n_valid: np.ndarray
    n_scored: np.ndarray
    n_gt1: np.ndarray
    n_gt3: np.ndarray
    n_gt5: np.ndarray
    sum_err: np.ndarray
    sum_err2: np.ndarray
    w_valid: np.ndarray
    w_scored: np.ndarray
    w_gt1: np.ndarray
    w_gt3: np.ndarray
    w_gt5: np.ndarray
    w_err: np.ndarray
    w_err2: np.ndarray
    n_md: np.ndarray
    sum_absrel: np.ndarray
    sum_sqerr_m2: np.ndarray
    n_d1: np.ndarray
    n_d2: np.ndarray
    n_d3: np.ndarray

    @classmethod
    def zeros(cls, shape: tuple[int, ...] = ()) -> ErrorStats:
        return cls(**{f.name: np.zeros(shape, np.float64) for f in fields(cls)})

    def __add__(self, other: ErrorStats) -> ErrorStats:
        return ErrorStats(**{f.name: getattr(self, f.name) + getattr(other, f.name) for f in fields(self)})

    def to_dict(self) -> dict[str, float]:
        """A scalar statistics set as {field: float} (the `stats` of the results' per-frame rows)."""
        return {f.name: float(np.asarray(getattr(self, f.name)).reshape(())) for f in fields(self)}

    @classmethod
    def from_dict(cls, d: dict[str, float]) -> ErrorStats:
        """Inverse of `to_dict` (scalar arrays)."""
        return cls(**{f.name: np.asarray(float(d[f.name]), np.float64) for f in fields(cls)})

    def __getitem__(self, i) -> ErrorStats:
        """The statistics of one label (or a slice of labels)."""
        return ErrorStats(**{f.name: np.asarray(getattr(self, f.name)[i]) for f in fields(self)})

    # -- derived metrics (one scalar statistics set) ----------------------------------------------
    def metric_arrays(self) -> dict[str, np.ndarray]:
        """Every metric of `metrics` as float64 arrays of the statistics' shape (NaN where the denominator is
        zero): one statistics set, or many at once (e.g. bootstrap resamples, shape (B,))."""
        s = {f.name: np.asarray(getattr(self, f.name), np.float64) for f in fields(self)}

        def ratio(a, b, scale=1.0):
            with np.errstate(divide="ignore", invalid="ignore"):
                return np.where(b > 0, a / b * scale, np.nan)

        def rms(a, b):
            with np.errstate(divide="ignore", invalid="ignore"):
                return np.where(b > 0, np.sqrt(a / b), np.nan)

        out = {
            ">1": ratio(s["n_gt1"], s["n_scored"], 100),
            ">3": ratio(s["n_gt3"], s["n_scored"], 100),
            ">5": ratio(s["n_gt5"], s["n_scored"], 100),
            "MAE": ratio(s["sum_err"], s["n_scored"]),
            "RMS": rms(s["sum_err2"], s["n_scored"]),
            "coverage": ratio(s["n_scored"], s["n_valid"], 100),
            ">1_sa": ratio(s["w_gt1"], s["w_scored"], 100),
            ">3_sa": ratio(s["w_gt3"], s["w_scored"], 100),
            ">5_sa": ratio(s["w_gt5"], s["w_scored"], 100),
            "MAE_sa": ratio(s["w_err"], s["w_scored"]),
            "RMS_sa": rms(s["w_err2"], s["w_scored"]),
            "coverage_sa": ratio(s["w_scored"], s["w_valid"], 100),
        }
        # Strict: every valid pixel counts; an uncovered one has the maximal error (exceeds every threshold).
        missing = s["n_valid"] - s["n_scored"]
        out.update(
            {
                ">1_strict": ratio(s["n_gt1"] + missing, s["n_valid"], 100),
                ">3_strict": ratio(s["n_gt3"] + missing, s["n_valid"], 100),
                ">5_strict": ratio(s["n_gt5"] + missing, s["n_valid"], 100),
                "MAE_strict": ratio(s["sum_err"] + missing * STRICT_ERROR_PCT, s["n_valid"]),
                "RMS_strict": rms(s["sum_err2"] + missing * STRICT_ERROR_PCT**2, s["n_valid"]),
            }
        )
        out.update(
            {
                "AbsRel": ratio(s["sum_absrel"], s["n_md"]),
                "RMSE_m": rms(s["sum_sqerr_m2"], s["n_md"]),
                "d1": ratio(s["n_d1"], s["n_md"], 100),
                "d2": ratio(s["n_d2"], s["n_md"], 100),
                "d3": ratio(s["n_d3"], s["n_md"], 100),
            }
        )
        out.update({"count": s["n_scored"], "valid": s["n_valid"], "count_md": s["n_md"]})
        return out

    def metrics(self) -> dict[str, float | None]:
        """All metrics of a scalar statistics set; None where the denominator is zero.

        Keys: `>1`..`RMS` (pixel means over scored pixels), `coverage` (percent of valid pixels scored),
        `>1_sa`..`RMS_sa` and `coverage_sa` (solid-angle-weighted), `>1_strict`..`RMS_strict` (uncovered
        valid pixels count as STRICT_ERROR_PCT), AbsRel, RMSE_m, d1..d3 (percent), and the counts
        `count` (scored pixels), `valid` (valid pixels), `count_md` (pixels of the metric-depth family).
        """
        out: dict[str, float | None] = {}
        for k, v in self.metric_arrays().items():
            x = float(np.asarray(v).reshape(()))
            out[k] = None if np.isnan(x) else x
        return out


FULL_METRICS: tuple[str, ...] = (
    *LEGACY_METRICS,
    "coverage",
    ">1_sa",
    ">3_sa",
    ">5_sa",
    "MAE_sa",
    "RMS_sa",
    "coverage_sa",
    ">1_strict",
    ">3_strict",
    ">5_strict",
    "MAE_strict",
    "RMS_strict",
    *METRIC_DEPTH_METRICS,
)
"""Every metric name of `ErrorStats.metrics` (the counts excepted), in report order."""


@dataclass(frozen=True)
class PixelTerms:
    """Per-pixel terms of one frame, flattened over the valid GT pixels (length V).

    Built once per frame by `pixel_terms`; `label_stats` then sums them per region label.
    """

    valid_index: np.ndarray  # (V,) int64 flat positions of the valid pixels in the (h, w) grid
    scored: np.ndarray  # (V,) bool: prediction finite
    err_pct: np.ndarray  # (V,) float64 index error in percent of N (0 where not scored)
    weight_sr: np.ndarray  # (V,) float64 solid angle of each pixel
    md: np.ndarray  # (V,) bool: scored and GT range finite (metric-depth family)
    absrel: np.ndarray  # (V,) float64 (0 where not md)
    sqerr_m2: np.ndarray  # (V,) float64
    ratio: np.ndarray  # (V,) float64 max(d/d*, d*/d) (1 where not md)


def pixel_terms(
    pred_index: np.ndarray,
    gt_index: np.ndarray,
    valid: np.ndarray,
    num_invdepth: int,
    weight_sr: np.ndarray,
    pred_range_m: np.ndarray,
    gt_range_m: np.ndarray,
    gt_range_valid: np.ndarray,
) -> PixelTerms:
    """Per-pixel error terms on the valid GT pixels of one frame.

    pred_index, gt_index: (h, w) continuous indices; valid: (h, w) bool GT validity (spec 6.3);
    weight_sr: (h, w) solid angle (sr); pred_range_m, gt_range_m: (h, w) ranges along the ray (m), the
    prediction's already clipped to the GT's range limits; gt_range_valid: (h, w) bool, GT range finite.
    A pixel is scored when its prediction is finite (NaN and +-inf are not covered, see docs/benchmark.md).
    """
    flat_valid = np.flatnonzero(np.asarray(valid, bool).ravel())
    p = np.asarray(pred_index).ravel()[flat_valid]
    g = np.asarray(gt_index).ravel()[flat_valid]
    scored = np.isfinite(p)
    err = np.zeros(p.shape, np.float64)
    # The error itself in the reference's float32 arithmetic, so that the threshold counts equal
    # `legacy_metrics` exactly; only the sums run in float64.
    err[scored] = index_error_pct(p[scored], g[scored], num_invdepth)
    md = scored & np.asarray(gt_range_valid, bool).ravel()[flat_valid]
    d_pred = np.asarray(pred_range_m, np.float64).ravel()[flat_valid]
    d_gt = np.asarray(gt_range_m, np.float64).ravel()[flat_valid]
    absrel = np.zeros(p.shape, np.float64)
    sqerr = np.zeros(p.shape, np.float64)
    ratio = np.ones(p.shape, np.float64)
    dp, dg = d_pred[md], d_gt[md]
    absrel[md] = np.abs(dp - dg) / dg
    sqerr[md] = (dp - dg) ** 2
    ratio[md] = np.maximum(dp / dg, dg / dp)
    return PixelTerms(
        flat_valid, scored, err, np.asarray(weight_sr, np.float64).ravel()[flat_valid], md, absrel, sqerr, ratio
    )


def _columns(terms: PixelTerms) -> list[np.ndarray]:
    """The 20 per-pixel contributions (V,), one per ErrorStats field (in field order)."""
    s, err, w = terms.scored, terms.err_pct, terms.weight_sr
    gt = [s & (err > t) for t in THRESHOLDS_PCT]
    delta = [terms.md & (terms.ratio < DELTA_BASE**k) for k in DELTA_POWERS]
    return [
        np.ones(err.shape),
        s,
        gt[0],
        gt[1],
        gt[2],
        err,
        err * err,
        w,
        w * s,
        w * gt[0],
        w * gt[1],
        w * gt[2],
        w * err,
        w * err * err,
        terms.md,
        terms.absrel,
        terms.sqerr_m2,
        delta[0],
        delta[1],
        delta[2],
    ]


_FIELDS = tuple(f.name for f in fields(ErrorStats))
_DENSE_KEY_LIMIT = 1 << 22
"""Combined label keys below this are compacted with a lookup table, above with np.unique."""


def label_stats(terms: PixelTerms, labels: np.ndarray | None, num_labels: int = 1) -> ErrorStats:
    """Sum the per-pixel terms per label.

    labels: (h, w) int label map with values in [0, num_labels) on every valid pixel (a partition of the
    valid pixels), or None for a single label covering all valid pixels. Returns ErrorStats whose arrays
    have shape (num_labels,).
    """
    if labels is None:
        sums = np.array([[np.sum(c, dtype=np.float64) for c in _columns(terms)]])
        return ErrorStats(**{name: sums[:, i].copy() for i, name in enumerate(_FIELDS)})
    return label_stats_many(terms, [(labels, num_labels)])[0]


def label_stats_many(terms: PixelTerms, label_maps: Sequence[tuple[np.ndarray, int]]) -> list[ErrorStats]:
    """`label_stats` for several partitions at once, in one pass over the pixels.

    Pixels that carry the same label in every partition are summed together first (one `np.bincount` per
    statistic over the combined label), then each partition's labels are summed from those groups; a frame
    has a few hundred such groups, not 10^5 pixels.
    """
    if not label_maps:
        return []
    labs = []
    for labels, n in label_maps:
        lab = np.asarray(labels).ravel()[terms.valid_index].astype(np.int64)
        if lab.size and (lab.min() < 0 or lab.max() >= n):
            raise ValueError(
                f"region labels must cover every valid pixel with a value in [0, {n}), found [{lab.min()}, {lab.max()}]"
            )
        labs.append(lab)
    sizes = [int(n) for _, n in label_maps]
    if np.prod(np.asarray(sizes, dtype=np.float64)) < 2.0**62:
        key = np.zeros(terms.valid_index.shape, np.int64)
        for lab, n in zip(labs, sizes):
            key = key * n + lab
        span = int(np.prod(sizes, dtype=np.int64))
        if span <= _DENSE_KEY_LIMIT:
            present = np.zeros(span, bool)
            present[key] = True
            groups = np.flatnonzero(present)
            lut = np.cumsum(present) - 1
            inverse = lut[key]
        else:
            groups, inverse = np.unique(key, return_inverse=True)
        # Each partition's label of each group, decoded from the mixed-radix key.
        group_labels, stride = [], 1
        for n in reversed(sizes):
            group_labels.append((groups // stride) % n)
            stride *= n
        group_labels.reverse()
    else:  # too many combinations for one key: group by the tuple of labels
        groups, inverse = np.unique(np.stack(labs, 1), axis=0, return_inverse=True)
        group_labels = [groups[:, i] for i in range(len(labs))]
        inverse = inverse.ravel()
    n_groups = len(group_labels[0])
    sums = np.stack(
        [np.bincount(inverse, weights=np.asarray(c, np.float64), minlength=n_groups) for c in _columns(terms)], axis=1
    )  # (groups, 20)
    out = []
    for gl, n in zip(group_labels, sizes):
        per = np.zeros((n, sums.shape[1]))
        np.add.at(per, gl, sums)
        out.append(ErrorStats(**{name: per[:, i].copy() for i, name in enumerate(_FIELDS)}))
    return out
