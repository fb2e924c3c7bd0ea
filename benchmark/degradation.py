"""How much a method degrades under corruption: relative degradation and ImageNet-C's corruption errors.

The robustness benchmark (`omnibench robustness`, docs/robustness.md) scores a method on a clean dataset and on
corrupted copies (corruption x severity, `benchmark.corruptions`); this module turns those scores into numbers:
- `cell_metrics`: what is kept of one scored cell (legacy and full frame means, per-region MAE and >3);
- `relative_degradation`: (E_cell - E_clean) / E_clean per error metric;
- `corruption_errors`: CE, relative CE and their means (mCE) against a baseline method;
- `regions_mean`: per region, the clean MAE beside the MAE averaged over the corrupted cells.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from .metrics import FULL_METRICS, LEGACY_METRICS

ERROR_METRICS: tuple[str, ...] = (*LEGACY_METRICS, "MAE_sa", ">3_sa", "MAE_strict", "AbsRel", "RMSE_m")
"""Metrics where lower is better: relative degradation and corruption errors are computed for these."""
MIN_BASELINE_DEGRADATION = 0.01
"""Relative CE only where the baseline's error grew by more than 1 % of its clean error per severity."""


def cell_metrics(res) -> dict[str, Any]:
    """The numbers of one scored cell: legacy (frame mean, the reference's), full (frame mean) and regions."""
    full = res.summary.get("frame_mean") or {}
    regions: dict[str, dict[str, Any]] = {}
    for set_name, reg in (res.regions or {}).items():
        regions[set_name] = {
            str(lab["label"]): {
                "share": lab.get("share"),
                **{k: (lab.get("metrics") or {}).get(k) for k in ("MAE", ">3")},
            }
            for lab in reg.get("labels", [])
        }
    return {
        "legacy": res.legacy,
        "full": {k: full.get(k) for k in FULL_METRICS if k in full},
        "regions": regions,
        "frames_scored": len(res.frames.get("scored", [])),
    }


def cell_metric(m: dict[str, Any] | None, key: str) -> float | None:
    if not m:
        return None
    v = (m.get("legacy") or {}).get(key) if key in LEGACY_METRICS else (m.get("full") or {}).get(key)
    return None if v is None or not math.isfinite(v) else float(v)


def relative_degradation(cell: dict[str, Any], clean: dict[str, Any]) -> dict[str, float | None]:
    """(E_cell - E_clean) / E_clean for every error metric (positive = worse); None when E_clean is 0."""
    out = {}
    for k in ERROR_METRICS:
        a, b = cell_metric(cell, k), cell_metric(clean, k)
        out[k] = None if a is None or b is None or b == 0 else (a - b) / b
    return out


def corruption_errors(
    cells: dict[str, dict[int, dict]],
    base_cells: dict[str, dict[int, dict]],
    clean: dict,
    base_clean: dict,
    metric: str,
) -> dict[str, Any]:
    """ImageNet-C's corruption error for one metric: CE_c = sum_s E_{c,s} / sum_s E^base_{c,s} and the relative
    CE_c = sum_s (E_{c,s} - E_clean) / sum_s (E^base_{c,s} - E^base_clean); mCE = mean over corruptions.
    A corruption whose baseline sum is 0 gets None and is left out of the mean; so does, for the relative CE,
    one the baseline does not degrade on (its summed increase at most MIN_BASELINE_DEGRADATION of its clean
    error per severity), where the ratio would divide by noise."""
    ce, rce = {}, {}
    e0, b0 = cell_metric(clean, metric), cell_metric(base_clean, metric)
    for name, by_sev in cells.items():
        sev = sorted(s for s in by_sev if s in base_cells.get(name, {}))
        e = [cell_metric(by_sev[s], metric) for s in sev]
        b = [cell_metric(base_cells[name][s], metric) for s in sev]
        if not sev or any(v is None for v in e + b):
            ce[name] = rce[name] = None
            continue
        ce[name] = sum(e) / sum(b) if sum(b) > 0 else None
        db = sum(v - b0 for v in b) if b0 is not None else None
        degraded = db is not None and db > MIN_BASELINE_DEGRADATION * len(sev) * b0
        rce[name] = (sum(v - e0 for v in e) / db) if degraded and e0 is not None else None
    mean = [v for v in ce.values() if v is not None]
    rmean = [v for v in rce.values() if v is not None]
    return {
        "metric": metric,
        "ce": ce,
        "relative_ce": rce,
        "mce": float(np.mean(mean)) if mean else None,
        "relative_mce": float(np.mean(rmean)) if rmean else None,
    }


def regions_mean(clean: dict[str, Any], cells: dict[str, dict[int, dict]]) -> dict[str, dict[str, dict]]:
    """Per region set and label: share and MAE of the clean run, and the MAE averaged over every corrupted cell."""
    out: dict[str, dict[str, dict]] = {}
    for set_name, labels in (clean.get("regions") or {}).items():
        out[set_name] = {}
        for label, v in labels.items():
            vals = [
                c["regions"][set_name][label]["MAE"]
                for sev in cells.values()
                for c in sev.values()
                if (c.get("regions") or {}).get(set_name, {}).get(label, {}).get("MAE") is not None
            ]
            out[set_name][label] = {
                "share": v.get("share"),
                "clean": v.get("MAE"),
                "corrupted": float(np.mean(vals)) if vals else None,
            }
    return out


# The robustness document's CSV files
def _fmt_csv(v: Any) -> str:
    return "" if v is None else (f"{v:.6g}" if isinstance(v, float) else str(v))


def summary_csv(doc: dict[str, Any]) -> str:
    """robustness.csv of a robustness document (`omnibench robustness`): per method the clean row and one row per
    corruption and severity, with every metric and the relative degradation of the error metrics."""
    full_keys = [k for k in FULL_METRICS if k not in LEGACY_METRICS]
    head = ["method", "corruption", "severity", *LEGACY_METRICS, *full_keys, *[f"rel_{k}" for k in ERROR_METRICS]]
    lines = [",".join(head)]
    for method, md in doc["methods"].items():
        rows = [("clean", "0", md["clean"], {})]
        rows += [(name, s, m, m["relative_degradation"]) for name, sev in md["cells"].items() for s, m in sev.items()]
        for name, s, m, rel in rows:
            vals = [cell_metric(m, k) for k in LEGACY_METRICS] + [(m.get("full") or {}).get(k) for k in full_keys]
            lines.append(
                ",".join(
                    [method, name, str(s)] + [_fmt_csv(v) for v in vals] + [_fmt_csv(rel.get(k)) for k in ERROR_METRICS]
                )
            )
    return "\n".join(lines) + "\n"


def regions_csv(doc: dict[str, Any]) -> str:
    """robustness_regions.csv: per method, corruption and severity, every region label's share, MAE and >3."""
    lines = ["method,corruption,severity,region_set,label,share,MAE,>3"]
    for method, md in doc["methods"].items():
        rows = [("clean", "0", md["clean"])] + [(n, s, m) for n, sev in md["cells"].items() for s, m in sev.items()]
        for name, s, m in rows:
            for set_name, labels in (m.get("regions") or {}).items():
                for label, v in labels.items():
                    lines.append(
                        ",".join(
                            [
                                method,
                                name,
                                str(s),
                                set_name,
                                f'"{label}"',
                                _fmt_csv(v.get("share")),
                                _fmt_csv(v.get("MAE")),
                                _fmt_csv(v.get(">3")),
                            ]
                        )
                    )
    return "\n".join(lines) + "\n"


__all__ = [
    "ERROR_METRICS",
    "MIN_BASELINE_DEGRADATION",
    "cell_metric",
    "cell_metrics",
    "corruption_errors",
    "regions_csv",
    "regions_mean",
    "relative_degradation",
    "summary_csv",
]
