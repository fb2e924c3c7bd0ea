"""Scene validation: geometry sanity, topology promises, camera clearance and bounds.

:func:`validate_scene` raises :class:`scenes.SceneError` listing every problem (each
naming the object); :func:`find_problems` returns the list instead.

Checks
------
* names unique and non-empty; ``instance_id`` in 1..65535 and unique; semantic class in
  :data:`scenes.SEMANTIC_CLASSES`; tags are strings;
* mesh: at least one face, finite vertices, face indices in range, no zero-area faces;
  ``to_world`` finite affine with positive determinant (a mirroring transform would flip
  the winding);
* UVs present (``(V, 2)``, finite) on textured objects, normals ``(V, 3)`` if present;
* topology (after welding coincident vertices): consistent winding for every object;
  for objects promising ``watertight``: closed, with outward normals (positive volume),
  or inward ones (negative volume) for objects tagged ``enclosure``;
* clearance: no geometry within ``clearance_m`` of any camera centre (given in the rig
  frame, mapped through ``rig_to_world``), and no camera centre inside a closed object
  (enclosures excepted);
* the rig origin, where the ERP ground truth is taken: no geometry within ``clearance_m`` of it and
  not inside a closed object (an object inside the baseline that encloses the origin makes the
  whole ERP ground truth its inside, nearer than any min depth), unless the object is tagged
  ``around_origin`` (an explicit, documented choice such as the stress generator's cube inside the
  baseline: such a scene is not scoreable on the ERP ground truth);
* every object's world AABB inside ``Scene.bounds``; rig_to_world rigid; film gain > 0.
"""

from __future__ import annotations

import numpy as np
import trimesh

from .geometry import weld
from .model import (
    SEMANTIC_CLASSES,
    EnvironmentLight,
    PointLight,
    Scene,
    SceneError,
    SceneObject,
    SunLight,
    SunSkyLight,
)

__all__ = [
    "default_rig_centres",
    "find_problems",
    "validate_scene",
    "min_distance_to_points",
    "winding_number",
]


def default_rig_centres(radius_m: float = 0.6) -> np.ndarray:
    """Camera centres ``(4, 3)`` of the default rig, in the rig frame (metres).

    Four fisheyes on a horizontal square: front (0, 0, r), right (r, 0, 0), back
    (0, 0, -r), left (-r, 0, 0).
    """
    r = float(radius_m)
    return np.array([[0.0, 0.0, r], [r, 0.0, 0.0], [0.0, 0.0, -r], [-r, 0.0, 0.0]])


def min_distance_to_points(
    vertices: np.ndarray, faces: np.ndarray, points: np.ndarray, cutoff: float = np.inf
) -> np.ndarray:
    """Distance from each of ``(N, 3)`` points to the triangle mesh surface.

    Triangles that provably lie farther than ``cutoff`` (centroid distance minus their
    bounding radius) are skipped, so the result is exact below ``cutoff`` and only a
    lower bound >= cutoff above it.
    """
    tri = np.asarray(vertices, dtype=np.float64)[np.asarray(faces)]
    cen = tri.mean(axis=1)
    rad = np.linalg.norm(tri - cen[:, None, :], axis=2).max(axis=1)
    out = np.empty(len(points))
    for k, p in enumerate(np.asarray(points, dtype=np.float64).reshape(-1, 3)):
        lower = np.linalg.norm(cen - p, axis=1) - rad
        if np.isfinite(cutoff):
            cand = np.nonzero(lower < cutoff)[0]
            if len(cand) == 0:
                out[k] = max(float(lower.min()), cutoff)
                continue
        else:
            cand = np.arange(len(tri))
        cp = trimesh.triangles.closest_point(tri[cand], np.broadcast_to(p, (len(cand), 3)))
        out[k] = float(np.linalg.norm(cp - p, axis=1).min())
    return out


def winding_number(vertices: np.ndarray, faces: np.ndarray, point: np.ndarray) -> float:
    """Generalised winding number of a closed mesh about ``point`` (+1 inside an
    outward mesh, -1 inside an inward one, 0 outside), by summed solid angles."""
    tri = np.asarray(vertices, dtype=np.float64)[np.asarray(faces)] - np.asarray(point, dtype=np.float64)
    a, b, c = tri[:, 0], tri[:, 1], tri[:, 2]
    la, lb, lc = (np.linalg.norm(x, axis=1) for x in (a, b, c))
    num = np.einsum("ij,ij->i", a, np.cross(b, c))
    den = (
        la * lb * lc
        + np.einsum("ij,ij->i", a, b) * lc
        + np.einsum("ij,ij->i", b, c) * la
        + np.einsum("ij,ij->i", c, a) * lb
    )
    return float(np.sum(2.0 * np.arctan2(num, den)) / (4 * np.pi))


BOUNDS_TOL_M = 1e-6
"""How far geometry may reach past the scene bounds (float rounding) and still count as inside."""


def leaves_bounds(world_vertices: np.ndarray, bounds: np.ndarray) -> bool:
    """Whether any of the (V, 3) world vertices lies outside the (2, 3) scene bounds (by more than
    BOUNDS_TOL_M): the test `find_problems` applies to every object."""
    lo, hi = world_vertices.min(axis=0), world_vertices.max(axis=0)
    return bool(np.any(lo < bounds[0] - BOUNDS_TOL_M) or np.any(hi > bounds[1] + BOUNDS_TOL_M))


def _fmt(p: np.ndarray) -> str:
    return "(" + ", ".join(f"{x:.3g}" for x in p) + ")"


def _object_problems(o: SceneObject, check_topology: bool) -> list[str]:
    who = f"object {o.name!r} (instance {o.instance_id})"
    probs: list[str] = []
    v = np.asarray(o.mesh.vertices)
    f = np.asarray(o.mesh.faces)
    if v.ndim != 2 or v.shape[1] != 3 or len(v) == 0:
        return [f"{who}: mesh has no (V, 3) vertices"]
    if f.ndim != 2 or f.shape[1] != 3 or len(f) == 0:
        return [f"{who}: mesh has no (F, 3) triangle faces"]
    if not np.all(np.isfinite(v)):
        return [f"{who}: mesh has {int((~np.isfinite(v)).any(axis=1).sum())} non-finite vertices"]
    if f.min() < 0 or f.max() >= len(v):
        return [f"{who}: face indices out of range [0, {len(v)})"]
    tri = v[f]
    area2 = np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1)
    scale = max(float(np.ptp(v, axis=0).max()), 1e-9)
    n_deg = int((area2 <= 1e-12 * scale * scale).sum())
    if n_deg:
        probs.append(f"{who}: {n_deg} degenerate (zero-area) faces")
    m = o.to_world
    if not np.all(np.isfinite(m)) or not np.allclose(m[3], [0, 0, 0, 1]):
        probs.append(f"{who}: to_world must be a finite affine 4x4 matrix with last row (0, 0, 0, 1)")
    elif np.linalg.det(m[:3, :3]) <= 0:
        probs.append(f"{who}: to_world has determinant <= 0 (mirroring or singular); expected det > 0")
    if o.material.is_textured and o.uv is None:
        probs.append(f"{who}: material {o.material.name!r} is textured but the object has no UVs")
    if o.uv is not None and (o.uv.shape != (len(v), 2) or not np.all(np.isfinite(o.uv))):
        probs.append(f"{who}: uv must be a finite ({len(v)}, 2) array, got shape {o.uv.shape}")
    if o.normals is not None and (o.normals.shape != (len(v), 3) or not np.all(np.isfinite(o.normals))):
        probs.append(f"{who}: normals must be a finite ({len(v)}, 3) array, got shape {o.normals.shape}")
    if o.semantic_class not in SEMANTIC_CLASSES or o.semantic_class == "none":
        probs.append(
            f"{who}: unknown semantic class {o.semantic_class!r}; expected one of {sorted(SEMANTIC_CLASSES)[1:]}"
        )
    if not all(isinstance(t, str) and t for t in o.tags):
        probs.append(f"{who}: tags must be non-empty strings")
    if check_topology and not probs:
        w = weld(o.mesh)
        if not w.is_winding_consistent:
            probs.append(f"{who}: inconsistent face winding (neighbouring faces disagree on orientation)")
        elif o.watertight:
            if not w.is_watertight:
                probs.append(f"{who}: promised watertight but the welded mesh has open or non-manifold edges")
            else:
                vol = float(w.volume) * float(np.linalg.det(m[:3, :3]))
                inward = "enclosure" in o.tags
                if inward and vol >= 0:
                    probs.append(f"{who}: tagged 'enclosure' but its normals point outwards (expected inwards)")
                elif not inward and vol <= 0:
                    probs.append(f"{who}: normals point inwards (negative volume); expected outwards")
    return probs


def find_problems(
    scene: Scene,
    camera_centres: np.ndarray | None = None,
    clearance_m: float = 0.3,
    check_topology: bool = True,
) -> list[str]:
    """All validation problems of ``scene`` (empty list = valid).

    Args:
        scene: the scene.
        camera_centres: ``(N, 3)`` camera centres in the **rig** frame (metres); default
            :func:`default_rig_centres` of ``scene.metadata["rig_radius_m"]`` (0.6).
        clearance_m: minimum distance from any camera centre to any geometry (metres).
        check_topology: run the (slower) winding / watertightness checks.
    """
    probs: list[str] = []
    if camera_centres is None:
        camera_centres = default_rig_centres(float(scene.metadata.get("rig_radius_m", 0.6)))
    centres_rig = np.asarray(camera_centres, dtype=np.float64).reshape(-1, 3)
    rt = scene.rig_to_world
    if rt.shape != (4, 4) or not np.all(np.isfinite(rt)):
        probs.append("scene rig_to_world must be a finite 4x4 matrix")
        rt = np.eye(4)
    else:
        r = rt[:3, :3]
        if (
            not np.allclose(r.T @ r, np.eye(3), atol=1e-6)
            or np.linalg.det(r) < 0
            or not np.allclose(rt[3], [0, 0, 0, 1])
        ):
            probs.append("scene rig_to_world must be rigid (rotation + translation, no scale or mirroring)")
    centres = centres_rig @ rt[:3, :3].T + rt[:3, 3]
    origin = rt[:3, 3].reshape(1, 3)  # the rig origin in the world
    b = scene.bounds
    if b.shape != (2, 3) or not np.all(np.isfinite(b)) or np.any(b[0] >= b[1]):
        probs.append(f"scene bounds must be a finite (2, 3) array with min < max, got {b.tolist()}")
        b = np.array([[-np.inf] * 3, [np.inf] * 3])
    if not (np.isfinite(scene.film_gain) and scene.film_gain > 0):
        probs.append(f"scene film_gain must be > 0, got {scene.film_gain}")
    for i, li in enumerate(scene.lights):
        if not isinstance(li, (SunLight, EnvironmentLight, PointLight, SunSkyLight)):
            probs.append(f"light {i}: unknown light type {type(li).__name__}")
    seen_names: set[str] = set()
    seen_ids: dict[int, str] = {}
    for o in scene.objects:
        if not o.name:
            probs.append(f"object with instance {o.instance_id}: empty name")
        elif o.name in seen_names:
            probs.append(f"object {o.name!r}: duplicate name")
        seen_names.add(o.name)
        if not 1 <= o.instance_id <= 65535:
            probs.append(f"object {o.name!r}: instance_id {o.instance_id} outside 1..65535 (0 is reserved for sky)")
        elif o.instance_id in seen_ids:
            probs.append(f"object {o.name!r}: instance_id {o.instance_id} already used by {seen_ids[o.instance_id]!r}")
        seen_ids.setdefault(o.instance_id, o.name)
        op = _object_problems(o, check_topology)
        probs += op
        if op:
            continue
        who = f"object {o.name!r} (instance {o.instance_id})"
        wv = o.world_vertices()
        lo, hi = wv.min(axis=0), wv.max(axis=0)
        if leaves_bounds(wv, b):
            probs.append(
                f"{who}: world bounds {_fmt(lo)}..{_fmt(hi)} leave the scene bounds {_fmt(b[0])}..{_fmt(b[1])}"
            )
        around_origin = "around_origin" in o.tags
        points = centres if around_origin else np.vstack([centres, origin])
        d = min_distance_to_points(wv, o.mesh.faces, points, cutoff=clearance_m)
        for k in np.nonzero(d < clearance_m)[0]:
            what = f"camera {k} centre" if k < len(centres) else "the rig origin (where the ERP ground truth is taken)"
            probs.append(
                f"{who}: geometry within {d[k]:.3f} m of {what} {_fmt(points[k])}; clearance is {clearance_m:.3f} m"
            )
        if o.watertight and "enclosure" not in o.tags:
            inside_box = np.all((points >= lo) & (points <= hi), axis=1)
            for k in np.nonzero(inside_box)[0]:
                if winding_number(wv, o.mesh.faces, points[k]) > 0.5:
                    if k < len(centres):
                        probs.append(f"{who}: camera {k} centre {_fmt(points[k])} is inside this closed object")
                    else:
                        probs.append(
                            f"{who}: the rig origin {_fmt(points[k])}, where the ERP ground truth is taken, is "
                            "inside this closed object (tag it 'around_origin' if that is intended: the scene is "
                            "then not scoreable)"
                        )
    return probs


def validate_scene(
    scene: Scene,
    camera_centres: np.ndarray | None = None,
    clearance_m: float = 0.3,
    check_topology: bool = True,
) -> Scene:
    """Raise :class:`SceneError` listing every problem on one line (the first 20, separated by
    "; "); return the scene if valid.

    Arguments as for :func:`find_problems`.
    """
    probs = find_problems(scene, camera_centres, clearance_m, check_topology)
    if probs:
        shown = probs[:20]
        more = f"; ... and {len(probs) - 20} more" if len(probs) > 20 else ""
        raise SceneError(f"scene {scene.name!r} is invalid ({len(probs)} problems): " + "; ".join(shown) + more)
    return scene
