"""Equirectangular (ERP) grids: pixel <-> unit direction in the rig frame (spec 4.3).

For an h x w grid with half-range phi_max: longitude lambda = 2 pi c / w - pi, measured from +Z (front)
towards +X (right); latitude phi = phi_max (r - (h-1)/2) / ((h-1)/2), row 0 looking up (-Y), both end
rows included. Direction = (cos phi sin lambda, sin phi, cos phi cos lambda). Column 0 looks back,
w/4 left, w/2 front, 3w/4 right.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

import numpy as np

from ._xp import as_float, namespace


@dataclass(frozen=True)
class ErpGrid:
    """An ERP grid of `height` x `width` pixels covering latitudes [-phi_max_deg, +phi_max_deg]."""

    height: int
    width: int
    phi_max_deg: float

    def __post_init__(self) -> None:
        if self.height < 2 or self.width < 2:
            raise ValueError(f"ERP grid must be at least 2x2, got {self.height}x{self.width}")
        if not 0 < self.phi_max_deg <= 90:
            raise ValueError(f"ERP phi_max_deg must be in (0, 90], got {self.phi_max_deg}")

    @classmethod
    def parse(cls, text: str) -> ErpGrid:
        """'legacy', 'full', or 'HxW' (full sphere for H >= W/2 - 1... else legacy-like +-45) or 'HxW@PHI'."""
        if text in ERP_PRESETS:
            return ERP_PRESETS[text]
        try:
            size, _, phi = text.partition("@")
            h, w = (int(v) for v in size.lower().split("x"))
            phi_deg = float(phi) if phi else (90.0 if 2 * h >= w else 45.0)
        except ValueError:
            raise ValueError(f"bad ERP grid {text!r}: expected 'legacy', 'full', 'HxW' or 'HxW@PHI_DEG'") from None
        return cls(h, w, phi_deg)

    @property
    def shape(self) -> tuple[int, int]:
        return (self.height, self.width)

    @property
    def phi_max_rad(self) -> float:
        return math.radians(self.phi_max_deg)

    @property
    def row_spacing_rad(self) -> float:
        return 2 * self.phi_max_rad / (self.height - 1)

    def downsampled(self, factor: int) -> ErpGrid:
        """The grid at 1/factor resolution with the same latitude range (as RomniStereo regenerates it)."""
        if self.height % factor or self.width % factor:
            raise ValueError(f"ERP {self.height}x{self.width} is not divisible by {factor}")
        return ErpGrid(self.height // factor, self.width // factor, self.phi_max_deg)

    def latitudes_rad(self) -> np.ndarray:
        """(h,) latitude of each row, radians, float64."""
        half = (self.height - 1) / 2
        return self.phi_max_rad * (np.arange(self.height, dtype=np.float64) - half) / half

    def longitudes_rad(self) -> np.ndarray:
        """(w,) longitude of each column, radians, float64."""
        return 2 * math.pi * np.arange(self.width, dtype=np.float64) / self.width - math.pi

    def pixel_to_dir(self, pix):
        """(col, row) (..., 2), continuous -> unit rig-frame directions (..., 3). numpy or torch."""
        pix = as_float(pix)
        xp = namespace(pix)
        half = (self.height - 1) / 2
        lam = 2 * math.pi * pix[..., 0] / self.width - math.pi
        phi = self.phi_max_rad * (pix[..., 1] - half) / half
        cphi = xp.cos(phi)
        return xp.stack([cphi * xp.sin(lam), xp.sin(phi), cphi * xp.cos(lam)], -1)

    def dir_to_pixel(self, dirs):
        """Directions (..., 3), any length -> (col, row) (..., 2) and validity (latitude inside the grid).

        Inverse of `pixel_to_dir`. Columns are wrapped into [0, w). Valid where the row lies within
        [-0.5, h-0.5] (the rows' own coverage).
        """
        dirs = as_float(dirs)
        xp = namespace(dirs)
        x, y, z = dirs[..., 0], dirs[..., 1], dirs[..., 2]
        n = xp.sqrt(x * x + y * y + z * z)
        lam = xp.atan2(x, z)
        phi = xp.arcsin(xp.clip(y / n, -1.0, 1.0))
        half = (self.height - 1) / 2
        col = xp.remainder((lam + math.pi) * self.width / (2 * math.pi), self.width)
        row = phi / self.phi_max_rad * half + half
        valid = (row >= -0.5) & (row <= self.height - 0.5) & (n > 0)
        return xp.stack([col, row], -1), valid

    def directions(self, dtype=np.float64) -> np.ndarray:
        """(h, w, 3) unit direction of every ERP pixel (row-major, spec 4.3)."""
        rows, cols = np.meshgrid(
            np.arange(self.height, dtype=np.float64), np.arange(self.width, dtype=np.float64), indexing="ij"
        )
        return self.pixel_to_dir(np.stack([cols, rows], -1)).astype(dtype)

    def solid_angle_sr(self) -> np.ndarray:
        """(h, w) solid angle of each pixel in steradians: its row band [phi - d/2, phi + d/2] (clipped to
        the poles) times 2 pi / w. Sums to 4 pi on a full-sphere grid."""
        phi = self.latitudes_rad()
        d = self.row_spacing_rad / 2
        lo = np.clip(phi - d, -math.pi / 2, math.pi / 2)
        hi = np.clip(phi + d, -math.pi / 2, math.pi / 2)
        band = (np.sin(hi) - np.sin(lo)) * (2 * math.pi / self.width)
        return np.repeat(band[:, None], self.width, axis=1)


ERP_PRESETS: dict[str, ErpGrid] = {
    "legacy": ErpGrid(160, 640, 45.0),  # the reference evaluation grid (spec 4.4)
    "full": ErpGrid(320, 640, 90.0),  # full sphere, first and last rows on the poles
}


RESAMPLE_METHODS = ("nearest", "bilinear")
ResampleMethod = Literal["nearest", "bilinear"]


def resample(values: np.ndarray, src: ErpGrid, dst: ErpGrid, method: ResampleMethod = "bilinear") -> np.ndarray:
    """Resample a (h, w) map given on ERP grid `src` onto grid `dst`, on the sphere.

    The one ERP resampler of the suite (predictions onto the evaluation grid, GT onto a model's coarser
    grid). Every `dst` pixel looks up its direction in `src` (columns wrap around the 0/360 degree seam).
    'nearest' takes the closest `src` pixel (depth edges stay sharp); 'bilinear' interpolates. The result
    is float32 and NaN (not covered) wherever a non-finite `src` pixel contributes and wherever the
    direction lies outside `src`'s latitude range. The quantity is whatever `values` holds (inverse index,
    inverse depth in 1/m): resampling does not convert it.
    """
    if method not in RESAMPLE_METHODS:
        raise ValueError(f"resample method must be one of {RESAMPLE_METHODS}, got {method!r}")  # a caller's bug
    values = np.asarray(values)
    if values.shape != src.shape:
        raise ValueError(f"values are {values.shape[0]}x{values.shape[1]}, the source grid is {src.height}x{src.width}")
    import cv2

    h, w = src.shape
    pix, inside = src.dir_to_pixel(dst.directions(np.float64))
    col = pix[..., 0] + 1.0  # +1: one wrapped column is padded on each side below
    row = np.clip(pix[..., 1], 0.0, h - 1.0)
    finite = np.isfinite(values)
    data = np.where(finite, values, 0.0).astype(np.float32)
    padded = np.concatenate([data[:, -1:], data, data[:, :1]], axis=1)
    weight = np.concatenate([finite[:, -1:], finite, finite[:, :1]], axis=1).astype(np.float32)
    interp = cv2.INTER_NEAREST if method == "nearest" else cv2.INTER_LINEAR
    mx, my = col.astype(np.float32), row.astype(np.float32)
    out = cv2.remap(padded, mx, my, interp, borderMode=cv2.BORDER_REPLICATE)
    cover = cv2.remap(weight, mx, my, interp, borderMode=cv2.BORDER_REPLICATE)
    ok = inside & (cover > 1 - 1e-6)
    return np.where(ok, out, np.float32(np.nan)).astype(np.float32)
