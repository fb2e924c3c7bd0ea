"""The rig as ONE Mitsuba sensor: every camera side by side on one film, rays from the contract.

Design (measured in docs/perf/render.md): a Python `mi.Sensor` rendered by `mi.render` is traced
into the same Dr.Jit kernel as the integrator, so it costs what Mitsuba's own perspective sensor
costs; building ray arrays in numpy and calling the integrator per camera was ~3x slower.

* **Film layout** (`FilmLayout`): camera k occupies film columns [x0_k, x0_k + W_k), rows [0, H_k),
  left to right with a `gap_px` column between cameras. One `mi.render` call renders the whole rig.
  The gap keeps Dr.Jit's float32 round-off away from camera boundaries: a sample is attributed to
  the camera whose tile contains it, and the only ambiguous positions lie inside the gap, whose
  pixels are discarded.
* **Rays** (`build_ray_table`): the contract's `pixel_to_ray` is evaluated in float64 at every
  integer pixel position of each camera plus a `margin_px` ring (positions outside the image are
  valid inputs of the contract), rotated to the rig frame and stored as a float32 RGBA texture
  (xyz direction, 1 where the contract's ray is finite). The sensor interpolates it bilinearly at the
  sample's continuous position and normalises: at a pixel centre this *is* the contract's ray
  (tested), between centres it is the interpolation of its neighbours.
* **Pixel filter** (`PixelFilter`): the film always accumulates with a box filter, so each sample
  lands in exactly one pixel. Float additions into a pixel from two threads happen at most once
  (a pixel's samples are consecutive), which keeps the sum order-independent: a frame is bit
  identical for any Dr.Jit thread count. A wider reconstruction filter is obtained by *filter
  importance sampling* (as Cycles does): the sensor moves each sample's ray position by an offset
  drawn from the filter. Mitsuba's own Gaussian film splats into neighbours with atomic adds, whose
  order varies between runs (measured), so it is not used.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cache
from typing import Any, Literal

import numpy as np

from ..rig import Rig
from .errors import RenderSettingsError, out_of_range


@dataclass(frozen=True)
class PixelFilter:
    """How sample positions are spread over the image plane (built from a mapping by `omnicore.typed`,
    `to_plain` is the inverse; `parse` reads the CLI form).

    kind: 'box' (uniform over the pixel's square: plain area sampling) or 'gaussian' (separable
        Gaussian of standard deviation `sigma_px`, truncated at 3 sigma, realised by warping the
        film's uniform jitter; see `warp_jitter`).
    sigma_px: the Gaussian's standard deviation in pixels, [0.2, 2.0] (unused by 'box').
    """

    kind: Literal["box", "gaussian"] = "box"
    sigma_px: float = 0.5

    def __post_init__(self) -> None:
        if self.kind not in ("box", "gaussian"):
            raise out_of_range("pixel filter", "kind", "'box' or 'gaussian'", self.kind)
        if self.kind == "gaussian" and not 0.2 <= self.sigma_px <= 2.0:
            # Below 0.2 px the truncated support (3 sigma) no longer covers the pixel's own square,
            # which the warp needs (see warp_jitter).
            raise out_of_range("pixel filter", "sigma_px", "a gaussian sigma in [0.2, 2.0] pixels", self.sigma_px)

    @property
    def radius_px(self) -> float:
        """Largest offset of a sample from its pixel centre, pixels."""
        return 0.5 if self.kind == "box" else 3.0 * self.sigma_px

    def describe(self) -> str:
        return "box" if self.kind == "box" else f"gaussian(sigma={self.sigma_px:g}px)"

    @classmethod
    def parse(cls, text: str) -> PixelFilter:
        """'box', 'gaussian' or 'gaussian:0.4' (the `--pixel-filter` form)."""
        kind, _, sigma = text.partition(":")
        try:
            return cls(kind, float(sigma)) if sigma else cls(kind)
        except ValueError as exc:
            raise RenderSettingsError(
                f"bad pixel filter {text!r}: {exc} (expected 'box', 'gaussian' or 'gaussian:SIGMA')"
            ) from None


def _gaussian_constants(sigma: float) -> tuple[float, float, float, float]:
    """(radius, lower CDF offset a, normaliser Z, tail mass m) of the truncated Gaussian on [-R, R]."""
    radius = 3.0 * sigma

    def phi(x: float) -> float:
        return 0.5 * (1.0 + math.erf(x / math.sqrt(2.0)))

    a = phi(-radius / sigma)
    z = 1.0 - 2.0 * a
    m = (phi(-0.5 / sigma) - a) / z  # mass of [-R, -0.5] (and, by symmetry, of [0.5, R])
    return radius, a, z, m


def warp_jitter(j, pixel_filter: PixelFilter, *, select, erfinv):
    """Offset h(j) added to a film position x = pixel + j (j in [0, 1)) so that x + h(j) - (pixel + 0.5)
    follows the filter's distribution. Works on numpy arrays or Dr.Jit arrays (pass np.where /
    scipy.special.erfinv or dr.select / dr.erfinv).

    The film hands the sensor x = pixel + j in float32; recovering `pixel` by floor(x) is ambiguous
    by one when j is within an ulp of 0 or 1. The warp is therefore built with h(0) = h(1) = 0, so
    the final position x + h(frac(x)) is continuous in x and the ambiguity has no effect.
    w(j) = j - 0.5 + h(j) (the offset from the pixel centre) runs continuously from -0.5 down to -R,
    up to +R and back down to +0.5, at speeds chosen so that its density is the filter's: the tails
    [-R, -0.5] and [0.5, R] are traversed twice at half density, the middle once at full density.
    """
    if pixel_filter.kind == "box":
        return j * 0.0
    sigma = pixel_filter.sigma_px
    _, a, z, m = _gaussian_constants(sigma)

    def inv_cdf(u):  # inverse CDF of the truncated Gaussian on [-R, R]
        return sigma * math.sqrt(2.0) * erfinv(2.0 * (a + u * z) - 1.0)

    t = j - 0.5 * m
    u_a = m - 2.0 * j  # j in [0, m/2): -0.5 -> -R
    u_b1 = 2.0 * t  # t in [0, m/2): -R -> -0.5
    u_b2 = t + 0.5 * m  # t in [m/2, 1 - 3m/2): -0.5 -> 0.5
    u_b3 = 1.0 - m + 2.0 * (t - (1.0 - 1.5 * m))  # t in [1 - 3m/2, 1 - m): 0.5 -> R
    u_c = 1.0 - 2.0 * (j - (1.0 - 0.5 * m))  # j in [1 - m/2, 1): R -> 0.5
    u = select(
        j < 0.5 * m,
        u_a,
        select(t < 0.5 * m, u_b1, select(t < 1.0 - 1.5 * m, u_b2, select(j < 1.0 - 0.5 * m, u_b3, u_c))),
    )
    w = inv_cdf(u)
    return w - (j - 0.5)


@dataclass(frozen=True)
class FilmLayout:
    """Placement of the rig's cameras on the shared film and in the shared ray table.

    sizes: (height, width) per camera. gap_px: film columns between cameras. margin_px: ring of extra
    table texels around each camera (covers filter offsets and the bilinear footprint).
    """

    sizes: tuple[tuple[int, int], ...]
    gap_px: int = 1
    margin_px: int = 2

    @classmethod
    def for_rig(cls, rig: Rig, pixel_filter: PixelFilter, gap_px: int = 1) -> FilmLayout:
        return cls(tuple(c.image_size for c in rig.cameras), gap_px, int(math.ceil(pixel_filter.radius_px)) + 1)

    @property
    def num_cameras(self) -> int:
        return len(self.sizes)

    @property
    def film_x0(self) -> tuple[int, ...]:
        """First film column of each camera."""
        out, x = [], 0
        for _, w in self.sizes:
            out.append(x)
            x += w + self.gap_px
        return tuple(out)

    @property
    def film_width(self) -> int:
        return sum(w for _, w in self.sizes) + self.gap_px * (self.num_cameras - 1)

    @property
    def film_height(self) -> int:
        return max(h for h, _ in self.sizes)

    @property
    def table_x0(self) -> tuple[int, ...]:
        """First ray-table column of each camera's tile (its margin included)."""
        out, x = [], 0
        for _, w in self.sizes:
            out.append(x)
            x += w + 2 * self.margin_px
        return tuple(out)

    @property
    def table_shape(self) -> tuple[int, int]:
        m = self.margin_px
        return self.film_height + 2 * m, sum(w + 2 * m for _, w in self.sizes)

    @property
    def boundaries(self) -> tuple[float, ...]:
        """Film x (continuous) where camera k+1 starts being chosen: the middle of each gap."""
        return tuple(x0 - 0.5 * self.gap_px for x0 in self.film_x0[1:])

    def useful_pixels(self) -> int:
        return sum(h * w for h, w in self.sizes)

    def film_pixels(self) -> int:
        return self.film_width * self.film_height

    def crop(self, film: np.ndarray, cam_index: int) -> np.ndarray:
        """Camera `cam_index`'s (H, W, ...) image out of a (film_height, film_width, ...) film."""
        h, w = self.sizes[cam_index]
        x0 = self.film_x0[cam_index]
        return film[:h, x0 : x0 + w]

    def film_position(self, cam_index: int, pix: np.ndarray) -> np.ndarray:
        """Contract pixel positions (col, row) (..., 2) of a camera -> normalised film positions in [0, 1]^2
        (what Mitsuba hands the sensor): pixel centre (c, r) is film point (x0 + c + 0.5, r + 0.5)."""
        pix = np.asarray(pix, dtype=np.float64)
        x = (self.film_x0[cam_index] + pix[..., 0] + 0.5) / self.film_width
        y = (pix[..., 1] + 0.5) / self.film_height
        return np.stack([x, y], -1)


def build_ray_table(rig: Rig, layout: FilmLayout) -> tuple[np.ndarray, np.ndarray]:
    """The sensor's ray texture and camera centres, rig frame (the renderer moves the scene into the rig
    frame, see `translate.scene_to_mitsuba`, so one table serves every frame).

    Returns:
        table: (TH, TW, 4) float32; texel (row m + r, table_x0[k] + m + c) holds camera k's unit ray at
            contract pixel (col c, row r), for c in [-m, W+m), r in [-m, H+m) (m = margin_px), and 1.0
            in channel 3 where that ray is finite (0.0 and the optical axis where it is not, e.g. outside
            a double-sphere camera's domain, or rows beyond a shorter camera's height).
        origins: (N, 3) float64 camera centres in the rig frame.
    """
    th, tw = layout.table_shape
    table = np.zeros((th, tw, 4), dtype=np.float32)
    table[..., 2] = 1.0
    m = layout.margin_px
    for k, cam in enumerate(rig.cameras):
        h, w = cam.image_size
        rows, cols = np.meshgrid(
            np.arange(-m, h + m, dtype=np.float64), np.arange(-m, w + m, dtype=np.float64), indexing="ij"
        )
        rays_cam, _ = cam.pixel_to_ray(np.stack([cols, rows], -1))
        defined = np.all(np.isfinite(rays_cam), axis=-1)
        axis = np.array([0.0, 0.0, 1.0])
        rays_cam = np.where(defined[..., None], rays_cam, axis)
        dirs_rig = rig.poses[k].dirs_cam_to_rig(rays_cam)
        x0 = layout.table_x0[k]
        table[: h + 2 * m, x0 : x0 + w + 2 * m, :3] = dirs_rig
        table[: h + 2 * m, x0 : x0 + w + 2 * m, 3] = defined
    return table, rig.centres_m()


SENSOR_PLUGIN = "rigsim_rig_fisheye"


@cache
def sensor_class(variant: str):
    """The Python sensor class for `variant` (defined and registered once per variant)."""
    from .variant import mitsuba

    mi = mitsuba()
    if mi.variant() != variant:
        raise RuntimeError(f"sensor_class({variant!r}) requested while the active variant is {mi.variant()!r}")
    import drjit as dr

    scalar = variant.startswith("scalar")

    class RigFisheyeSensor(mi.Sensor):
        """All cameras of a rig on one film (see the module docstring). Configure with `configure`."""

        def __init__(self, props):
            mi.Sensor.__init__(self, props)
            self._layout: FilmLayout | None = None

        def configure(
            self, layout: FilmLayout, table: np.ndarray, origins: np.ndarray, pixel_filter: PixelFilter
        ) -> None:
            size = self.film().size()
            if (int(size[0]), int(size[1])) != (layout.film_width, layout.film_height):
                raise ValueError(
                    f"sensor film is {size[0]}x{size[1]}, layout needs {layout.film_width}x{layout.film_height}"
                )
            self._layout = layout
            self._filter = pixel_filter
            self._table_np = np.ascontiguousarray(table, dtype=np.float32)
            self._origins_np = np.asarray(origins, dtype=np.float64)
            th, tw = layout.table_shape
            self._tex = mi.Texture2f(
                mi.TensorXf(self._table_np),
                filter_mode=dr.FilterMode.Linear,
                wrap_mode=dr.WrapMode.Clamp,
                use_accel=False,
            )
            self._fw, self._fh = float(layout.film_width), float(layout.film_height)
            self._tw, self._th = float(tw), float(th)
            self._m = float(layout.margin_px)
            if not scalar:
                self._origins = mi.Point3f(self._origins_np.T.astype(np.float32))
                self._film_x0 = mi.Float(np.asarray(layout.film_x0, np.float32))
                self._table_x0 = mi.Float(np.asarray(layout.table_x0, np.float32))
                self._col_max = mi.Float(np.asarray([w - 1 + layout.margin_px for _, w in layout.sizes], np.float32))

        # -- the ray of one (vector of) film position(s) ---------------------------------------------
        def _ray(self, time, sample2):
            if self._layout is None:
                raise RuntimeError("RigFisheyeSensor.configure() was not called")
            if scalar:
                return self._ray_scalar(time, sample2)
            x = sample2.x * self._fw
            y = sample2.y * self._fh
            k = mi.UInt32(0)
            for b in self._layout.boundaries:
                k += dr.select(x >= b, mi.UInt32(1), mi.UInt32(0))
            if self._filter.kind != "box":
                x = x + warp_jitter(x - dr.floor(x), self._filter, select=dr.select, erfinv=dr.erfinv)
                y = y + warp_jitter(y - dr.floor(y), self._filter, select=dr.select, erfinv=dr.erfinv)
            # film x -> contract column of camera k (pixel centre of column c is at film x0 + c + 0.5)
            col = x - dr.gather(mi.Float, self._film_x0, k) - 0.5
            col = dr.clip(col, -self._m, dr.gather(mi.Float, self._col_max, k))
            row = dr.clip(y - 0.5, -self._m, self._fh - 1.0 + self._m)
            u = (dr.gather(mi.Float, self._table_x0, k) + col + self._m + 0.5) / self._tw
            v = (row + self._m + 0.5) / self._th
            val = self._tex.eval(mi.Point2f(u, v))
            d = dr.normalize(mi.Vector3f(val[0], val[1], val[2]))
            weight = dr.select(val[3] > 0.999, 1.0, 0.0)
            o = dr.gather(mi.Point3f, self._origins, k)
            return mi.Ray3f(o, d, time, []), mi.Spectrum(weight)

        def _ray_scalar(self, time, sample2):
            layout = self._layout
            x = float(sample2[0]) * self._fw
            y = float(sample2[1]) * self._fh
            k = sum(1 for b in layout.boundaries if x >= b)
            if self._filter.kind != "box":
                from scipy.special import erfinv

                x += float(warp_jitter(np.float64(x - math.floor(x)), self._filter, select=np.where, erfinv=erfinv))
                y += float(warp_jitter(np.float64(y - math.floor(y)), self._filter, select=np.where, erfinv=erfinv))
            col = min(max(x - layout.film_x0[k] - 0.5, -self._m), layout.sizes[k][1] - 1 + self._m)
            row = min(max(y - 0.5, -self._m), self._fh - 1.0 + self._m)
            u = (layout.table_x0[k] + col + self._m + 0.5) / self._tw
            v = (row + self._m + 0.5) / self._th
            val = self._tex.eval(mi.Point2f(u, v))
            d = dr.normalize(mi.Vector3f(val[0], val[1], val[2]))
            o = mi.Point3f(*(float(c) for c in self._origins_np[k]))
            return mi.Ray3f(o, d, time, []), mi.Spectrum(1.0 if val[3] > 0.999 else 0.0)

        def sample_ray(self, time, sample1, sample2, sample3, active=True):
            return self._ray(time, sample2)

        def sample_ray_differential(self, time, sample1, sample2, sample3, active=True):
            ray, weight = self._ray(time, sample2)
            return mi.RayDifferential3f(ray), weight

        def to_string(self):
            n = self._layout.num_cameras if self._layout else 0
            return f"RigFisheyeSensor[cameras={n}, filter={self._filter.describe() if self._layout else '?'}]"

    mi.register_sensor(SENSOR_PLUGIN, lambda props: RigFisheyeSensor(props))
    return RigFisheyeSensor


@dataclass
class RigSensor:
    """A configured rig sensor plus what is needed to cut its film into per-camera images."""

    sensor: Any
    layout: FilmLayout
    pixel_filter: PixelFilter

    def crop_all(self, film: np.ndarray) -> list[np.ndarray]:
        return [self.layout.crop(film, k) for k in range(self.layout.num_cameras)]


def make_rig_sensor(rig: Rig, pixel_filter: PixelFilter = PixelFilter(), gap_px: int = 1) -> RigSensor:
    """Build the Mitsuba sensor that renders every camera of `rig` in one `mi.render` call."""
    from .variant import mitsuba

    mi = mitsuba()
    sensor_class(mi.variant())
    layout = FilmLayout.for_rig(rig, pixel_filter, gap_px)
    sensor = mi.load_dict(
        {
            "type": SENSOR_PLUGIN,
            "film": {
                "type": "hdrfilm",
                "width": layout.film_width,
                "height": layout.film_height,
                "pixel_format": "rgb",
                "component_format": "float32",
                "rfilter": {"type": "box"},
                "sample_border": False,
            },
            "sampler": {"type": "independent"},
        }
    )
    table, origins = build_ray_table(rig, layout)
    sensor.configure(layout, table, origins, pixel_filter)
    return RigSensor(sensor, layout, pixel_filter)


__all__ = [
    "PixelFilter",
    "FilmLayout",
    "RigSensor",
    "build_ray_table",
    "make_rig_sensor",
    "sensor_class",
    "warp_jitter",
    "SENSOR_PLUGIN",
]
