"""The one small-dataset writer of the tests: an OmniMVS-layout folder (config.yaml, optional masks and
splits, images, GT inverse-depth TIFFs) written through `rigsim.DatasetWriter` from arrays the test chooses.
(`benchmark.synthetic` writes the analytic box scene; this writes whatever the test's own callables return.)"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from pathlib import Path

import numpy as np


def write_small_dataset(
    root: Path,
    cfg,
    frames: tuple[int, ...],
    *,
    gt_invdepth_per_m: Callable[[int], np.ndarray] | None,
    image: Callable[[int, int], np.ndarray] | None = None,
    splits: dict[str, list[int]] | None = None,
    masks: bool = False,
    dataset: dict | None = None,
    rigsim: dict | None = None,
):
    """Write `cfg` (a RigConfig) with its dataset section's start/end set to `frames` (and the fields of `dataset`
    updated; `rigsim` replaces the rigsim: section when given), then the invalid masks (`masks`), `splits`, and per
    frame f: `image(f, k)` (uint8, camera k's size) for every camera when `image` is given, then
    `gt_invdepth_per_m(f)` (float32 inverse depth in 1/m; None: no GT). In this order, so a test drawing arrays from one
    generator gets the same bytes as before. Returns the RigConfig written."""
    from rigsim import DatasetWriter

    fields = {**cfg.dataset, "start": min(frames), "end": max(frames), **(dataset or {})}
    cfg = dataclasses.replace(cfg, dataset=fields, **({} if rigsim is None else {"rigsim": rigsim}))
    writer = DatasetWriter(root, cfg)
    writer.write_config()
    if masks:
        writer.write_masks()
    if splits is not None:
        writer.write_splits(splits)
    for f in frames:
        if image is not None:
            for k in range(len(cfg.cameras)):
                writer.write_image(k, f, image(f, k))
        if gt_invdepth_per_m is not None:
            writer.write_gt(f, gt_invdepth_per_m(f))
    return cfg
