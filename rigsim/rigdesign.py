"""Rig-design geometry: what a rig can triangulate, before any method runs.

For the rig-design study (`rigsim study`, docs/rig-design.md) and anyone comparing rigs from Python:
- `pixel_angle_rad`: each camera's angular pixel pitch;
- `pair_geometry`: per camera pair and direction, the triangulation angle and the inverse-depth sensitivity;
- `frame_geometry` / `geometry_stats`: coverage and triangulation maps of a rendered frame from its GT (visibility
  bitmask and inverse depth), and their solid-angle weighted statistics;
- `resolution_vs_distance`: the inverse-index resolution the geometry predicts on spheres of radius d;
- `rig_cost`: cameras, pixels and lenses;
- `back_to_back`: the two-lens back-to-back rig preset.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from .config import RigConfig
from .dataset import DatasetError, OmniMVSDataset
from .erp import ErpGrid
from .extras import bit_planes, read_extra
from .presets import equidistant_ring
from .rig import Pose, Rig
from .riginfo import camera_coverage


def back_to_back(
    fov_deg: float = 220.0,
    separation_m: float = 0.3,
    min_depth_m: float = 1.65,
    image_size: tuple[int, int] = (768, 800),
) -> RigConfig:
    """Two equidistant fisheyes of `rigsim.equidistant_ring`'s lens, one facing front (+Z) `separation_m / 2`
    above the rig centre, one facing back below it: the vertical baseline triangulates the side band that
    both lenses see (|angle from the Z = 0 plane| < fov/2 - 90 deg)."""
    lens = equidistant_ring(num_cameras=2, fov_deg=fov_deg, image_size=image_size).rig.cameras[0]
    h = separation_m / 2  # rig frame: Y down, so "above" is -Y
    poses = (Pose((0.0, 0.0, 0.0), (0.0, -h, 0.0)), Pose((0.0, math.pi, 0.0), (0.0, h, 0.0)))
    return RigConfig.from_rig(Rig((lens, lens), poses), min_depth_m=min_depth_m)


def pixel_angle_rad(cfg: RigConfig) -> np.ndarray:
    """(N,) median angle between the rays of horizontally adjacent valid pixels of each camera, radians."""
    out = []
    for cam in cfg.rig.cameras:
        rays, valid = cam.pixel_rays()
        dot = np.clip(np.sum(rays[:, 1:] * rays[:, :-1], axis=-1), -1.0, 1.0)
        ok = valid[:, 1:] & valid[:, :-1]
        out.append(float(np.median(np.arccos(dot[ok]))))
    return np.asarray(out)


def pair_geometry(
    centres_m: np.ndarray, dirs: np.ndarray, invdepth_per_m: np.ndarray, pairs: list[tuple[int, int]]
) -> tuple[np.ndarray, np.ndarray]:
    """Per camera pair and direction: triangulation angle (rad) and inverse-depth sensitivity (m).

    The point is P = d / rho (rho = inverse depth along the ERP ray from the rig origin). Camera k sees it
    along u_k = (P - c_k) / |P - c_k|; the triangulation angle alpha of pair (i, j) is the angle between u_i
    and u_j. The sensitivity is |d alpha / d rho| (radians per 1/m of inverse depth): one pixel (delta_theta
    rad) of disparity is an inverse-depth step of delta_theta / sensitivity. With du_k/drho =
    -(I - u_k u_k^T) d / (rho^2 |P - c_k|) and e_i the unit tangent at u_i towards u_j,
    d alpha / d rho = -(du_i/drho . e_i + du_j/drho . e_j); where alpha = 0 the tangents coincide and it is
    |du_i/drho - du_j/drho|. Far away the sensitivity tends to the baseline component perpendicular to d.

    centres_m (N, 3); dirs (..., 3) unit; invdepth_per_m (...) > 0. Returns two (P, ...) arrays.
    """
    rho = np.asarray(invdepth_per_m, np.float64)[..., None]
    p = dirs / rho
    u, du = [], []
    for c in centres_m:
        v = p - c
        dist = np.linalg.norm(v, axis=-1, keepdims=True)
        uk = v / dist
        proj = dirs - np.sum(uk * dirs, axis=-1, keepdims=True) * uk
        u.append(uk)
        du.append(-proj / (rho * rho * dist))
    angles, sens = [], []
    for i, j in pairs:
        c = np.clip(np.sum(u[i] * u[j], axis=-1, keepdims=True), -1.0, 1.0)
        s = np.linalg.norm(np.cross(u[i], u[j]), axis=-1, keepdims=True)
        safe = np.maximum(s, 1e-300)
        e_i, e_j = (u[j] - c * u[i]) / safe, (u[i] - c * u[j]) / safe
        rate = np.abs(np.sum(du[i] * e_i, axis=-1) + np.sum(du[j] * e_j, axis=-1))
        angles.append(np.arctan2(s[..., 0], c[..., 0]))
        sens.append(np.where(s[..., 0] > 1e-12, rate, np.linalg.norm(du[i] - du[j], axis=-1)))
    return np.stack(angles), np.stack(sens)


@dataclass
class FrameGeometry:
    """One frame's per-direction maps on the GT grid (NaN where undefined)."""

    cams_seeing: np.ndarray  # (h, w) int: cameras seeing the GT point unoccluded (visibility bitmask)
    surface: np.ndarray  # (h, w) bool: a GT surface (not sky)
    best_angle_deg: np.ndarray  # (h, w) largest triangulation angle over the pairs that both see the point
    index_per_px: np.ndarray  # (h, w) inverse-index units per pixel of disparity, best pair


def gt_grid(ds: OmniMVSDataset) -> ErpGrid:
    """The ERP grid of a rendered dataset's GT, by the one rule (`OmniMVSDataset.gt_grid`, recorded in its
    `rigsim:` section): a folder without a recorded grid is refused, since the geometry needs the exact grid."""
    grid = ds.recorded_gt_grid()
    if grid is None:
        raise DatasetError(f"{ds.config_path}: field 'rigsim.gt_erp': expected the GT grid of a rigsim dataset")
    return grid


def frame_geometry(root: Path, frame: int, pixel_rad: np.ndarray) -> FrameGeometry:
    """Coverage and triangulation maps of one rendered frame, from its GT range and visibility bitmask."""
    ds = OmniMVSDataset.open(root)
    erp = gt_grid(ds)
    rig, index = ds.rig, ds.index
    n = rig.num_cameras
    sees = bit_planes(read_extra(root, "visibility_erp", frame), n)
    inv = ds.read_gt_invdepth(frame, erp.width).astype(np.float64)
    surface = np.isfinite(inv) & (inv > 0)
    count = np.where(surface, sees.sum(0), 0)
    pairs = list(itertools.combinations(range(n), 2))
    angle, sens = pair_geometry(rig.centres_m(), erp.directions(), np.where(surface, inv, 1.0), pairs)
    both = np.stack([sees[i] & sees[j] for i, j in pairs]) & surface
    best_angle = np.where(both, angle, -np.inf).max(0)
    px = np.asarray([(pixel_rad[i] + pixel_rad[j]) / 2 for i, j in pairs])[:, None, None]
    idx_per_px = np.where(both, px / np.maximum(sens, 1e-12) / index.step, np.inf).min(0)
    stereo = both.any(0)
    return FrameGeometry(
        count, surface, np.where(stereo, np.degrees(best_angle), np.nan), np.where(stereo, idx_per_px, np.nan)
    )


def weighted_quantile(values: np.ndarray, weights: np.ndarray, q: float) -> float | None:
    """The q-quantile of the finite `values` weighted by `weights` > 0 (e.g. solid angle); None if there are none."""
    ok = np.isfinite(values) & (weights > 0)
    if not ok.any():
        return None
    v, w = values[ok], weights[ok]
    order = np.argsort(v)
    cw = np.cumsum(w[order])
    return float(v[order][np.searchsorted(cw, q * cw[-1])])


def geometry_stats(frames: list[FrameGeometry], solid_angle_sr: np.ndarray, num_cameras: int) -> dict[str, Any]:
    """Solid-angle weighted statistics over every frame's directions."""
    w = np.broadcast_to(solid_angle_sr, frames[0].surface.shape)
    surf = np.stack([f.surface for f in frames])
    ws = np.where(surf, w, 0.0)
    total = float(w.sum() * len(frames))
    count = np.stack([f.cams_seeing for f in frames])
    share = {str(k): float(ws[count == k].sum() / max(ws.sum(), 1e-30)) for k in range(num_cameras + 1)}
    ang = np.stack([f.best_angle_deg for f in frames])
    res = np.stack([f.index_per_px for f in frames])
    stereo = np.isfinite(ang)
    return {
        "surface_share": float(ws.sum() / total),
        "cams_seeing_share": share,  # of the surface directions
        "stereo_share": float(np.where(stereo, w, 0).sum() / max(ws.sum(), 1e-30)),
        "mean_cams_seeing": float((count * ws).sum() / max(ws.sum(), 1e-30)),
        "best_angle_deg": {
            "p10": weighted_quantile(ang, ws, 0.1),
            "median": weighted_quantile(ang, ws, 0.5),
            "p90": weighted_quantile(ang, ws, 0.9),
            "share_below_1deg": float(
                np.where(stereo & (ang < 1.0), w, 0).sum() / max(np.where(stereo, w, 0).sum(), 1e-30)
            ),
        },
        "index_per_px": {
            "p10": weighted_quantile(res, ws, 0.1),
            "median": weighted_quantile(res, ws, 0.5),
            "p90": weighted_quantile(res, ws, 0.9),
        },
    }


def resolution_vs_distance(
    cfg: RigConfig, distances_m: tuple[float, ...], pixel_rad: np.ndarray, erp_spec: str = "80x160@90"
) -> dict[str, Any]:
    """The index resolution the geometry predicts on spheres of radius d (no occlusion): per distance, the
    solid-angle median over directions in the view of >= 2 cameras of the best pair's inverse-index units
    per pixel of disparity, and the range error (m) that one pixel of disparity and one index unit are."""
    erp = ErpGrid.parse(erp_spec)
    rig, index = cfg.rig, cfg.index
    dirs, w = erp.directions(), erp.solid_angle_sr()
    pairs = list(itertools.combinations(range(rig.num_cameras), 2))
    px = np.asarray([(pixel_rad[i] + pixel_rad[j]) / 2 for i, j in pairs])[:, None, None]
    rows = []
    for d in distances_m:
        inview = camera_coverage(rig, erp, d)
        both = np.stack([inview[i] & inview[j] for i, j in pairs])
        _, sens = pair_geometry(rig.centres_m(), dirs, np.full(erp.shape, 1.0 / d), pairs)
        res = np.where(both, px / np.maximum(sens, 1e-12) / index.step, np.inf).min(0)
        res = np.where(np.isfinite(res), res, np.nan)
        med = weighted_quantile(res, w, 0.5)
        idx = float(index.range_to_index(np.float64(d))[0])
        one_index_m = float(
            index.index_to_range(np.float64(idx - 0.5))[0] - index.index_to_range(np.float64(idx + 0.5))[0]
        )
        rows.append(
            {
                "distance_m": d,
                "index_per_px_median": med,
                "stereo_share": float(w[np.isfinite(res)].sum() / w.sum()),
                "one_index_m": one_index_m,
                "range_error_per_px_m": None if med is None else med * one_index_m,
            }
        )
    return {"grid": erp_spec, "rows": rows}


def rig_cost(cfg: RigConfig) -> dict[str, Any]:
    """What a rig costs in hardware and bandwidth: cameras, pixels (all and valid), image sizes, lens fields of
    view, its radius and minimum depth."""
    cams = cfg.rig.cameras
    return {
        "cameras": len(cams),
        "pixels": int(sum(c.height * c.width for c in cams)),
        "valid_pixels": int(sum(c.height * c.width - int(c.invalid_mask().sum()) for c in cams)),
        "image_sizes": sorted({f"{c.height}x{c.width}" for c in cams}),
        "max_fov_deg": sorted({float(c.max_fov_deg) for c in cams}),
        "radius_m": cfg.rig.radius_m(),
        "min_depth_m": float(cfg.min_depth_m),
    }


__all__ = [
    "FrameGeometry",
    "back_to_back",
    "frame_geometry",
    "geometry_stats",
    "gt_grid",
    "pair_geometry",
    "pixel_angle_rad",
    "resolution_vs_distance",
    "rig_cost",
    "weighted_quantile",
]
