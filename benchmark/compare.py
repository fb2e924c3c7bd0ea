"""Regression gate: compare two results files metric by metric, region by region, with paired bootstrap
confidence intervals over frames.

A metric is *worse beyond tolerance* when it is worse than the baseline by more than
max(absolute tolerance of that metric, relative tolerance * |baseline|); "worse" is larger for errors
and smaller for coverage and the delta accuracies (`benchmark.metrics.HIGHER_IS_BETTER`). Two gates:

* `mean` (the default, the rule omnibench has always applied): a gated number regresses when it is worse
  beyond tolerance;
* `significant`: it must also be worse with the bootstrap interval of the change excluding zero, so that
  noise on a few test frames does not fire the gate while a real change confined to a few frames or one
  region does.

A metric that the baseline has and the new results lack (or that became undefined) fails either gate.
Region labels with fewer valid pixels than `min_region_pixels` (in either file) are shown but not gated.

The interval: frames are resampled with replacement (`Bootstrap.resamples` times, seeded, the same
resamples for every number of a comparison: paired, since both files scored the same frames). A summary
number (a mean over frames) is recomputed as the mean of the resampled frames' per-frame changes; a
region number (pooled over the pixels of all frames) from the resampled frames' additive statistics
(`per_frame_regions`), new and baseline on the same resample. The interval is the central `confidence`
range of the resampled changes (percentile bootstrap).

Results are only comparable when they scored the same thing: same protocol, dataset config, index scale,
evaluation grid and frames (else `ResultsError`, unless told otherwise). The frames are those evaluated
(`frames.scored` and `frames.without_scored_pixels`): a run that covered nothing is compared, and regresses,
instead of being "not comparable".

Every number the gate reports must come from the rows it is gated with: each file's summary (legacy and frame
means, pooled) and each region label's pooled numbers are recomputed from its per-frame rows, and a file whose
rows do not give its numbers (edited, or rows copied from another file) is refused (`ResultsError`) instead of
letting the bootstrap of the copied rows hide a change of the summary.

Memory is bounded: the resamples are drawn in chunks (`CHUNK_ELEMENTS`) and only each gated number's resampled
changes are kept; a request whose kept values exceed `BOOTSTRAP_MEMORY_BYTES` is refused with the number of
resamples that fit.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Literal

import numpy as np

from omnicore.errors import UserError

from .metrics import FULL_METRICS, HIGHER_IS_BETTER, LEGACY_METRICS, ErrorStats
from .results import Results, ResultsError, frame_mean_from_rows, pooled_from_rows

DEFAULT_REGION_METRICS: tuple[str, ...] = (*LEGACY_METRICS, "coverage")
NUMERIC_SLACK = 1e-12
"""Differences below this are float noise, never a regression."""
GATES: tuple[str, ...] = ("mean", "significant")
Gate = Literal["mean", "significant"]
KNOWN_METRICS: frozenset[str] = frozenset(FULL_METRICS)
MAX_RESAMPLES = 1_000_000
CHUNK_ELEMENTS = 1 << 22
"""Most values of one block of bootstrap work (draws, counts, summed statistics): 32 MiB of float64."""
BOOTSTRAP_MEMORY_BYTES = 1 << 30
"""Most memory the kept resampled changes (resamples x gated numbers x 8 bytes) may take."""
ROW_MATCH_REL, ROW_MATCH_ABS = 1e-4, 1e-6
"""How closely a file's numbers must match those recomputed from its rows (float32 sums of the legacy protocol
differ from float64 means in the last digits; a copied or edited row differs by far more)."""


class CompareError(UserError, ValueError):
    """A comparison option that cannot be used (tolerance, gate, bootstrap settings); names the option."""


def _check_tolerance(option: str, value: float) -> float:
    if not isinstance(value, (int, float)) or isinstance(value, bool) or math.isnan(value) or math.isinf(value):
        raise CompareError(f"{option}: expected a finite number >= 0, got {value!r}")
    if value < 0:
        raise CompareError(f"{option}: expected a number >= 0 (the allowed worsening), got {value!r}")
    return float(value)


@dataclass(frozen=True)
class Tolerance:
    """abs_tol: allowed worsening in the metric's own unit (percent for the index metrics); rel_tol: as a
    fraction of the baseline value; per_metric: absolute tolerances by metric name, overriding abs_tol.
    Every value must be finite and >= 0, every name a metric of `benchmark.metrics.FULL_METRICS`."""

    abs_tol: float = 0.0
    rel_tol: float = 0.0
    per_metric: dict[str, float] = field(default_factory=dict)

    def __post_init__(self) -> None:
        _check_tolerance("--tolerance", self.abs_tol)
        _check_tolerance("--rel-tolerance", self.rel_tol)
        for name, value in self.per_metric.items():
            if name not in KNOWN_METRICS:
                raise CompareError(
                    f"--metric-tolerance {name}={value}: unknown metric {name!r}; expected one of "
                    f"{', '.join(FULL_METRICS)}"
                )
            _check_tolerance(f"--metric-tolerance {name}", value)

    def allowed(self, metric: str, baseline: float) -> float:
        return max(self.per_metric.get(metric, self.abs_tol), self.rel_tol * abs(baseline)) + NUMERIC_SLACK


@dataclass(frozen=True)
class Bootstrap:
    """Paired bootstrap over frames: `resamples` draws (0: no intervals), seeded by `seed`, central
    `confidence` interval."""

    resamples: int = 2000
    seed: int = 0
    confidence: float = 0.95

    def __post_init__(self) -> None:
        if not isinstance(self.resamples, int) or isinstance(self.resamples, bool) or self.resamples < 0:
            raise CompareError(f"--resamples: expected an integer >= 0, got {self.resamples!r}")
        if self.resamples > MAX_RESAMPLES:
            raise CompareError(f"--resamples: expected at most {MAX_RESAMPLES}, got {self.resamples}")
        if not isinstance(self.seed, int) or isinstance(self.seed, bool) or not 0 <= self.seed < 2**63:
            raise CompareError(f"--seed: expected an integer from 0 to 2**63 - 1, got {self.seed!r}")
        if not (isinstance(self.confidence, (int, float)) and 0 < self.confidence < 1):
            raise CompareError(f"--confidence: expected a number between 0 and 1, got {self.confidence!r}")


@dataclass(frozen=True)
class Delta:
    """One compared number. where: 'summary' or 'region_set=label'; ci: bootstrap interval of new - baseline
    (None when not available); worse_beyond_tolerance: the mean rule's verdict; regressed: the gate's."""

    where: str
    metric: str
    baseline: float | None
    new: float | None
    gated: bool
    regressed: bool
    note: str = ""
    ci: tuple[float, float] | None = None
    worse_beyond_tolerance: bool = False

    @property
    def delta(self) -> float | None:
        if self.baseline is None or self.new is None:
            return None
        return self.new - self.baseline

    @property
    def significant(self) -> bool | None:
        """Whether the interval excludes zero on the worse side (None without an interval)."""
        if self.ci is None:
            return None
        lo, hi = self.ci
        return hi < 0 if self.metric in HIGHER_IS_BETTER else lo > 0


@dataclass
class Comparison:
    deltas: list[Delta]
    notes: list[str]
    gate: str = "mean"
    bootstrap: Bootstrap | None = None
    frames: int = 0

    @property
    def regressions(self) -> list[Delta]:
        return [d for d in self.deltas if d.regressed]

    @property
    def passed(self) -> bool:
        return not self.regressions


def _check_comparable(new: Results, base: Results, allow_frame_mismatch: bool) -> list[str]:
    notes = []
    pairs = [
        ("protocol", new.protocol, base.protocol),
        ("dataset config", new.dataset.get("config_sha256"), base.dataset.get("config_sha256")),
        ("index scale (num_invdepth)", new.dataset.get("num_invdepth"), base.dataset.get("num_invdepth")),
        ("evaluation grid", new.geometry.get("eval_grid"), base.geometry.get("eval_grid")),
    ]
    for what, a, b in pairs:
        if a != b:
            raise ResultsError(f"results are not comparable: {what} differs (new {a!r}, baseline {b!r})")
    fa, fb = _evaluated(new), _evaluated(base)
    if fa != fb:
        msg = f"evaluated frames differ (new {len(fa)}, baseline {len(fb)})"
        if not allow_frame_mismatch:
            raise ResultsError(f"results are not comparable: {msg}; pass --allow-frame-mismatch to compare anyway")
        notes.append(msg + "; intervals use the frames both scored")
    if new.dataset.get("name") != base.dataset.get("name"):
        notes.append(f"dataset folder names differ: {new.dataset.get('name')} vs {base.dataset.get('name')}")
    return notes


def _evaluated(res: Results) -> list[int]:
    """The frames a results file evaluated: scored, and those whose prediction covered no pixel."""
    return sorted(set(res.frames.get("scored", [])) | set(res.frames.get("without_scored_pixels", [])))


def _differs(claimed, derived) -> bool:
    if claimed is None or derived is None:
        return (claimed is None) != (derived is None)
    if math.isnan(claimed) or math.isnan(derived):
        return math.isnan(claimed) != math.isnan(derived)
    return abs(claimed - derived) > ROW_MATCH_ABS + ROW_MATCH_REL * abs(derived)


def check_rows_match(res: Results, name: str, region_metrics: tuple[str, ...] = DEFAULT_REGION_METRICS) -> None:
    """Refuse a results file whose summary or region numbers are not those of its own per-frame rows (a
    `ResultsError` naming the file, the field, the claimed and the recomputed value)."""

    def refuse(field_name: str, claimed, derived) -> None:
        raise ResultsError(
            f"{name}: field '{field_name}' is {claimed!r} but its per-frame rows give {derived!r}: the rows do "
            "not come from these numbers (edited, or copied from another file?); score again"
        )

    rows = [r for r in res.per_frame if isinstance(r.get("metrics"), dict)]
    if not rows:
        return
    leg = res.summary.get("legacy") or {}
    derived = frame_mean_from_rows(rows, tuple(k for k in LEGACY_METRICS if k in leg))
    for k, v in derived.items():
        if _differs(leg.get(k), v):
            refuse(f"summary.legacy.{k}", leg.get(k), v)
    fm = res.summary.get("frame_mean") or {}
    derived = frame_mean_from_rows(rows, tuple(k for k in FULL_METRICS if k in fm))
    for k, v in derived.items():
        if _differs(fm.get(k), v):
            refuse(f"summary.frame_mean.{k}", fm.get(k), v)
    pooled = res.summary.get("pooled") or {}
    with_stats = [r for r in rows if isinstance(r.get("stats"), dict)]
    if pooled and len(with_stats) == len(rows):
        derived = pooled_from_rows(with_stats)
        for k in FULL_METRICS:
            if k in pooled and _differs(pooled[k], derived.get(k)):
                refuse(f"summary.pooled.{k}", pooled[k], derived.get(k))
    by_label: dict[tuple[str, str], list[dict]] = {}
    for row in res.per_frame_regions:
        by_label.setdefault((row["region_set"], row["label"]), []).append(row)
    if not by_label:
        return
    for set_name, rs in res.regions.items():
        for j, lab in enumerate(rs.get("labels", [])):
            label_rows = by_label.get((set_name, lab["label"]))
            if label_rows is None:
                continue
            derived = pooled_from_rows(label_rows)
            for k in region_metrics:
                if k in lab["metrics"] and _differs(lab["metrics"][k], derived.get(k)):
                    refuse(f"regions.{set_name}.labels[{j}].metrics.{k}", lab["metrics"][k], derived.get(k))


class _Resampler:
    """The bootstrap of one comparison: `resamples` draws of the common frames with replacement (one seeded
    stream, drawn in chunks of at most CHUNK_ELEMENTS values), and for every gated number the resampled changes
    new - baseline, computed chunk by chunk so that memory stays bounded whatever `resamples` is."""

    def __init__(
        self, new: Results, base: Results, boot: Bootstrap, summary_metrics: list[str], region_metrics: tuple[str, ...]
    ) -> None:
        nf = {r["frame"]: r for r in new.per_frame}
        bf = {r["frame"]: r for r in base.per_frame}
        self.frames = [f for f in bf if f in nf]
        self.new_rows, self.base_rows = nf, bf
        self.boot = boot
        self._new, self._base = new, base
        self.samples: dict[tuple[str, ...], np.ndarray] = {}
        self.active = boot.resamples > 0 and len(self.frames) >= 2
        self.with_regions = bool(new.per_frame_regions and base.per_frame_regions)
        if self.active:
            self._run(summary_metrics, region_metrics)

    def _interval(self, samples: np.ndarray | None) -> tuple[float, float] | None:
        if samples is None:
            return None
        samples = samples[np.isfinite(samples)]
        if samples.size < max(10, self.boot.resamples // 2):
            return None
        a = (1 - self.boot.confidence) / 2
        lo, hi = np.quantile(samples, [a, 1 - a])
        return float(lo), float(hi)

    def _deltas(self, metric: str) -> np.ndarray:
        """Per-frame changes of a metric over the common frames (NaN where either row lacks it)."""
        d = np.full(len(self.frames), np.nan)
        for i, f in enumerate(self.frames):
            a, b = self.new_rows[f]["metrics"].get(metric), self.base_rows[f]["metrics"].get(metric)
            if a is not None and b is not None:
                d[i] = float(a) - float(b)
        return d

    def _stats(self) -> dict[tuple[str, str], tuple[np.ndarray, np.ndarray]]:
        """(set, label) -> ((F, 20) new statistics, (F, 20) baseline statistics) over the common frames."""
        pos = {f: i for i, f in enumerate(self.frames)}
        names = ErrorStats.zeros().to_dict().keys()
        out: dict[tuple[str, str], tuple[np.ndarray, np.ndarray]] = {}
        for which, res in ((0, self._new), (1, self._base)):
            for row in res.per_frame_regions:
                i = pos.get(row["frame"])
                if i is None:
                    continue
                key = (row["region_set"], row["label"])
                if key not in out:
                    out[key] = (np.zeros((len(self.frames), len(names))), np.zeros((len(self.frames), len(names))))
                out[key][which][i] = [row["stats"][k] for k in names]
        return out

    def _count_chunks(self):
        """(rows, F) float64 counts of how often each common frame is drawn, chunk after chunk of one stream."""
        n, total = len(self.frames), self.boot.resamples
        rng = np.random.default_rng(self.boot.seed)
        step = max(1, CHUNK_ELEMENTS // n)
        for start in range(0, total, step):
            m = min(step, total - start)
            idx = rng.integers(0, n, size=(m, n))
            flat = (idx + (np.arange(m, dtype=np.int64) * n)[:, None]).ravel()
            yield np.bincount(flat, minlength=m * n).reshape(m, n).astype(np.float64)

    def _run(self, summary_metrics: list[str], region_metrics: tuple[str, ...]) -> None:
        deltas = {}
        for k in summary_metrics:
            d = self._deltas(k)
            if np.isfinite(d).sum() >= 2:
                deltas[k] = d
        stats = self._stats() if self.with_regions and region_metrics else {}
        keys = list(stats)
        numbers = len(deltas) + len(keys) * len(region_metrics)
        need = self.boot.resamples * numbers * 8
        if need > BOOTSTRAP_MEMORY_BYTES:
            fit = max(BOOTSTRAP_MEMORY_BYTES // (numbers * 8), 0)
            raise CompareError(
                f"--resamples {self.boot.resamples}: the intervals of {numbers} numbers would keep "
                f"{need / 2**30:.1f} GiB of resampled changes, more than {BOOTSTRAP_MEMORY_BYTES / 2**30:g} GiB; "
                f"at most {fit} resamples fit (or gate fewer region numbers: --no-regions)"
            )
        parts: dict[tuple[str, ...], list[np.ndarray]] = {}
        stacked = np.concatenate([np.concatenate(stats[k], axis=1) for k in keys], axis=1) if keys else None
        names = list(ErrorStats.zeros().to_dict())
        for counts in self._count_chunks():
            for k, d in deltas.items():
                ok = np.isfinite(d)
                c = counts[:, ok]
                with np.errstate(invalid="ignore", divide="ignore"):
                    parts.setdefault(("summary", k), []).append((c @ d[ok]) / c.sum(axis=1))
            if stacked is None:
                continue
            sub = max(1, CHUNK_ELEMENTS // stacked.shape[1])
            for start in range(0, counts.shape[0], sub):
                block = counts[start : start + sub]
                sums = (block @ stacked).reshape(block.shape[0], len(keys), 2, -1)
                for i, key in enumerate(keys):
                    new_m, base_m = (
                        ErrorStats(**{name: sums[:, i, w, j] for j, name in enumerate(names)}).metric_arrays()
                        for w in (0, 1)
                    )
                    for metric in region_metrics:
                        parts.setdefault((*key, metric), []).append(new_m[metric] - base_m[metric])
        self.samples = {k: np.concatenate(v) for k, v in parts.items()}

    def summary_ci(self, metric: str) -> tuple[float, float] | None:
        """Interval of the change of a frame mean: resampled weighted mean of per-frame changes."""
        return self._interval(self.samples.get(("summary", metric))) if self.active else None

    def region_ci(self, set_name: str, label: str, metric: str) -> tuple[float, float] | None:
        """Interval of the change of a pooled region number: both files' statistics summed over each resample."""
        if not self.active or not self.with_regions:
            return None
        return self._interval(self.samples.get((set_name, label, metric)))


def _judge(
    where: str, metric: str, b, n, tol: Tolerance, gated: bool, gate: str, ci: tuple[float, float] | None
) -> Delta:
    if b is None:
        return Delta(where, metric, None, n, False, False, "undefined in baseline", ci)
    if n is None:
        return Delta(where, metric, b, None, gated, gated, "undefined or missing in new results", ci, gated)
    worse = (b - n) if metric in HIGHER_IS_BETTER else (n - b)
    if math.isnan(worse):
        return Delta(where, metric, b, n, gated, gated, "not a number", ci, gated)
    beyond = gated and worse > tol.allowed(metric, b)
    d = Delta(where, metric, b, n, gated, beyond, "", ci, beyond)
    if gate == "significant" and beyond:
        if ci is None:
            return Delta(where, metric, b, n, gated, True, "no interval (too few frames): mean rule", ci, beyond)
        return Delta(
            where, metric, b, n, gated, bool(d.significant), "" if d.significant else "not significant", ci, beyond
        )
    return d


def compare_results(
    new: Results,
    base: Results,
    tol: Tolerance | None = None,
    region_metrics: tuple[str, ...] = DEFAULT_REGION_METRICS,
    min_region_pixels: int = 1000,
    gate_regions: bool = True,
    allow_frame_mismatch: bool = False,
    gate: Gate = "mean",
    bootstrap: Bootstrap | None = None,
    names: tuple[str, str] = ("new results", "baseline"),
) -> Comparison:
    """Every summary metric, and `region_metrics` of every region label, new vs baseline, with bootstrap
    intervals (`bootstrap`, default 2000 resamples, seed 0; Bootstrap(resamples=0) for none). `names` (the
    files, for messages): a file whose numbers do not come from its own rows is refused (`check_rows_match`)."""
    tol = tol or Tolerance()
    boot = bootstrap or Bootstrap()
    if gate not in GATES:
        raise CompareError(f"--gate: expected one of {', '.join(GATES)}, got {gate!r}")
    if min_region_pixels < 0:
        raise CompareError(f"--min-region-pixels: expected an integer >= 0, got {min_region_pixels}")
    unknown = [k for k in region_metrics if k not in KNOWN_METRICS]
    if unknown:
        raise CompareError(f"region metrics: unknown metric(s) {unknown}; expected names of {', '.join(FULL_METRICS)}")
    notes = _check_comparable(new, base, allow_frame_mismatch)
    check_rows_match(new, names[0], region_metrics)
    check_rows_match(base, names[1], region_metrics)
    bl, nl = base.summary.get("legacy") or {}, new.summary.get("legacy") or {}
    bf, nf = base.summary.get("frame_mean") or {}, new.summary.get("frame_mean") or {}
    summary_metrics = list(LEGACY_METRICS) + [
        k for k in FULL_METRICS if k not in LEGACY_METRICS and (k in bf or k in nf)
    ]
    rs = _Resampler(new, base, boot, summary_metrics, region_metrics if base.regions else ())
    if (
        gate == "significant"
        and base.regions
        and gate_regions
        and not (new.per_frame_regions and base.per_frame_regions)
    ):
        notes.append(
            "a results file has no per-frame region rows (scored before omnibench 0.2): region "
            "numbers are gated by the mean rule"
        )
    deltas: list[Delta] = []
    # Summary: the five reference numbers, then (full protocol) every other frame-mean metric.
    for k in summary_metrics:
        b, n = (bl.get(k), nl.get(k)) if k in LEGACY_METRICS else (bf.get(k), nf.get(k))
        deltas.append(_judge("summary", k, b, n, tol, True, gate, rs.summary_ci(k)))
    for set_name, brs in base.regions.items():
        nrs = new.regions.get(set_name)
        new_labels = {lab["label"]: lab for lab in (nrs or {}).get("labels", [])}
        for blab in brs.get("labels", []):
            nlab = new_labels.get(blab["label"])
            where = f"{set_name}={blab['label']}"
            big = blab["count"] >= min_region_pixels and (nlab is None or nlab["count"] >= min_region_pixels)
            for k in region_metrics:
                nval = None if nlab is None else nlab["metrics"].get(k)
                ci = rs.region_ci(set_name, blab["label"], k) if nlab is not None else None
                deltas.append(_judge(where, k, blab["metrics"].get(k), nval, tol, gate_regions and big, gate, ci))
    extra = sorted(set(new.regions) - set(base.regions))
    if extra:
        notes.append(f"region sets only in the new results (not gated): {extra}")
    return Comparison(deltas, notes, gate, boot, len(rs.frames))


def format_comparison(cmp: Comparison, show_all: bool = False) -> str:
    """A table of deltas: all summary rows; region rows that regressed, or all of them with show_all."""
    conf = f"{cmp.bootstrap.confidence * 100:g}% CI" if cmp.bootstrap else "CI"
    lines = [f"{'where':34}{'metric':>12}{'baseline':>12}{'new':>12}{'delta':>12}{conf:>22}  status"]

    def fmt(v):
        return f"{'-':>12}" if v is None else f"{v:>12.4f}"

    for d in cmp.deltas:
        if d.where != "summary" and not (show_all or d.regressed):
            continue
        status = "REGRESSED" if d.regressed else ("ok" if d.gated else "not gated")
        if d.note:
            status += f" ({d.note})"
        ci = f"{'-':>22}" if d.ci is None else f"{f'[{d.ci[0]:+.4f}, {d.ci[1]:+.4f}]':>22}"
        lines.append(f"{d.where[:34]:34}{d.metric:>12}{fmt(d.baseline)}{fmt(d.new)}{fmt(d.delta)}{ci}  {status}")
    n_reg = len(cmp.regressions)
    n_gated = sum(d.gated for d in cmp.deltas)
    lines += [f"note: {n}" for n in cmp.notes]
    if cmp.bootstrap and cmp.bootstrap.resamples:
        lines.append(
            f"intervals: paired bootstrap over {cmp.frames} frames, {cmp.bootstrap.resamples} resamples, "
            f"seed {cmp.bootstrap.seed}"
        )
    lines.append(f"{n_reg} regression(s) among {n_gated} gated numbers ({len(cmp.deltas)} compared, gate {cmp.gate})")
    return "\n".join(lines)


def comparison_to_dict(cmp: Comparison) -> dict:
    """The comparison as plain data (for the HTML report and scripts)."""
    return {
        "gate": cmp.gate,
        "frames": cmp.frames,
        "notes": list(cmp.notes),
        "bootstrap": None
        if cmp.bootstrap is None
        else {"resamples": cmp.bootstrap.resamples, "seed": cmp.bootstrap.seed, "confidence": cmp.bootstrap.confidence},
        "deltas": [
            {
                "where": d.where,
                "metric": d.metric,
                "baseline": d.baseline,
                "new": d.new,
                "delta": d.delta,
                "ci": None if d.ci is None else list(d.ci),
                "gated": d.gated,
                "regressed": d.regressed,
                "significant": d.significant,
                "note": d.note,
            }
            for d in cmp.deltas
        ],
    }
