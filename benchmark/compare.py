"""Regression gate: compare two results files metric by metric, region by region.

A metric regresses when it is worse than the baseline by more than its tolerance,
max(absolute tolerance of that metric, relative tolerance * |baseline|); "worse" is larger for errors
and smaller for coverage and the delta accuracies (`benchmark.metrics.HIGHER_IS_BETTER`). A metric that
the baseline has and the new results lack (or that became undefined) also fails the gate. Region labels
with fewer valid pixels than `min_region_pixels` (in either file) are shown but not gated: a handful of
pixels is noise.

Results are only comparable when they scored the same thing: same protocol, dataset config, index scale,
evaluation grid and frames (else `ResultsError`, unless told otherwise).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from .metrics import FULL_METRICS, HIGHER_IS_BETTER, LEGACY_METRICS
from .results import Results, ResultsError

DEFAULT_REGION_METRICS: tuple[str, ...] = (*LEGACY_METRICS, "coverage")
NUMERIC_SLACK = 1e-12
"""Differences below this are float noise, never a regression."""


@dataclass(frozen=True)
class Tolerance:
    """abs_tol: allowed worsening in the metric's own unit (percent for the index metrics); rel_tol: as a
    fraction of the baseline value; per_metric: absolute tolerances by metric name, overriding abs_tol."""

    abs_tol: float = 0.0
    rel_tol: float = 0.0
    per_metric: dict[str, float] = field(default_factory=dict)

    def allowed(self, metric: str, baseline: float) -> float:
        return max(self.per_metric.get(metric, self.abs_tol), self.rel_tol * abs(baseline)) + NUMERIC_SLACK


@dataclass(frozen=True)
class Delta:
    """One compared number. where: 'summary' or 'region_set=label'; worse_by > 0 means worse."""

    where: str
    metric: str
    baseline: float | None
    new: float | None
    gated: bool
    regressed: bool
    note: str = ""

    @property
    def delta(self) -> float | None:
        if self.baseline is None or self.new is None:
            return None
        return self.new - self.baseline


@dataclass
class Comparison:
    deltas: list[Delta]
    notes: list[str]

    @property
    def regressions(self) -> list[Delta]:
        return [d for d in self.deltas if d.regressed]

    @property
    def passed(self) -> bool:
        return not self.regressions


def _check_comparable(new: Results, base: Results, allow_frame_mismatch: bool) -> list[str]:
    notes = []
    pairs = [("protocol", new.protocol, base.protocol),
             ("dataset config", new.dataset.get("config_sha256"), base.dataset.get("config_sha256")),
             ("index scale (num_invdepth)", new.dataset.get("num_invdepth"), base.dataset.get("num_invdepth")),
             ("evaluation grid", new.geometry.get("eval_grid"), base.geometry.get("eval_grid"))]
    for what, a, b in pairs:
        if a != b:
            raise ResultsError(f"results are not comparable: {what} differs (new {a!r}, baseline {b!r})")
    fa, fb = new.frames.get("scored", []), base.frames.get("scored", [])
    if fa != fb:
        msg = f"scored frames differ (new {len(fa)}, baseline {len(fb)})"
        if not allow_frame_mismatch:
            raise ResultsError(f"results are not comparable: {msg}; pass --allow-frame-mismatch to compare anyway")
        notes.append(msg)
    if new.dataset.get("name") != base.dataset.get("name"):
        notes.append(f"dataset folder names differ: {new.dataset.get('name')} vs {base.dataset.get('name')}")
    return notes


def _judge(where: str, metric: str, b, n, tol: Tolerance, gated: bool) -> Delta:
    if b is None:
        return Delta(where, metric, None, n, False, False, "undefined in baseline")
    if n is None:
        return Delta(where, metric, b, None, gated, gated, "undefined or missing in new results")
    worse = (b - n) if metric in HIGHER_IS_BETTER else (n - b)
    if math.isnan(worse):
        return Delta(where, metric, b, n, gated, gated, "not a number")
    return Delta(where, metric, b, n, gated, gated and worse > tol.allowed(metric, b))


def compare_results(new: Results, base: Results, tol: Tolerance | None = None,
                    region_metrics: tuple[str, ...] = DEFAULT_REGION_METRICS, min_region_pixels: int = 1000,
                    gate_regions: bool = True, allow_frame_mismatch: bool = False) -> Comparison:
    """Every summary metric, and `region_metrics` of every region label, new vs baseline."""
    tol = tol or Tolerance()
    notes = _check_comparable(new, base, allow_frame_mismatch)
    deltas: list[Delta] = []
    # Summary: the five reference numbers, then (full protocol) every other frame-mean metric.
    bl, nl = base.summary.get("legacy") or {}, new.summary.get("legacy") or {}
    for k in LEGACY_METRICS:
        deltas.append(_judge("summary", k, bl.get(k), nl.get(k), tol, True))
    bf, nf = base.summary.get("frame_mean") or {}, new.summary.get("frame_mean") or {}
    for k in FULL_METRICS:
        if k not in LEGACY_METRICS and (k in bf or k in nf):
            deltas.append(_judge("summary", k, bf.get(k), nf.get(k), tol, True))
    for set_name, brs in base.regions.items():
        nrs = new.regions.get(set_name)
        new_labels = {lab["label"]: lab for lab in (nrs or {}).get("labels", [])}
        for blab in brs.get("labels", []):
            nlab = new_labels.get(blab["label"])
            where = f"{set_name}={blab['label']}"
            big = blab["count"] >= min_region_pixels and (nlab is None or nlab["count"] >= min_region_pixels)
            for k in region_metrics:
                nval = None if nlab is None else nlab["metrics"].get(k)
                deltas.append(_judge(where, k, blab["metrics"].get(k), nval, tol, gate_regions and big))
    extra = sorted(set(new.regions) - set(base.regions))
    if extra:
        notes.append(f"region sets only in the new results (not gated): {extra}")
    return Comparison(deltas, notes)


def format_comparison(cmp: Comparison, show_all: bool = False) -> str:
    """A table of deltas: all summary rows; region rows that regressed, or all of them with show_all."""
    lines = [f"{'where':34}{'metric':>12}{'baseline':>12}{'new':>12}{'delta':>12}  status"]

    def fmt(v):
        return f"{'-':>12}" if v is None else f"{v:>12.4f}"

    for d in cmp.deltas:
        if d.where != "summary" and not (show_all or d.regressed):
            continue
        status = "REGRESSED" if d.regressed else ("ok" if d.gated else "not gated")
        if d.note:
            status += f" ({d.note})"
        lines.append(f"{d.where[:34]:34}{d.metric:>12}{fmt(d.baseline)}{fmt(d.new)}{fmt(d.delta)}  {status}")
    n_reg = len(cmp.regressions)
    n_gated = sum(d.gated for d in cmp.deltas)
    lines += [f"note: {n}" for n in cmp.notes]
    lines.append(f"{n_reg} regression(s) among {n_gated} gated numbers ({len(cmp.deltas)} compared)")
    return "\n".join(lines)
