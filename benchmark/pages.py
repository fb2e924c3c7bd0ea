"""The page machinery of every HTML page of the suite (omnibench report, demo, rig study, robustness).

One Jinja2 environment per template search path (autoescape on, undefined names are errors) over the
templates of the calling packages and then benchmark's own: `_base.html.j2` (the one layout and style
sheet) and `_macros.html.j2` (tables, ERP panels, colour bars, legends). One number format (`fmt_num`, the
`num` filter), one figure-to-data-URI helper (`figure_uri`), and the pieces that make a table draw its own
conclusion: `best_cells` marks the best value of every row (lower is better unless told otherwise) and
`winner_sentence` says, computed from the numbers, where each method wins.

Pages are self-contained files: every image is a base64 PNG, the style sheet is inline. Library code
only: matplotlib through `Figure` and the Agg canvas, never pyplot or `matplotlib.use`.
"""

from __future__ import annotations

import base64
import functools
import io
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from rigsim.dataset import DatasetError

CAMERA_THUMB_PX = 360
"""Fisheye inputs are shown at most this many pixels wide."""
ERROR_DISPLAY_MAX_PCT = 10.0
"""Every page's error maps saturate at 10 % of N: the `>5` threshold is the middle of the scale (at 5 most pixels
of the demo's methods were one flat colour, at 20 a good model's errors all looked black)."""
INVDEPTH_LABEL = "inverse depth (1/m); colour top: 99th percentile of the frame's GT"
"""The colour-bar label of every inverse-depth panel (one quantity and scale on every page)."""
ERROR_LABEL = f"|index error|, % of N (saturating at {ERROR_DISPLAY_MAX_PCT:g}; the >5 threshold is mid-scale)"
"""The colour-bar label of every error panel."""
LOWER_IS_BETTER_NOTE = (
    "Lower is better for every error (>1, >3, >5, MAE, RMS, AbsRel, RMSE); higher is better for coverage and the "
    "δ columns."
)
BEST_IN_BOLD_NOTE = "The best value of each row is in bold."


# ==================================================================================================
# Templates and numbers
# ==================================================================================================
def fmt_num(v: Any, digits: int = 2) -> str:
    """The one number format of the pages: `digits` decimals, '–' for no value (None, NaN), ints as they are."""
    if v is None or (isinstance(v, float) and not math.isfinite(v)):
        return "–"
    if isinstance(v, bool) or isinstance(v, int | np.integer):
        return str(v)
    if isinstance(v, float | np.floating):
        return f"{float(v):.{digits}f}"
    return str(v)


@functools.cache
def template_env(*packages: str):
    """The Jinja2 environment over the templates of `packages` (searched in order), then benchmark's own
    (the base layout and macros); one per search path. Filters: `num` (fmt_num)."""
    import jinja2

    loaders = [jinja2.PackageLoader(p, "templates") for p in (*packages, "benchmark")]
    env = jinja2.Environment(
        loader=jinja2.ChoiceLoader(loaders),
        autoescape=True,
        undefined=jinja2.StrictUndefined,
        trim_blocks=True,
        lstrip_blocks=True,
    )
    env.filters["num"] = fmt_num
    return env


def render_page(template: str, *packages: str, **context: Any) -> str:
    """Render `template` (found in `packages`, then benchmark) with the shared base layout."""
    return template_env(*packages).get_template(template).render(**context)


# ==================================================================================================
# Images
# ==================================================================================================
def png_uri(data: bytes) -> str:
    """PNG bytes as a data URI."""
    return "data:image/png;base64," + base64.b64encode(data).decode()


PNG_COMPRESS_LEVEL = 3
"""zlib level of every PNG of the pages: 2.2x faster to write than the default 6 for 13 % more bytes (measured on
the demo's ERP previews); encoding was a third of a report's figure time."""


def _png_bytes(rgb_or_rgba: np.ndarray) -> bytes:
    """An (h, w, 3|4) uint8 array as PNG bytes (Pillow, PNG_COMPRESS_LEVEL, no metadata: the same bytes every run)."""
    from PIL import Image

    buf = io.BytesIO()
    Image.fromarray(np.ascontiguousarray(rgb_or_rgba)).save(buf, format="png", compress_level=PNG_COMPRESS_LEVEL)
    return buf.getvalue()


def figure_png(fig, dpi: float | None = None) -> bytes:
    """PNG bytes of a matplotlib Figure (Agg canvas, no pyplot, no timestamp in the file). Drawn once on the
    canvas and encoded from its pixels, which is what `savefig` does at the figure's dpi, at about half its cost."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg

    canvas = FigureCanvasAgg(fig)
    if dpi is not None:
        fig.set_dpi(dpi)
    canvas.draw()
    return _png_bytes(np.asarray(canvas.buffer_rgba()))


def figure_uri(fig, dpi: float | None = None) -> str:
    """The one figure-to-data-URI helper of the pages."""
    return png_uri(figure_png(fig, dpi))


def rgb_uri(rgb: np.ndarray) -> str:
    """An (h, w, 3) uint8 or float [0, 1] RGB array as a PNG data URI, at its own resolution."""
    arr = np.asarray(rgb)
    if arr.dtype != np.uint8:
        arr = (np.clip(arr, 0, 1) * 255).astype(np.uint8)
    return png_uri(_png_bytes(arr))


@functools.lru_cache(maxsize=64)
def colourbar_uri(scale, label: str) -> str:
    """A horizontal colour bar of a `rigsim.colour` scale (frozen, hashable), labelled with the quantity and its
    unit. Cached: a page repeats the same few bars (every error map's, every panel of one frame's)."""
    from matplotlib.figure import Figure

    fig = Figure(figsize=(5.2, 0.62), dpi=100, layout="constrained")
    ax = fig.add_subplot(1, 1, 1)
    cb = fig.colorbar(scale.mappable(), cax=ax, orientation="horizontal")
    cb.set_label(label, fontsize=8)
    ax.tick_params(labelsize=8)
    return figure_uri(fig)


@dataclass(frozen=True)
class Panel:
    """One ERP image of a page: caption, image, optional colour bar and legend [(name, css colour)]."""

    title: str
    src: str
    colourbar: str | None = None
    legend: tuple[tuple[str, str], ...] = ()


def erp_panel(
    title: str, rgb: np.ndarray, colourbar: str | None = None, legend: Sequence[tuple[str, str]] = ()
) -> Panel:
    return Panel(title, rgb_uri(rgb), colourbar, tuple(legend))


def camera_images(ds, frame: int, max_px: int = CAMERA_THUMB_PX) -> list[dict[str, str | None]]:
    """The fisheye inputs of a frame as [{title, src}] (src None when the image is missing), downsampled to at
    most `max_px` wide."""
    out = []
    for k in range(ds.num_cameras):
        try:
            img = np.asarray(ds.read_image(k, frame))
        except DatasetError:
            out.append({"title": f"cam{k + 1}", "src": None})
            continue
        step = max(1, int(np.ceil(img.shape[1] / max_px)))
        img = img[::step, ::step]
        if img.ndim == 2:
            img = np.repeat(img[..., None], 3, axis=2)
        if img.dtype != np.uint8:
            img = np.clip(img / max(float(np.max(img)), 1e-9), 0, 1)
        out.append({"title": f"cam{k + 1}", "src": rgb_uri(img[..., :3])})
    return out


# ==================================================================================================
# Tables that draw their conclusion
# ==================================================================================================
HIGHER_IS_BETTER = frozenset({"coverage", "coverage_sa", "d1", "d2", "d3"})
"""Metrics where a larger number is better; every other metric of the suite is an error (lower is better)."""


def lower_is_better(metric: str) -> bool:
    return metric.split(" ")[0] not in HIGHER_IS_BETTER


def best_index(values: Sequence[float | None], lower: bool = True) -> list[int]:
    """Positions of the best value (ties: all of them); [] when fewer than two values exist."""
    vals = [(i, float(v)) for i, v in enumerate(values) if v is not None and math.isfinite(float(v))]
    if len(vals) < 2:
        return []
    best = min(v for _, v in vals) if lower else max(v for _, v in vals)
    return [i for i, v in vals if abs(v - best) <= 1e-12 * max(1.0, abs(best))]


def best_cells(values: Sequence[float | None], lower: bool = True, digits: int = 2) -> list[dict[str, Any]]:
    """Table cells {text, best} of one row of comparable numbers, the best one(s) marked (drawn in bold)."""
    best = set(best_index(values, lower))
    return [{"text": fmt_num(v, digits), "best": i in best} for i, v in enumerate(values)]


def _join(names: Sequence[str], most: int = 6) -> str:
    names = list(names)
    if len(names) > most:
        names = [*names[:most], f"{len(names) - most} more"]
    return names[0] if len(names) == 1 else ", ".join(names[:-1]) + " and " + names[-1]


def winner_sentence(
    rows: Mapping[str, Mapping[str, float | None]],
    subject: str,
    what: str = "labels",
    lower: bool | Mapping[str, bool] = True,
) -> str:
    """One sentence, computed from the numbers, saying where each method has the best value.

    rows: {row name: {method: value}}; subject: what is compared ("MAE", "On things"); lower: whether lower is
    better, for all rows or per row (then the sentence does not repeat it). E.g. "MAE (lower is better): sweep is
    best on near, edge and thin (3 of 7 labels), omnids on the other 4." Rows with fewer than two values are left
    out; ties are named."""
    wins: dict[str, list[str]] = {}
    ties: list[str] = []
    counted = 0
    for row, by in rows.items():
        methods = list(by)
        best = best_index([by[m] for m in methods], lower if isinstance(lower, bool) else lower[row])
        if not best:
            continue
        counted += 1
        if len(best) > 1:
            ties.append(row)
        else:
            wins.setdefault(methods[best[0]], []).append(row)
    head = subject + (f" ({'lower' if lower else 'higher'} is better)" if isinstance(lower, bool) else "")
    if not counted:
        return f"{head}: no {what} with numbers of two methods to compare."
    if len(wins) == 1 and not ties:
        ((m, won),) = wins.items()
        where = _join(won) if counted <= 6 else "every one"
        return f"{head}: {m} is best on {where} (all {counted} {what})."
    ranked = sorted(wins.items(), key=lambda kv: len(kv[1]))
    parts = [f"{m} is best on {_join(won)} ({len(won)} of {counted} {what})" for m, won in ranked[:-1]]
    if ranked:
        m, won = ranked[-1]
        if not parts:
            parts.append(f"{m} is best on {_join(won)} ({len(won)} of {counted} {what})")
        else:
            parts.append(f"{m} on {_join(won)}" if len(won) <= 6 else f"{m} on the other {len(won)}")
    text = f"{head}: " + ", ".join(parts)
    if ties:
        text += f"; tied on {_join(ties)}"
    return text + "."
