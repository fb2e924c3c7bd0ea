"""The figures of the workflows' reports, drawn from the numbers the workflows computed.

`rigsim study` (omnirig.study): `geometry_figure`, `resolution_figure` and `metrics_figure`, written to
--out/figures/ and returned as data URIs for index.html. `omnibench robustness` (omnirig.robustness):
`curves_figure` (PNG bytes of the degradation curves) and `labelled_strip` (the contact sheets of the
corruptions). Matplotlib figures are drawn without pyplot and encoded by `benchmark.pages.figure_png`, the
same bytes every run; matplotlib and OpenCV are imported when a figure is drawn, not with the module.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np

from benchmark.corruptions import SEVERITIES
from benchmark.degradation import cell_metric
from omnicore.files import atomic_write_bytes
from rigsim.rigdesign import FrameGeometry


# ==================================================================================================
# rigsim study
# ==================================================================================================
def _save(fig, path: Path) -> str:
    """The study's figure as a 72 dpi PNG at `path`, returned as a data URI for the report."""
    from benchmark.pages import figure_png, png_uri

    png = figure_png(fig, dpi=72)
    atomic_write_bytes(path, png)
    return png_uri(png)


def geometry_figure(label: str, geo: FrameGeometry, num_cameras: int, path: Path) -> str:
    """Coverage, best triangulation angle and index resolution maps of one frame."""
    from matplotlib import colormaps
    from matplotlib.colors import BoundaryNorm, ListedColormap, LogNorm
    from matplotlib.figure import Figure

    # constrained layout keeps every colour bar and its label clear of the next panel's ticks
    fig = Figure(figsize=(15, 3.1), layout="constrained")
    fig.get_layout_engine().set(w_pad=0.08, wspace=0.04)
    axes = fig.subplots(1, 3)
    colours = [(0.45, 0, 0)] + [colormaps["viridis"](v) for v in np.linspace(0, 1, max(num_cameras, 1))]
    cmap = ListedColormap(colours[: num_cameras + 1])
    count = np.where(geo.surface, geo.cams_seeing, -1).astype(float)
    count[count < 0] = np.nan
    im = axes[0].imshow(
        count, cmap=cmap, norm=BoundaryNorm(np.arange(-0.5, num_cameras + 1), num_cameras + 1), interpolation="nearest"
    )
    fig.colorbar(im, ax=axes[0], ticks=range(num_cameras + 1), fraction=0.03, pad=0.02, label="cameras")
    axes[0].set_title(f"{label}: cameras seeing the GT point (white: sky)", fontsize=9)
    # Fixed logarithmic scales, the same for every rig, so that the maps compare across rigs.
    im = axes[1].imshow(geo.best_angle_deg, cmap="viridis", norm=LogNorm(0.3, 30.0))
    fig.colorbar(im, ax=axes[1], fraction=0.03, pad=0.02, label="deg")
    axes[1].set_title("best triangulation angle", fontsize=9)
    im = axes[2].imshow(geo.index_per_px, cmap="magma_r", norm=LogNorm(0.5, 50.0))
    fig.colorbar(im, ax=axes[2], fraction=0.03, pad=0.02, label="index / px")
    axes[2].set_title("inverse-index units per pixel of disparity (best pair)", fontsize=9)
    for ax in axes:
        ax.set_xticks([0, count.shape[1] // 2, count.shape[1] - 1], ["-180", "0", "180"])
        ax.set_yticks([0, count.shape[0] // 2, count.shape[0] - 1], ["up", "0", "down"])
    return _save(fig, path)


def resolution_figure(curves: dict[str, dict[str, Any]], path: Path) -> str:
    from matplotlib.figure import Figure

    fig = Figure(figsize=(12, 3.6), layout="constrained")
    axes = fig.subplots(1, 2)
    for label, c in curves.items():
        d = [r["distance_m"] for r in c["rows"]]
        axes[0].plot(
            d,
            [np.nan if r["index_per_px_median"] is None else r["index_per_px_median"] for r in c["rows"]],
            label=label,
        )
        axes[1].plot(
            d,
            [np.nan if r["range_error_per_px_m"] is None else r["range_error_per_px_m"] for r in c["rows"]],
            label=label,
        )
    first = next(iter(curves.values()))["rows"]
    axes[1].plot([r["distance_m"] for r in first], [r["one_index_m"] for r in first], "k--", label="1 index unit")
    axes[0].set(
        xscale="log",
        xlabel="distance (m)",
        ylabel="index units per pixel (median)",
        title="inverse-index resolution of one pixel of disparity",
    )
    axes[1].set(
        xscale="log",
        yscale="log",
        xlabel="distance (m)",
        ylabel="range error (m)",
        title="range error of one pixel of disparity",
    )
    for ax in axes:
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    return _save(fig, path)


def metrics_figure(rows: list[dict[str, Any]], path: Path) -> str | None:
    from matplotlib.figure import Figure

    rows = [r for r in rows if r.get("MAE") is not None]
    if not rows:
        return None
    fig = Figure(figsize=(12, 0.9 + 0.35 * len(rows)), layout="constrained")
    axes = fig.subplots(1, 2)
    names = [f"{r['scene']} {r['rig']} {r['method']}" for r in rows]
    y = np.arange(len(rows))
    axes[0].barh(y, [r["MAE"] for r in rows], color="#4a7")
    axes[0].set(yticks=y, yticklabels=names, xlabel="MAE (% of N, legacy)")
    axes[1].barh(y, [r[">3"] for r in rows], color="#a74")
    axes[1].set(yticks=y, yticklabels=[""] * len(rows), xlabel=">3 (% of pixels, legacy)")
    for ax in axes:
        ax.invert_yaxis()
        ax.grid(axis="x", alpha=0.3)
    return _save(fig, path)


# ==================================================================================================
# omnibench robustness
# ==================================================================================================
def _png(fig) -> bytes:
    """The robustness report's figure as 80 dpi PNG bytes."""
    from benchmark.pages import figure_png

    return figure_png(fig, dpi=80)


def curves_figure(doc: dict[str, Any], metric: str, relative: bool = False) -> bytes:
    """One panel per corruption: `metric` (or its relative degradation, %) against severity, one line per
    method, the clean value dashed."""
    from matplotlib.figure import Figure

    names = list(doc["corruptions"])
    cols = min(5, len(names))
    rows = math.ceil(len(names) / cols)
    fig = Figure(figsize=(2.7 * cols, 2.3 * rows + 0.3), layout="constrained")
    axes = fig.subplots(rows, cols, squeeze=False, sharex=True)
    for ax in axes.ravel()[len(names) :]:
        ax.axis("off")
    colours = {"sweep": "tab:blue", "omnids": "tab:orange"}
    for ax, name in zip(axes.ravel(), names):
        for method, md in doc["methods"].items():
            sev = md["cells"].get(name, {})
            xs = [int(s) for s in sev]
            if relative:
                ys = [100 * v if (v := sev[s]["relative_degradation"].get(metric)) is not None else np.nan for s in sev]
            else:
                ys = [cell_metric(sev[s], metric) for s in sev]
                c = cell_metric(md["clean"], metric)
                if c is not None:
                    ax.axhline(c, color=colours.get(method, "k"), ls="--", lw=0.8)
            ax.plot(xs, [np.nan if y is None else y for y in ys], "o-", ms=3, color=colours.get(method), label=method)
        ax.set_title(name.replace("_", " "), fontsize=9)
        ax.set_xticks(list(SEVERITIES))
        ax.tick_params(labelsize=7)
        ax.grid(alpha=0.3)
    axes[0, 0].legend(fontsize=7)
    label = f"{metric} change (%)" if relative else f"{metric} (% of N)"
    fig.supxlabel("severity", fontsize=9)
    fig.supylabel(label, fontsize=9)
    return _png(fig)


def labelled_strip(panels: list[np.ndarray], labels: list[str], width_px: int = 128) -> bytes:
    """Images (h, w) or (h, w, 3) uint8 side by side as PNG bytes, each resized to `width_px` wide (all to the
    first one's aspect), grey ones as RGB, with its label in white on a black box at the top left."""
    import cv2

    from rigsim.dataset import encode_png

    h, w = panels[0].shape[:2]
    size = (width_px, round(h * width_px / w))
    small = []
    for p, text in zip(panels, labels):
        q = cv2.resize(p, size, interpolation=cv2.INTER_AREA)
        q = np.ascontiguousarray(q if q.ndim == 3 else np.repeat(q[..., None], 3, axis=2))
        (tw, th), _ = cv2.getTextSize(text, cv2.FONT_HERSHEY_SIMPLEX, 0.38, 1)
        cv2.rectangle(q, (0, 0), (tw + 6, th + 8), (0, 0, 0), -1)
        cv2.putText(q, text, (3, th + 4), cv2.FONT_HERSHEY_SIMPLEX, 0.38, (255, 255, 255), 1, cv2.LINE_AA)
        small.append(q)
    return encode_png(np.concatenate(small, axis=1))
