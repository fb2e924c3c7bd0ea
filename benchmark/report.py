"""A self-contained HTML report of a results file, rendered from Jinja2 templates (benchmark/templates).

Every image is embedded as a base64 PNG, the style sheet is inline: the page is one file that opens
anywhere. ERP maps are embedded at their own resolution and drawn at the page width (pixelated), with
titles, colour bars and legends as HTML, so no text can overlap a panel. Per-frame images (the fisheye
inputs, GT and predicted inverse depth in 1/m on one colour scale fitted to the GT (`rigsim.colour`), the
error map, region overlays) need the dataset and, for the prediction and error, the predictions folder: their paths are
taken from the results file unless given. With a baseline the report adds the comparison (bootstrap
intervals); with a history database that holds the run, its trend.

The page machinery (one Jinja2 environment, base template, number format, figure helpers) is
`benchmark.pages`, shared with the demo, study and robustness pages.
"""

from __future__ import annotations

import os
import shlex
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
from matplotlib.figure import Figure

from omnicore.errors import UserError
from omnicore.files import atomic_write_bytes, sha256_bytes
from rigsim.colour import ErrorScale, InvDepthScale
from rigsim.dataset import DatasetError

from .evaluate import FrameInspector, FrameView, ScoreConfig
from .metrics import LEGACY_METRICS
from .pages import (
    ERROR_DISPLAY_MAX_PCT,
    ERROR_LABEL,
    INVDEPTH_LABEL,
    LOWER_IS_BETTER_NOTE,
    best_cells,
    camera_images,
    colourbar_uri,
    erp_panel,
    figure_png,
    figure_uri,
    fmt_num,
    lower_is_better,
    png_uri,
    render_page,
)
from .predictions import PredictionError
from .regions import RegionMap
from .results import Results


class ReportError(UserError, ValueError):
    """A report cannot be written where asked (the message names the path)."""


def check_out_dir(out: str | os.PathLike) -> Path:
    """The report folder; refused when it exists and is not a folder."""
    p = Path(out)
    if p.exists() and not p.is_dir():
        raise ReportError(f"{p}: --out is an existing file; expected a folder for index.html")
    return p


# ==================================================================================================
# Region overlays (also drawn by `omnibench regions --figures`)
# ==================================================================================================
def _css(rgb: np.ndarray) -> str:
    r, g, b = (int(round(float(c) * 255)) for c in rgb[:3])
    return f"#{r:02x}{g:02x}{b:02x}"


def _label_colours(n: int) -> np.ndarray:
    from matplotlib import colormaps

    return colormaps["tab10" if n <= 10 else "tab20"](np.arange(n) % (10 if n <= 10 else 20))[:, :3]


def region_overlay_rgb(
    grey: np.ndarray, valid: np.ndarray, rmap: RegionMap
) -> tuple[np.ndarray, list[tuple[str, str]]]:
    """A region set's labels in colour over a grey rendering of the GT (grey in [0, 1]; invalid pixels dark),
    and the legend [(label, css colour)] of the labels present."""
    cols = _label_colours(len(rmap.labels))
    lab = np.where(valid, rmap.label_map, -1)
    rgb = np.where((lab >= 0)[..., None], 0.45 * grey[..., None] + 0.55 * cols[np.clip(lab, 0, None)], 0.15)
    present = sorted(set(np.unique(lab[lab >= 0]).tolist()))
    return rgb, [(rmap.labels[i], _css(cols[i])) for i in present]


def draw_region_overlay(ax, grey: np.ndarray, valid: np.ndarray, rmap: RegionMap, fontsize: int = 7) -> None:
    """The overlay of `region_overlay_rgb` on a matplotlib axis, with a legend below (for PNG figures)."""
    rgb, legend = region_overlay_rgb(grey, valid, rmap)
    ax.imshow(rgb, interpolation="nearest")
    handles = [ax.plot([], [], "s", color=c, label=name)[0] for name, c in legend[:12]]
    ax.legend(
        handles=handles,
        fontsize=fontsize,
        loc="upper center",
        bbox_to_anchor=(0.5, 0.0),
        frameon=False,
        ncol=min(len(handles), 6) or 1,
        handletextpad=0.2,
        columnspacing=0.8,
    )
    ax.set_title(f"{rmap.name} ({rmap.source})", fontsize=fontsize + 2)
    ax.axis("off")


def region_map_png(label_map: np.ndarray, rmap: RegionMap, dpi: int = 100) -> bytes:
    """PNG bytes of one region set's labels (int map, -1 off the valid pixels: black) at the map's own
    resolution, with the legend of the labels present below it (`omnibench regions`)."""
    cols = _label_colours(len(rmap.labels))
    lab = np.asarray(label_map)
    rgb = np.where((lab >= 0)[..., None], cols[np.clip(lab, 0, None)], 0.0)
    present = sorted(set(np.unique(lab[lab >= 0]).tolist()))
    h, w = lab.shape
    rows = max(1, int(np.ceil(min(len(present) + 1, 24) / 6)))
    legend_in = 0.22 * rows + 0.12
    fig = Figure(figsize=(w / dpi, h / dpi + legend_in), dpi=dpi)
    ax = fig.add_axes((0, legend_in / (h / dpi + legend_in), 1, 1 - legend_in / (h / dpi + legend_in)))
    ax.imshow(rgb, interpolation="nearest", aspect="auto")
    ax.axis("off")
    handles = [ax.plot([], [], "s", color=cols[i], label=str(rmap.labels[i]))[0] for i in present[:23]]
    handles.append(ax.plot([], [], "s", color="black", label="not valid")[0])
    fig.legend(
        handles=handles,
        loc="lower center",
        ncol=min(len(handles), 6),
        fontsize=7,
        frameon=False,
        handletextpad=0.2,
        columnspacing=0.8,
        borderaxespad=0.1,
    )
    return figure_png(fig)


def region_overlay_png(gt_index: np.ndarray, valid: np.ndarray, rmap: RegionMap, num_invdepth: int) -> bytes:
    """PNG bytes of one region set drawn over the GT (for `omnibench regions --figures` and docs/regions.md)."""
    h, w = gt_index.shape
    fig = Figure(figsize=(10, 10 * h / w + 0.9), dpi=90, layout="constrained")
    ax = fig.add_subplot(1, 1, 1)
    draw_region_overlay(ax, _grey(gt_index, valid, num_invdepth), valid, rmap, fontsize=9)
    return figure_png(fig)


def _grey(gt_index: np.ndarray, valid: np.ndarray, num_invdepth: int) -> np.ndarray:
    """The GT inverse index on [0, 1] (99.5th percentile = 1) for overlays."""
    gt = np.where(valid, gt_index, 0.0)
    hi = float(np.percentile(gt[valid], 99.5)) if valid.any() else float(num_invdepth)
    return np.clip(gt / (hi or 1), 0, 1)


def _fmt(v, digits: int = 3) -> str:
    return fmt_num(v, digits)


# ==================================================================================================
# The omnibench report
# ==================================================================================================
def summary_tables(res: Results) -> list[dict[str, Any]]:
    leg, fm, pooled = res.summary.get("legacy"), res.summary.get("frame_mean"), res.summary.get("pooled")
    rows = [["reference protocol (frame mean)", *(_fmt((leg or {}).get(k)) for k in LEGACY_METRICS)]]
    if fm is not None:
        rows.append(["solid-angle weighted (frame mean)", *(_fmt(fm.get(k + "_sa")) for k in LEGACY_METRICS)])
        rows.append(["strict: uncovered = 100 (frame mean)", *(_fmt(fm.get(k + "_strict")) for k in LEGACY_METRICS)])
        rows.append(["all pixels pooled", *(_fmt(pooled.get(k)) for k in LEGACY_METRICS)])
    out = [{"header": ["inverse-index error, % of N", *LEGACY_METRICS], "rows": rows}]
    if fm is not None:
        names = ("coverage", "coverage_sa", "AbsRel", "RMSE_m", "d1", "d2", "d3")
        out.append(
            {
                "header": [
                    "",
                    "coverage %",
                    "coverage (solid angle) %",
                    "AbsRel",
                    "RMSE (m)",
                    "δ<1.25 %",
                    "δ<1.25² %",
                    "δ<1.25³ %",
                ],
                "rows": [
                    ["frame mean", *(_fmt(fm.get(k)) for k in names)],
                    ["all pixels pooled", *(_fmt(pooled.get(k)) for k in names)],
                ],
            }
        )
    return out


def per_frame_figure(res: Results) -> str | None:
    rows = [r for r in res.per_frame if r["metrics"].get("MAE") is not None]
    if len(rows) < 2:
        return None
    frames = [r["frame"] for r in rows]
    fig = Figure(figsize=(11, 2.8), dpi=90)
    # fixed margins in inches (a constrained layout re-measured every text for the same result, at twice the cost)
    fig.subplots_adjust(left=0.5 / 11, right=1 - 0.6 / 11, bottom=0.6 / 2.8, top=1 - 0.1 / 2.8)
    ax = fig.add_subplot(1, 1, 1)
    ax.plot(frames, [r["metrics"]["MAE"] for r in rows], ".-", lw=1, ms=3, label="MAE (% of N)")
    ax.plot(frames, [r["metrics"][">3"] / 10 for r in rows], ".-", lw=1, ms=3, label=">3 / 10 (%)")
    ax.set_xlabel("frame")
    ax.xaxis.get_major_locator().set_params(integer=True)
    ax.grid(alpha=0.3)
    if res.protocol == "full":
        ax2 = ax.twinx()
        ax2.plot(frames, [r["metrics"].get("coverage") or 0 for r in rows], color="0.5", lw=1, label="coverage %")
        ax2.set_ylim(0, 105)
        ax2.set_ylabel("coverage %")
        ax2.legend(loc="upper right", fontsize=8)
    ax.legend(loc="upper left", fontsize=8)
    return figure_uri(fig)


def region_figure(name: str, rs: dict, overall: dict | None) -> str:
    labels = [lab for lab in rs["labels"] if lab["count"] > 0]
    names = [str(lab["label"]) for lab in labels]
    height_in = 0.9 + 0.3 * max(len(names), 2)
    fig = Figure(figsize=(10, height_in), dpi=90)
    # fixed margins in inches, the left one from the longest label (8 pt: at most 0.075 in per character); a
    # constrained layout measured every text again for each chart, 40 % of the chart's cost
    left_in = 0.2 + 0.075 * max((len(n) for n in names), default=4)
    fig.subplots_adjust(
        left=left_in / 10, right=1 - 0.15 / 10, bottom=0.45 / height_in, top=1 - 0.3 / height_in, wspace=0.04
    )
    ax1, ax2 = fig.subplots(1, 2, sharey=True)
    y = np.arange(len(names))
    ax1.barh(y, [lab["share"] * 100 for lab in labels], color="#8aa")
    ax1.set_xlabel("share of valid pixels %")
    ax1.set_yticks(y, names, fontsize=8)
    ax1.invert_yaxis()
    mae = [lab["metrics"].get("MAE") or 0 for lab in labels]
    gt3 = [lab["metrics"].get(">3") or 0 for lab in labels]
    ax2.barh(y - 0.2, mae, height=0.4, color="#c63", label="MAE (pooled)")
    ax2.barh(y + 0.2, np.asarray(gt3) / 10, height=0.4, color="#36a", label=">3 / 10 (pooled)")
    if overall and overall.get("MAE") is not None:
        ax2.axvline(overall["MAE"], color="#c63", ls="--", lw=1, label="MAE, all pixels")
    ax2.set_xlabel("% of N")
    ax2.legend(fontsize=8, loc="lower left", bbox_to_anchor=(0.0, 1.01), ncol=3, frameon=False, borderaxespad=0)
    for a in (ax1, ax2):
        a.grid(axis="x", alpha=0.3)
        a.tick_params(labelsize=8)
    return figure_uri(fig)


def region_sections(res: Results) -> list[dict[str, Any]]:
    cols = (">1", ">3", ">5", "MAE", "RMS", "coverage", "AbsRel")
    pooled = res.summary.get("pooled")
    out = []
    for name, rs in res.regions.items():
        rows = []
        for lab in rs["labels"]:
            fm = lab.get("frame_mean") or {}
            rows.append(
                [
                    lab["label"],
                    lab["count"],
                    _fmt(lab["share"] * 100, 2),
                    lab.get("frames", "–"),
                    *(_fmt(lab["metrics"].get(c)) for c in cols),
                    _fmt(fm.get("MAE")),
                ]
            )
        out.append(
            {
                "name": name,
                "source": rs["source"],
                "description": rs["description"],
                "header": ["label", "pixels", "share %", "frames", *cols, "MAE frame mean"],
                "rows": rows,
                "chart": region_figure(name, rs, pooled),
            }
        )
    return out


class FrameFigures:
    """The figures of a frame that depend on its dataset only, never on the predictions: the fisheye inputs, the GT
    panel with its colour scale and the region overlays. Drawn once per (dataset, frame, evaluation grid, region
    sets) and reused by every report built with the same instance (the demo's pages of several methods on one
    dataset show the same frames)."""

    def __init__(self) -> None:
        self._drawn: dict[tuple, dict[str, Any]] = {}

    def get(self, view: FrameView, inspector: FrameInspector) -> dict[str, Any]:
        """{"scale", "gt_panel", "regions", "cams"} of `view`'s frame."""
        ds = inspector.dataset
        key = (
            str(Path(ds.root).resolve()),
            view.frame,
            view.gt_index.shape,
            tuple((m.name, m.source) for m in view.regions),
        )
        if key not in self._drawn:
            self._drawn[key] = self._draw(view, ds)
        return self._drawn[key]

    @staticmethod
    def _draw(view: FrameView, ds) -> dict[str, Any]:
        n = ds.index.num_invdepth
        gt_inv = ds.index.index_to_invdepth(view.gt_index)
        scale = InvDepthScale.fit(gt_inv, view.valid)  # one scale for GT and prediction, from the GT
        gt_panel = erp_panel(
            "GT inverse depth (1/m); grey: not scored",
            scale.rgb_float(gt_inv, view.valid),
            colourbar_uri(scale, INVDEPTH_LABEL),
        )
        grey = _grey(view.gt_index, view.valid, n)
        regions = []
        for rmap in view.regions:
            rgb, legend = region_overlay_rgb(grey, view.valid, rmap)
            regions.append(erp_panel(f"regions: {rmap.name} ({rmap.source})", rgb, legend=legend))
        return {"scale": scale, "gt_panel": gt_panel, "regions": regions, "cams": camera_images(ds, view.frame)}


def frame_section(
    view: FrameView, res: Results, inspector: FrameInspector, figures: FrameFigures | None = None
) -> dict[str, Any]:
    """Inputs, GT and prediction on one colour scale, error map, region overlays of one frame (the parts that do
    not depend on the predictions from `figures`, when given)."""
    ds = inspector.dataset
    n = ds.index.num_invdepth
    shared = (figures or FrameFigures()).get(view, inspector)
    scale = shared["scale"]
    bar = colourbar_uri(scale, INVDEPTH_LABEL)
    panels = [shared["gt_panel"]]
    if view.pred_index is not None:
        pred_inv = ds.index.index_to_invdepth(view.pred_index)
        panels.append(erp_panel("predicted inverse depth (1/m); grey: no estimate", scale.rgb_float(pred_inv), bar))
        err_scale = ErrorScale(ERROR_DISPLAY_MAX_PCT)
        panels.append(
            erp_panel(
                "|index error| (% of N); grey: not scored",
                err_scale.rgb_float(view.error_pct(n)),
                colourbar_uri(err_scale, ERROR_LABEL),
            )
        )
    m = next((r["metrics"] for r in res.per_frame if r["frame"] == view.frame), {})
    title = f"frame {view.frame}: MAE {_fmt(m.get('MAE'))}, >3 {_fmt(m.get('>3'))}, coverage {_fmt(m.get('coverage'))}"
    return {"title": title, "cams": shared["cams"], "panels": panels, "regions": shared["regions"]}


def _frame_list(frames: Sequence[int], most: int = 12) -> str:
    """A short readable list of frame numbers."""
    if not frames:
        return "none"
    shown = ", ".join(str(f) for f in frames[:most])
    return shown + (f", ... ({len(frames)} frames)" if len(frames) > most else "")


def pick_frames(res: Results, count: int = 3) -> list[int]:
    """Worst, median and best frames by MAE (then more, evenly spread), without repeats."""
    rows = sorted((r for r in res.per_frame if r["metrics"].get("MAE") is not None), key=lambda r: -r["metrics"]["MAE"])
    if not rows:
        return [r["frame"] for r in res.per_frame[:count]]
    picks = [rows[0], rows[len(rows) // 2], rows[-1]]
    if count > 3:
        picks += [rows[int(i)] for i in np.linspace(0, len(rows) - 1, count)]
    out: list[int] = []
    for r in picks:
        if r["frame"] not in out:
            out.append(r["frame"])
    return out[:count]


def comparison_section(res: Results, baseline: Results, seed: int = 0) -> dict[str, Any]:
    """The change against a baseline (mean gate, intervals): summary rows and every region row of MAE."""
    from .compare import Bootstrap, compare_results

    cmp = compare_results(res, baseline, bootstrap=Bootstrap(seed=seed), allow_frame_mismatch=True)
    rows = []
    for d in cmp.deltas:
        if d.where != "summary" and d.metric != "MAE":
            continue
        ci = "–" if d.ci is None else f"[{d.ci[0]:+.4f}, {d.ci[1]:+.4f}]"
        sig = {True: "yes", False: "no", None: "–"}[d.significant]
        status = "REGRESSED" if d.regressed else ("ok" if d.gated else "not gated")
        rows.append(
            [
                d.where,
                d.metric,
                *best_cells([d.baseline, d.new], lower_is_better(d.metric), 4),
                _fmt(d.delta, 4),
                ci,
                sig,
                status + (f" ({d.note})" if d.note else ""),
            ]
        )
    b = cmp.bootstrap
    return {
        "meta": [
            f"baseline: {baseline.dataset.get('name')}, predictions {baseline.predictions.get('source')}",
            f"paired bootstrap over {cmp.frames} frames, {b.resamples} resamples, seed {b.seed}, "
            f"{b.confidence * 100:g}% intervals; gate: mean, tolerance 0",
        ],
        "notes": cmp.notes,
        "header": [
            "where",
            "metric",
            "baseline",
            "new",
            "delta",
            f"{b.confidence * 100:g}% interval",
            "worse, interval excludes 0",
            "status",
        ],
        "rows": rows,
        "verdict": (
            f"{len(cmp.regressions)} regression(s) by the mean rule; "
            f"{sum(bool(d.significant) for d in cmp.deltas if d.gated)} gated number(s) "
            "significantly worse. Gate with omnibench compare --gate significant."
        ),
    }


def history_section(res: Results, results_bytes: bytes | None, db: str | None) -> dict[str, Any] | None:
    """The run's place in the history database (if the database exists and holds these results)."""

    from .history import History, HistoryError, trend_png

    if results_bytes is None:
        return None
    try:
        h = History(db, create=False)
    except HistoryError:
        return None
    with h:
        ids = h.find(sha256_bytes(results_bytes))
        if not ids:
            return None
        rows = h.query("MAE", None, res.dataset.get("name"))
        rows = [r for r in rows if r.protocol == res.protocol]
        if not rows:
            return None
        return {
            "metric": "MAE",
            "chart": png_uri(trend_png(rows, highlight=ids[-1], width_in=11)),
            "text": f"This run is run #{ids[-1]} of {len(rows)} recorded {res.protocol}-protocol run(s) on "
            f"{res.dataset.get('name')} in {h.url}.",
            "command": shlex.join(  # copy-paste safe whatever the URL or dataset name holds
                ["omnibench", "history", "--db", str(h.url), "--data", str(res.dataset.get("name"))]
                + ["--metric", "MAE"]
            ),
        }


def build_report(
    res: Results,
    out_dir: str | os.PathLike,
    frames: Sequence[int] | None = None,
    num_frames: int = 3,
    dataset: str | os.PathLike | None = None,
    predictions: str | os.PathLike | None = None,
    baseline: Results | None = None,
    results_bytes: bytes | None = None,
    db: str | None = None,
    seed: int = 0,
    overwrite: bool = False,
    figures: FrameFigures | None = None,
) -> Path:
    """Write `out_dir/index.html`; returns its path. baseline: add the comparison; results_bytes (the
    results file's bytes) and db: add the run's history when the database holds it. An existing index.html
    is refused unless `overwrite`; frames that were not scored are refused (both before any work). figures:
    a FrameFigures shared with other reports of the same dataset (each frame's GT-only figures drawn once)."""
    out = check_out_dir(out_dir)
    if (out / "index.html").exists() and not overwrite:
        raise ReportError(f"{out / 'index.html'}: exists; the report never overwrites a file (--force replaces it)")
    if frames is not None:
        scored = set(res.frames.get("scored", []))
        unscored = [f for f in frames if f not in scored]
        if unscored:
            raise ReportError(
                f"--frames: frame(s) {unscored} were not scored in this results file (scored: "
                f"{_frame_list(sorted(scored))})"
            )
    ds_root = dataset or res.dataset.get("root")
    pred = predictions or (None if res.predictions.get("source") == "memory" else res.predictions.get("source"))
    notes: list[str] = list(res.warnings)
    frame_parts: list[dict[str, Any]] = []
    chosen = list(frames) if frames is not None else pick_frames(res, num_frames)
    if chosen:
        try:
            cfg = ScoreConfig.from_dict(res.settings, progress=False, missing="empty")
            inspector = FrameInspector(ds_root, pred, cfg, chosen[0])
            if pred is None:
                notes.append("predictions were scored from memory: the frame images show the GT only")
            figures = figures or FrameFigures()
            for f in chosen:
                frame_parts.append(frame_section(inspector.view(f), res, inspector, figures))
        except (DatasetError, PredictionError, OSError) as exc:
            notes.append(f"frame images left out: {exc}")
    ds, geo = res.dataset, res.geometry
    eg = geo["eval_grid"]
    meta = [
        f"dataset {ds.get('name')} ({ds.get('root')}), min depth {ds.get('min_depth_m')} m, "
        f"N = {ds.get('num_invdepth')}, {ds.get('num_cameras')} cameras",
        f"protocol {res.protocol}, {len(res.frames.get('scored', []))} frames scored "
        f"({len(res.frames.get('missing', []))} missing, policy {res.settings.get('missing')})",
        f"evaluation grid {eg['height']}x{eg['width']}, latitudes {geo['latitude_range_deg'][0]:.2f}° to "
        f"{geo['latitude_range_deg'][1]:.2f}°; predictions {res.predictions.get('source')} "
        f"({res.predictions.get('kind')})",
        "software " + ", ".join(f"{k} {v}" for k, v in res.software.items()),
    ]
    page = render_page(
        "report.html.j2",
        dataset_name=str(ds.get("name")),
        meta=meta,
        notes=notes,
        summary_tables=summary_tables(res),
        comparison=comparison_section(res, baseline, seed) if baseline is not None else None,
        history=history_section(res, results_bytes, db),
        per_frame_chart=per_frame_figure(res),
        regions=region_sections(res),
        unavailable=sorted(res.regions_unavailable.items()),
        frames=frame_parts,
        lower_is_better=LOWER_IS_BETTER_NOTE,
    )
    path = out / "index.html"
    atomic_write_bytes(path, page.encode())
    return path


def build_reports(jobs: Sequence[tuple[str | os.PathLike, str | os.PathLike]], num_frames: int = 3) -> list[Path]:
    """`build_report` of several results files, [(results file, out folder)], replacing their index.html, with
    one FrameFigures for all of them: the reports of several methods on one dataset draw each shown frame's
    GT-only figures once. A module-level function of paths and numbers, so that a process pool can run it (the
    demo builds its pages in parallel, one batch per dataset)."""
    figures = FrameFigures()
    return [
        build_report(Results.read(results), out, num_frames=num_frames, overwrite=True, figures=figures)
        for results, out in jobs
    ]
