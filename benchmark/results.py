"""The results file: a versioned JSON schema, its CSV tables and its text tables.

Schema `omnibench-results/1` (docs/benchmark.md "Results file" lists every field):

    schema, protocol, dataset{root, name, config_sha256, min_depth_m, num_invdepth, num_cameras},
    predictions{source, kind}, geometry{eval_grid, gt_grid, gt_grid_assumed, crop_start_row, ...},
    settings{...the ScoreConfig...}, frames{requested, scored, missing, skipped, without_scored_pixels,
    low_valid_gt}, summary{legacy, frame_mean, pooled},
    per_frame[{frame, status, metrics, prediction, gt{valid_px, grid_px, valid_fraction}, stats}],
    regions{set: {source, description, labels[{label, count, share, frames, metrics (pooled), frame_mean}]}},
    per_frame_regions[{frame, region_set, label, metrics, stats}], regions_unavailable{set: why},
    warnings[...], software{...}

`stats` are the additive sufficient statistics of a row (`benchmark.metrics.ErrorStats`): every pooled
number is derived from the rows (`pooled_from_rows`), every frame mean is the mean of the rows' values
(`frame_mean_from_rows`).

`frames.low_valid_gt` lists the frames whose share of evaluation-grid pixels with valid GT is below
`settings.min_valid_gt_fraction` (1 % by default; a warning names them too): their numbers rest on few pixels.
Files written before these fields existed read back with an empty list.

Metric values are floats or null (undefined: no pixel to average over). Keys are written in the order
above and the file holds no time stamp, so the same scoring gives the same bytes.
"""

from __future__ import annotations

import csv
import io
import json
import os
import platform
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from omnicore.errors import UserError
from omnicore.files import atomic_write_bytes

from .metrics import FULL_METRICS, LEGACY_METRICS, ErrorStats

SCHEMA = "omnibench-results/1"
STATUSES = ("scored", "no_scored_pixels", "missing_scored_empty")


class ResultsError(UserError, ValueError):
    """A results file that cannot be used; the message names the file and the field."""


ROW_METRIC_KEYS: tuple[str, ...] = (*FULL_METRICS, "count", "valid", "count_md")
"""Keys of a full-protocol row's `metrics` (every metric and the three pixel counts)."""


def pooled_from_rows(rows: list[dict[str, Any]]) -> dict[str, float | None]:
    """Pool rows' pixels: the metrics of the sum of their additive statistics (`stats`), summed in row order.

    The results' `summary.pooled` is this over `per_frame`, and each region label's pooled `metrics` this
    over the label's rows of `per_frame_regions`."""
    total = ErrorStats.zeros()
    for row in rows:
        total = total + ErrorStats.from_dict(row["stats"])
    m = total.metrics()
    return {k: m[k] for k in ROW_METRIC_KEYS}


def frame_mean_from_rows(rows: list[dict[str, Any]], names: tuple[str, ...] = FULL_METRICS) -> dict[str, float | None]:
    """Unweighted mean over rows (frames) of each metric, over the rows where it is defined (None if none)."""
    import numpy as np

    out: dict[str, float | None] = {}
    for k in names:
        vals = [row["metrics"][k] for row in rows if row["metrics"].get(k) is not None]
        out[k] = float(np.mean(np.asarray(vals, np.float64))) if vals else None
    return out


def software_versions() -> dict[str, str]:
    import numpy
    import scipy

    import rigsim

    from . import __version__

    return {
        "omnibench": __version__,
        "rigsim": rigsim.__version__,
        "numpy": numpy.__version__,
        "scipy": scipy.__version__,
        "python": platform.python_version(),
    }


@dataclass
class Results:
    """Everything `score_predictions` measured; `to_dict` is the JSON document."""

    protocol: str
    dataset: dict[str, Any]
    predictions: dict[str, Any]
    geometry: dict[str, Any]
    settings: dict[str, Any]
    frames: dict[str, list[int]]
    summary: dict[str, dict[str, Any] | None]
    per_frame: list[dict[str, Any]]
    regions: dict[str, dict[str, Any]] = field(default_factory=dict)
    per_frame_regions: list[dict[str, Any]] = field(default_factory=list)
    regions_unavailable: dict[str, str] = field(default_factory=dict)
    warnings: list[str] = field(default_factory=list)
    software: dict[str, str] = field(default_factory=software_versions)

    # -- convenience ---------------------------------------------------------------------------------
    @property
    def low_valid_gt_frames(self) -> list[int]:
        """Frames with valid GT on fewer than `settings.min_valid_gt_fraction` of their ERP pixels."""
        return list(self.frames.get("low_valid_gt", []))

    @property
    def legacy(self) -> dict[str, float] | None:
        """The five reference numbers (frame mean, spec 6.5): {'>1', '>3', '>5', 'MAE', 'RMS'}."""
        leg = self.summary.get("legacy")
        return None if leg is None else {k: leg[k] for k in LEGACY_METRICS}

    def metric(self, name: str, block: str = "frame_mean") -> float | None:
        """One summary number, e.g. metric('MAE'), metric('coverage'), metric('AbsRel', 'pooled')."""
        if block == "legacy" or (name in LEGACY_METRICS and block == "frame_mean" and self.summary.get(block) is None):
            return (self.summary.get("legacy") or {}).get(name)
        return (self.summary.get(block) or {}).get(name)

    # -- serialisation -------------------------------------------------------------------------------
    def to_dict(self) -> dict[str, Any]:
        return {
            "schema": SCHEMA,
            "protocol": self.protocol,
            "dataset": self.dataset,
            "predictions": self.predictions,
            "geometry": self.geometry,
            "settings": self.settings,
            "frames": self.frames,
            "summary": self.summary,
            "per_frame": self.per_frame,
            "regions": self.regions,
            "per_frame_regions": self.per_frame_regions,
            "regions_unavailable": self.regions_unavailable,
            "warnings": self.warnings,
            "software": self.software,
        }

    def to_json(self) -> str:
        return json.dumps(self.to_dict(), indent=1, allow_nan=False) + "\n"

    @classmethod
    def from_dict(cls, doc: Any, origin: str = "<results>") -> Results:
        if not isinstance(doc, dict):
            raise ResultsError(f"{origin}: expected a JSON object, got {type(doc).__name__}")
        if doc.get("schema") != SCHEMA:
            raise ResultsError(f"{origin}: field 'schema': expected {SCHEMA!r}, got {doc.get('schema')!r}")
        required = {
            "protocol": str,
            "dataset": dict,
            "predictions": dict,
            "geometry": dict,
            "settings": dict,
            "frames": dict,
            "summary": dict,
            "per_frame": list,
        }
        for key, typ in required.items():
            if not isinstance(doc.get(key), typ):
                raise ResultsError(
                    f"{origin}: field '{key}': expected a JSON {typ.__name__}, got {type(doc.get(key)).__name__}"
                )
        if doc["protocol"] not in ("legacy", "full"):
            raise ResultsError(f"{origin}: field 'protocol': expected 'legacy' or 'full', got {doc['protocol']!r}")
        leg = doc["summary"].get("legacy")
        if leg is not None and (not isinstance(leg, dict) or any(k not in leg for k in LEGACY_METRICS)):
            raise ResultsError(f"{origin}: field 'summary.legacy': expected the keys {list(LEGACY_METRICS)}")
        for i, row in enumerate(doc["per_frame"]):
            if not isinstance(row, dict) or not _is_int(row.get("frame")) or not isinstance(row.get("metrics"), dict):
                raise ResultsError(
                    f"{origin}: field 'per_frame[{i}]': expected an object with an integer 'frame' and "
                    "a 'metrics' object"
                )
            _check_numbers(row["metrics"], f"{origin}: field 'per_frame[{i}].metrics'")
        for key in ("scored", "requested", "missing", "low_valid_gt"):
            vals = doc["frames"].get(key, [])
            if not isinstance(vals, list) or not all(_is_int(v) for v in vals):
                raise ResultsError(f"{origin}: field 'frames.{key}': expected a list of frame numbers")
        for block in ("legacy", "frame_mean", "pooled"):
            vals = doc["summary"].get(block)
            if vals is not None:
                if not isinstance(vals, dict):
                    raise ResultsError(f"{origin}: field 'summary.{block}': expected an object or null")
                _check_numbers(vals, f"{origin}: field 'summary.{block}'")
        regions = doc.get("regions") or {}
        if not isinstance(regions, dict):
            raise ResultsError(f"{origin}: field 'regions': expected an object")
        for name, rs in regions.items():
            labels = rs.get("labels") if isinstance(rs, dict) else None
            if not isinstance(labels, list):
                raise ResultsError(f"{origin}: field 'regions.{name}.labels': expected a list")
            for j, lab in enumerate(labels):
                if (
                    not isinstance(lab, dict)
                    or not isinstance(lab.get("label"), str)
                    or not _is_int(lab.get("count"))
                    or not isinstance(lab.get("metrics"), dict)
                ):
                    raise ResultsError(
                        f"{origin}: field 'regions.{name}.labels[{j}]': expected an object with "
                        "'label' (text), 'count' (integer) and 'metrics'"
                    )
                _check_numbers(lab["metrics"], f"{origin}: field 'regions.{name}.labels[{j}].metrics'")
        rows = doc.get("per_frame_regions") or []
        if not isinstance(rows, list):
            raise ResultsError(f"{origin}: field 'per_frame_regions': expected a list")
        stat_keys = set(ErrorStats.zeros().to_dict())
        for i, row in enumerate(rows):
            if (
                not isinstance(row, dict)
                or not _is_int(row.get("frame"))
                or not isinstance(row.get("metrics"), dict)
                or not isinstance(row.get("stats"), dict)
                or set(row["stats"]) != stat_keys
                or not isinstance(row.get("region_set"), str)
                or not isinstance(row.get("label"), str)
            ):
                raise ResultsError(
                    f"{origin}: field 'per_frame_regions[{i}]': expected an object with frame, "
                    "region_set, label, metrics and the 20 additive stats"
                )
            _check_numbers(row["stats"], f"{origin}: field 'per_frame_regions[{i}].stats'", allow_null=False)
        return cls(
            protocol=doc["protocol"],
            dataset=doc["dataset"],
            predictions=doc["predictions"],
            geometry=doc["geometry"],
            settings=doc["settings"],
            frames=doc["frames"],
            summary=doc["summary"],
            per_frame=doc["per_frame"],
            regions=doc.get("regions") or {},
            per_frame_regions=list(doc.get("per_frame_regions") or []),
            regions_unavailable=doc.get("regions_unavailable") or {},
            warnings=list(doc.get("warnings") or []),
            software=doc.get("software") or {},
        )

    @classmethod
    def read(cls, path: str | os.PathLike) -> Results:
        path = Path(path)
        try:
            doc = json.loads(path.read_text())
        except OSError as exc:
            raise ResultsError(f"{path}: cannot read: {exc.strerror}") from None
        except json.JSONDecodeError as exc:
            raise ResultsError(f"{path}: not valid JSON: {exc}") from None
        return cls.from_dict(doc, str(path))

    @staticmethod
    def check_out(path: str | os.PathLike) -> Path:
        """The results file name `write` accepts (a .json name, not a folder); callers check it before scoring."""
        path = Path(path)
        if path.is_dir():
            raise ResultsError(
                f"{path}: --out is a folder; expected the results file's name, e.g. {path / 'results.json'}"
            )
        if path.suffix.lower() != ".json":
            raise ResultsError(f"{path}: --out: expected a .json file name (CSV tables are written beside it)")
        return path

    def write(self, path: str | os.PathLike, csv_tables: bool = True) -> list[Path]:
        """Write the JSON (atomically) and, beside it, `<stem>.summary.csv`, `<stem>.per_frame.csv`,
        `<stem>.regions.csv` and `<stem>.frame_regions.csv`. Returns the paths written."""
        path = self.check_out(path)
        outputs = [(path, self.to_json())]
        if csv_tables:
            outputs += [
                (path.with_name(f"{path.stem}.{name}.csv"), text)
                for name, text in (
                    ("summary", self.summary_csv()),
                    ("per_frame", self.per_frame_csv()),
                    ("regions", self.regions_csv()),
                    ("frame_regions", self.frame_regions_csv()),
                )
            ]
        written = []
        for p, text in outputs:
            try:
                atomic_write_bytes(p, text.encode())
            except OSError as exc:
                raise ResultsError(f"{p}: cannot write: {exc.strerror or exc}") from None
            written.append(p)
        return written

    # -- CSV -----------------------------------------------------------------------------------------
    def metric_names(self) -> tuple[str, ...]:
        return LEGACY_METRICS if self.protocol == "legacy" else FULL_METRICS

    def summary_csv(self) -> str:
        buf = io.StringIO()
        w = csv.writer(buf, lineterminator="\n")
        w.writerow(["block", "metric", "value"])
        for block, vals in self.summary.items():
            for k, v in (vals or {}).items():
                w.writerow([block, k, _fmt(v)])
        return buf.getvalue()

    def per_frame_csv(self) -> str:
        names = self.metric_names()
        buf = io.StringIO()
        w = csv.writer(buf, lineterminator="\n")
        w.writerow(["frame", "status", *names, "count", "gt_valid_fraction"])
        for row in self.per_frame:
            m = row["metrics"]
            share = (row.get("gt") or {}).get("valid_fraction")
            w.writerow(
                [row["frame"], row["status"], *(_fmt(m.get(k)) for k in names), _fmt(m.get("count")), _fmt(share)]
            )
        return buf.getvalue()

    def regions_csv(self) -> str:
        """One row per region label and aggregation: `pooled` (the pixels of all frames together) and
        `frame_mean` (the unweighted mean over the frames where the label has scored pixels)."""
        names = self.metric_names()
        buf = io.StringIO()
        w = csv.writer(buf, lineterminator="\n")
        w.writerow(["region_set", "label", "source", "aggregation", "count", "share", "frames", *names])
        for set_name, rs in self.regions.items():
            for lab in rs["labels"]:
                for agg, vals in (("pooled", lab["metrics"]), ("frame_mean", lab.get("frame_mean") or {})):
                    w.writerow(
                        [
                            set_name,
                            lab["label"],
                            rs["source"],
                            agg,
                            lab["count"],
                            _fmt(lab["share"]),
                            _fmt(lab.get("frames")),
                            *(_fmt(vals.get(k)) for k in names),
                        ]
                    )
        return buf.getvalue()

    def frame_regions_csv(self) -> str:
        """One row per frame x region label: every metric and the pixel counts (find the frames that regress)."""
        names = self.metric_names()
        buf = io.StringIO()
        w = csv.writer(buf, lineterminator="\n")
        w.writerow(["frame", "region_set", "label", "valid", "count", *names])
        for row in self.per_frame_regions:
            m = row["metrics"]
            w.writerow(
                [
                    row["frame"],
                    row["region_set"],
                    row["label"],
                    _fmt(m.get("valid")),
                    _fmt(m.get("count")),
                    *(_fmt(m.get(k)) for k in names),
                ]
            )
        return buf.getvalue()

    # -- text tables ---------------------------------------------------------------------------------
    def format_table(self, regions: bool = True) -> str:
        """Human-readable tables: the five reference numbers in the papers' column order first."""
        ds, geo = self.dataset, self.geometry
        eg = geo["eval_grid"]
        lines = [
            f"omnibench {self.protocol} | {ds.get('name')} | {len(self.frames.get('scored', []))} frames | "
            f"eval grid {eg['height']}x{eg['width']} phi_max {eg['phi_max_deg']:g} deg | "
            f"predictions {self.predictions.get('source')} ({self.predictions.get('kind')})"
        ]
        head = "".join(f"{k:>9}" for k in LEGACY_METRICS)
        lines.append(f"{'':24}{head}")
        leg = self.summary.get("legacy")
        lines.append(f"{'legacy (frame mean)':24}" + _row(leg, LEGACY_METRICS))
        fm, pooled = self.summary.get("frame_mean"), self.summary.get("pooled")
        if fm is not None:
            for title, suffix in (("solid-angle weighted", "_sa"), ("strict (uncovered=100)", "_strict")):
                lines.append(f"{title:24}" + _row(fm, [k + suffix for k in LEGACY_METRICS]))
            lines.append(f"{'pooled pixels':24}" + _row(pooled, LEGACY_METRICS))
            lines.append("")
            md_names = ("coverage", "coverage_sa", "AbsRel", "RMSE_m", "d1", "d2", "d3")
            lines.append(f"{'':24}" + "".join(f"{k:>12}" for k in md_names))
            lines.append(f"{'frame mean':24}" + _row(fm, md_names, 12))
            lines.append(f"{'pooled pixels':24}" + _row(pooled, md_names, 12))
        if self.frames.get("missing"):
            lines.append(
                f"missing predictions: {len(self.frames['missing'])} frame(s) ({self.settings.get('missing')} policy)"
            )
        if regions and self.regions:
            cols = (">1", ">3", ">5", "MAE", "RMS", "coverage")
            for set_name, rs in self.regions.items():
                lines.append("")
                lines.append(f"[{set_name}] ({rs['source']}) pooled over frames: {rs['description']}")
                lines.append(f"  {'label':24}{'pixels':>12}{'share%':>8}" + "".join(f"{c:>9}" for c in cols))
                for lab in rs["labels"]:
                    lines.append(
                        f"  {lab['label']:24}{lab['count']:>12d}{_num(lab['share'] * 100, 8)}"
                        + _row(lab["metrics"], cols)
                    )
        if self.regions_unavailable:
            lines.append("")
            for k, why in self.regions_unavailable.items():
                lines.append(f"region set {k} not computed: {why}")
        for wmsg in self.warnings:
            lines.append(f"warning: {wmsg}")
        return "\n".join(lines)


def _is_int(v: Any) -> bool:
    return isinstance(v, int) and not isinstance(v, bool)


def _check_numbers(values: dict, where: str, allow_null: bool = True) -> None:
    """Every value a finite number (or null where allowed)."""
    import math

    for k, v in values.items():
        ok = (v is None and allow_null) or (
            isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)
        )
        if not ok:
            raise ResultsError(f"{where}: key {k!r}: expected a number{' or null' if allow_null else ''}, got {v!r}")


def _fmt(v: Any) -> str:
    if v is None:
        return ""
    if isinstance(v, float):
        return repr(v)
    return str(v)


def _num(v: float | None, width: int = 9) -> str:
    return f"{'-':>{width}}" if v is None else f"{v:>{width}.3f}"


def _row(d: dict | None, keys, width: int = 9) -> str:
    d = d or {}
    return "".join(_num(d.get(k), width) for k in keys)
