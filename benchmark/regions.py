"""Region sets: partitions of the valid GT pixels that explain where a model fails.

Each region set labels every valid GT pixel of a frame with exactly one label (a partition; tested), so
its label counts add up to the valid pixel count and its per-label metrics can be compared with the
whole-frame numbers. Definitions, with pictures, are in docs/regions.md. Sources:

* `rigsim`: the renderer's extra ground truth (`rigsim_gt/*_erp/%05d.png`, on the GT grid);
* `derived`: computed from the GT inverse depth and the rig alone, so they exist for the official datasets
  too (depth discontinuities, depth segments, shadow rays against the GT surface, see `benchmark.raycast`);
* `geometry`: the pixel's direction or GT range only.

| set | labels | source |
|---|---|---|
| cams_seeing | 0 .. N: cameras that see the point (in FOV, on the sensor, unoccluded) | rigsim visibility_erp, else derived |
| visibility | consistent / conflict / occluded / no_view | as cams_seeing |
| self_occlusion | back_face_seen / front_faces_only | rigsim backface_erp |
| thin | thin / not_thin | rigsim thin_erp, else derived |
| semantic | class names (scenes.SEMANTIC_CLASSES) | rigsim semantic_erp |
| transparent | transparent / opaque: glass and mirror surfaces, whose GT is the pane, not what the image shows | rigsim semantic_erp |
| depth_edge | edge_near_side / edge_far_side / interior | derived |
| latitude | elevation bands | geometry |
| distance | GT range bins | geometry |

The sets are a registry (`REGION_SETS`, one `RegionSet` each: name, description, what it needs, how it is
computed); adding one is one entry there (docs/architecture.md, "Where to add a region set").

Derived maps are computed on the full GT grid (so that objects outside the evaluated rows still occlude
and still bound segments) and then cropped to the evaluated rows (spec 5.3). They can be cached per
frame (`RegionCache`), keyed by the GT file's bytes, the config and the parameters.
"""

from __future__ import annotations

import io
import json
import math
import os
import threading
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from scipy import ndimage

from omnicore.files import atomic_write_bytes, sha256_file, sha256_json
from omnicore.typed import from_mapping, to_plain
from rigsim import extras
from rigsim.dataset import DatasetError, OmniMVSDataset
from rigsim.invdepth import GT_FINITE_MIN_INVDEPTH, gt_index_and_valid, invdepth_to_range
from rigsim.rig import Rig

from .geometry import EvalGeometry

EXTRA_KINDS: dict[str, str] = {
    "visibility": "visibility_erp",
    "backface": "backface_erp",
    "thin": "thin_erp",
    "semantic": "semantic_erp",
}
"""The rigsim extras (`rigsim.extras` kinds) the region sets read."""
EXTRA_DIRS: dict[str, str] = {k: f"{extras.GT_ROOT}/{kind}" for k, kind in EXTRA_KINDS.items()}
"""Their folders relative to the dataset root, for messages (the layout itself is `rigsim.extras`'s)."""
DEFAULT_THIN_WIDTH_PX = 4
"""Thin-structure width when neither the caller nor config.yaml says (rigsim render's default k)."""
DERIVED_VERSION = 1
"""Bump when a derived definition changes: it is part of the cache key."""


@dataclass(frozen=True)
class RegionConfig:
    """Which region sets, and the parameters of the derived ones (all documented in docs/regions.md).

    sets: 'all', 'basic' (all but ray-cast visibility on datasets without rigsim visibility maps), 'none',
    or a tuple of names from REGION_SET_NAMES.
    edge_rel_jump: a discontinuity needs |d invdepth| > edge_rel_jump * the larger of the two inverse depths;
    edge_slope_factor: ... and > edge_slope_factor * the smaller of the neighbouring steps on either side (a
    jump that the surface's own slope explains, such as the ground near the horizon, is not an edge);
    edge_band_px: ERP pixel distance from an edge pixel that is still in the band;
    thin_width_px: structures narrower than this are thin (None: config.yaml rigsim.thin_width_px, else 4, the renderer's default);
    latitude_edges_deg: elevation band edges (up positive); distance_edges_m: GT range bin edges;
    visibility_rel_tol, visibility_abs_tol_m: a shadow ray stops max(rel * length, abs) before the point;
    far_point_m: where valid GT pixels farther than 1000 m (index about 0) are placed for visibility.

    Built from a mapping by `omnicore.typed.from_mapping` (`from_dict`, which refuses unknown keys and wrong
    types, naming the key); `omnicore.typed.to_plain` is its inverse, `to_dict` the JSON form (inf as "inf").
    """

    sets: str | tuple[str, ...] = "all"
    edge_rel_jump: float = 0.05
    edge_slope_factor: float = 3.0
    edge_band_px: int = 3
    thin_width_px: int | None = None
    latitude_edges_deg: tuple[float, ...] = (-90.0, -60.0, -30.0, 0.0, 30.0, 60.0, 90.0)
    distance_edges_m: tuple[float, ...] = (0.0, 2.0, 5.0, 10.0, 20.0, 50.0, 100.0, 1000.0, math.inf)
    visibility_rel_tol: float = 0.01
    visibility_abs_tol_m: float = 0.01
    far_point_m: float = 1e5

    def __post_init__(self) -> None:
        if isinstance(self.sets, str):
            if self.sets not in ("all", "basic", "none"):
                names = tuple(s.strip() for s in self.sets.split(",") if s.strip())
                object.__setattr__(self, "sets", names)
        if not isinstance(self.sets, str):
            unknown = [s for s in self.sets if s not in REGION_SET_NAMES]
            if unknown:
                raise ValueError(
                    f"unknown region set(s) {unknown}: expected 'all', 'basic', 'none' or names from "
                    f"{list(REGION_SET_NAMES)}"
                )
        if self.edge_band_px < 0 or (self.thin_width_px is not None and self.thin_width_px < 2):
            raise ValueError("edge_band_px must be >= 0 and thin_width_px >= 2")
        # The bins must cover every valid pixel, or the set would not partition them.
        for name, edges, lo, hi in (
            ("latitude_edges_deg", self.latitude_edges_deg, -90.0, 90.0),
            ("distance_edges_m", self.distance_edges_m, 0.0, math.inf),
        ):
            if len(edges) < 2 or any(b <= a for a, b in zip(edges, edges[1:])) or edges[0] > lo or edges[-1] < hi:
                raise ValueError(f"{name} must be increasing values from {lo:g} or less to {hi:g} or more, got {edges}")

    def to_dict(self) -> dict:
        """The plain form (`to_plain`) with infinite distance edges written "inf" (JSON has no infinity)."""
        d = to_plain(self)
        d["distance_edges_m"] = [v if math.isfinite(v) else "inf" for v in d["distance_edges_m"]]
        return d

    @classmethod
    def from_dict(cls, d: Mapping[str, Any], source: str = "region settings") -> RegionConfig:
        """Inverse of `to_dict` (as recorded in a results file's settings), built by `omnicore.typed`: an
        unknown key or a value of the wrong type is a `TypedConfigError` naming `source` and the key."""
        d = dict(d)
        if isinstance(d.get("distance_edges_m"), list):
            d["distance_edges_m"] = [math.inf if v == "inf" else v for v in d["distance_edges_m"]]
        return from_mapping(cls, d, source=source)


@dataclass(frozen=True)
class RegionMap:
    """One region set of one frame on the evaluation grid.

    label_map: (h, w) int16, the label index (into `labels`) of every valid pixel; -1 only off the valid pixels.
    """

    name: str
    source: str
    labels: tuple[str, ...]
    label_map: np.ndarray

    def check_partition(self, valid: np.ndarray) -> None:
        """Raise unless every valid pixel has exactly one label in range."""
        lab = self.label_map[valid]
        if lab.size and (lab.min() < 0 or lab.max() >= len(self.labels)):
            raise AssertionError(f"region set {self.name}: labels outside [0, {len(self.labels)}) on valid pixels")


# ==================================================================================================
# The GT surface: discontinuities, edges, segments (derived from GT inverse depth alone)
# ==================================================================================================
@dataclass(frozen=True)
class GtSurface:
    """The GT inverse depth of one frame on its full grid (H_gt, w), as the derived regions see it.

    invdepth: float64, the GT where it is a surface (>= 1e-3 1/m, spec 6.3's 'finite'), 0 where it is
    sky-like (farther than 1000 m, zero, negative) and NaN where unknown (NaN in the file, or a hole that
    the reference's cleaning fills, spec 6.3): unknown pixels bound no edge.
    """

    invdepth: np.ndarray

    @classmethod
    def from_gt(cls, gt_invdepth: np.ndarray, index, gt_index: np.ndarray | None = None) -> GtSurface:
        """gt_index: `rigsim.invdepth.gt_index_and_valid(gt_invdepth, index)[0]` of the same full map, if the
        caller has it (saves the closing)."""
        gt = np.asarray(gt_invdepth)
        with np.errstate(invalid="ignore"):
            surface = gt >= GT_FINITE_MIN_INVDEPTH
        # Holes are where the reference's cleaning set the index to exactly -1 (rigsim.gt_index_and_valid);
        # a non-hole needs a GT of exactly EPS - step (a negative value) to give -1.
        g = gt_index if gt_index is not None else gt_index_and_valid(gt, index)[0]
        hole = ~surface & (g == -1)
        inv = np.where(surface, gt.astype(np.float64), 0.0)
        inv[hole | np.isnan(gt)] = np.nan
        return cls(inv)

    @property
    def surface(self) -> np.ndarray:
        """(H, W) bool: a finite surface point."""
        return np.nan_to_num(self.invdepth, nan=0.0) > 0


def _axis_cuts(inv: np.ndarray, axis: int, wrap: bool, rel_jump: float, slope_factor: float) -> np.ndarray:
    """Discontinuities between each pixel and the next one along `axis`: (H, W) if wrap else one shorter."""
    a = np.moveaxis(inv, axis, 0)  # (L, ...) with the neighbour relation along axis 0
    if wrap:
        b, c = a, np.roll(a, -1, axis=0)  # b[i] -- c[i] = a[i+1]
        left = np.abs(b - np.roll(a, 1, axis=0))  # step on b's other side
        right = np.abs(np.roll(a, -2, axis=0) - c)  # step on c's other side
    else:
        b, c = a[:-1], a[1:]
        left = np.abs(b - np.concatenate([b[:1] * np.nan, a[:-2]], axis=0))
        right = np.abs(np.concatenate([a[2:], c[-1:] * np.nan], axis=0) - c)
    jump = np.abs(c - b)
    # An unknown or missing neighbour step does not explain the jump: treat it as 0.
    slope = np.minimum(np.nan_to_num(left, nan=0.0), np.nan_to_num(right, nan=0.0))
    with np.errstate(invalid="ignore"):
        cut = (jump > rel_jump * np.maximum(b, c)) & (jump > slope_factor * slope)
    cut &= ~np.isnan(jump)
    return np.moveaxis(cut, 0, axis)


def depth_discontinuities(
    surf: GtSurface, rel_jump: float = 0.05, slope_factor: float = 3.0
) -> tuple[np.ndarray, np.ndarray]:
    """(cut_h (H, W), cut_v (H-1, W)): True where neighbouring GT pixels lie on different surfaces.

    cut_h[i, j] is between (i, j) and (i, (j+1) % W) (the ERP columns wrap around); cut_v[i, j] between (i, j)
    and (i+1, j). A cut needs a jump in inverse depth larger than `rel_jump` times the larger of the two
    values AND larger than `slope_factor` times the smaller of the two neighbouring steps (on b's far side and
    on c's far side). Inverse depth is linear in the direction on a plane, so a surface seen at a grazing angle
    has steps of similar size in a row and is not cut; a real edge stands out from both sides. Sky-like pixels
    (inverse depth 0) do form edges with surfaces; unknown pixels form none.
    """
    inv = surf.invdepth
    return (_axis_cuts(inv, 1, True, rel_jump, slope_factor), _axis_cuts(inv, 0, False, rel_jump, slope_factor))


def edge_pixels(surf: GtSurface, cut_h: np.ndarray, cut_v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(near, far): (H, W) bool, pixels next to a cut on its near (larger inverse depth) or far side."""
    inv = np.nan_to_num(surf.invdepth, nan=0.0)
    near = np.zeros(inv.shape, bool)
    far = np.zeros(inv.shape, bool)
    right = np.roll(inv, -1, axis=1)
    h_near_left = cut_h & (inv > right)  # left pixel is the near one
    near |= h_near_left | np.roll(cut_h & (right > inv), 1, axis=1)
    far |= (cut_h & ~(inv > right)) | np.roll(cut_h & ~(right > inv), 1, axis=1)
    below = inv[1:]
    top_near = cut_v & (inv[:-1] > below)
    near[:-1] |= top_near
    far[:-1] |= cut_v & ~top_near
    near[1:] |= cut_v & (below > inv[:-1])
    far[1:] |= cut_v & ~(below > inv[:-1])
    far &= ~near  # a pixel on the near side of one edge and the far side of another counts as near
    return near, far


def edge_band_labels(near: np.ndarray, far: np.ndarray, band_px: int) -> np.ndarray:
    """(H, W) int16: 0 = near side, 1 = far side (within band_px of an edge pixel, sided by the nearest one),
    2 = interior. Distances are Euclidean in ERP pixels, with the columns wrapping around."""
    h, w = near.shape
    edge = near | far
    if not edge.any():
        return np.full((h, w), 2, np.int16)
    pad = min(band_px + 1, w)
    e = np.concatenate([edge[:, -pad:], edge, edge[:, :pad]], axis=1)
    n = np.concatenate([near[:, -pad:], near, near[:, :pad]], axis=1)
    dist, (ri, ci) = ndimage.distance_transform_edt(~e, return_indices=True)
    dist, ri, ci = dist[:, pad:-pad], ri[:, pad:-pad], ci[:, pad:-pad]
    side_near = n[ri, ci]
    lab = np.full((h, w), 2, np.int16)
    band = dist <= band_px
    lab[band & side_near] = 0
    lab[band & ~side_near] = 1
    return lab


def _box_sums(a: np.ndarray, kr: int, kc: int) -> np.ndarray:
    """Sums of `a` (H, W) over the kr x kc windows anchored at their top-left pixel (r0, c0), columns wrapping
    around: (H - kr + 1, W) int64."""
    h, w = a.shape
    p = np.concatenate([a, a[:, : kc - 1]], axis=1).astype(np.int64)
    c = np.zeros((p.shape[0] + 1, p.shape[1] + 1), np.int64)
    c[1:, 1:] = p.cumsum(0).cumsum(1)
    return c[kr:, kc : kc + w] - c[: h - kr + 1, kc : kc + w] - c[kr:, :w] + c[: h - kr + 1, :w]


def thin_mask(surf: GtSurface, cut_h: np.ndarray, cut_v: np.ndarray, width_px: int) -> np.ndarray:
    """(H, W) bool: surface pixels removed by a morphological opening with a width_px x width_px square on
    the depth segments, i.e. parts of surfaces narrower than width_px between depth discontinuities.

    The opening works on the surface graph, not on a label image (a pole standing on the ground is one
    connected surface with the ground and the wall behind): a square window 'fits' where all its pixels are
    surface and no discontinuity (cut) lies between two of its pixels; the opening keeps every pixel covered
    by a fitting window (rows: windows stay inside the grid; columns wrap around).
    """
    k = int(width_px)
    h, w = surf.invdepth.shape
    if h < k:
        return surf.surface.copy()
    bad = _box_sums(~surf.surface, k, k)
    bad += _box_sums(cut_h, k, k - 1)  # cut_h[i, j] joins columns j and j+1: k - 1 of them in a window row
    bad += _box_sums(cut_v, k - 1, k)  # cut_v[i, j] joins rows i and i+1
    fits = np.zeros((h, w), np.int64)
    fits[: h - k + 1] = bad == 0
    # Covered by a fitting window anchored at (r0, c0) with r - k < r0 <= r and c - k < c0 <= c:
    padded = np.concatenate([np.zeros((k - 1, w), np.int64), fits], axis=0)
    padded = np.concatenate([padded[:, w - (k - 1) :], padded], axis=1)
    c = np.zeros((padded.shape[0] + 1, padded.shape[1] + 1), np.int64)
    c[1:, 1:] = padded.cumsum(0).cumsum(1)
    covered = c[k:, k:] - c[:-k, k:] - c[k:, :-k] + c[:-k, :-k]
    return surf.surface & (covered[:h, :w] == 0)


# ==================================================================================================
# Visibility
# ==================================================================================================
def gt_points_m(directions: np.ndarray, gt_invdepth: np.ndarray, far_point_m: float) -> np.ndarray:
    """(..., 3) rig-frame points of GT pixels: direction * range (spec 5.2); pixels without a finite range
    within far_point_m are placed at far_point_m."""
    range_m, ok = invdepth_to_range(np.asarray(gt_invdepth, np.float64))
    range_m = np.where(ok, np.minimum(range_m, far_point_m), far_point_m)
    return directions * range_m[..., None]


def cameras_in_view(rig: Rig, points_m: np.ndarray) -> np.ndarray:
    """(K, M) bool: point inside camera k's max_fov AND projecting inside its image rectangle."""
    # float32 halves the cost; a decision within 1e-7 of the FOV edge or the image border may flip.
    pix, valid = rig.project_all(np.asarray(points_m, np.float32))
    in_img = np.stack([rig.cameras[k].in_image(pix[k]) for k in range(rig.num_cameras)])
    return np.asarray(valid, bool) & np.asarray(in_img, bool)


def visibility_label_maps(
    sees: np.ndarray, in_view: np.ndarray, shape: tuple[int, int], valid_flat: np.ndarray, num_cameras: int
) -> tuple[np.ndarray, np.ndarray]:
    """cams_seeing and visibility label maps (h, w) int16 from per-camera (K, M) masks on the valid pixels."""
    n_see = sees.sum(axis=0)
    occluded = (in_view & ~sees).any(axis=0)
    vis = np.where(in_view.any(axis=0), np.where(n_see > 0, np.where(occluded, 1, 0), 2), 3)
    cams = np.full(shape[0] * shape[1], -1, np.int16)
    vlab = np.full(shape[0] * shape[1], -1, np.int16)
    cams[valid_flat] = n_see
    vlab[valid_flat] = vis
    return cams.reshape(shape), vlab.reshape(shape)


VISIBILITY_LABELS = ("consistent", "conflict", "occluded", "no_view")


# ==================================================================================================
# Semantic class names
# ==================================================================================================
def semantic_class_names() -> dict[int, str]:
    """{code: name} from scenes.SEMANTIC_CLASSES ({name: code}, {code: name} or a sequence indexed by code);
    empty when the scenes package does not provide it (codes are then named 'class_<code>')."""
    try:
        from scenes import SEMANTIC_CLASSES  # type: ignore[attr-defined]
    except ImportError:
        return {}
    if isinstance(SEMANTIC_CLASSES, dict):
        items = list(SEMANTIC_CLASSES.items())
        if all(isinstance(k, str) for k, _ in items):
            return {int(v): k for k, v in items}
        return {int(k): str(v) for k, v in items}
    return {i: str(n) for i, n in enumerate(SEMANTIC_CLASSES)}


# ==================================================================================================
# Cache of derived maps
# ==================================================================================================
def default_cache_dir() -> Path:
    """$OMNIBENCH_CACHE, else the user's cache folder (platformdirs: $XDG_CACHE_HOME/omnibench or
    ~/.cache/omnibench on Linux)."""
    if os.environ.get("OMNIBENCH_CACHE"):
        return Path(os.environ["OMNIBENCH_CACHE"])
    from platformdirs import user_cache_dir

    return Path(user_cache_dir("omnibench", appauthor=False))


@dataclass
class RegionCache:
    """Derived region maps per frame as .npz files under `root`; never inside the dataset."""

    root: Path

    def load(self, key: str) -> dict[str, np.ndarray] | None:
        p = self.root / key[:2] / f"{key}.npz"
        if not p.is_file():
            return None
        try:
            with np.load(p, allow_pickle=False) as z:
                return {k: z[k] for k in z.files}
        except (OSError, ValueError):
            return None  # a damaged cache entry is recomputed and overwritten

    def store(self, key: str, maps: dict[str, np.ndarray]) -> None:
        buf = io.BytesIO()
        np.savez_compressed(buf, **maps)
        atomic_write_bytes(self.root / key[:2] / f"{key}.npz", buf.getvalue())


# ==================================================================================================
# Per-dataset region computer
# ==================================================================================================
@dataclass
class RegionComputer:
    """Computes the selected region sets of one dataset, frame by frame.

    `available` lists the sets that can be computed for this dataset and `unavailable` says why the others
    cannot (e.g. semantic classes need rigsim's semantic_erp maps).
    """

    ds: OmniMVSDataset
    geometry: EvalGeometry
    config: RegionConfig = field(default_factory=RegionConfig)
    cache: RegionCache | None = None
    available: tuple[str, ...] = field(init=False)
    unavailable: dict[str, str] = field(init=False)
    source: dict[str, str] = field(init=False)  # set name -> 'rigsim' | 'derived' | 'geometry'

    def __post_init__(self) -> None:
        self.extras = {k for k, kind in EXTRA_KINDS.items() if extras.has_extra(self.ds.root, kind)}
        self.source = {}
        want = self.config.sets
        names = REGION_SET_NAMES if want in ("all", "basic") else (() if want == "none" else want)
        avail, why = [], {}
        for name in names:
            rs = REGION_SETS[name]
            missing = [k for k in rs.needs if k not in self.extras]
            if missing:
                why[name] = f"needs rigsim's {EXTRA_DIRS[missing[0]]} maps"
                continue
            if rs.uses is not None and rs.uses in self.extras:
                self.source[name] = "rigsim"
            elif rs.uses is not None and rs.raycast and want == "basic":
                why[name] = f"needs shadow rays (no rigsim {rs.uses} maps); not in 'basic'"
                continue
            else:
                self.source[name] = rs.source
            avail.append(name)
        self.available = tuple(avail)
        self.unavailable = why
        self.thin_width_px = int(
            self.config.thin_width_px or self.ds.config.rigsim_section.thin_width_px or DEFAULT_THIN_WIDTH_PX
        )
        self._class_names = semantic_class_names() if "semantic" in self.available else {}
        self._config_digest = sha256_file(self.ds.root / "config.yaml")
        self._raycast_lock = threading.Lock()

    # -- extras ------------------------------------------------------------------------------------
    def _extra(self, kind: str, frame: int) -> np.ndarray:
        p = extras.extra_path(self.ds.root, EXTRA_KINDS[kind], frame)
        if not p.is_file():
            raise DatasetError(f"{p}: missing ({EXTRA_DIRS[kind]} exists for other frames)")
        return extras.read_extra(self.ds.root, EXTRA_KINDS[kind], frame, shape=self.geometry.gt_grid.shape)

    # -- cache ---------------------------------------------------------------------------------------
    def _cache_key(self, frame: int, gt_digest: str) -> str:
        """Everything the maps depend on: GT bytes, rigsim extras bytes, config, grid, parameters, code version."""
        maps = {}
        for name in self.available:
            if self.source[name] == "rigsim":
                rs = REGION_SETS[name]
                for kind in rs.needs + ((rs.uses,) if rs.uses else ()):
                    maps[kind] = sha256_file(extras.extra_path(self.ds.root, EXTRA_KINDS[kind], frame))
        doc = {
            "v": DERIVED_VERSION,
            "gt": gt_digest,
            "extras": maps,
            "config": self._config_digest,
            "frame": frame,
            "geometry": self.geometry.to_dict(),
            "params": self.config.to_dict(),
            "thin": self.thin_width_px,
            "sets": list(self.available),
            "sources": self.source,
        }
        return sha256_json(doc)

    @staticmethod
    def _pack(maps: list[RegionMap]) -> dict[str, np.ndarray]:
        out = {f"map_{m.name}": m.label_map for m in maps}
        out["index"] = np.array(json.dumps([[m.name, m.source, list(m.labels)] for m in maps]))
        return out

    @staticmethod
    def _unpack(arrays: dict[str, np.ndarray]) -> list[RegionMap] | None:
        try:
            index = json.loads(str(arrays["index"]))
            return [RegionMap(name, src, tuple(labels), arrays[f"map_{name}"]) for name, src, labels in index]
        except (KeyError, ValueError, TypeError):
            return None

    # -- all sets of one frame -----------------------------------------------------------------------
    def compute(
        self,
        frame: int,
        gt_invdepth: np.ndarray,
        valid: np.ndarray,
        gt_digest: str | None = None,
        gt_index_full: np.ndarray | None = None,
    ) -> list[RegionMap]:
        """Region maps of one frame. gt_invdepth: (H_gt, w) raw GT (1/m); valid: (h, w) GT validity (spec 6.3);
        gt_digest: SHA-256 of the GT file, which enables the cache (all maps of the frame are cached together);
        gt_index_full: the GT index map of the full GT grid, when the caller has it."""
        key = self._cache_key(frame, gt_digest) if (self.cache is not None and gt_digest) else None
        if key is not None:
            hit = self.cache.load(key)
            maps = self._unpack(hit) if hit is not None else None
            if maps is not None and [m.name for m in maps] == list(self.available):
                return maps
        maps = self._compute(frame, gt_invdepth, valid, gt_index_full)
        if key is not None:
            self.cache.store(key, self._pack(maps))
        return maps

    def _compute(
        self, frame: int, gt_invdepth: np.ndarray, valid: np.ndarray, gt_index_full: np.ndarray | None
    ) -> list[RegionMap]:
        derived = self._derived(gt_invdepth, valid, gt_index_full)
        fr = RegionFrame(frame, self.geometry.crop(gt_invdepth), valid, derived)
        maps: list[RegionMap] = []
        for name in self.available:
            lab, labels = REGION_SETS[name].compute(self, fr)
            maps.append(RegionMap(name, self.source[name], tuple(labels), np.asarray(lab, np.int16)))
        return maps

    def _derived(
        self, gt_invdepth: np.ndarray, valid: np.ndarray, gt_index_full: np.ndarray | None
    ) -> dict[str, np.ndarray]:
        """The maps computed from the GT depth and the rig alone (full GT grid, then cropped)."""
        names = [n for n in self.available if self.source[n] == "derived"]
        if not names:
            return {}
        cfg, geo = self.config, self.geometry
        surf = GtSurface.from_gt(gt_invdepth, self.ds.index, gt_index_full)
        cut_h, cut_v = depth_discontinuities(surf, cfg.edge_rel_jump, cfg.edge_slope_factor)
        out: dict[str, np.ndarray] = {}
        if "depth_edge" in names:
            near, far = edge_pixels(surf, cut_h, cut_v)
            out["depth_edge"] = geo.crop(edge_band_labels(near, far, cfg.edge_band_px))
        if "thin" in names:
            thin = thin_mask(surf, cut_h, cut_v, self.thin_width_px)
            out["thin"] = np.where(geo.crop(thin), 0, 1).astype(np.int16)
        if RAYCAST_SETS & set(names):
            from .raycast import erp_surface_mesh, unoccluded

            pts_full = gt_points_m(geo.gt_directions, np.nan_to_num(surf.invdepth, nan=0.0), cfg.far_point_m)
            mesh = erp_surface_mesh(pts_full, surf.surface, cut_h, cut_v)
            valid_flat = np.flatnonzero(valid.ravel())
            pts = gt_points_m(geo.directions, geo.crop(gt_invdepth), cfg.far_point_m).reshape(-1, 3)[valid_flat]
            rig = self.ds.rig
            in_view = cameras_in_view(rig, pts)
            with self._raycast_lock:  # Mitsuba / Dr.Jit: one frame's rays at a time
                free = unoccluded(mesh, rig.centres_m(), pts, cfg.visibility_rel_tol, cfg.visibility_abs_tol_m)
            sees = in_view & free
            cams, vis = visibility_label_maps(sees, in_view, geo.shape, valid_flat, rig.num_cameras)
            out["cams_seeing"], out["visibility"] = cams, vis
        return out

    def _rigsim_visibility(self, frame: int, gt_crop: np.ndarray, valid: np.ndarray) -> dict[str, np.ndarray]:
        geo, rig = self.geometry, self.ds.rig
        bits = geo.crop(self._extra("visibility", frame)).astype(np.int64)
        valid_flat = np.flatnonzero(valid.ravel())
        pts = gt_points_m(geo.directions, gt_crop, self.config.far_point_m).reshape(-1, 3)[valid_flat]
        in_view = cameras_in_view(rig, pts)
        b = bits.ravel()[valid_flat]
        # Bit k is camera k (0-based, folder cam{k+1}); the renderer checks FOV and occlusion, and the
        # sensor rectangle is added here so that both sources mean the same thing.
        sees = np.stack([(b >> k) & 1 for k in range(rig.num_cameras)]).astype(bool) & in_view
        cams, vis = visibility_label_maps(sees, in_view, geo.shape, valid_flat, rig.num_cameras)
        return {"cams_seeing": cams, "visibility": vis}

    def _semantic(self, frame: int) -> tuple[np.ndarray, tuple[str, ...]]:
        codes = self.geometry.crop(self._extra("semantic", frame)).astype(np.int64)
        # Only the classes present in this frame: pooling over frames goes by label name.
        present = np.flatnonzero(np.bincount(codes.ravel())).tolist()  # codes are uint16: bincount beats unique
        lut = np.full(present[-1] + 1, -1, np.int16)
        lut[present] = np.arange(len(present))
        names = self._class_names
        labels = tuple(names.get(c, "none" if c == 0 else f"class_{c}") for c in present)
        return lut[codes], labels

    def _latitude(self, shape: tuple[int, int]) -> tuple[np.ndarray, tuple[str, ...]]:
        edges = np.asarray(self.config.latitude_edges_deg, np.float64)
        elev = -np.degrees(self.geometry.latitudes_rad)  # row 0 looks up (-Y): elevation = -latitude
        band = np.clip(np.searchsorted(edges, elev, side="right") - 1, 0, len(edges) - 2)
        band[(elev < edges[0]) | (elev > edges[-1])] = -1
        labels = tuple(f"{a:+.0f}..{b:+.0f} deg" for a, b in zip(edges, edges[1:]))
        return np.repeat(band[:, None], shape[1], axis=1).astype(np.int16), labels

    def _distance(self, gt_crop: np.ndarray) -> tuple[np.ndarray, tuple[str, ...]]:
        edges = np.asarray(self.config.distance_edges_m, np.float64)
        range_m, ok = invdepth_to_range(np.asarray(gt_crop, np.float64))
        b = np.clip(np.searchsorted(edges, range_m, side="right") - 1, 0, len(edges) - 2)
        b = np.where(ok, b, -1)

        def fmt(v):
            return f"{v:g}"

        labels = tuple(
            f"{fmt(a)}-{fmt(b_)} m" if math.isfinite(b_) else f">={fmt(a)} m" for a, b_ in zip(edges, edges[1:])
        )
        return b.astype(np.int16), labels


# ==================================================================================================
# The registry of region sets
# ==================================================================================================
@dataclass
class RegionFrame:
    """What a region set's `compute` gets for one frame (besides the `RegionComputer`): the frame number,
    the GT inverse depth cropped to the evaluated rows (1/m), the GT validity (spec 6.3) and the derived maps
    of the sets whose source is 'derived' (by set name). `memo` holds values shared by sets of one frame."""

    frame: int
    gt_crop: np.ndarray
    valid: np.ndarray
    derived: dict[str, np.ndarray]
    memo: dict[str, Any] = field(default_factory=dict)


@dataclass(frozen=True)
class RegionSet:
    """One region set: `compute(computer, frame) -> (label map (h, w) int, label names)` labels every valid
    pixel (a partition of the valid pixels).

    needs: rigsim extras (keys of EXTRA_KINDS) without which the set is unavailable (source 'rigsim');
    uses: a rigsim extra read when the dataset has it (source 'rigsim'), else the set is computed from the
    GT depth and the rig (source 'derived', by `RegionComputer._derived`); raycast: that derived fallback
    casts shadow rays (left out of `--regions basic`); source: where the labels come from when neither
    applies ('geometry': the pixel's direction or GT range; 'rigsim' for sets with `needs`).
    """

    name: str
    description: str
    compute: Callable[[RegionComputer, RegionFrame], tuple[np.ndarray, tuple[str, ...]]]
    needs: tuple[str, ...] = ()
    uses: str | None = None
    raycast: bool = False
    source: str = "geometry"


def _visibility_maps(comp: RegionComputer, fr: RegionFrame, name: str) -> np.ndarray:
    if comp.source[name] == "derived":
        return fr.derived[name]
    if "rigsim_visibility" not in fr.memo:
        fr.memo["rigsim_visibility"] = comp._rigsim_visibility(fr.frame, fr.gt_crop, fr.valid)
    return fr.memo["rigsim_visibility"][name]


def _cams_seeing(comp: RegionComputer, fr: RegionFrame):
    return _visibility_maps(comp, fr, "cams_seeing"), tuple(str(k) for k in range(comp.ds.num_cameras + 1))


def _visibility(comp: RegionComputer, fr: RegionFrame):
    return _visibility_maps(comp, fr, "visibility"), VISIBILITY_LABELS


def _self_occlusion(comp: RegionComputer, fr: RegionFrame):
    back = comp.geometry.crop(comp._extra("backface", fr.frame)) != 0
    return np.where(back, 0, 1).astype(np.int16), ("back_face_seen", "front_faces_only")


def _thin(comp: RegionComputer, fr: RegionFrame):
    if comp.source["thin"] == "rigsim":
        lab = np.where(comp.geometry.crop(comp._extra("thin", fr.frame)) != 0, 0, 1).astype(np.int16)
    else:
        lab = fr.derived["thin"]
    return lab, ("thin", "not_thin")


def _transparent(comp: RegionComputer, fr: RegionFrame):
    codes = comp.geometry.crop(comp._extra("semantic", fr.frame)).astype(np.int64)
    see_through = [c for c, n in semantic_class_names().items() if n in TRANSPARENT_CLASSES]
    return np.where(np.isin(codes, see_through), 0, 1).astype(np.int16), ("transparent", "opaque")


TRANSPARENT_CLASSES = ("glass", "mirror")
"""Semantic classes of the `transparent` set: the GT is the pane or mirror surface (what a depth sensor
sees), the image shows what lies behind or what it reflects (docs/scenes.md, "Glass and mirrors")."""

REGION_SETS: dict[str, RegionSet] = {
    rs.name: rs
    for rs in (
        RegionSet(
            "cams_seeing",
            "number of cameras that see the GT point: inside max_fov, projecting onto the sensor, unoccluded",
            _cams_seeing,
            uses="visibility",
            raycast=True,
            source="derived",
        ),
        RegionSet(
            "visibility",
            "consistent: every camera with the point in view sees it; conflict: seen by some, occluded in "
            "others; occluded: in view of some camera but seen by none; no_view: in no camera's view",
            _visibility,
            uses="visibility",
            raycast=True,
            source="derived",
        ),
        RegionSet(
            "self_occlusion",
            "back_face_seen: some camera that sees the point sees the back of its surface (rigsim backface_erp)",
            _self_occlusion,
            needs=("backface",),
            source="rigsim",
        ),
        RegionSet(
            "thin",
            "thin structures: narrower than the thin width (rigsim: tagged thin or narrow instances; derived: "
            "depth segments removed by a morphological opening)",
            _thin,
            uses="thin",
            source="derived",
        ),
        RegionSet(
            "semantic",
            "semantic class of the GT surface (rigsim semantic_erp, scenes.SEMANTIC_CLASSES)",
            lambda comp, fr: comp._semantic(fr.frame),
            needs=("semantic",),
            source="rigsim",
        ),
        RegionSet(
            "transparent",
            "transparent: glass and mirror surfaces (the GT is the pane or the mirror, the image shows what is "
            "behind it or its reflection); opaque: everything else (rigsim semantic_erp)",
            _transparent,
            needs=("semantic",),
            source="rigsim",
        ),
        RegionSet(
            "depth_edge",
            "pixels within the band width of a depth discontinuity, on its near (foreground) or far side",
            lambda comp, fr: (fr.derived["depth_edge"], ("edge_near_side", "edge_far_side", "interior")),
            source="derived",
        ),
        RegionSet(
            "latitude",
            "elevation band of the pixel's direction (positive = up)",
            lambda comp, fr: comp._latitude(comp.geometry.shape),
        ),
        RegionSet(
            "distance",
            "GT range along the ray from the rig origin",
            lambda comp, fr: comp._distance(fr.gt_crop),
        ),
    )
}
"""Every region set, in report order: the one place a set is defined."""

REGION_SET_NAMES: tuple[str, ...] = tuple(REGION_SETS)
REGION_DESCRIPTIONS: dict[str, str] = {name: rs.description for name, rs in REGION_SETS.items()}
RAYCAST_SETS: frozenset[str] = frozenset(name for name, rs in REGION_SETS.items() if rs.raycast)
"""Sets that need shadow rays (Mitsuba) when the dataset has no rigsim visibility maps."""
