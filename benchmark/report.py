"""A self-contained HTML report of a results file: tables, bar charts per region set, per-frame images.

Every image is a matplotlib figure embedded as a base64 PNG, the style sheet is inline: the page is one
file that opens anywhere. Per-frame images (the fisheye inputs, GT and predicted inverse depth on one
colour scale, the error map, region overlays) need the dataset and, for the prediction and error, the
predictions folder: their paths are taken from the results file unless given.
"""

from __future__ import annotations

import base64
import html
import io
import os
from collections.abc import Sequence
from pathlib import Path

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from rigsim.config import atomic_write_bytes
from rigsim.dataset import DatasetError

from .evaluate import FrameInspector, FrameView, ScoreConfig
from .metrics import LEGACY_METRICS
from .predictions import PredictionError
from .regions import RegionMap
from .results import Results

ERROR_DISPLAY_MAX_PCT = 5.0
"""Error maps saturate at 5 % of N (the `>5` threshold)."""

_CSS = """
body{font-family:system-ui,-apple-system,Segoe UI,Roboto,sans-serif;margin:24px auto;max-width:1280px;color:#222;
padding:0 16px}
h1{font-size:24px;margin-bottom:4px}h2{font-size:19px;border-bottom:1px solid #ddd;padding-bottom:4px;margin-top:32px}
h3{font-size:15px;margin:20px 0 6px}
table{border-collapse:collapse;font-size:13px;margin:8px 0}
th,td{border:1px solid #ddd;padding:3px 8px;text-align:right}th{background:#f4f4f4}
td.l,th.l{text-align:left;white-space:nowrap}
.meta{color:#555;font-size:13px;line-height:1.5}.warn{color:#a40;font-size:13px}
img{max-width:100%;height:auto;display:block;margin:6px 0}
.desc{color:#555;font-size:13px;margin:2px 0 6px}
.regionset{display:grid;grid-template-columns:minmax(0,1fr) minmax(0,1fr);gap:16px;align-items:start}
@media (max-width:900px){.regionset{grid-template-columns:1fr}}
"""


def _png(fig: Figure) -> str:
    FigureCanvasAgg(fig)
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=fig.dpi, metadata={"Software": None})
    return "data:image/png;base64," + base64.b64encode(buf.getvalue()).decode()


def _fmt(v, digits: int = 3) -> str:
    return "–" if v is None else f"{v:.{digits}f}"


def _table(header: Sequence[str], rows: Sequence[Sequence], left: int = 1) -> str:
    th = "".join(f'<th class="{"l" if i < left else ""}">{html.escape(str(h))}</th>' for i, h in enumerate(header))
    body = []
    for r in rows:
        body.append("<tr>" + "".join(f'<td class="{"l" if i < left else ""}">{html.escape(str(v))}</td>'
                                     for i, v in enumerate(r)) + "</tr>")
    return f"<table><tr>{th}</tr>{''.join(body)}</table>"


def summary_html(res: Results) -> str:
    leg, fm, pooled = res.summary.get("legacy"), res.summary.get("frame_mean"), res.summary.get("pooled")
    rows = [["reference protocol (frame mean)", *(_fmt((leg or {}).get(k)) for k in LEGACY_METRICS)]]
    if fm is not None:
        rows.append(["solid-angle weighted (frame mean)", *(_fmt(fm.get(k + "_sa")) for k in LEGACY_METRICS)])
        rows.append(["strict: uncovered = 100 (frame mean)", *(_fmt(fm.get(k + "_strict")) for k in LEGACY_METRICS)])
        rows.append(["all pixels pooled", *(_fmt(pooled.get(k)) for k in LEGACY_METRICS)])
    out = _table(["inverse-index error, % of N", *LEGACY_METRICS], rows)
    if fm is not None:
        names = ("coverage", "coverage_sa", "AbsRel", "RMSE_m", "d1", "d2", "d3")
        out += _table(["", "coverage %", "coverage (solid angle) %", "AbsRel", "RMSE (m)", "δ<1.25 %", "δ<1.25² %",
                       "δ<1.25³ %"], [["frame mean", *(_fmt(fm.get(k)) for k in names)],
                                      ["all pixels pooled", *(_fmt(pooled.get(k)) for k in names)]])
    return out


def per_frame_figure(res: Results) -> str | None:
    rows = [r for r in res.per_frame if r["metrics"].get("MAE") is not None]
    if len(rows) < 2:
        return None
    frames = [r["frame"] for r in rows]
    fig = Figure(figsize=(11, 2.6), dpi=90, layout="constrained")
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
    return _png(fig)


def region_figure(name: str, rs: dict, overall: dict | None) -> str:
    labels = [lab for lab in rs["labels"] if lab["count"] > 0]
    names = [lab["label"] for lab in labels]
    fig = Figure(figsize=(6.2, 0.55 + 0.3 * max(len(names), 2)), dpi=90, layout="constrained")
    ax1, ax2 = fig.subplots(1, 2, sharey=True)
    y = np.arange(len(names))
    ax1.barh(y, [lab["share"] * 100 for lab in labels], color="#8aa")
    ax1.set_xlabel("share of valid pixels %")
    ax1.set_yticks(y, names, fontsize=8)
    ax1.invert_yaxis()
    mae = [lab["metrics"].get("MAE") or 0 for lab in labels]
    gt3 = [lab["metrics"].get(">3") or 0 for lab in labels]
    ax2.barh(y - 0.2, mae, height=0.4, color="#c63", label="MAE")
    ax2.barh(y + 0.2, np.asarray(gt3) / 10, height=0.4, color="#36a", label=">3 / 10")
    if overall and overall.get("MAE") is not None:
        ax2.axvline(overall["MAE"], color="#c63", ls="--", lw=1)
    ax2.set_xlabel("% of N")
    ax2.legend(fontsize=7, loc="lower right")
    for a in (ax1, ax2):
        a.grid(axis="x", alpha=0.3)
        a.tick_params(labelsize=8)
    fig.suptitle(name, fontsize=10)
    return _png(fig)


def regions_html(res: Results) -> str:
    parts = []
    cols = (">1", ">3", ">5", "MAE", "RMS", "coverage", "AbsRel")
    pooled = res.summary.get("pooled")
    for name, rs in res.regions.items():
        rows = [[lab["label"], lab["count"], _fmt(lab["share"] * 100, 2), *(_fmt(lab["metrics"].get(c)) for c in cols)]
                for lab in rs["labels"]]
        table = _table(["label", "pixels", "share %", *cols], rows)
        parts.append(f'<h3>{html.escape(name)} <span class="desc">({html.escape(rs["source"])})</span></h3>'
                     f'<div class="desc">{html.escape(rs["description"])}. Pooled over all frames.</div>'
                     f'<div class="regionset"><div>{table}</div><img alt="{html.escape(name)}" '
                     f'src="{region_figure(name, rs, pooled)}"></div>')
    for name, why in res.regions_unavailable.items():
        parts.append(f'<div class="desc">{html.escape(name)}: not computed ({html.escape(why)})</div>')
    return "".join(parts)


def _label_colours(n: int) -> np.ndarray:
    from matplotlib import colormaps

    return colormaps["tab10" if n <= 10 else "tab20"](np.arange(n) % (10 if n <= 10 else 20))[:, :3]


def draw_region_overlay(ax, grey: np.ndarray, valid: np.ndarray, rmap: RegionMap, fontsize: int = 7) -> None:
    """A region set's labels in colour over a grey rendering of the GT (invalid pixels dark), with a legend."""
    cols = _label_colours(len(rmap.labels))
    lab = np.where(valid, rmap.label_map, -1)
    rgb = np.where((lab >= 0)[..., None], 0.45 * grey[..., None] + 0.55 * cols[np.clip(lab, 0, None)], 0.15)
    ax.imshow(rgb, interpolation="nearest")
    present = sorted(set(np.unique(lab[lab >= 0]).tolist()))
    handles = [ax.plot([], [], "s", color=cols[i], label=rmap.labels[i])[0] for i in present[:12]]
    ax.legend(handles=handles, fontsize=fontsize, loc="upper center", bbox_to_anchor=(0.5, 0.0), frameon=False,
              ncol=min(len(handles), 6), handletextpad=0.2, columnspacing=0.8)
    ax.set_title(f"{rmap.name} ({rmap.source})", fontsize=fontsize + 2)
    ax.axis("off")


def region_overlay_png(gt_index: np.ndarray, valid: np.ndarray, rmap: RegionMap, num_invdepth: int) -> bytes:
    """PNG bytes of one region set drawn over the GT (for `omnibench regions --figures` and docs/regions.md)."""
    h, w = gt_index.shape
    fig = Figure(figsize=(10, 10 * h / w + 0.9), dpi=90, layout="constrained")
    ax = fig.add_subplot(1, 1, 1)
    gt = np.where(valid, gt_index, 0.0)
    hi = float(np.percentile(gt[valid], 99.5)) if valid.any() else float(num_invdepth)
    draw_region_overlay(ax, np.clip(gt / (hi or 1), 0, 1), valid, rmap, fontsize=9)
    FigureCanvasAgg(fig)
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=fig.dpi, metadata={"Software": None})
    return buf.getvalue()


def frame_figure(view: FrameView, res: Results, inspector: FrameInspector) -> str:
    """Inputs, GT and prediction on one colour scale, error map, region overlays of one frame."""
    from matplotlib import colormaps

    ds = inspector.dataset
    n_cam = ds.num_cameras
    n = ds.index.num_invdepth
    gt_show = np.where(view.valid, view.gt_index, np.nan)
    finite = gt_show[np.isfinite(gt_show)]
    vmax = float(np.percentile(finite, 99.5)) if finite.size else float(n)
    cmap = colormaps["magma"].with_extremes(bad="0.75")
    panels = [(gt_show, "GT inverse index (grey: not valid)", cmap, 0, vmax)]
    if view.pred_index is not None:
        panels.append((view.pred_index, "predicted inverse index", cmap, 0, vmax))
        panels.append((view.error_pct(n), f"error, % of N (saturates at {ERROR_DISPLAY_MAX_PCT:g})",
                       colormaps["viridis"].with_extremes(bad="0.75"), 0, ERROR_DISPLAY_MAX_PCT))
    n_map_rows = (len(panels) + 1) // 2 + (len(view.regions) + 1) // 2
    h, w = view.gt_index.shape
    erp_h = 6.0 * h / w  # inches: two ERP maps side by side on a 12-inch figure
    fig = Figure(figsize=(12, 3.0 + n_map_rows * (erp_h + 0.75)), dpi=80, layout="constrained")
    top, rest = fig.subfigures(2, 1, height_ratios=[3.0, n_map_rows * (erp_h + 0.75)])
    for k, ax in enumerate(np.atleast_1d(top.subplots(1, n_cam))):
        try:
            img = ds.read_image(k, view.frame)
            ax.imshow(img, cmap="gray" if img.ndim == 2 else None, vmin=0, vmax=255 if img.dtype == np.uint8 else None)
        except DatasetError:
            ax.text(0.5, 0.5, "image missing", ha="center", va="center", transform=ax.transAxes)
        ax.set_title(f"cam{k + 1}", fontsize=9)
        ax.axis("off")
    axes = rest.subplots(n_map_rows, 2, squeeze=False).ravel()
    for ax, (arr, title, cm, lo, hi) in zip(axes, panels):
        im = ax.imshow(arr, cmap=cm, vmin=lo, vmax=hi, interpolation="nearest")
        ax.set_title(title, fontsize=9)
        ax.axis("off")
        rest.colorbar(im, ax=ax, location="right", fraction=0.03, pad=0.01)
    grey = np.clip(np.nan_to_num(gt_show, nan=0.0) / (vmax or 1), 0, 1)
    first = 2 * ((len(panels) + 1) // 2)
    for ax in axes[len(panels):first]:
        ax.axis("off")
    for ax, rmap in zip(axes[first:], view.regions):
        draw_region_overlay(ax, grey, view.valid, rmap)
    for ax in axes[first + len(view.regions):]:
        ax.axis("off")
    m = next((r["metrics"] for r in res.per_frame if r["frame"] == view.frame), {})
    fig.suptitle(f"frame {view.frame}: MAE {_fmt(m.get('MAE'))}, >3 {_fmt(m.get('>3'))}, "
                 f"coverage {_fmt(m.get('coverage'))}", fontsize=11)
    return _png(fig)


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


def build_report(res: Results, out_dir: str | os.PathLike, frames: Sequence[int] | None = None, num_frames: int = 3,
                 dataset: str | os.PathLike | None = None, predictions: str | os.PathLike | None = None) -> Path:
    """Write `out_dir/index.html`; returns its path."""
    out = Path(out_dir)
    ds_root = dataset or res.dataset.get("root")
    pred = predictions or (None if res.predictions.get("source") == "memory" else res.predictions.get("source"))
    notes: list[str] = list(res.warnings)
    frame_imgs: list[tuple[int, str]] = []
    chosen = list(frames) if frames is not None else pick_frames(res, num_frames)
    if chosen:
        try:
            cfg = ScoreConfig.from_dict(res.settings, progress=False, missing="empty")
            inspector = FrameInspector(ds_root, pred, cfg, chosen[0])
            if pred is None:
                notes.append("predictions were scored from memory: the frame images show the GT only")
            for f in chosen:
                frame_imgs.append((f, frame_figure(inspector.view(f), res, inspector)))
        except (DatasetError, PredictionError, OSError) as exc:
            notes.append(f"frame images left out: {exc}")
    ds, geo = res.dataset, res.geometry
    eg = geo["eval_grid"]
    meta = [
        f"dataset <b>{html.escape(str(ds.get('name')))}</b> ({html.escape(str(ds.get('root')))}), "
        f"min depth {ds.get('min_depth_m')} m, N = {ds.get('num_invdepth')}, {ds.get('num_cameras')} cameras",
        f"protocol <b>{res.protocol}</b>, {len(res.frames.get('scored', []))} frames scored "
        f"({len(res.frames.get('missing', []))} missing, policy {html.escape(str(res.settings.get('missing')))})",
        f"evaluation grid {eg['height']}x{eg['width']}, latitudes {geo['latitude_range_deg'][0]:.2f}° to "
        f"{geo['latitude_range_deg'][1]:.2f}°; predictions {html.escape(str(res.predictions.get('source')))} "
        f"({html.escape(str(res.predictions.get('kind')))})",
        "software " + ", ".join(f"{k} {v}" for k, v in res.software.items()),
    ]
    body = [f"<h1>omnibench report</h1><div class='meta'>{'<br>'.join(meta)}</div>"]
    body += [f"<div class='warn'>{html.escape(n)}</div>" for n in notes]
    body.append("<h2>Summary</h2>" + summary_html(res))
    body.append("<div class='desc'>Inverse-index errors in percent of N; >k: percent of pixels with an error above "
                "k % of N (spec 6.4). Frame mean = unweighted mean over frames, the papers' way.</div>")
    pf = per_frame_figure(res)
    if pf:
        body.append(f"<h2>Per frame</h2><img alt='per-frame metrics' src='{pf}'>")
    if res.regions or res.regions_unavailable:
        body.append("<h2>Regions</h2>" + regions_html(res))
    if frame_imgs:
        body.append("<h2>Frames</h2>")
        body += [f"<img alt='frame {f}' src='{img}'>" for f, img in frame_imgs]
    page = (f"<!DOCTYPE html><html lang='en'><head><meta charset='utf-8'><title>omnibench: "
            f"{html.escape(str(ds.get('name')))}</title><style>{_CSS}</style></head><body>{''.join(body)}</body></html>\n")
    path = out / "index.html"
    atomic_write_bytes(path, page.encode())
    return path
