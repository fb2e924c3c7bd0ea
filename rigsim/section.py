"""The typed `rigsim:` section of a dataset's config.yaml, and the one accessor of the recorded GT grid.

The reference loaders read only `config`, `dataset` and `cameras`; `rigsim render` (and the analytic box
datasets of `benchmark.synthetic`) add a `rigsim:` mapping with what our own tools need. Its schema is
`RigsimSection` (built with `omnicore.typed`: wrong types and unknown keys are refused with the file and the
dotted key named). Every package asks this module for the GT grid instead of reading `rigsim.gt_erp`
itself: `recorded_gt_grid(cfg)` is the strict recorded value, `resolve_gt_grid` adds the one rule for
datasets that record nothing (the official ones).
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from typing import Any

from omnicore.errors import UserError
from omnicore.typed import from_mapping

from .erp import ERP_PRESETS, ErpGrid

DATASET_FORMAT = "rigsim-dataset/1"


@dataclass(frozen=True)
class RigsimSection:
    """The `rigsim:` mapping of config.yaml. Every field is optional (a dataset may record only some).

    format: 'rigsim-dataset/1'. gt_erp: the GT grid. sky_invdepth: the GT value of sky pixels (1/m).
    num_cameras: N. extras: the extra GT folders present (rigsim.extras). thin_width_px /
    visibility_range_tol: the parameters of the thin and visibility maps. scene, seed, rig, render,
    settings_sha256: how `rigsim render` made the frames (kept as written; the settings SHA-256 decides
    whether a rerun may resume).
    """

    format: str | None = None
    gt_erp: ErpGrid | None = None  # {height, width, phi_max_deg}: the grid of the GT TIFFs and *_erp maps
    sky_invdepth: float = 0.0
    num_cameras: int | None = None
    extras: tuple[str, ...] = ()
    thin_width_px: int | None = None
    visibility_range_tol: float | None = None
    scene: dict[str, Any] | None = None
    seed: int | None = None
    rig: dict[str, Any] | None = None
    render: dict[str, Any] | None = None
    settings_sha256: str | None = None

    def __post_init__(self) -> None:
        if self.format is not None and self.format != DATASET_FORMAT:
            raise SectionError(f"config key 'rigsim.format': expected {DATASET_FORMAT!r}, got {self.format!r}")
        if self.num_cameras is not None and self.num_cameras < 1:
            raise SectionError(f"config key 'rigsim.num_cameras': expected a positive integer, got {self.num_cameras}")
        if self.thin_width_px is not None and self.thin_width_px < 1:
            raise SectionError(
                f"config key 'rigsim.thin_width_px': expected a positive integer, got {self.thin_width_px}"
            )

    @property
    def gt_grid(self) -> ErpGrid | None:
        return self.gt_erp


class SectionError(UserError, ValueError):
    """A `rigsim:` section that does not fit `RigsimSection` (the config reader re-raises it as ConfigError)."""


def parse_rigsim_section(
    data: Any, source: str | os.PathLike = "<config>", error: type[UserError] = SectionError
) -> RigsimSection:
    """Validate a loaded `rigsim:` mapping (None or {} -> an empty section)."""
    if data is None:
        return RigsimSection()
    if isinstance(data, dict) and data.get("gt_erp") is not None:
        # checked on its own first so that the message names the inner key (omnicore.typed reports an
        # `X | None` field that does not fit as a whole)
        rec = data["gt_erp"]
        missing = [k for k in ("height", "width", "phi_max_deg") if isinstance(rec, dict) and k not in rec]
        if missing:  # omnicore.typed would fail inside the dataclass constructor
            raise error(
                f"{source}: config key 'rigsim.gt_erp': missing {missing}; expected height, width and phi_max_deg"
            )
        try:
            from_mapping(ErpGrid, rec, source=str(source), prefix="rigsim.gt_erp", error=error)
        except ValueError as exc:
            if isinstance(exc, UserError):
                raise
            raise error(f"{source}: config key 'rigsim.gt_erp': {exc}") from None  # ErpGrid's own check
    return from_mapping(RigsimSection, data, source=str(source), prefix="rigsim", error=error)


def recorded_gt_grid(cfg) -> ErpGrid | None:
    """The GT grid recorded in a config's `rigsim.gt_erp` (a `RigConfig` or an `OmniMVSDataset`), or None."""
    cfg = getattr(cfg, "config", cfg)
    return cfg.rigsim_section.gt_grid


def resolve_gt_grid(
    recorded: ErpGrid | None,
    gt_shape: tuple[int, int],
    source: str | os.PathLike,
    same_shape: ErpGrid | None = None,
    error: type[UserError] = SectionError,
) -> tuple[ErpGrid, bool]:
    """(grid of GT maps of shape `gt_shape`, assumed) by the one rule of the suite.

    The recorded grid when there is one (it must have that shape, else `error` naming `source`); else the
    grid `same_shape` when the shape is its own (e.g. the evaluation grid); else the legacy grid for
    160x640 maps; else a full sphere with both end rows on the poles, and `assumed` is True (an official
    dataset with a taller GT, spec 11 question 1).
    """
    h, w = (int(v) for v in gt_shape)
    if recorded is not None:
        if recorded.shape != (h, w):
            raise error(
                f"{source}: field 'rigsim.gt_erp' says {recorded.height}x{recorded.width}, but the GT files are {h}x{w}"
            )
        return recorded, False
    if same_shape is not None and same_shape.shape == (h, w):
        return same_shape, False
    if ERP_PRESETS["legacy"].shape == (h, w):
        return ERP_PRESETS["legacy"], False
    return ErpGrid(h, w, 90.0), True


__all__ = [
    "DATASET_FORMAT",
    "RigsimSection",
    "SectionError",
    "parse_rigsim_section",
    "recorded_gt_grid",
    "resolve_gt_grid",
]
