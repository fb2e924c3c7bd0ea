"""Scoring: one function, `score_predictions`, for the benchmark CLI and for validation during training.

    from benchmark.evaluate import score_predictions
    res = score_predictions("data/sunny", "runs/x/pred", frames="test")             # folder of %05d.tiff
    res = score_predictions(root, {701: inv_index_701, ...}, protocol="legacy", pred_kind="index")
    res.legacy  # {'>1': ..., '>3': ..., '>5': ..., 'MAE': ..., 'RMS': ...}, the papers' numbers

Per frame (spec 6.3-6.4): the GT is read (`rigsim.dataset.read_invdepth_tiff`), cropped to the evaluation
rows and turned into an index map and validity (`rigsim.invdepth.gt_index_and_valid`, the reference's
cleaning); the prediction is turned into the float32 inverse index (`benchmark.predictions`) and scored
by `benchmark.metrics.legacy_metrics` (bit-exact). The `full` protocol adds per-pixel terms, summed per
frame, over all frames, and per region label (`benchmark.metrics.label_stats`).

Aggregation is explicit (docs/benchmark.md "Aggregation"): `summary.legacy` and `summary.frame_mean` are
unweighted means over frames of per-frame values (the reference's way, spec 6.5), frames without any
scored pixel left out; `summary.pooled` and every region number pool the pixels of all frames.
"""

from __future__ import annotations

import dataclasses
import math
import os
from collections.abc import Mapping, Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

import numpy as np

from omnicore.errors import UserError
from omnicore.files import sha256_bytes, sha256_file
from omnicore.typed import from_mapping, to_plain
from rigsim.dataset import DatasetError, OmniMVSDataset, read_invdepth_tiff
from rigsim.erp import ERP_PRESETS, ErpGrid
from rigsim.invdepth import GT_FINITE_MIN_INVDEPTH, gt_index_and_valid, invdepth_to_range

from .geometry import EvalGeometry
from .metrics import (
    FULL_METRICS,
    LEGACY_METRICS,
    ErrorStats,
    LegacyMetrics,
    label_stats,
    label_stats_many,
    legacy_metrics,
    mean_over_frames,
    pixel_terms,
)
from .predictions import (
    HUGE_INDEX_FACTOR,
    MISSING_POLICIES,
    PRED_KINDS,
    RESIZE_POLICIES,
    MissingPolicy,
    PredictionDiagnostics,
    PredictionSource,
    PredKind,
    ResizePolicy,
    fit_to_grid,
    huge_count,
    to_inverse_index,
)
from .regions import (
    REGION_DESCRIPTIONS,
    RegionCache,
    RegionComputer,
    RegionConfig,
    RegionMap,
    default_cache_dir,
)
from .results import Results, frame_mean_from_rows, pooled_from_rows

Protocol = Literal["legacy", "full"]
PROTOCOLS: tuple[str, ...] = ("legacy", "full")


class ScoreError(UserError, ValueError):
    """Scoring cannot go on (missing predictions under the 'error' policy, frames without GT, ...)."""


RUN_ONLY_FIELDS = ("progress", "workers", "cache_dir")
"""ScoreConfig fields that change how a scoring runs, not its numbers: not recorded in results."""


@dataclass(frozen=True)
class ScoreConfig:
    """How to score. Every field is recorded in the results (`settings`).

    protocol: 'legacy' (the reference's five numbers only, spec 6) or 'full' (those plus coverage, solid-angle
    weighting, the strict variant, the metric-depth family and regions).
    grid: evaluation grid: 'legacy' (160x640 +-45 deg, the reference's), 'full', 'gt' (the GT's own grid) or
    'HxW@PHI'. pred_kind: what .npy files and in-memory arrays hold ('invdepth' in 1/m or 'index');
    missing / resize: the policies of `benchmark.predictions`; pred_grid: the predictions' ERP grid when it is
    not the evaluation grid's latitude range ('HxW@PHI'); max_range_m: GT pixels farther than this are left
    out of the metric-depth family and predicted ranges are clipped to [nearest valid GT range, max_range_m];
    regions: which region sets and their parameters; min_valid_gt_fraction: a frame with a smaller share of
    its evaluation-grid pixels holding valid GT is named in a warning and in `frames.low_valid_gt` (its numbers
    rest on few pixels); cache / cache_dir: where derived region maps are kept (None:
    `benchmark.regions.default_cache_dir()`); workers: threads reading and scoring frames; progress: show a
    tqdm bar.

    Built by `omnicore.typed` (`from_dict`, unknown keys and wrong types refused with the key named);
    `typed.to_plain` is its inverse, `to_dict` the part recorded in results (`settings`).
    """

    protocol: Protocol = "full"
    grid: str = "legacy"
    pred_kind: PredKind = "invdepth"
    missing: MissingPolicy = "error"
    resize: ResizePolicy = "error"
    pred_grid: str | None = None
    max_range_m: float = 1.0 / GT_FINITE_MIN_INVDEPTH
    regions: RegionConfig = field(default_factory=RegionConfig)
    min_valid_gt_fraction: float = 0.01
    cache: bool = True
    cache_dir: str | None = None
    workers: int = 2
    progress: bool = True

    def __post_init__(self) -> None:
        if self.protocol not in PROTOCOLS:
            raise ScoreError(f"--protocol: expected one of {PROTOCOLS}, got {self.protocol!r}")
        if self.missing not in MISSING_POLICIES:
            raise ScoreError(f"--missing: expected one of {MISSING_POLICIES}, got {self.missing!r}")
        if self.resize not in RESIZE_POLICIES:
            raise ScoreError(f"--resize: expected one of {RESIZE_POLICIES}, got {self.resize!r}")
        if self.pred_kind not in PRED_KINDS:
            raise ScoreError(f"--pred-kind: expected one of {PRED_KINDS}, got {self.pred_kind!r}")
        if not isinstance(self.workers, int) or self.workers < 1:
            raise ScoreError(f"--jobs: expected an integer >= 1, got {self.workers}")
        if not self.max_range_m > 0:
            raise ScoreError(f"max_range_m: expected a number > 0, got {self.max_range_m}")
        if not 0 <= self.min_valid_gt_fraction <= 1:
            raise ScoreError(f"min_valid_gt_fraction: expected a fraction in [0, 1], got {self.min_valid_gt_fraction}")
        parsed: dict[str, ErpGrid | None] = {}
        for option, text in (("--grid", self.grid), ("--pred-grid", self.pred_grid)):
            parsed[option] = None
            if text is None or (option == "--grid" and text == "gt"):
                continue
            try:
                parsed[option] = ErpGrid.parse(text)
            except ValueError as exc:
                raise ScoreError(f"{option}: {exc}") from None
        # parsed once, here; the scorer reads these (the string fields stay what the results record)
        object.__setattr__(self, "_eval_erp", parsed["--grid"])
        object.__setattr__(self, "_pred_erp", parsed["--pred-grid"])

    @property
    def eval_erp(self) -> ErpGrid | None:
        """The evaluation grid, None for 'gt' (the GT file's own grid)."""
        return self._eval_erp

    @property
    def pred_erp(self) -> ErpGrid | None:
        """The predictions' stated grid, None when not given."""
        return self._pred_erp

    def to_dict(self) -> dict[str, Any]:
        """The settings a results file records: `typed.to_plain` without the fields that change no number
        (progress, workers, cache_dir), infinite region bin edges written "inf" (JSON has no infinity)."""
        d = {k: v for k, v in to_plain(self).items() if k not in RUN_ONLY_FIELDS}
        d["regions"] = self.regions.to_dict()
        return d

    @classmethod
    def from_dict(cls, d: Any, source: str = "score settings", **overrides: Any) -> ScoreConfig:
        """Inverse of `to_dict` and of `typed.to_plain` (a results file's `settings`), through `omnicore.typed`:
        unknown keys and wrong types are refused naming `source` and the key. `overrides` replace fields."""
        if not isinstance(d, Mapping):
            raise ScoreError(f"{source}: expected a mapping of score settings, got {type(d).__name__}")
        data = {**d, **overrides}
        regions = data.get("regions")
        if isinstance(regions, Mapping) and isinstance(regions.get("distance_edges_m"), list | tuple):
            # to_dict's JSON spelling of an infinite bin edge
            edges = [math.inf if v == "inf" else v for v in regions["distance_edges_m"]]
            data["regions"] = {**regions, "distance_edges_m": edges}
        if isinstance(data.get("regions"), RegionConfig):
            data["regions"] = to_plain(data["regions"])
        return from_mapping(cls, data, source=source, error=ScoreError)


@dataclass
class FrameOutcome:
    """What one frame contributed (kept until all frames are done, then summed in frame order)."""

    frame: int
    status: str
    legacy: LegacyMetrics
    diagnostics: PredictionDiagnostics
    valid_gt_px: int = 0  # evaluation-grid pixels with valid GT (spec 6.3)
    grid_px: int = 0  # evaluation-grid pixels
    stats: ErrorStats | None = None
    # (set name, source, labels, per-label statistics); the label maps themselves are not kept (memory).
    regions: list[tuple[str, str, tuple[str, ...], ErrorStats]] = field(default_factory=list)


@dataclass
class FrameView:
    """One frame on the evaluation grid: GT inverse depth (1/m) and index, validity (spec 6.3), the predicted
    index (None when missing) and the region maps."""

    frame: int
    gt_invdepth: np.ndarray
    gt_index: np.ndarray
    valid: np.ndarray
    pred_index: np.ndarray | None
    regions: list[RegionMap]

    def error_pct(self, num_invdepth: int) -> np.ndarray:
        """(h, w) float32 |P - G| / N * 100 where scored; NaN elsewhere (for display only)."""
        if self.pred_index is None:
            return np.full(self.gt_index.shape, np.nan, np.float32)
        with np.errstate(invalid="ignore"):
            e = np.abs(self.pred_index - self.gt_index) / num_invdepth * 100
        return np.where(self.valid & np.isfinite(self.pred_index), e, np.nan).astype(np.float32)


class FrameInspector:
    """Rebuilds the arrays of scored frames from a results file (or a config), for reports."""

    def __init__(
        self,
        dataset: str | os.PathLike | OmniMVSDataset,
        predictions: Mapping[int, np.ndarray] | str | os.PathLike | None,
        config: ScoreConfig,
        first_frame: int,
    ) -> None:
        ds = dataset if isinstance(dataset, OmniMVSDataset) else OmniMVSDataset.open(dataset)
        source = PredictionSource.open(predictions if predictions is not None else {}, config.pred_kind)
        self.scorer = _Scorer(ds, source, config)
        self.scorer.setup(first_frame)
        self.dataset = ds

    def view(self, frame: int) -> FrameView:
        return self.scorer.view(frame)


class _Scorer:
    """Per-dataset state shared by the frames: dataset, geometry, prediction source, region computer."""

    def __init__(self, ds: OmniMVSDataset, source: PredictionSource, cfg: ScoreConfig) -> None:
        self.ds, self.source, self.cfg = ds, source, cfg
        self.index = ds.index
        self.geometry: EvalGeometry | None = None
        self.regions: RegionComputer | None = None
        self.pred_grid = cfg.pred_erp
        self.want_regions = cfg.protocol == "full" and cfg.regions.sets != "none"
        self.width = None

    def setup(self, first_frame: int) -> None:
        """Resolve the geometry from the first frame's GT shape."""
        gt_width = _recorded_gt_width(self.ds)
        eval_erp = self.cfg.eval_erp
        width = eval_erp.width if eval_erp is not None else (gt_width or ERP_PRESETS["legacy"].width)
        if gt_width is not None and width != gt_width:
            raise DatasetError(
                f"{self.ds.root / 'config.yaml'}: the GT is {gt_width} columns wide (rigsim.gt_erp), "
                f"the evaluation grid {self.cfg.grid!r} is {width}: the reference never resamples the "
                f"GT (spec 5.3); use grid 'gt' or a grid {gt_width} wide"
            )
        gt = self.ds.read_gt_invdepth(first_frame, width)
        self.width = width
        self.geometry = EvalGeometry.resolve(self.ds, eval_erp if eval_erp is not None else "gt", gt.shape)
        if self.want_regions:
            cache = None
            if self.cfg.cache:
                cache = RegionCache(Path(self.cfg.cache_dir) if self.cfg.cache_dir else default_cache_dir())
            self.regions = RegionComputer(self.ds, self.geometry, self.cfg.regions, cache)

    def score(self, frame: int) -> FrameOutcome | None:
        cfg, geo, index = self.cfg, self.geometry, self.index
        assert geo is not None
        path = self.ds.gt_path(frame, self.width)
        if not path.is_file():
            raise DatasetError(f"{path}: ground truth for frame {frame} is missing")
        gt = read_invdepth_tiff(path)
        if gt.shape != geo.gt_grid.shape:
            raise DatasetError(
                f"{path}: GT is {gt.shape[0]}x{gt.shape[1]}, the other frames' GT is "
                f"{geo.gt_grid.height}x{geo.gt_grid.width}"
            )
        gt_index, valid = gt_index_and_valid(gt, index, erp_height=geo.eval_grid.height)
        h, w = geo.shape
        raw = self.source.load(frame, (h, w) if cfg.resize == "error" else None)  # header checked before reading
        if raw is None:
            if cfg.missing == "skip":
                return None
            pred_index = np.full((h, w), np.nan, np.float32)  # 'empty': nothing covered
            diag = dataclasses.replace(PredictionDiagnostics(), missing=True)
            status = "missing_scored_empty"
        else:
            converted = to_inverse_index(raw, index)
            huge = huge_count(raw, converted, index.num_invdepth)
            pred_index, resized = fit_to_grid(converted, geo.eval_grid, cfg.resize, raw.origin, self.pred_grid)
            diag = PredictionDiagnostics.of(pred_index, index.num_invdepth, resized, huge)
            status = "scored"
            if diag.posinf or diag.neginf:
                # Policy: every non-finite pixel is 'not covered'. The reference excludes only NaN and would
                # make MAE and RMS infinite; the results carry a warning with the count.
                pred_index = np.where(np.isinf(pred_index), np.float32(np.nan), pred_index)
        leg = legacy_metrics(pred_index, gt_index, valid, index.num_invdepth)
        if raw is not None and leg.count == 0:
            status = "no_scored_pixels"
        out = FrameOutcome(frame, status, leg, diag, int(valid.sum()), int(valid.size))
        if cfg.protocol == "legacy":
            return out
        terms = self._terms(pred_index, gt_index, valid, geo.crop(gt))
        out.stats = label_stats(terms, None, 1)
        if self.regions is not None:
            maps = self._region_maps(frame, path, gt, gt_index, valid)
            stats = label_stats_many(terms, [(m.label_map, len(m.labels)) for m in maps])
            out.regions = [(m.name, m.source, m.labels, st) for m, st in zip(maps, stats)]
        return out

    def view(self, frame: int) -> FrameView:
        """The arrays behind one frame's numbers, for reports and inspection."""
        geo, index = self.geometry, self.index
        assert geo is not None
        gt = self.ds.read_gt_invdepth(frame, self.width)
        gt_index, valid = gt_index_and_valid(gt, index, erp_height=geo.eval_grid.height)
        raw = self.source.load(frame)
        pred_index = None
        if raw is not None:
            pred_index, _ = fit_to_grid(
                to_inverse_index(raw, index), geo.eval_grid, self.cfg.resize, raw.origin, self.pred_grid
            )
        maps = self._region_maps(frame, self.ds.gt_path(frame, self.width), gt, gt_index, valid) if self.regions else []
        return FrameView(frame, geo.crop(gt), gt_index, valid, pred_index, maps)

    def _region_maps(
        self, frame: int, gt_path: Path, gt: np.ndarray, gt_index: np.ndarray, valid: np.ndarray
    ) -> list[RegionMap]:
        geo = self.geometry
        digest = sha256_file(gt_path) if self.regions.cache else None
        full = gt_index if geo.gt_grid.height == geo.eval_grid.height else None  # the same map: no 2nd closing
        return self.regions.compute(frame, gt, valid, digest, full)

    def _terms(self, pred_index, gt_index, valid, gt_crop):
        index, geo = self.index, self.geometry
        gt_range, gt_range_ok = invdepth_to_range(gt_crop.astype(np.float64))
        with np.errstate(invalid="ignore"):
            gt_range_ok &= gt_range <= self.cfg.max_range_m
        # Predicted range clipped to the GT's valid range: [range at index N, max_range_m] (docs/benchmark.md).
        nearest_m = 1.0 / float(index.index_to_invdepth(index.num_invdepth))
        pred_inv = index.index_to_invdepth(
            np.nan_to_num(pred_index.astype(np.float64), nan=0.0, posinf=0.0, neginf=0.0)
        )
        pred_inv = np.clip(pred_inv, 1.0 / self.cfg.max_range_m, 1.0 / nearest_m)
        pred_range, _ = invdepth_to_range(pred_inv)
        return pixel_terms(
            pred_index, gt_index, valid, index.num_invdepth, geo.solid_angle_sr, pred_range, gt_range, gt_range_ok
        )


def _first_ten(words: Sequence[str]) -> str:
    """At most ten items of a list for a message, comma-separated, with ' ...' when there are more."""
    return ", ".join(words[:10]) + (" ..." if len(words) > 10 else "")


def _recorded_gt_width(ds: OmniMVSDataset) -> int | None:
    """The GT folder's ERP width recorded in config.yaml (rigsim.gt_erp), or None (official datasets: the GT
    folder name carries the evaluation grid's width, 640 by default, spec 1.1)."""
    grid = ds.recorded_gt_grid()
    return None if grid is None else int(grid.width)


def resolve_frames(ds: OmniMVSDataset, source: PredictionSource, frames: str | Sequence[int] | None) -> list[int]:
    """Frames to score: a split name or range ('test', '701-1000'), an explicit list, or None = every frame
    the predictions hold."""
    if frames is None:
        found = source.frames()
        if not found:
            raise ScoreError(f"{source.description}: no predictions (%05d.tiff or %05d.npy) found")
        return found
    if isinstance(frames, str):
        return ds.frames(frames)
    return [int(f) for f in frames]


def score_predictions(
    dataset: str | os.PathLike | OmniMVSDataset,
    predictions: Mapping[int, np.ndarray] | str | os.PathLike,
    frames: str | Sequence[int] | None = None,
    config: ScoreConfig | None = None,
    **overrides: Any,
) -> Results:
    """Score predictions against a dataset's GT; THE scoring function of the project.

    dataset: an OmniMVS-layout folder (or an opened OmniMVSDataset); predictions: a folder of %05d.tiff /
    %05d.npy, or {frame: (h, w) array} (numpy, or CPU torch tensors) of inverse depth (1/m) or inverse index
    (`pred_kind`); frames: split name, range, list, or None for every predicted frame; config / overrides:
    ScoreConfig fields (e.g. protocol='legacy', pred_kind='index', regions=RegionConfig(sets='none')).
    Returns `Results` (`.legacy` has the five reference numbers; `.write(path)` saves JSON and CSV).
    """
    cfg = dataclasses.replace(config or ScoreConfig(), **overrides)
    ds = dataset if isinstance(dataset, OmniMVSDataset) else OmniMVSDataset.open(dataset)
    source = PredictionSource.open(predictions, cfg.pred_kind)
    frame_list = resolve_frames(ds, source, frames)
    if not frame_list:
        raise ScoreError(f"{ds.root}: no frames to score")
    missing = [f for f in frame_list if not source.has(f)]
    if missing and cfg.missing == "error":
        shown = _first_ten([str(f) for f in missing])
        raise ScoreError(
            f"{source.description}: no prediction for {len(missing)} of {len(frame_list)} frames "
            f"({shown}); pass --missing skip|empty (missing=...) to score anyway"
        )
    scorer = _Scorer(ds, source, cfg)
    scorer.setup(frame_list[0])
    outcomes = _run(scorer, frame_list, cfg)
    return _assemble(ds, source, scorer, cfg, frame_list, missing, outcomes, requested_all=frames is None)


def _run(scorer: _Scorer, frames: list[int], cfg: ScoreConfig) -> list[FrameOutcome | None]:
    from tqdm.auto import tqdm

    bar = tqdm(total=len(frames), desc=f"omnibench {cfg.protocol}", unit="frame", disable=not cfg.progress, leave=False)
    try:
        if cfg.workers == 1:
            out = []
            for f in frames:
                out.append(scorer.score(f))
                bar.update()
            return out
        with ThreadPoolExecutor(cfg.workers) as pool:
            futures = [pool.submit(scorer.score, f) for f in frames]
            out = []
            for fut in futures:  # in frame order: the sums below do not depend on thread timing
                out.append(fut.result())
                bar.update()
            return out
    finally:
        bar.close()


def _frame_metrics(o: FrameOutcome, protocol: str) -> dict[str, Any]:
    m: dict[str, Any] = dict(o.legacy.as_dict())
    if protocol == "full" and o.stats is not None:
        full = o.stats[0].metrics()
        for k in FULL_METRICS:
            if k not in LEGACY_METRICS:
                m[k] = full[k]
        m["valid"] = int(full["valid"])
        m["count_md"] = int(full["count_md"])
    m["count"] = o.legacy.count
    return m


def _region_row(frame: int, set_name: str, label: str, st: ErrorStats) -> dict[str, Any]:
    """One frame x region label row: every metric of the label's pixels in that frame and their statistics."""
    m = st.metrics()
    metrics = {k: m[k] for k in FULL_METRICS}
    metrics.update({"count": int(m["count"]), "valid": int(m["valid"]), "count_md": int(m["count_md"])})
    return {"frame": frame, "region_set": set_name, "label": label, "metrics": metrics, "stats": st.to_dict()}


def _assemble(
    ds: OmniMVSDataset,
    source: PredictionSource,
    scorer: _Scorer,
    cfg: ScoreConfig,
    frames: list[int],
    missing: list[int],
    outcomes: list[FrameOutcome | None],
    requested_all: bool = False,
) -> Results:
    geo = scorer.geometry
    assert geo is not None
    done = [o for o in outcomes if o is not None]
    per_frame = []
    for o in done:
        row = {
            "frame": o.frame,
            "status": o.status,
            "metrics": _frame_metrics(o, cfg.protocol),
            "prediction": o.diagnostics.to_dict(),
            "gt": {
                "valid_px": o.valid_gt_px,
                "grid_px": o.grid_px,
                "valid_fraction": o.valid_gt_px / o.grid_px if o.grid_px else 0.0,
            },
        }
        if o.stats is not None:
            row["stats"] = o.stats[0].to_dict()
        per_frame.append(row)
    legacy_mean = mean_over_frames([o.legacy for o in done])
    summary: dict[str, Any] = {
        "legacy": None if legacy_mean is None else {**legacy_mean, "frames": sum(1 for o in done if o.legacy.count > 0)}
    }
    regions: dict[str, Any] = {}
    region_rows: list[dict[str, Any]] = []
    if cfg.protocol == "full":
        # Frame mean: the per-frame values of the rows above, averaged over the frames where each is defined;
        # pooled: the metrics of the summed statistics of the same rows.
        fm: dict[str, Any] = frame_mean_from_rows(per_frame)
        if legacy_mean is not None:
            fm.update(legacy_mean)
        summary["frame_mean"] = fm
        summary["pooled"] = pooled_from_rows(per_frame)
        region_rows = [
            _region_row(o.frame, name, lab, st[i])
            for o in done
            for name, _, labels, st in o.regions
            for i, lab in enumerate(labels)
        ]
        sources = {name: source for o in done for name, source, _, _ in o.regions}
        regions = _pool_regions(region_rows, sources, float(summary["pooled"]["valid"]))
    warnings = []
    if geo.gt_grid_assumed:
        warnings.append(
            f"the GT grid ({geo.gt_grid.height}x{geo.gt_grid.width}) is not recorded in config.yaml "
            "(rigsim.gt_erp); a full sphere (+-90 deg) was assumed for solid angles, latitudes and "
            "3-D points"
        )
    if missing:
        warnings.append(f"{len(missing)} frame(s) without prediction, policy '{cfg.missing}'")
    n_nonfinite = sum(o.diagnostics.posinf + o.diagnostics.neginf for o in done)
    if n_nonfinite:
        warnings.append(
            f"{n_nonfinite} infinite prediction pixel(s) were counted as not covered (the reference "
            "would let them into MAE and RMS)"
        )
    n_below = sum(o.diagnostics.below_zero for o in done)
    if n_below:
        warnings.append(
            f"{n_below} prediction pixel(s) in {sum(o.diagnostics.below_zero > 0 for o in done)} frame(s) "
            "are negative inverse depth (farther than infinity); they are scored as predicted"
        )
    n_huge = sum(o.diagnostics.huge for o in done)
    if n_huge:
        warnings.append(
            f"{n_huge} finite prediction pixel(s) were too large for a float32 inverse index and were "
            f"clamped to +-{HUGE_INDEX_FACTOR:g} N (scored, with an enormous error)"
        )
    low_gt = [o for o in done if o.grid_px and o.valid_gt_px < cfg.min_valid_gt_fraction * o.grid_px]
    if low_gt:
        shown = _first_ten([f"{o.frame} ({100 * o.valid_gt_px / o.grid_px:.2f} %)" for o in low_gt])
        warnings.append(
            f"{len(low_gt)} frame(s) have valid GT on fewer than {100 * cfg.min_valid_gt_fraction:g} % of their "
            f"ERP pixels: {shown}; their numbers rest on few pixels"
        )
    empty = [o.frame for o in done if o.status == "no_scored_pixels"]
    if empty:
        shown = _first_ten([str(f) for f in empty])
        warnings.append(
            f"{len(empty)} frame(s) have a prediction without a single scored pixel (no finite "
            f"value where the GT is valid): {shown}; they are left out of the frame means"
        )
    if requested_all:
        known = set(ds.frames(None))
        more = len(known - set(frames))
        if more:
            warnings.append(
                f"scored the {len(frames)} frame(s) that have predictions; the dataset lists {more} "
                "more: pass --frames (e.g. test) to score a split"
            )
    n_resized = sum(o.diagnostics.resized for o in done)
    if n_resized:
        warnings.append(f"{n_resized} prediction(s) were resampled onto the evaluation grid ({cfg.resize})")
    cfg_bytes = (ds.root / "config.yaml").read_bytes()
    return Results(
        protocol=cfg.protocol,
        dataset={
            "root": str(ds.root.resolve()),
            "name": ds.name,
            "config_sha256": sha256_bytes(cfg_bytes),
            "min_depth_m": ds.index.min_depth_m,
            "num_invdepth": ds.index.num_invdepth,
            "num_cameras": ds.num_cameras,
        },
        predictions={
            "source": str(Path(source.folder).resolve()) if source.folder else "memory",
            "kind": cfg.pred_kind,
        },
        geometry=geo.to_dict(),
        settings=cfg.to_dict(),
        frames={
            "requested": list(frames),
            "scored": [o.frame for o in done if o.legacy.count > 0],
            "missing": list(missing),
            "skipped": [f for f, o in zip(frames, outcomes) if o is None],
            "without_scored_pixels": [o.frame for o in done if o.legacy.count == 0],
            "low_valid_gt": [o.frame for o in low_gt],
        },
        summary=summary,
        per_frame=per_frame,
        regions=regions,
        per_frame_regions=region_rows,
        regions_unavailable=dict(scorer.regions.unavailable) if scorer.regions else {},
        warnings=warnings,
    )


def _pool_regions(rows: list[dict[str, Any]], sources: dict[str, str], total_valid: float) -> dict[str, Any]:
    """Each region label over all frames, derived from its frame x label rows (labels in first-seen order):
    `metrics` pools the pixels (`pooled_from_rows`), `frame_mean` averages each metric over the frames where
    the label has valid pixels and the metric is defined (`frame_mean_from_rows`), `frames` counts those frames."""
    grouped: dict[str, dict[str, list[dict[str, Any]]]] = {}
    for row in rows:
        grouped.setdefault(row["region_set"], {}).setdefault(row["label"], []).append(row)
    out: dict[str, Any] = {}
    for name, labels in grouped.items():
        entries = []
        for lab, lab_rows in labels.items():
            m = pooled_from_rows(lab_rows)
            present = [r for r in lab_rows if r["metrics"]["valid"] > 0]
            entries.append(
                {
                    "label": lab,
                    "count": int(m["valid"]),
                    "share": float(m["valid"] / total_valid) if total_valid > 0 else 0.0,
                    "frames": len(present),
                    "metrics": {k: m[k] for k in (*FULL_METRICS, "count", "count_md")},
                    "frame_mean": frame_mean_from_rows(present),
                }
            )
        out[name] = {"source": sources[name], "description": REGION_DESCRIPTIONS[name], "labels": entries}
    return out
