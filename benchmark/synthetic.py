"""Analytic scenes of axis-aligned boxes, with exact GT and exact visibility, for tests, docs and bench/.

A `BoxScene` is a set of axis-aligned boxes (a box of zero thickness is a two-sided plate). Rays and
segments are intersected exactly (slab method), so the GT inverse depth, the per-camera visibility and
the back-face flags are known in closed form: region definitions are tested against them.

`box_wall_scene` is the standard scene: a wall in front, a ground plane, a cube in front of the wall, a
thin pole, and a plate seen almost edge-on that the right camera sees from behind; sky elsewhere.
`write_box_wall_dataset` writes it as an OmniMVS-layout dataset with the rigsim extra GT layout.
"""

from __future__ import annotations

import os
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from omnicore.typed import to_plain
from rigsim.config import RigConfig
from rigsim.dataset import DatasetWriter
from rigsim.erp import ErpGrid
from rigsim.extras import write_extra
from rigsim.rig import Rig
from rigsim.section import DATASET_FORMAT, RigsimSection

SEMANTIC = {"none": 0, "wall": 1, "pole": 12, "sign": 13, "ground": 16, "object": 17}
"""Codes of scenes.SEMANTIC_CLASSES for the names used here (kept literal: tests must not need `scenes`)."""


@dataclass(frozen=True)
class Box:
    """An axis-aligned box [lo, hi] in the rig frame (metres; X right, Y down, Z front)."""

    lo: tuple[float, float, float]
    hi: tuple[float, float, float]
    instance: int
    semantic: int
    thin: bool = False


@dataclass(frozen=True)
class BoxScene:
    boxes: tuple[Box, ...]

    def _slabs(self, origins: np.ndarray, dirs: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(B, ...) entry and exit ray parameters of every box, and the entry axis."""
        lo = np.array([b.lo for b in self.boxes], np.float64).reshape((-1,) + (1,) * (dirs.ndim - 1) + (3,))
        hi = np.array([b.hi for b in self.boxes], np.float64).reshape(lo.shape)
        with np.errstate(divide="ignore", invalid="ignore"):
            inv = 1.0 / dirs
            t1 = (lo - origins) * inv
            t2 = (hi - origins) * inv
        # A ray parallel to a slab: inside it -> (-inf, inf), outside -> empty.
        par = dirs == 0
        inside = (origins >= lo) & (origins <= hi)
        tnear = np.where(par, np.where(inside, -np.inf, np.inf), np.minimum(t1, t2))
        tfar = np.where(par, np.where(inside, np.inf, -np.inf), np.maximum(t1, t2))
        return tnear.max(-1), tfar.min(-1), tnear.argmax(-1)

    def ray_hits(self, origins: np.ndarray, dirs: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Nearest hit of rays (..., 3) from origins (..., 3) or (3,): ray parameter t (inf on a miss), box index
        (-1 on a miss) and the unit normal facing the ray's origin (zeros on a miss)."""
        dirs = np.asarray(dirs, np.float64)
        origins = np.broadcast_to(np.asarray(origins, np.float64), dirs.shape)
        tn, tf, axis = self._slabs(origins, dirs)
        hit = (tf >= tn) & (tn > 1e-9)
        t = np.where(hit, tn, np.inf)
        best = np.argmin(t, axis=0)
        t_best = np.take_along_axis(t, best[None], 0)[0]
        ax = np.take_along_axis(axis, best[None], 0)[0]
        miss = ~np.isfinite(t_best)
        normal = np.zeros(dirs.shape)
        comp = np.take_along_axis(dirs, ax[..., None], -1)[..., 0]
        np.put_along_axis(normal, ax[..., None], -np.sign(comp)[..., None], -1)
        normal[miss] = 0
        return t_best, np.where(miss, -1, best), normal

    def segment_free(self, origins: np.ndarray, targets: np.ndarray, rel_tol: float = 1e-7) -> np.ndarray:
        """(...) bool: the open segment origin -> target crosses no box (its last rel_tol excepted)."""
        targets = np.asarray(targets, np.float64)
        origins = np.broadcast_to(np.asarray(origins, np.float64), targets.shape)
        tn, tf, _ = self._slabs(origins, targets - origins)
        blocked = (tf >= tn) & (tf > 1e-9) & (tn < 1 - rel_tol)
        return ~blocked.any(axis=0)


def box_wall_scene(box_offset_m: tuple[float, float, float] = (0.0, 0.0, 0.0)) -> BoxScene:
    """The standard analytic scene. `box_offset_m` moves the cube (frames of a dataset differ by it)."""
    ox, oy, oz = box_offset_m
    return BoxScene(
        (
            Box((-20.0, -6.0, 8.0), (20.0, 1.5, 9.0), 1, SEMANTIC["wall"]),  # wall in front, 8 m
            Box((-20.0, 1.5, -20.0), (20.0, 1.6, 9.0), 2, SEMANTIC["ground"]),  # ground 1.5 m below the rig
            Box((-0.6 + ox, -0.6 + oy, 2.5 + oz), (0.6 + ox, 0.6 + oy, 3.7 + oz), 3, SEMANTIC["object"]),  # cube
            Box((1.5, -3.0, 2.95), (1.55, 1.5, 3.0), 4, SEMANTIC["pole"], thin=True),  # 5 cm pole at 3 m
            Box((0.3, -0.3, 1.2), (0.3, 0.3, 2.2), 5, SEMANTIC["sign"]),  # plate edge-on, between origin and cam 2
        )
    )


@dataclass(frozen=True)
class ErpTruth:
    """Exact GT of a scene on an ERP grid: inverse depth (1/m, 0 = sky), instance, semantic, the normal facing
    the origin, and the 3-D points."""

    invdepth: np.ndarray
    instance: np.ndarray
    semantic: np.ndarray
    normal: np.ndarray
    points_m: np.ndarray
    hit: np.ndarray


def render_erp(scene: BoxScene, grid: ErpGrid) -> ErpTruth:
    """Cast the ERP rays of `grid` from the rig origin (spec 4.3, 5.2)."""
    dirs = grid.directions(np.float64)
    t, box, normal = scene.ray_hits(np.zeros(3), dirs)
    hit = box >= 0
    inv = np.where(hit, 1.0 / np.where(hit, t, 1.0), 0.0).astype(np.float32)
    inst = np.array([b.instance for b in scene.boxes] + [0])[box]
    sem = np.array([b.semantic for b in scene.boxes] + [0])[box]
    pts = np.where(hit[..., None], dirs * np.where(hit, t, 0.0)[..., None], 0.0)
    return ErpTruth(inv, inst.astype(np.uint16), sem.astype(np.uint16), normal, pts, hit)


def exact_visibility(scene: BoxScene, rig: Rig, truth: ErpTruth) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(in_view, sees, back) (K, H, W) bool: in camera k's FOV and image; and unoccluded (exact segments);
    and seeing the back of the surface (dot(normal, C_k - X) < 0), among those that see it."""
    pts = truth.points_m
    k_n = rig.num_cameras
    pix, fov = rig.project_all(pts)
    in_view = np.stack([fov[k] & rig.cameras[k].in_image(pix[k]) for k in range(k_n)]) & truth.hit[None]
    centres = rig.centres_m()
    sees = np.stack([scene.segment_free(centres[k], pts) for k in range(k_n)]) & in_view
    back = np.stack([np.einsum("...i,...i->...", truth.normal, centres[k] - pts) < 0 for k in range(k_n)]) & sees
    return in_view, sees, back


def thin_truth(scene: BoxScene, truth: ErpTruth) -> np.ndarray:
    """(H, W) bool: pixels of boxes tagged thin."""
    thin_ids = np.array([b.instance for b in scene.boxes if b.thin])
    return np.isin(truth.instance, thin_ids) & truth.hit


def render_fisheye(scene: BoxScene, rig: Rig, cam_index: int) -> np.ndarray:
    """A grey uint8 image of camera `cam_index`: Lambert shading with a 1 m checkerboard, black outside the FOV."""
    origin, dirs, valid = rig.pixel_rays_rig(cam_index)
    t, box, normal = scene.ray_hits(origin, dirs)
    hit = (box >= 0) & valid
    p = origin + dirs * np.where(hit, t, 0.0)[..., None]
    light = np.array([0.3, -0.8, -0.5]) / np.linalg.norm([0.3, -0.8, -0.5])
    shade = 0.35 + 0.65 * np.clip(-(normal @ light), 0, 1)
    checker = (np.floor(p[..., 0]) + np.floor(p[..., 1]) + np.floor(p[..., 2])) % 2
    img = np.where(hit, (90 + 100 * checker + 20 * (box % 3)) * shade, np.where(valid, 200.0, 0.0))
    return np.clip(img, 0, 255).astype(np.uint8)


def write_box_wall_dataset(
    root: str | os.PathLike,
    config: RigConfig,
    grid: ErpGrid,
    frames: int = 2,
    rng: np.random.Generator | None = None,
    extras: bool = True,
    images: bool = True,
) -> Path:
    """An OmniMVS-layout dataset of `frames` frames of `box_wall_scene` (the cube moved at random per frame,
    from `rng`), GT on `grid` recorded in config.yaml's rigsim section, and, if `extras`, the rigsim extra GT
    maps (visibility, back face, thin, semantic, instance) from the exact geometry."""
    rng = rng or np.random.default_rng(0)
    root = Path(root)
    rig = config.rig
    names = ("instance_erp", "semantic_erp", "visibility_erp", "backface_erp", "thin_erp") if extras else ()
    section = RigsimSection(
        format=DATASET_FORMAT,
        gt_erp=ErpGrid(grid.height, grid.width, float(grid.phi_max_deg)),
        sky_invdepth=0.0,
        num_cameras=rig.num_cameras,
        extras=names,
        thin_width_px=5,
    )
    rs = {k: v for k, v in to_plain(section).items() if v is not None}
    cfg = replace(config, rigsim=rs, dataset={**config.dataset, "start": 1, "step": 1, "end": frames})
    w = DatasetWriter(root, cfg)
    w.write_config()
    for frame in range(1, frames + 1):
        offset = (
            tuple(float(v) for v in rng.uniform(-0.3, 0.3, 3) * np.array([1.0, 0.5, 1.0])) if frame > 1 else (0, 0, 0)
        )
        scene = box_wall_scene(offset)  # type: ignore[arg-type]
        truth = render_erp(scene, grid)
        w.write_gt(frame, truth.invdepth)
        if images:
            for k in range(rig.num_cameras):
                w.write_image(k, frame, render_fisheye(scene, rig, k))
        if extras:
            _, sees, back = exact_visibility(scene, rig, truth)
            bits_dtype = np.uint8 if rig.num_cameras <= 8 else np.uint16
            bits = sum((sees[k].astype(np.uint32) << k) for k in range(rig.num_cameras)).astype(bits_dtype)
            bback = sum((back[k].astype(np.uint32) << k) for k in range(rig.num_cameras)).astype(bits_dtype)
            maps = {
                "instance_erp": truth.instance,
                "semantic_erp": truth.semantic,
                "visibility_erp": bits,
                "backface_erp": bback,
                "thin_erp": np.where(thin_truth(scene, truth), 255, 0).astype(np.uint8),
            }
            for kind, image in maps.items():
                write_extra(root, kind, frame, image)
    return root


def small_rig_config(image_px: int = 64, min_depth_m: float = 0.55) -> RigConfig:
    """A four-camera equidistant 220-degree ring at 0.6 m (the urban rig's layout) with tiny images."""
    from rigsim.presets import equidistant_ring

    return equidistant_ring(radius_m=0.6, num_cameras=4, image_size=(image_px, image_px), min_depth_m=min_depth_m)


def write_gt_only_dataset(
    root: str | os.PathLike,
    grid: ErpGrid,
    gt_invdepth_per_m: dict[int, np.ndarray],
    image_px: int = 16,
    min_depth_m: float = 1.65,
) -> Path:
    """A dataset holding ground truth only (no images): `small_rig_config(image_px, min_depth_m)`, frames
    min..max of `gt_invdepth_per_m` (frame -> (h, w) inverse depth in 1/m on `grid`), the grid recorded in the
    `rigsim:` section. For scoring tests that bring their own predictions."""
    frames = sorted(gt_invdepth_per_m)
    cfg = small_rig_config(image_px, min_depth_m)
    rigsim = {"gt_erp": {"height": grid.height, "width": grid.width, "phi_max_deg": grid.phi_max_deg}}
    cfg = replace(cfg, dataset={**cfg.dataset, "start": frames[0], "end": frames[-1]}, rigsim=rigsim)
    w = DatasetWriter(root, cfg)
    w.write_config()
    for f in frames:
        w.write_gt(f, np.asarray(gt_invdepth_per_m[f], np.float32))
    return Path(root)
