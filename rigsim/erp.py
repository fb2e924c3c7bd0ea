"""Equirectangular (ERP) grids: pixel <-> unit direction in the rig frame (spec 4.3).

For an h x w grid with half-range phi_max: longitude lambda = 2 pi c / w - pi, measured from +Z (front)
towards +X (right); latitude phi = phi_max (r - (h-1)/2) / ((h-1)/2), row 0 looking up (-Y), both end
rows included. Direction = (cos phi sin lambda, sin phi, cos phi cos lambda). Column 0 looks back,
w/4 left, w/2 front, 3w/4 right.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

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
        rows, cols = np.meshgrid(np.arange(self.height, dtype=np.float64), np.arange(self.width, dtype=np.float64),
                                 indexing="ij")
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
