"""Prediction: any method (the OmniDS network, the sweep baseline, the blind prior of `omnids.prior`) over
OmniMVS-layout frames, written in the format `omnibench score` reads, with colour-mapped PNGs and, for raw
captures, point clouds. `look_away_predictor` runs a method on another frame's images (the look-away test).

Output folder:
    %05d.tiff        two-page TIFF (spec 5.1), float32 inverse depth in 1/m on the evaluation ERP grid;
                     NaN where the method gives no estimate (the reference evaluator excludes NaN, spec 6.4)
    %05d.png         colour-mapped inverse depth (magma, black = no estimate) with its colour bar in 1/m; the top of the
                     scale is the frame's 99th percentile, or one value shared by every frame (--png-max-invdepth)
    %05d.ply         (optional) coloured point cloud in the rig frame, metres
    prediction.json  method, checkpoint, provenance (e.g. DINO weights), grid, frames, timings
"""

from __future__ import annotations

import dataclasses
import json
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch

from omnicore.errors import UserError
from omnicore.files import atomic_write_bytes
from rigsim import ERP_PRESETS, ErpGrid, InverseDepthIndex, Rig, write_invdepth_tiff
from rigsim.colour import InvDepthScale, with_colourbar_png

from .data import FrameSample, OmniFrames

Predictor = Callable[[FrameSample], tuple[np.ndarray, np.ndarray]]
"""sample -> (inverse index (h, w) float32, valid (h, w) bool)."""


def sweep_predictor(rig: Rig, erp: ErpGrid, index: InverseDepthIndex, config=None, device: str = "cpu") -> Predictor:
    """The classical spherical sweep (omnids.sweep) as a predictor; uses the grey normalised images."""
    from .sweep import SphericalSweep

    sweep = SphericalSweep(rig, erp, index, config, device=device)

    def run(sample: FrameSample) -> tuple[np.ndarray, np.ndarray]:
        res = sweep(sample.images[:, 0], sample.invalid)
        return res.inv_index.numpy().astype(np.float32), res.valid.numpy()

    return run


def model_predictor(
    model: torch.nn.Module, device: str | torch.device = "cpu", iters: int | None = None, num_invdepth: int = 192
) -> Predictor:
    """An OmniDS model as a predictor: the last iteration's inverse index, clamped to [0, N-1] as
    RomniStereo does in test mode (spec 6.2). Only that iteration is upsampled (all_iterations=False: the
    same numbers, bit for bit, without the intermediate mask heads and upsamplings)."""
    device = torch.device(device)
    model = model.to(device).eval()

    def run(sample: FrameSample) -> tuple[np.ndarray, np.ndarray]:
        with torch.no_grad():
            dino = None if sample.intensities is None else sample.intensities[None].to(device)
            images, invalid = sample.images[None].to(device), sample.invalid.to(device)
            preds = model(images, invalid, iters=iters, all_iterations=False, dino_images=dino)
        idx = preds[-1][0].clamp(0, num_invdepth - 1).float().cpu().numpy()
        if not np.isfinite(idx).any():  # e.g. huge finite weights overflowing: refuse instead of an all-NaN result
            raise ModelOutputError(
                f"frame {sample.frame}: every pixel of the model's prediction is NaN or infinite; the checkpoint's "
                "weights do not give a usable model (diverged, damaged or edited?)"
            )
        return idx, np.isfinite(idx)

    return run


class ModelOutputError(UserError, ValueError):
    """A model whose output cannot be a prediction (no finite pixel): a problem of the checkpoint given."""


@dataclass
class PredictionSummary:
    out_dir: Path
    frames: list[int]
    seconds_per_frame: float


def point_cloud(
    erp: ErpGrid,
    invdepth: np.ndarray,
    valid: np.ndarray,
    rig: Rig,
    images: list[np.ndarray],
    max_range_m: float = 100.0,
) -> tuple[np.ndarray, np.ndarray]:
    """ERP inverse depth -> rig-frame points (P, 3) in metres and colours (P, 3) uint8, each point coloured
    from the camera that sees it closest to its optical axis (the sharpest part of a fisheye)."""
    dirs = erp.directions()
    ok = valid & (invdepth > 1.0 / max_range_m)
    pts = dirs[ok] / invdepth[ok, None].astype(np.float64)
    colours = np.zeros((len(pts), 3), np.uint8)
    best = np.full(len(pts), np.inf)
    for k, cam in enumerate(rig.cameras):
        pix, vis = rig.project(pts, k)
        cam_pts = rig.poses[k].rig_to_cam(pts)
        angle = np.arccos(np.clip(cam_pts[:, 2] / np.linalg.norm(cam_pts, axis=1), -1, 1))
        inside = vis & cam.in_image(pix)
        take = inside & (angle < best)
        img = images[k] if images[k].ndim == 3 else np.repeat(images[k][..., None], 3, axis=2)
        c = np.clip(np.rint(pix[take]).astype(int), 0, [cam.width - 1, cam.height - 1])
        colours[take] = img[c[:, 1], c[:, 0]]
        best[take] = angle[take]
    return pts, colours


def write_ply(path: Path, points: np.ndarray, colours: np.ndarray) -> None:
    import trimesh

    cloud = trimesh.PointCloud(points, colors=np.concatenate([colours, np.full((len(colours), 1), 255, np.uint8)], 1))
    atomic_write_bytes(path, cloud.export(file_type="ply"))


def write_prediction(
    out: Path,
    frame: int,
    inv_index: np.ndarray,
    valid: np.ndarray,
    index: InverseDepthIndex,
    erp: ErpGrid,
    png_max_invdepth_per_m: float | None = None,
) -> np.ndarray:
    """Write one frame of the output folder (module doc): `inv_index` (h, w) float32 inverse index on `erp`
    where `valid`, as %05d.tiff (inverse depth, 1/m, NaN = no estimate) and its colour-mapped %05d.png with a
    colour bar (top: `png_max_invdepth_per_m`, shared by every frame, or the frame's 99th percentile).
    Returns the inverse depth written."""
    invdepth = np.where(valid, index.index_to_invdepth(inv_index), np.nan).astype(np.float32)
    write_invdepth_tiff(out / f"{frame:05d}.tiff", invdepth)
    scale = InvDepthScale.fit(invdepth, valid, vmax=png_max_invdepth_per_m)
    label = "inverse depth (1/m); black: no estimate" + ("" if png_max_invdepth_per_m else "; top: 99th percentile")
    atomic_write_bytes(out / f"{frame:05d}.png", with_colourbar_png(scale.rgb(invdepth, valid), scale, label))
    return invdepth


def write_prediction_record(
    out: Path,
    record: dict[str, Any],
    dataset_root: Path,
    frames: list[int],
    erp: ErpGrid,
    method_erp: ErpGrid,
    index: InverseDepthIndex,
    seconds_per_frame: float,
) -> None:
    """prediction.json: the method's `record`, then the dataset, frames, grids, index and timing."""
    doc = {
        "format": "omnids-predictions/1",
        **record,
        "dataset": str(dataset_root),
        "frames": list(frames),
        "erp": {"height": erp.height, "width": erp.width, "phi_max_deg": erp.phi_max_deg},
        "method_erp": {"height": method_erp.height, "width": method_erp.width, "phi_max_deg": method_erp.phi_max_deg},
        "quantity": "inverse depth (1/m) along the ERP ray from the rig origin; NaN = no estimate",
        "min_depth_m": index.min_depth_m,
        "num_invdepth": index.num_invdepth,
        "seconds_per_frame": seconds_per_frame,
    }
    atomic_write_bytes(out / "prediction.json", json.dumps(doc, indent=2, default=str).encode())


def look_away_pairs(frames: list[int], shift: int = 1) -> dict[int, int]:
    """{frame: the frame whose camera images it is given} for the look-away test: the frame `shift` places
    further along `frames` (cyclically), so no frame keeps its own images. Needs two frames or more."""
    if len(frames) < 2:
        raise ValueError(f"the look-away test needs at least 2 frames, got {len(frames)}")  # callers check first
    if shift % len(frames) == 0:
        raise ValueError(f"look-away shift {shift} maps every one of the {len(frames)} frames onto itself")
    return {f: frames[(i + shift) % len(frames)] for i, f in enumerate(frames)}


def look_away_predictor(predictor: Predictor, data: OmniFrames, pairs: dict[int, int]) -> Predictor:
    """`predictor` run on the camera images (and DINO intensities) of frame `pairs[frame]` instead of the
    frame's own; the rig, masks and everything else stay the frame's (the look-away test,
    `benchmark.lookaway`)."""
    position = {f: i for i, f in enumerate(data.frames)}

    def run(sample: FrameSample) -> tuple[np.ndarray, np.ndarray]:
        other = data.get(position[pairs[sample.frame]], 0)
        return predictor(dataclasses.replace(sample, images=other.images, intensities=other.intensities))

    return run


def predict_frames(
    predictor: Predictor,
    data: OmniFrames,
    out_dir: str | Path,
    record: dict[str, Any],
    point_clouds: bool = False,
    progress: bool = True,
    out_grid: ErpGrid | None = None,
    png_max_invdepth_per_m: float | None = None,
) -> PredictionSummary:
    """Run `predictor` on every frame of `data` and write the output folder described in the module doc.

    Predictions are written on `out_grid` (default: the reference evaluation grid, 160x640 +-45 deg); a
    method working on another grid is resampled on the sphere (bilinear, NaN-aware: benchmark.predictions).
    """
    from tqdm import tqdm

    from benchmark.predictions import fit_to_grid

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    index, erp = data.index, out_grid or ERP_PRESETS["legacy"]
    times = []
    for i in tqdm(range(len(data)), desc="predict", unit="frame", disable=not progress, dynamic_ncols=True):
        sample = data.get(i, 0)
        t0 = time.perf_counter()
        inv_index, valid = predictor(sample)
        times.append(time.perf_counter() - t0)
        if data.erp != erp:
            inv_index, _ = fit_to_grid(
                np.where(valid, inv_index, np.nan).astype(np.float32), erp, "bilinear", pred_grid=data.erp
            )
            valid = np.isfinite(inv_index)
        invdepth = write_prediction(out, sample.frame, inv_index, valid, index, erp, png_max_invdepth_per_m)
        if point_clouds:
            raw = [data._resize(data.ds.read_image(k, sample.frame), k) for k in range(data.ds.num_cameras)]
            pts, cols = point_cloud(erp, np.nan_to_num(invdepth), valid, data.rig, raw)
            write_ply(out / f"{sample.frame:05d}.ply", pts, cols)
    summary = PredictionSummary(out, list(data.frames), float(np.mean(times)) if times else float("nan"))
    write_prediction_record(out, record, data.ds.root, summary.frames, erp, data.erp, index, summary.seconds_per_frame)
    return summary
