"""Shadow rays against the GT depth surface: which camera centres see which GT points (derived regions).

The surface is a triangle mesh built from the ERP inverse depth, one vertex per GT pixel at
`direction * range` from the rig origin (spec 5.2), two triangles per grid quad (columns wrap around),
**split at depth discontinuities**: a triangle whose grid edges cross a discontinuity is dropped, so
foreground objects are open shells, not walls joined to the background. A point X is unoccluded from a
camera centre C when the segment C -> X, shortened by the range tolerance, hits no triangle.

The shadow rays are cast by the renderer package, `rigsim.render.raycast.MeshOcclusion` (Mitsuba 3's
`scene.ray_test`, Embree-class BVH, in the variant `rigsim.render.variant` chooses: CUDA, else LLVM, else
scalar). It is imported only inside `unoccluded`, i.e. only when derived visibility is asked for:
`benchmark` itself never imports Mitsuba or Dr.Jit (tests/test_imports.py).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class SurfaceMesh:
    """vertices: (V, 3) float32 rig-frame metres; faces: (F, 3) uint32 vertex indices."""

    vertices: np.ndarray
    faces: np.ndarray


def erp_surface_mesh(points_m: np.ndarray, surface: np.ndarray, cut_h: np.ndarray, cut_v: np.ndarray) -> SurfaceMesh:
    """Mesh of an ERP depth map, split at discontinuities.

    points_m: (H, W, 3) 3-D point of every pixel (rig frame, m); surface: (H, W) bool, pixel has a finite
    surface point; cut_h: (H, W) bool, discontinuity between (i, j) and (i, (j+1) % W); cut_v: (H-1, W) bool,
    between (i, j) and (i+1, j). Quad (i, j) gives triangles a = [(i,j), (i,j+1), (i+1,j)] (kept when its
    edges cut_h[i, j] and cut_v[i, j] are not cut) and b = [(i,j+1), (i+1,j+1), (i+1,j)] (cut_v[i, j+1] and
    cut_h[i+1, j]); both need their three vertices on the surface.
    """
    h, w = surface.shape
    idx = np.arange(h * w, dtype=np.int64).reshape(h, w)
    right = np.roll(idx, -1, axis=1)
    s, s_r = surface, np.roll(surface, -1, axis=1)
    # (H-1, W) quads: top-left, top-right, bottom-left, bottom-right
    tl, tr, bl, br = idx[:-1], right[:-1], idx[1:], right[1:]
    s_tl, s_tr, s_bl, s_br = s[:-1], s_r[:-1], s[1:], s_r[1:]
    cut_v_r = np.roll(cut_v, -1, axis=1)
    keep_a = s_tl & s_tr & s_bl & ~cut_h[:-1] & ~cut_v
    keep_b = s_tr & s_br & s_bl & ~cut_v_r & ~cut_h[1:]
    faces = np.concatenate(
        [
            np.stack([tl[keep_a], tr[keep_a], bl[keep_a]], -1),
            np.stack([tr[keep_b], br[keep_b], bl[keep_b]], -1),
        ]
    ).astype(np.uint32)
    verts = np.where(surface[..., None], points_m, 0.0).reshape(-1, 3).astype(np.float32)
    return SurfaceMesh(verts, faces)


def unoccluded(
    mesh: SurfaceMesh, origins_m: np.ndarray, targets_m: np.ndarray, rel_tol: float = 0.01, abs_tol_m: float = 0.01
) -> np.ndarray:
    """(K, M) bool: True where the segment from origins_m[k] (K, 3) to targets_m[m] (M, 3) is free.

    The segment stops `max(rel_tol * length, abs_tol_m)` before the target, so the surface the target lies
    on does not occlude it (the renderer's 'shadow ray with a range tolerance').
    """
    origins_m = np.asarray(origins_m, np.float64).reshape(-1, 3)
    targets_m = np.asarray(targets_m, np.float64).reshape(-1, 3)
    out = np.ones((len(origins_m), len(targets_m)), dtype=bool)
    if len(mesh.faces) == 0 or len(targets_m) == 0:
        return out
    from rigsim.render.raycast import MeshOcclusion

    occluder = MeshOcclusion(mesh.vertices, mesh.faces)
    for k, origin in enumerate(origins_m):
        d = targets_m - origin
        length = np.linalg.norm(d, axis=1)
        d = d / np.maximum(length, 1e-12)[:, None]
        maxt = np.maximum(length - np.maximum(rel_tol * length, abs_tol_m), 0.0)
        out[k] = ~occluder.occluded(origin, d, maxt)
    return out
