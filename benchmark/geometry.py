"""Where the evaluated pixels are: the evaluation grid, the GT file's own grid and the row crop between them.

The reference compares a prediction and the GT element by element on the evaluation grid (160 x 640,
+-45 deg by default) after keeping the central rows of a taller GT (spec 5.3, `rigsim.invdepth.crop_gt_rows`).
Nothing is resampled. The GT pixels therefore keep the directions of the GT file's grid: a 320-row
full-sphere GT cropped to 160 rows covers +-44.86 deg, not +-45. Everything geometric in the benchmark
(solid angles, latitude bands, 3-D points for the visibility regions) uses those true GT directions.

The GT grid comes from the one accessor of the suite, `OmniMVSDataset.gt_grid` (`rigsim.section`): the
grid recorded in config.yaml (`rigsim: gt_erp: {height, width, phi_max_deg}`, written by `rigsim render`),
else the evaluation grid when the GT has exactly its shape, else the legacy grid for 160x640 GT. Otherwise
(an official dataset with a taller GT, spec 11 question 1) a full-sphere grid with both end rows on the
poles is assumed, and `EvalGeometry.gt_grid_assumed` says so in the results.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np

from rigsim.dataset import DatasetError, OmniMVSDataset
from rigsim.erp import ErpGrid
from rigsim.invdepth import crop_gt_rows


def parse_grid(text: str) -> ErpGrid:
    """'legacy' (160x640 +-45 deg), 'full' (320x640 +-90 deg) or 'HxW@PHI_DEG' (rigsim's ErpGrid.parse)."""
    return ErpGrid.parse(text)


def recorded_gt_grid(ds: OmniMVSDataset) -> ErpGrid | None:
    """The GT grid recorded in config.yaml's `rigsim.gt_erp`, or None (`OmniMVSDataset.recorded_gt_grid`;
    the typed section was validated when config.yaml was read)."""
    return ds.recorded_gt_grid()


@dataclass(frozen=True)
class EvalGeometry:
    """The evaluation grid and the GT pixels it is made of.

    eval_grid: the grid predictions are compared on (h, w); gt_grid: the GT file's own grid (H_gt, w);
    crop_start: first GT row kept, round((H_gt - h) / 2) (spec 5.3); gt_grid_assumed: the GT grid was neither
    recorded nor equal to the evaluation grid, so a full sphere was assumed.
    """

    eval_grid: ErpGrid
    gt_grid: ErpGrid
    crop_start: int
    gt_grid_assumed: bool = False

    @classmethod
    def resolve(cls, ds: OmniMVSDataset, eval_grid: ErpGrid | str, gt_shape: tuple[int, int]) -> EvalGeometry:
        """Evaluation geometry of a dataset whose GT maps have shape `gt_shape` (H_gt, W).

        `eval_grid` may be an ErpGrid, a preset / 'HxW@PHI' string, or 'gt' (evaluate on the GT grid itself).
        """
        h_gt, w_gt = (int(v) for v in gt_shape)
        if isinstance(eval_grid, str):
            eval_grid = ds.gt_grid((h_gt, w_gt))[0] if eval_grid == "gt" else parse_grid(eval_grid)
        if w_gt != eval_grid.width:
            raise DatasetError(
                f"{ds.root}: GT maps are {w_gt} columns wide, the evaluation grid "
                f"{eval_grid.height}x{eval_grid.width} needs {eval_grid.width} (spec 5.3: no resampling)"
            )
        if h_gt < eval_grid.height:
            raise DatasetError(
                f"{ds.root}: GT maps have {h_gt} rows, fewer than the evaluation grid's {eval_grid.height} (spec 5.3)"
            )
        gt_grid, assumed = ds.gt_grid((h_gt, w_gt), same_shape=eval_grid)
        return cls(eval_grid, gt_grid, round((h_gt - eval_grid.height) / 2), assumed)

    @property
    def shape(self) -> tuple[int, int]:
        """(h, w) of the evaluation grid."""
        return self.eval_grid.shape

    @property
    def rows(self) -> slice:
        """The GT rows kept, as a slice of the GT grid."""
        return slice(self.crop_start, self.crop_start + self.eval_grid.height)

    def crop(self, gt_map: np.ndarray) -> np.ndarray:
        """A map on the GT grid (H_gt, w, ...) -> its evaluated rows (h, w, ...) (spec 5.3)."""
        if gt_map.shape[:2] != self.gt_grid.shape:
            raise ValueError(f"map of shape {gt_map.shape[:2]} is not on the GT grid {self.gt_grid.shape}")
        return crop_gt_rows(gt_map, self.eval_grid.height)

    @cached_property
    def gt_directions(self) -> np.ndarray:
        """(H_gt, w, 3) unit rig-frame direction of every GT pixel (spec 4.3), float64."""
        return self.gt_grid.directions(np.float64)

    @cached_property
    def directions(self) -> np.ndarray:
        """(h, w, 3) unit direction of every evaluated pixel."""
        return self.gt_directions[self.rows]

    @cached_property
    def solid_angle_sr(self) -> np.ndarray:
        """(h, w) solid angle of every evaluated pixel, steradians (rows of the GT grid)."""
        return self.gt_grid.solid_angle_sr()[self.rows]

    @cached_property
    def latitudes_rad(self) -> np.ndarray:
        """(h,) latitude of every evaluated row, radians; negative is up (row 0 looks up, spec 4.3)."""
        return self.gt_grid.latitudes_rad()[self.rows]

    def to_dict(self) -> dict:
        g, e = self.gt_grid, self.eval_grid
        return {
            "eval_grid": {"height": e.height, "width": e.width, "phi_max_deg": e.phi_max_deg},
            "gt_grid": {"height": g.height, "width": g.width, "phi_max_deg": g.phi_max_deg},
            "gt_grid_assumed": self.gt_grid_assumed,
            "crop_start_row": self.crop_start,
            "latitude_range_deg": [float(np.degrees(self.latitudes_rad[0])), float(np.degrees(self.latitudes_rad[-1]))],
        }
