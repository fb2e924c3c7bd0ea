"""Rig summaries, plausibility warnings, coverage maps and mask folders (`rigsim info`, `rigsim masks`).

Part of the rigsim core: no Mitsuba here.

Everything is computed through the contract (`CameraModel.invalid_mask`, `Rig.project`,
`ErpGrid.directions`); nothing re-derives a projection.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from .config import COVERAGE_FILE, RigConfig
from .dataset import DatasetWriter, write_png
from .erp import ErpGrid
from .rig import Rig


@dataclass
class CameraSummary:
    index: int  # 1-based, as cam%d
    model: str
    height: int
    width: int
    max_fov_deg: float
    invalid_pixels: int
    centre_m: tuple[float, float, float]
    optical_axis: tuple[float, float, float]  # unit, rig frame


def camera_summaries(rig: Rig) -> list[CameraSummary]:
    out = []
    for k, (cam, pose) in enumerate(zip(rig.cameras, rig.poses)):
        axis = pose.rotation @ np.array([0.0, 0.0, 1.0])
        out.append(
            CameraSummary(
                k + 1,
                cam.model_name,
                cam.height,
                cam.width,
                float(cam.max_fov_deg),
                int(cam.invalid_mask().sum()),
                tuple(float(v) for v in pose.centre_m),
                tuple(float(v) for v in axis),
            )
        )
    return out


def baselines_m(rig: Rig) -> np.ndarray:
    """(N, N) distances between camera centres, metres."""
    c = rig.centres_m()
    return np.linalg.norm(c[:, None, :] - c[None, :, :], axis=-1)


def rig_summary(cfg: RigConfig) -> dict[str, Any]:
    """Plain-data summary of a rig config (what `rigsim info --json` prints)."""
    rig = cfg.rig
    b = baselines_m(rig)
    pairs = {f"cam{i + 1}-cam{j + 1}": float(b[i, j]) for i, j in itertools.combinations(range(rig.num_cameras), 2)}
    return {
        "num_cameras": rig.num_cameras,
        "min_depth_m": float(cfg.min_depth_m),
        "radius_m": rig.radius_m(),
        "cameras": [vars(s) for s in camera_summaries(rig)],
        "baselines_m": pairs,
    }


def azimuth_elevation_deg(v) -> tuple[float, float]:
    """Azimuth (from +Z front towards +X right, the ERP longitude of spec 4.3) and elevation (up = -Y) of a
    rig-frame direction, degrees."""
    x, y, z = (float(c) for c in v)
    return math.degrees(math.atan2(x, z)), math.degrees(math.atan2(-y, math.hypot(x, z)))


def format_rig_summary(cfg: RigConfig, source: str = "") -> str:
    """Human-readable `rigsim info` text."""
    s = rig_summary(cfg)
    lines = [
        f"rig {source}: {s['num_cameras']} cameras, radius {s['radius_m']:.4f} m, "
        f"min depth {s['min_depth_m']:g} m".replace("rig : ", "rig: ")
    ]
    lines.append(
        f"{'cam':>4} {'model':<15} {'size HxW':>10} {'FOV':>7} {'invalid px':>11} {'centre (m)':>27}  optical axis"
    )
    for c in s["cameras"]:
        size = f"{c['height']}x{c['width']}"
        total = c["height"] * c["width"]
        centre = "(" + ", ".join(f"{v:+.4f}" for v in c["centre_m"]) + ")"
        axis = "(" + ", ".join(f"{v:+.3f}" for v in c["optical_axis"]) + ")"
        az, el = azimuth_elevation_deg(c["optical_axis"])
        lines.append(
            f"{c['index']:>4} {c['model']:<15} {size:>10} {c['max_fov_deg']:>6.1f}° "
            f"{c['invalid_pixels']:>7} {100 * c['invalid_pixels'] / total:>2.0f}% {centre:>27}  "
            f"{axis} az {az:+6.1f}° el {el:+5.1f}°"
        )
    lines.append("baselines (m): " + ", ".join(f"{k} {v:.4f}" for k, v in s["baselines_m"].items()))
    return "\n".join(lines)


COINCIDENT_CENTRES_M = 1e-3
"""Camera centres closer than this are reported as coincident (no baseline between them)."""


def rig_warnings(cfg: RigConfig, source: str = "config.yaml") -> list[str]:
    """Implausible but usable things about a rig, one line each (the CLIs print them; nothing is refused):
    duplicate cam_id or mask names, coincident camera centres, a distortion centre / principal point outside
    the image, a camera whose pixels are all beyond max_fov, dataset.start after dataset.end."""
    out = []
    ids = [e.cam_id for e in cfg.cameras]
    dups = sorted({i for i in ids if ids.count(i) > 1})
    if dups:
        out.append(f"{source}: field 'cameras[*].cam_id': duplicate camera ids {dups}")
    masks = [e.invalid_mask for e in cfg.cameras]
    dup_masks = sorted({m for m in masks if masks.count(m) > 1})
    if dup_masks:
        out.append(
            f"{source}: field 'cameras[*].invalid_mask': several cameras share {dup_masks} (each mask "
            "file is written once per camera: the last one wins)"
        )
    rig = cfg.rig
    b = baselines_m(rig)
    for i, j in itertools.combinations(range(rig.num_cameras), 2):
        if b[i, j] < COINCIDENT_CENTRES_M:
            out.append(
                f"{source}: fields 'cameras[{i}].pose', 'cameras[{j}].pose': the camera centres coincide "
                f"({1000 * b[i, j]:.3g} mm apart): no baseline, no depth from this pair"
            )
    for k, cam in enumerate(rig.cameras):
        centre, _ = cam.ray_to_pixel(np.array([0.0, 0.0, 1.0]))
        if not bool(cam.in_image(np.asarray(centre))):
            out.append(
                f"{source}: field 'cameras[{k}]': the optical axis projects to pixel (col {centre[0]:.1f}, "
                f"row {centre[1]:.1f}), outside the {cam.width}x{cam.height} image (centre / principal point "
                "in the wrong units or order?)"
            )
        if cam.invalid_mask().all():
            out.append(
                f"{source}: field 'cameras[{k}]': every pixel is beyond max_fov ({cam.max_fov_deg:g} deg): "
                "this camera sees nothing"
            )
    start, end = cfg.dataset.get("start", 1), cfg.dataset.get("end", 1)
    if isinstance(start, int) and isinstance(end, int) and start > end:
        out.append(
            f"{source}: fields 'dataset.start', 'dataset.end': start {start} is after end {end}: the frame "
            "list is empty"
        )
    return out


def camera_coverage(rig: Rig, erp: ErpGrid, distance_m: float = 10.0) -> np.ndarray:
    """(N, h, w) bool: camera k sees the point at `distance_m` along each ERP direction (inside its
    max_fov and on its image rectangle; occlusion by the rig itself is not modelled)."""
    if not distance_m > 0:
        raise ValueError(f"coverage distance must be > 0 m, got {distance_m}")
    points = erp.directions() * float(distance_m)
    out = []
    for k, cam in enumerate(rig.cameras):
        pix, valid = rig.project(points, k)
        out.append(valid & cam.in_image(pix))
    return np.stack(out)


def coverage_palette(num_cameras: int) -> np.ndarray:
    """(num_cameras + 1, 3) RGB in [0, 1]: the colour of each camera count, 0 = dark red, then viridis."""
    from matplotlib import colormaps

    levels = colormaps["viridis"](np.linspace(0.0, 1.0, max(num_cameras, 1)))[:, :3]
    return np.concatenate([[[0.45, 0.0, 0.0]], levels], axis=0)


def coverage_image(count: np.ndarray, num_cameras: int) -> np.ndarray:
    """Colour (h, w, 3) uint8 picture of a camera-count map: one colour per count (`coverage_palette`)."""
    palette = coverage_palette(num_cameras)
    return (palette[np.clip(count, 0, num_cameras)] * 255).round().astype(np.uint8)


def coverage_legend_image(count: np.ndarray, num_cameras: int, distance_m: float) -> np.ndarray:
    """(H, W, 3) uint8: `coverage_image` with a legend below it, the colour of each camera count."""
    from .colour import with_legend_rgb

    palette = coverage_palette(num_cameras)
    entries = [
        (f"{n} camera{'' if n == 1 else 's'}", tuple(float(c) for c in palette[n])) for n in range(num_cameras + 1)
    ]
    return with_legend_rgb(
        coverage_image(count, num_cameras), entries, f"cameras seeing each direction at {distance_m:g} m"
    )


def write_masks_folder(cfg: RigConfig, out: str | Path, erp: ErpGrid, distance_m: float = 10.0) -> dict[str, Any]:
    """Write mask%d.png, config.yaml and coverage_erp.png (cameras seeing each ERP direction at
    `distance_m`) to `out`; returns {'files': [...], 'coverage': {count: fraction of the sphere}}."""
    out = Path(out)
    writer = DatasetWriter(out, cfg)
    writer.mask_paths()  # every path checked before the first file is written
    writer.write_config()
    masks = writer.write_masks()
    count = camera_coverage(cfg.rig, erp, distance_m).sum(axis=0)
    cov_path = out / COVERAGE_FILE
    write_png(cov_path, coverage_legend_image(count, cfg.rig.num_cameras, distance_m))
    # Fractions weighted by solid angle: ERP pixels near the poles cover less of the sphere.
    sr = erp.solid_angle_sr()
    total = sr.sum()
    fractions = {int(n): float(sr[count == n].sum() / total) for n in range(cfg.rig.num_cameras + 1)}
    return {
        "files": [str(out / "config.yaml"), *map(str, masks), str(cov_path)],
        "coverage": fractions,
        "solid_angle_sr": float(total),
        "full_sphere": math.isclose(total, 4 * math.pi, rel_tol=1e-6),
    }


__all__ = [
    "CameraSummary",
    "camera_summaries",
    "baselines_m",
    "rig_summary",
    "format_rig_summary",
    "rig_warnings",
    "camera_coverage",
    "coverage_image",
    "coverage_palette",
    "coverage_legend_image",
    "write_masks_folder",
    "azimuth_elevation_deg",
]
