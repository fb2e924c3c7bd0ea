"""The one inverse-depth colouriser of the suite: prediction PNGs, the TIFF thumbnails, `rigsim preview`, the
omnibench report, the demo, study and robustness pages.

Inverse depth (1/m) or the continuous inverse index (both grow towards the camera) is drawn with the
`magma` colour map from 0 to the top of the scale; pixels without a value (not valid, NaN or +-inf) get
one fixed colour. The top of the scale is either given or a high percentile (99th) of the valid values, so
that a few very close pixels do not wash out the rest; a figure fits ONE scale to its ground truth
(`InvDepthScale.fit(gt, valid)`) and draws GT and every prediction with it, with a colour bar in the
quantity's unit.

    from rigsim.colour import InvDepthScale, colourise_invdepth
    rgb = colourise_invdepth(invdepth_per_m, valid)          # (h, w, 3) uint8, invalid pixels black
    scale = InvDepthScale.fit(gt_index, valid)               # one scale for GT and every prediction
    ax.imshow(scale.rgb(pred_index, pred_valid)); fig.colorbar(scale.mappable(), ax=ax)
    png = with_colourbar_png(rgb, scale, "inverse depth (1/m)")  # the image with its colour bar below

Error maps (|index error| in percent of N) use `ErrorScale` (viridis, saturating at a fixed percentage).
numpy and matplotlib's colour maps only, imported lazily: no pyplot, no global matplotlib state, and
`import rigsim` stays light.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

INVDEPTH_CMAP = "magma"
"""Colour map of inverse depth and inverse index (dark = far, bright = near)."""
ERROR_CMAP = "viridis"
"""Colour map of error maps."""
SCALE_PERCENTILE = 99.0
"""Default top of the inverse-depth scale: this percentile of the valid values."""
INVALID_RGB = (0, 0, 0)
"""Colour of pixels without a value in PNGs (black, as the prediction PNGs have always been)."""
INVALID_DISPLAY = (0.75, 0.75, 0.75)
"""Colour of pixels without a value in report figures (light grey, so that black stays 'far')."""


def _colormap(name: str):
    from matplotlib import colormaps

    return colormaps[name]


def _as_float(values: np.ndarray) -> np.ndarray:
    """Floating arrays keep their dtype (float32 maps give the same bytes as they always did), others float64."""
    v = np.asarray(values)
    return v if np.issubdtype(v.dtype, np.floating) else v.astype(np.float64)


def _value_mask(values: np.ndarray, valid: np.ndarray | None) -> np.ndarray:
    finite = np.isfinite(values)
    return finite if valid is None else (np.asarray(valid, bool) & finite)


@dataclass(frozen=True)
class _Scale:
    vmax: float
    vmin: float
    cmap: str

    def normalised(self, values: np.ndarray, valid: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        """(values - vmin) / (vmax - vmin) clipped to [0, 1] (0 where no value), and the value mask."""
        v = _as_float(values)
        ok = _value_mask(v, valid)
        span = max(self.vmax - self.vmin, 1e-9)
        return np.clip(np.where(ok, v - self.vmin, 0.0) / span, 0, 1), ok

    def rgb_float(
        self, values: np.ndarray, valid: np.ndarray | None = None, invalid: tuple[float, float, float] = INVALID_DISPLAY
    ) -> np.ndarray:
        """(h, w, 3) float RGB in [0, 1]; pixels without a value get `invalid` (floats in [0, 1])."""
        t, ok = self.normalised(values, valid)
        rgb = _colormap(self.cmap)(t)[..., :3]
        rgb[~ok] = invalid
        return rgb

    def rgb(
        self, values: np.ndarray, valid: np.ndarray | None = None, invalid: tuple[int, int, int] = INVALID_RGB
    ) -> np.ndarray:
        """(h, w, 3) uint8 RGB; pixels without a value (not valid, NaN, +-inf) get `invalid` (0..255)."""
        rgb = self.rgb_float(values, valid, tuple(c / 255 for c in invalid))
        return (rgb * 255).astype(np.uint8)

    def mappable(self):
        """A matplotlib ScalarMappable with this scale, for `fig.colorbar(scale.mappable(), ax=...)`."""
        from matplotlib.cm import ScalarMappable
        from matplotlib.colors import Normalize

        return ScalarMappable(Normalize(self.vmin, self.vmax), _colormap(self.cmap))


@dataclass(frozen=True)
class InvDepthScale(_Scale):
    """A colour scale for inverse depth (1/m) or the inverse index: `magma` from vmin to vmax."""

    vmax: float = 1.0
    vmin: float = 0.0
    cmap: str = INVDEPTH_CMAP

    @classmethod
    def fit(
        cls,
        values: np.ndarray,
        valid: np.ndarray | None = None,
        vmax: float | None = None,
        percentile: float = SCALE_PERCENTILE,
    ) -> InvDepthScale:
        """The scale from 0 to `vmax`, or (vmax None or 0) to the `percentile` of the valid finite values
        (1.0 when there is none)."""
        if vmax:
            return cls(float(vmax))
        v = _as_float(values)
        ok = _value_mask(v, valid)
        return cls(float(np.percentile(v[ok], percentile)) if ok.any() else 1.0)


@dataclass(frozen=True)
class ErrorScale(_Scale):
    """A colour scale for |index error| in percent of N: `viridis` from 0 to `vmax` (saturating there)."""

    vmax: float = 5.0
    vmin: float = 0.0
    cmap: str = ERROR_CMAP


def colourise_invdepth(
    invdepth: np.ndarray,
    valid: np.ndarray | None = None,
    vmax: float | None = None,
    invalid: tuple[int, int, int] = INVALID_RGB,
) -> np.ndarray:
    """(h, w) inverse depth (1/m) or inverse index -> (h, w, 3) uint8 RGB (magma); pixels that are not
    valid or not finite get `invalid` (black). vmax: top of the scale (default: 99th percentile of the
    valid values)."""
    return InvDepthScale.fit(invdepth, valid, vmax).rgb(invdepth, valid, invalid)


def with_colourbar_png(rgb: np.ndarray, scale: _Scale, label: str, dpi: int = 100) -> bytes:
    """PNG bytes of an (h, w, 3) image at its own resolution with a horizontal colour bar of `scale` below it,
    labelled `label` (the quantity and its unit)."""
    import io

    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    h, w = rgb.shape[:2]
    bar_in = 0.75
    fig = Figure(figsize=(w / dpi, h / dpi + bar_in), dpi=dpi)  # the image at its own resolution
    ax = fig.add_axes((0, bar_in / (h / dpi + bar_in), 1, 1 - bar_in / (h / dpi + bar_in)))
    ax.imshow(rgb, interpolation="nearest", aspect="auto")
    ax.axis("off")
    cax = fig.add_axes((0.1, 0.42 * bar_in / (h / dpi + bar_in), 0.8, 0.14 * bar_in / (h / dpi + bar_in)))
    cb = fig.colorbar(scale.mappable(), cax=cax, orientation="horizontal")
    cb.set_label(label, fontsize=8, labelpad=1)
    cax.tick_params(labelsize=7, pad=1)
    FigureCanvasAgg(fig)
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=dpi, metadata={"Software": None})
    return buf.getvalue()


def with_legend_rgb(rgb: np.ndarray, entries: list[tuple[str, tuple[float, float, float]]], title: str) -> np.ndarray:
    """(H, W, 3) uint8 RGB picture of an (h, w, 3) image of discrete classes at its own resolution with a legend strip below it:
    one colour swatch (RGB in [0, 1]) and label per entry, titled `title` (what the classes count)."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure
    from matplotlib.patches import Patch

    dpi = 100
    h, w = rgb.shape[:2]
    leg_in = 0.45 + 0.18 * ((len(entries) - 1) // 6)  # one legend row per six entries
    total_in = h / dpi + leg_in
    fig = Figure(figsize=(max(w / dpi, 4.0), total_in), dpi=dpi)
    ax = fig.add_axes((0, leg_in / total_in, 1, 1 - leg_in / total_in))
    ax.imshow(rgb, interpolation="nearest", aspect="auto")
    ax.axis("off")
    handles = [Patch(facecolor=colour, edgecolor="0.3", label=label) for label, colour in entries]
    fig.legend(
        handles=handles,
        loc="lower center",
        ncol=min(len(entries), 6),
        fontsize=7,
        title=title,
        title_fontsize=7,
        frameon=False,
        handlelength=1.2,
        columnspacing=1.0,
        borderaxespad=0.1,
    )
    canvas = FigureCanvasAgg(fig)
    canvas.draw()
    return np.array(np.asarray(canvas.buffer_rgba())[..., :3])
