"""Ground truth by pixel-centre ray casts: ERP maps from the rig origin and per-camera fisheye maps.

Definitions (docs/dataset-format.md is the user-facing version):

* ERP inverse depth (spec 5.2): 1 / |X - O_rig| along the spec 4.3 ray of each ERP pixel, float32;
  sky and misses are 0 (excluded by the metrics, spec 5.4).
* instance / semantic: the hit object's `instance_id` / `SEMANTIC_CLASSES` code, 0 for a miss.
* normal: the hit's geometric normal in the rig frame, flipped to face the rig origin; 0 for a miss.
* visibility bit k: camera k sees X, i.e. X projects inside camera k's `max_fov` (the contract's
  `ray_to_pixel` validity) and onto its image rectangle, and the segment from camera k's centre to X
  is free up to (1 - visibility_range_tol) of its length (`RayCaster.unoccluded`).
* backface bit k: visibility bit k AND dot(n_origin_facing, C_k - X) < 0: camera k looks at the other
  side of the surface the origin sees (open sheets, self-occlusion). Closed objects cannot set it:
  their own volume occludes the back side.
* thin: objects tagged 'thin' by the scene, OR pixels of an instance region narrower than
  `thin_width_px` ERP pixels: pixels that no thin_width_px x thin_width_px square of pixels of the same
  instance contains (a morphological opening with that square; columns wrap around, rows replicate
  at the poles). Sky is never thin.
* fisheye range: distance in metres from camera k's centre along the contract ray of the pixel centre,
  float32, 0 for a miss; fisheye instance: as above, per fisheye pixel. Every pixel of the rectangle
  is cast, as the image is rendered there too (spec 3.7); rays the contract leaves undefined give 0.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy import ndimage
from threadpoolctl import threadpool_limits

from ..erp import ErpGrid
from ..invdepth import range_to_invdepth
from ..rig import Rig
from .errors import out_of_range
from .raycast import RayCaster

MAX_CAMERAS_BITMASK = 16


@dataclass(frozen=True)
class GroundTruthSettings:
    """ERP grid and the tolerances of the derived masks (all recorded in config.yaml's rigsim: section).

    Built from a mapping by `omnicore.typed.from_mapping` (`to_plain` is the inverse). erp: the GT grid.
    visibility_range_tol: relative range tolerance of the visibility shadow rays, (0, 0.5).
    thin_width_px: instance regions narrower than this many ERP pixels are thin, [2, 64].
    fisheye_maps: also cast the per-camera range / instance maps.
    """

    erp: ErpGrid
    visibility_range_tol: float = 1e-3
    thin_width_px: int = 4
    fisheye_maps: bool = True

    def __post_init__(self) -> None:
        if not 0 < self.visibility_range_tol < 0.5:
            raise out_of_range(
                "ground-truth settings",
                "visibility_range_tol",
                "a relative tolerance in (0, 0.5)",
                self.visibility_range_tol,
            )
        if not 2 <= self.thin_width_px <= 64:
            raise out_of_range(
                "ground-truth settings", "thin_width_px", "an integer in [2, 64] ERP pixels", self.thin_width_px
            )


@dataclass
class ErpGroundTruth:
    """Per-ERP-pixel maps, (h, w) unless stated."""

    invdepth: np.ndarray  # float32, 1/m, 0 = sky / miss
    hit: np.ndarray  # bool
    instance: np.ndarray  # uint16
    semantic: np.ndarray  # uint16
    normal: np.ndarray  # (h, w, 3) float32, rig frame, facing the origin
    visibility: np.ndarray  # uint8 (<= 8 cameras) or uint16 bitmask
    backface: np.ndarray  # same dtype as visibility
    thin: np.ndarray  # uint8, 255 = thin

    def visible_count(self) -> np.ndarray:
        """(h, w) int: number of cameras seeing each ERP pixel's point."""
        v = self.visibility.astype(np.uint32)
        return sum(((v >> k) & 1) for k in range(8 * self.visibility.dtype.itemsize)).astype(np.int32)


@dataclass
class FisheyeGroundTruth:
    """Per-fisheye-pixel maps, one (H_k, W_k) array per camera."""

    range_m: list[np.ndarray] = field(default_factory=list)  # float32, 0 = miss
    instance: list[np.ndarray] = field(default_factory=list)  # uint16


def bitmask_dtype(num_cameras: int) -> np.dtype:
    if num_cameras > MAX_CAMERAS_BITMASK:
        raise ValueError(f"visibility bitmasks hold at most {MAX_CAMERAS_BITMASK} cameras, the rig has {num_cameras}")
    return np.dtype(np.uint8 if num_cameras <= 8 else np.uint16)


def narrow_regions(labels: np.ndarray, width_px: int) -> np.ndarray:
    """(h, w) bool: pixels of `labels` (any integer label map, ERP layout) that no width_px x width_px
    square of equal labels contains. Columns wrap (longitude is periodic), rows replicate."""
    k = int(width_px)
    lab = np.asarray(labels)
    mode = ("nearest", "wrap")
    # A square is uniform where the max and min label over it agree. Square at p covers p + [a, a+k-1]
    # per axis with a = -(k // 2) (scipy's default origin for size k).
    uniform = ndimage.maximum_filter(lab, size=k, mode=mode) == ndimage.minimum_filter(lab, size=k, mode=mode)
    # q is covered if some uniform square contains it: a max filter over the reflected square, which for
    # an even k is scipy's size-k window shifted by one (origin -1).
    o = -1 if k % 2 == 0 else 0
    covered = ndimage.maximum_filter(uniform, size=k, mode=mode, origin=o)
    return ~covered


def thin_mask(instance: np.ndarray, thin_tag_by_pixel: np.ndarray, width_px: int) -> np.ndarray:
    """uint8 0/255 thin-structure mask (see the module docstring)."""
    thin = (thin_tag_by_pixel | narrow_regions(instance, width_px)) & (instance > 0)
    return np.where(thin, 255, 0).astype(np.uint8)


@dataclass
class RigRays:
    """Rig-frame rays reused for every frame: ERP directions and per-camera pixel-centre rays."""

    erp_dirs: np.ndarray  # (h, w, 3) float64
    cam_origins: list[np.ndarray]  # (3,) float64 each
    cam_dirs: list[np.ndarray]  # (H, W, 3) float64 each (the contract's rays, rig frame)

    @classmethod
    def build(cls, rig: Rig, erp: ErpGrid, fisheye: bool = True) -> RigRays:
        origins, dirs = [], []
        if fisheye:
            for k in range(rig.num_cameras):
                o, d, _ = rig.pixel_rays_rig(k)
                origins.append(o)
                dirs.append(d)
        return cls(erp.directions(), origins, dirs)


def erp_ground_truth(caster: RayCaster, rig: Rig, rays: RigRays, settings: GroundTruthSettings) -> ErpGroundTruth:
    """Cast the ERP rays from the rig origin and derive every ERP map (see the module docstring)."""
    # numpy's BLAS threads compete with Dr.Jit's for the same cores; the small (n, 3) @ (3, 3) products of
    # the contract's projections ran ~20x slower with them (measured, docs/perf/render.md).
    with threadpool_limits(1, user_api="blas"):
        return _erp_ground_truth(caster, rig, rays, settings)


def _erp_ground_truth(caster: RayCaster, rig: Rig, rays: RigRays, settings: GroundTruthSettings) -> ErpGroundTruth:
    table = caster.mscene.table
    dirs = rays.erp_dirs
    hits = caster.cast(np.zeros(3), dirs)
    invdepth, _ = range_to_invdepth(hits.range_m)  # range 0 (no hit) -> 0, the sky value
    instance = table.lookup(hits.object_index, table.instance_id)
    semantic = table.lookup(hits.object_index, table.semantic_code)
    normal = hits.facing_normal(dirs)
    points = hits.points(np.zeros(3), dirs)
    dtype = bitmask_dtype(rig.num_cameras)
    hit_idx = np.nonzero(hits.hit.ravel())[0]
    pts = points.reshape(-1, 3)[hit_idx]
    # float32 suffices to decide "inside the FOV and the image" (the contract runs in either precision)
    pts32 = pts.astype(np.float32)
    seen_by = np.zeros((rig.num_cameras, len(pts)), bool)
    for k, cam in enumerate(rig.cameras):
        pix, in_fov = rig.project(pts32, k)
        seen_by[k] = in_fov & cam.in_image(pix)
    vis_hit, back_hit = caster.visibility_bits(
        pts32, normal.reshape(-1, 3)[hit_idx], seen_by, rig.centres_m(), settings.visibility_range_tol
    )
    visibility = np.zeros(dirs.shape[:-1], dtype)
    backface = np.zeros(dirs.shape[:-1], dtype)
    visibility.reshape(-1)[hit_idx] = vis_hit.astype(dtype)
    backface.reshape(-1)[hit_idx] = back_hit.astype(dtype)
    thin = thin_mask(instance, table.lookup(hits.object_index, table.thin_tag, False), settings.thin_width_px)
    return ErpGroundTruth(invdepth.astype(np.float32), hits.hit, instance, semantic, normal, visibility, backface, thin)


def fisheye_ground_truth(caster: RayCaster, rays: RigRays) -> FisheyeGroundTruth:
    """Range along the ray and instance id of every fisheye pixel centre."""
    table = caster.mscene.table
    out = FisheyeGroundTruth()
    with threadpool_limits(1, user_api="blas"):
        for origin, dirs in zip(rays.cam_origins, rays.cam_dirs):
            hits = caster.cast(origin, dirs)
            out.range_m.append(hits.range_m.astype(np.float32))  # 0 where no hit
            out.instance.append(table.lookup(hits.object_index, table.instance_id))
    return out


__all__ = [
    "GroundTruthSettings",
    "ErpGroundTruth",
    "FisheyeGroundTruth",
    "RigRays",
    "erp_ground_truth",
    "fisheye_ground_truth",
    "narrow_regions",
    "thin_mask",
    "bitmask_dtype",
]
