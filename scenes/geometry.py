"""Geometry helpers: transforms, primitives, UV mappings, area-light rectangles.

Primitives come from ``trimesh.creation``; what trimesh lacks (star-shaped extrusion
without shapely, UV unwrapping by projection, per-face texture atlases) is written here.

All primitives are returned **welded** (closed primitives are watertight, outward
normals) and centred on the origin unless stated.  :func:`textured` turns such a mesh
into the renderer form: vertices unwelded per face (so each face corner can carry its
own UV; a closed mesh stays closed once coincident vertices are welded), a ``(V, 2)
float32`` UV array and optional smooth normals.

UV conventions (see :mod:`scenes.model`): image space, ``v`` down, wrap = repeat.
``tile_m`` is the size in metres of one texture repeat.  Projections are chosen so that,
seen from outside with "up" = -Y, textures on vertical faces are upright and not
mirrored.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import trimesh
import trimesh.transformations as tf
from scipy.spatial.transform import Rotation
from trimesh.geometry import align_vectors

from .model import Material, SceneError, SceneObject

__all__ = [
    "translation",
    "scaling",
    "rotation_x",
    "rotation_y",
    "rotation_z",
    "euler_deg",
    "compose",
    "random_rotation",
    "rotation_from_z",
    "box",
    "boxes",
    "sphere",
    "cylinder",
    "capsule",
    "cone",
    "torus",
    "convex_hull",
    "extrude_star",
    "rectangle",
    "concat",
    "flip",
    "transformed",
    "unweld",
    "weld",
    "uv_box",
    "uv_planar",
    "uv_fit",
    "uv_cylindrical",
    "uv_spherical",
    "uv_atlas_box",
    "textured",
    "make_area_light",
    "UV_MAPPINGS",
]

UV_MAPPINGS = ("box", "planar", "fit", "cylindrical", "spherical", "atlas")
_AXES = {"x": 0, "y": 1, "z": 2}


# --------------------------------------------------------------------------- transforms
def translation(t: Sequence[float]) -> np.ndarray:
    """4x4 translation by ``t`` (metres)."""
    return tf.translation_matrix(np.asarray(t, dtype=np.float64))


def scaling(s: float | Sequence[float]) -> np.ndarray:
    """4x4 (possibly anisotropic) scaling."""
    s = np.broadcast_to(np.asarray(s, dtype=np.float64), (3,))
    return np.diag([s[0], s[1], s[2], 1.0])


def rotation_x(a: float) -> np.ndarray:
    """4x4 right-handed rotation about +X by ``a`` radians."""
    return tf.rotation_matrix(a, [1.0, 0.0, 0.0])


def rotation_y(a: float) -> np.ndarray:
    """4x4 rotation about +Y (down) by ``a`` radians: +Z turns towards +X for a > 0."""
    return tf.rotation_matrix(a, [0.0, 1.0, 0.0])


def rotation_z(a: float) -> np.ndarray:
    """4x4 rotation about +Z by ``a`` radians."""
    return tf.rotation_matrix(a, [0.0, 0.0, 1.0])


def _homogeneous(r: Rotation) -> np.ndarray:
    m = np.eye(4)
    m[:3, :3] = r.as_matrix()
    return m


def euler_deg(rx: float = 0.0, ry: float = 0.0, rz: float = 0.0) -> np.ndarray:
    """Rotation by extrinsic X, then Y, then Z angles in degrees (``Rz @ Ry @ Rx``)."""
    return _homogeneous(Rotation.from_euler("xyz", [rx, ry, rz], degrees=True))


def compose(*ms: np.ndarray) -> np.ndarray:
    """Matrix product ``ms[0] @ ms[1] @ ...`` (the last one is applied first)."""
    return tf.concatenate_matrices(np.eye(4), *ms)


def random_rotation(rng: np.random.Generator) -> np.ndarray:
    """A uniformly distributed random 4x4 rotation (from a normalised Gaussian quaternion
    ``(w, x, y, z)`` drawn from ``rng``)."""
    w, x, y, z = rng.normal(size=4)
    return _homogeneous(Rotation.from_quat([x, y, z, w]))


def rotation_from_z(direction: Sequence[float]) -> np.ndarray:
    """4x4 rotation taking +Z onto ``direction``."""
    d = np.asarray(direction, dtype=np.float64)
    return np.asarray(align_vectors([0.0, 0.0, 1.0], d / np.linalg.norm(d)), dtype=np.float64)


# --------------------------------------------------------------------------- primitives
def _axis_from_z(axis: str) -> np.ndarray:
    """Rotation taking trimesh's +Z primitive axis to ``axis``; 'y' maps +Z to -Y (up)."""
    if axis == "z":
        return np.eye(4)
    if axis == "y":
        return rotation_x(np.pi / 2)  # +Z -> -Y
    if axis == "x":
        return rotation_y(np.pi / 2)  # +Z -> +X
    raise SceneError(f"axis must be 'x', 'y' or 'z', got {axis!r}")


def transformed(mesh: trimesh.Trimesh, m: np.ndarray) -> trimesh.Trimesh:
    """A copy of ``mesh`` with vertices mapped by 4x4 ``m`` (faces flipped if det < 0)."""
    v = np.asarray(mesh.vertices) @ m[:3, :3].T + m[:3, 3]
    f = np.asarray(mesh.faces)
    if np.linalg.det(m[:3, :3]) < 0:
        f = f[:, ::-1]
    return trimesh.Trimesh(v, f, process=False)


def _clean(mesh: trimesh.Trimesh) -> trimesh.Trimesh:
    return trimesh.Trimesh(
        np.asarray(mesh.vertices, dtype=np.float64), np.asarray(mesh.faces, dtype=np.int64), process=False
    )


_UNIT_BOX = trimesh.creation.box(extents=(1.0, 1.0, 1.0))
_UNIT_BOX_V = np.asarray(_UNIT_BOX.vertices, dtype=np.float64).copy()
_UNIT_BOX_F = np.asarray(_UNIT_BOX.faces, dtype=np.int64).copy()


def box(extents: Sequence[float], center: Sequence[float] = (0.0, 0.0, 0.0)) -> trimesh.Trimesh:
    """Axis-aligned box with the given full ``extents`` (m), centred on ``center``.

    Same topology as ``trimesh.creation.box`` (whose unit box is scaled here: generators
    create thousands of boxes and trimesh's constructor is comparatively slow).
    """
    e = np.asarray(extents, dtype=np.float64)
    if e.shape != (3,) or np.any(e <= 0) or not np.all(np.isfinite(e)):
        raise SceneError(f"box: extents must be three positive lengths, got {extents!r}")
    v = _UNIT_BOX_V * e + np.asarray(center, dtype=np.float64)
    return trimesh.Trimesh(v, _UNIT_BOX_F.copy(), process=False)


def boxes(mins: np.ndarray, maxs: np.ndarray) -> trimesh.Trimesh:
    """Many axis-aligned boxes at once, as one mesh (each box a closed component, same topology
    as :func:`box`): ``mins``, ``maxs`` are ``(N, 3)`` corner arrays in metres."""
    lo, hi = np.asarray(mins, dtype=np.float64).reshape(-1, 3), np.asarray(maxs, dtype=np.float64).reshape(-1, 3)
    ext = hi - lo
    if len(lo) == 0 or lo.shape != hi.shape or np.any(ext <= 0) or not np.all(np.isfinite(ext)):
        raise SceneError("boxes: need one or more boxes with finite, positive extents")
    v = (_UNIT_BOX_V[None] * ext[:, None] + ((lo + hi) / 2)[:, None]).reshape(-1, 3)
    f = (_UNIT_BOX_F[None] + 8 * np.arange(len(lo))[:, None, None]).reshape(-1, 3)
    return trimesh.Trimesh(v, f, process=False)


def sphere(radius: float, subdivisions: int = 3) -> trimesh.Trimesh:
    """Icosphere of ``radius`` (m); 3 subdivisions = 1280 faces."""
    if radius <= 0:
        raise SceneError(f"sphere: radius must be > 0, got {radius}")
    return _clean(trimesh.creation.icosphere(subdivisions=int(subdivisions), radius=float(radius)))


def cylinder(radius: float, height: float, sections: int = 32, axis: str = "y") -> trimesh.Trimesh:
    """Closed cylinder centred on the origin with its axis along ``axis``."""
    if radius <= 0 or height <= 0:
        raise SceneError(f"cylinder: radius and height must be > 0, got {radius}, {height}")
    m = trimesh.creation.cylinder(radius=float(radius), height=float(height), sections=int(sections))
    return transformed(_clean(m), _axis_from_z(axis))


def capsule(radius: float, height: float, count: tuple[int, int] = (16, 16), axis: str = "y") -> trimesh.Trimesh:
    """Capsule of total length ``height + 2 radius``, centred, axis along ``axis``."""
    if radius <= 0 or height < 0:
        raise SceneError(f"capsule: radius must be > 0 and height >= 0, got {radius}, {height}")
    m = trimesh.creation.capsule(height=float(height), radius=float(radius), count=list(count))
    return transformed(_clean(m), _axis_from_z(axis))


def cone(radius: float, height: float, sections: int = 32, axis: str = "y", centered: bool = True) -> trimesh.Trimesh:
    """Closed cone; apex towards -Y ("up") for ``axis='y'``.

    ``centered`` puts the bounding-box centre at the origin, else the base centre.
    """
    if radius <= 0 or height <= 0:
        raise SceneError(f"cone: radius and height must be > 0, got {radius}, {height}")
    m = _clean(trimesh.creation.cone(radius=float(radius), height=float(height), sections=int(sections)))
    if centered:
        m = transformed(m, translation([0, 0, -height / 2]))
    return transformed(m, _axis_from_z(axis))


def torus(
    major_radius: float,
    minor_radius: float,
    major_sections: int = 32,
    minor_sections: int = 16,
    axis: str = "y",
) -> trimesh.Trimesh:
    """Torus centred on the origin whose symmetry axis is ``axis``."""
    if not 0 < minor_radius < major_radius:
        raise SceneError(f"torus: need 0 < minor_radius < major_radius, got {minor_radius}, {major_radius}")
    m = trimesh.creation.torus(
        major_radius=float(major_radius),
        minor_radius=float(minor_radius),
        major_sections=int(major_sections),
        minor_sections=int(minor_sections),
    )
    return transformed(_clean(m), _axis_from_z(axis))


def convex_hull(points: np.ndarray) -> trimesh.Trimesh:
    """Convex hull of ``(N, 3)`` points (scipy qhull via trimesh), outward normals."""
    m = trimesh.convex.convex_hull(np.asarray(points, dtype=np.float64))
    m = _clean(m)
    if m.volume < 0:
        m = flip(m)
    return m


def extrude_star(radii: Sequence[float], height: float, axis: str = "y") -> trimesh.Trimesh:
    """Prism over a star-shaped polygon, centred on the origin.

    ``radii[k]`` is the polygon's distance from the centre at angle ``2 pi k / n``.  The
    polygon is fan-triangulated from its centre (valid because it is star-shaped), so no
    polygon triangulator (shapely / earcut) is needed; trimesh extrudes it.
    """
    r = np.asarray(radii, dtype=np.float64)
    if r.ndim != 1 or len(r) < 3 or np.any(r <= 0) or height <= 0:
        raise SceneError("extrude_star: need >= 3 positive radii and height > 0")
    n = len(r)
    ang = 2 * np.pi * np.arange(n) / n
    verts = np.vstack([[0.0, 0.0], np.stack([r * np.cos(ang), r * np.sin(ang)], axis=1)])
    faces = np.array([[0, 1 + k, 1 + (k + 1) % n] for k in range(n)])
    m = _clean(trimesh.creation.extrude_triangulation(verts, faces, height=float(height)))
    if m.volume < 0:
        m = flip(m)
    m = transformed(m, translation([0, 0, -height / 2]))
    return transformed(m, _axis_from_z(axis))


def rectangle(width: float, height: float) -> trimesh.Trimesh:
    """Open rectangle ``[-w/2, w/2] x [-h/2, h/2]`` in the z = 0 plane, normal +Z."""
    w, h = width / 2, height / 2
    v = np.array([[-w, -h, 0], [w, -h, 0], [w, h, 0], [-w, h, 0]], dtype=np.float64)
    return trimesh.Trimesh(v, np.array([[0, 1, 2], [0, 2, 3]]), process=False)


def concat(meshes: Sequence[trimesh.Trimesh]) -> trimesh.Trimesh:
    """Concatenate meshes without merging any vertices."""
    vs, fs, off = [], [], 0
    for m in meshes:
        vs.append(np.asarray(m.vertices, dtype=np.float64))
        fs.append(np.asarray(m.faces, dtype=np.int64) + off)
        off += len(m.vertices)
    return trimesh.Trimesh(np.vstack(vs), np.vstack(fs), process=False)


def flip(mesh: trimesh.Trimesh) -> trimesh.Trimesh:
    """Copy with reversed winding (normals point the other way), e.g. for enclosures."""
    return trimesh.Trimesh(np.asarray(mesh.vertices), np.asarray(mesh.faces)[:, ::-1].copy(), process=False)


def unweld(mesh: trimesh.Trimesh) -> trimesh.Trimesh:
    """Copy where every face owns its three vertices (``3F`` vertices, same order of faces)."""
    v = np.asarray(mesh.vertices, dtype=np.float64)[np.asarray(mesh.faces)].reshape(-1, 3)
    return trimesh.Trimesh(v, np.arange(len(v), dtype=np.int64).reshape(-1, 3), process=False)


def weld(mesh: trimesh.Trimesh) -> trimesh.Trimesh:
    """Copy with coincident vertices merged (positions only), for topology checks."""
    m = trimesh.Trimesh(np.asarray(mesh.vertices, dtype=np.float64), np.asarray(mesh.faces), process=False)
    m.merge_vertices(merge_tex=True, merge_norm=True)
    return m


# --------------------------------------------------------------------------- UV mappings
def _corners(mesh: trimesh.Trimesh) -> tuple[np.ndarray, np.ndarray]:
    tri = np.asarray(mesh.vertices, dtype=np.float64)[np.asarray(mesh.faces)]  # (F, 3, 3)
    n = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    ln = np.linalg.norm(n, axis=1, keepdims=True)
    n = np.where(ln > 0, n / np.maximum(ln, 1e-300), 0.0)
    return tri, n


def _sgn(x: np.ndarray) -> np.ndarray:
    return np.where(x < 0, -1.0, 1.0)


def _box_local(tri: np.ndarray, n: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per-corner (u, v) in metres for box projection, and the dominant axis per face."""
    a = np.argmax(np.abs(n), axis=1)
    s = _sgn(n[np.arange(len(n)), a])[:, None]
    x, y, z = tri[..., 0], tri[..., 1], tri[..., 2]
    u = np.where((a == 0)[:, None], s * z, np.where((a == 2)[:, None], -s * x, x))
    # v follows +Y (down) on vertical faces: upright; on an up-facing face v = -z, so the
    # far (+Z) edge is the image top for a viewer looking forward
    v = np.where((a == 1)[:, None], s * z, y)
    return u, v, a


def uv_box(mesh: trimesh.Trimesh, tile_m: float = 1.0) -> np.ndarray:
    """Box (tri-planar) projection UVs per face corner: ``(3F, 2) float32``."""
    tri, n = _corners(mesh)
    u, v, _ = _box_local(tri, n)
    return (np.stack([u, v], axis=-1).reshape(-1, 2) / tile_m).astype(np.float32)


def uv_planar(mesh: trimesh.Trimesh, axis: str = "z", tile_m: float = 1.0) -> np.ndarray:
    """Planar projection along ``axis`` per face corner: ``(3F, 2) float32``."""
    tri, _ = _corners(mesh)
    ax = _AXES[axis]
    i, j = {0: (2, 1), 1: (0, 2), 2: (0, 1)}[ax]
    uv = np.stack([tri[..., i], tri[..., j]], axis=-1).reshape(-1, 2) / tile_m
    if ax == 2:
        uv[:, 0] = -uv[:, 0]  # seen from +Z (looking towards -Z) +X is on the left
    if ax == 1:
        uv[:, 1] = -uv[:, 1]  # seen from above (-Y) looking forward, +Z is the image top
    return uv.astype(np.float32)


def uv_fit(mesh: trimesh.Trimesh, axis: str = "y") -> np.ndarray:
    """Planar projection along ``axis`` stretched so the mesh spans exactly [0, 1]^2
    (one copy of the texture, e.g. a poster or a label): ``(3F, 2) float32``.

    For the ``plane`` primitive (normal -Y, axis "y") the image is upright and unmirrored
    when the plane is turned to stand facing the rig with ``rotation_x(+90 deg)``."""
    uv = uv_planar(mesh, axis, 1.0).astype(np.float64)
    lo, hi = uv.min(axis=0), uv.max(axis=0)
    return ((uv - lo) / np.maximum(hi - lo, 1e-12)).astype(np.float32)


def _fix_seam(u: np.ndarray, period: float) -> np.ndarray:
    """Unwrap periodic per-corner coordinates so no face spans the seam."""
    span = u.max(axis=1) - u.min(axis=1)
    bad = span > period / 2
    u = u.copy()
    u[bad] = np.where(u[bad] < period / 2, u[bad] + period, u[bad])
    return u


def uv_cylindrical(mesh: trimesh.Trimesh, axis: str = "y", tile_m: float = 1.0) -> np.ndarray:
    """Cylindrical UVs around ``axis`` through the origin; caps get a planar projection.

    The number of repeats around the circumference is rounded to an integer so the seam
    is invisible with tileable textures.
    """
    tri, n = _corners(mesh)
    ax = _AXES[axis]
    i, j = {0: (1, 2), 1: (2, 0), 2: (0, 1)}[ax]
    ang = np.arctan2(tri[..., j], tri[..., i])
    rad = np.hypot(tri[..., i], tri[..., j])
    k = max(1, int(round(2 * np.pi * float(rad.mean()) / tile_m)))
    u = _fix_seam((ang / (2 * np.pi) + 0.5) * k, k)
    v = tri[..., ax] / tile_m
    cap = np.abs(n[:, ax]) > 0.7
    cu, cv = tri[..., i] / tile_m, tri[..., j] / tile_m
    u = np.where(cap[:, None], cu, u)
    v = np.where(cap[:, None], cv, v)
    return np.stack([u, v], axis=-1).reshape(-1, 2).astype(np.float32)


def uv_spherical(mesh: trimesh.Trimesh, tile_m: float = 1.0) -> np.ndarray:
    """Longitude / latitude UVs about the origin (integer repeats, seam unwrapped)."""
    tri, _ = _corners(mesh)
    x, y, z = tri[..., 0], tri[..., 1], tri[..., 2]
    r = np.linalg.norm(tri, axis=-1)
    lam = np.arctan2(x, z)
    phi = np.arcsin(np.clip(y / np.maximum(r, 1e-12), -1, 1))
    k = max(1, int(round(2 * np.pi * float(r.mean()) / tile_m)))
    u = _fix_seam((lam / (2 * np.pi) + 0.5) * k, k)
    # at the poles longitude is undefined: use the mean of the face's other corners
    pole = np.hypot(x, z) < 1e-9 * np.maximum(r, 1e-12)
    if np.any(pole):
        rows = np.where(pole.any(axis=1))[0]
        for f in rows:
            ok = ~pole[f]
            u[f, ~ok] = u[f, ok].mean() if ok.any() else 0.0
    v = (phi / np.pi + 0.5) * max(1, round(k / 2))
    return np.stack([u, v], axis=-1).reshape(-1, 2).astype(np.float32)


def uv_atlas_box(mesh: trimesh.Trimesh, grid: tuple[int, int] = (2, 3), margin: float = 0.02) -> np.ndarray:
    """Per-direction atlas UVs: faces facing +X, -X, +Y, -Y, +Z, -Z map into atlas
    tiles 0..5 (row-major in a ``grid = (rows, cols)`` atlas), each filling its tile.

    Use with :func:`scenes.textures.atlas` so that each side of a box has its own
    texture (self-occlusion stress tests).  ``margin`` (fraction of a tile) avoids
    bleeding between tiles under bilinear filtering.
    """
    rows, cols = grid
    if rows * cols < 6:
        raise SceneError("uv_atlas_box: the atlas grid needs at least 6 tiles")
    tri, n = _corners(mesh)
    u, v, a = _box_local(tri, n)
    s = _sgn(n[np.arange(len(n)), a])
    tile = 2 * a + (s < 0)  # +X:0 -X:1 +Y:2 -Y:3 +Z:4 -Z:5
    uu, vv = np.empty_like(u), np.empty_like(v)
    for t in range(6):
        sel = tile == t
        if not sel.any():
            continue
        for src, dst in ((u, uu), (v, vv)):
            lo, hi = src[sel].min(), src[sel].max()
            dst[sel] = (src[sel] - lo) / max(hi - lo, 1e-12)
    r, c = np.divmod(tile, cols)
    uu = (c[:, None] + margin + (1 - 2 * margin) * uu) / cols
    vv = (r[:, None] + margin + (1 - 2 * margin) * vv) / rows
    return np.stack([uu, vv], axis=-1).reshape(-1, 2).astype(np.float32)


def textured(
    mesh: trimesh.Trimesh, mapping: str = "box", tile_m: float = 1.0, axis: str = "y", smooth: bool = False
) -> tuple[trimesh.Trimesh, np.ndarray, np.ndarray | None]:
    """Unweld ``mesh`` and compute UVs (and optional smooth normals).

    Args:
        mesh: welded object-space mesh.
        mapping: one of :data:`UV_MAPPINGS` ("atlas" = :func:`uv_atlas_box` with a 2x3 grid).
        tile_m: metres per texture repeat.
        axis: axis for planar / cylindrical mapping.
        smooth: also return per-corner smooth normals from the welded mesh.

    Returns:
        ``(unwelded_mesh, uv (3F, 2) float32, normals (3F, 3) float32 or None)``.
    """
    if tile_m <= 0:
        raise SceneError(f"uv mapping: tile_m must be > 0, got {tile_m}")
    if mapping == "box":
        uv = uv_box(mesh, tile_m)
    elif mapping == "planar":
        uv = uv_planar(mesh, axis, tile_m)
    elif mapping == "fit":
        uv = uv_fit(mesh, axis)
    elif mapping == "cylindrical":
        uv = uv_cylindrical(mesh, axis, tile_m)
    elif mapping == "spherical":
        uv = uv_spherical(mesh, tile_m)
    elif mapping == "atlas":
        uv = uv_atlas_box(mesh)
    else:
        raise SceneError(f"uv mapping must be one of {UV_MAPPINGS}, got {mapping!r}")
    normals = None
    if smooth:
        normals = np.asarray(mesh.vertex_normals, dtype=np.float32)[np.asarray(mesh.faces)].reshape(-1, 3)
    return unweld(mesh), uv, normals


def make_area_light(
    name: str,
    width: float,
    height: float,
    to_world: np.ndarray,
    radiance: Sequence[float],
    instance_id: int,
    two_sided: bool = False,
) -> SceneObject:
    """A rectangular area light as a scene object (semantic class ``light``).

    The rectangle is ``width x height`` metres, centred at ``to_world``'s origin, emitting
    along ``to_world``'s +Z axis (use :func:`rotation_from_z`); ``radiance`` is linear RGB
    W m^-2 sr^-1.  Its mesh is Mitsuba's canonical rectangle, so ``analytic`` is exact.
    """
    if width <= 0 or height <= 0:
        raise SceneError(f"area light {name!r}: width and height must be > 0")
    mat = Material(name=f"{name}_emitter", kind="emissive", emission=tuple(radiance), two_sided=two_sided)
    return SceneObject(
        name=name,
        mesh=rectangle(2.0, 2.0),
        material=mat,
        instance_id=instance_id,
        semantic_class="light",
        to_world=np.asarray(to_world, dtype=np.float64) @ scaling([width / 2, height / 2, 1.0]),
        tags=frozenset({"emissive"}),
        watertight=False,
        analytic={"type": "rectangle", "matrix": np.eye(4).tolist(), "flip_normals": False},
    )
