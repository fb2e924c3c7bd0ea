"""Object shapes: the primitives and mesh files (trimesh), converted to the project frame and metres; mesh
files may not reference files outside the scene's folder."""

from __future__ import annotations

import json
import urllib.parse
from pathlib import Path

import numpy as np
import trimesh

from omnicore.files import resolves_inside

from .. import geometry as g
from .context import SceneContext
from .schema import (
    UNITS,
    UP_AXES,
    up_axis_matrix,
)


def primitive_mesh(shape: str, d: dict, ctx: SceneContext, where: str):
    """Object-space mesh (project axes: up = -Y) and default (uv mapping, smooth, watertight)."""
    if shape == "box":
        return g.box(ctx.vec(d.get("size", [1, 1, 1]), 3, f"{where}.size", positive=True)), "box", False, True
    if shape == "sphere":
        r = ctx.num(d.get("radius", 0.5), f"{where}.radius", positive=True)
        n = int(ctx.num(d.get("subdivisions", 3), f"{where}.subdivisions", lo=0, hi=6, integer=True))
        return g.sphere(r, n), "spherical", True, True
    if shape in ("cylinder", "cone"):
        r = ctx.num(d.get("radius", 0.5), f"{where}.radius", positive=True)
        h = ctx.num(d.get("height", 1.0), f"{where}.height", positive=True)
        n = int(ctx.num(d.get("sections", 32), f"{where}.sections", lo=3, hi=1024, integer=True))
        m = g.cylinder(r, h, n) if shape == "cylinder" else g.cone(r, h, n, centered=False)
        return m, "cylindrical", False, True
    if shape == "capsule":
        r = ctx.num(d.get("radius", 0.25), f"{where}.radius", positive=True)
        h = ctx.num(d.get("height", 1.0), f"{where}.height", lo=0.0)
        return g.capsule(r, h), "cylindrical", True, True
    if shape == "torus":
        R = ctx.num(d.get("major_radius", 0.5), f"{where}.major_radius", positive=True)
        r = ctx.num(d.get("minor_radius", 0.15), f"{where}.minor_radius", positive=True)
        if r >= R:
            raise ctx.err(where, "minor_radius must be smaller than major_radius")
        return g.torus(R, r), "box", True, True
    if shape == "plane":
        w, dd = ctx.vec(d.get("size", [1, 1]), 2, f"{where}.size", positive=True)
        # rectangle in XZ facing up (-Y): rotate the +Z-facing XY rectangle by +90 deg about X
        m = g.transformed(g.rectangle(w, dd), g.rotation_x(np.pi / 2))
        return m, "planar_y", False, False
    raise ctx.err(f"{where}.shape", f"unknown shape {shape!r}")


def load_mesh(d: dict, ctx: SceneContext, where: str):
    """(mesh in project axes & metres, uv (file convention converted) or None, file material or None)."""
    p = ctx.path(d.get("file"), f"{where}.file") if "file" in d else None
    if p is None:
        raise ctx.err(where, "shape 'mesh' needs 'file: PATH'")
    units = ctx.string(d.get("units", "m"), f"{where}.units", tuple(UNITS))
    up = ctx.string(d.get("up_axis", "-y"), f"{where}.up_axis", tuple(UP_AXES))
    origin = ctx.string(d.get("origin", "file"), f"{where}.origin", ("file", "center", "bottom"))
    key = (str(p), units, up, origin)
    if key in ctx.mesh_cache:
        return ctx.mesh_cache[key]
    _check_sidecars(p, ctx, f"{where}.file")
    try:
        # trimesh's own resolver refuses references outside the file's folder: honour
        # allow_outside for them too (inside is already enforced by _check_sidecars)
        resolver = trimesh.resolvers.FilePathResolver(str(p), allow_anywhere=ctx.allow_outside)
        loaded = trimesh.load(str(p), force="mesh", process=False, resolver=resolver)
    except Exception as e:  # trimesh raises many types for corrupt / unsupported files
        raise ctx.err(f"{where}.file", f"cannot load mesh {str(p)!r}: {type(e).__name__}: {e}") from None
    if not isinstance(loaded, trimesh.Trimesh) or len(loaded.faces) == 0:
        raise ctx.err(f"{where}.file", f"{str(p)!r} contains no triangles")
    uv = None
    file_mat = None
    vis = loaded.visual
    if isinstance(vis, trimesh.visual.TextureVisuals):
        if vis.uv is not None and len(vis.uv) == len(loaded.vertices):
            uv = np.asarray(vis.uv, dtype=np.float64).copy()
            uv[:, 1] = 1.0 - uv[:, 1]  # trimesh stores OpenGL-style v (up); ours is image-space (down)
        file_mat = vis.material
    v = np.asarray(loaded.vertices, dtype=np.float64) * UNITS[units] @ up_axis_matrix(up).T
    f = np.asarray(loaded.faces, dtype=np.int64)
    keep = np.linalg.norm(np.cross(v[f[:, 1]] - v[f[:, 0]], v[f[:, 2]] - v[f[:, 0]]), axis=1) > 0
    if not keep.any():
        raise ctx.err(f"{where}.file", f"{str(p)!r} has only degenerate faces")
    f = f[keep]
    if origin != "file":
        lo, hi = v[np.unique(f)].min(axis=0), v[np.unique(f)].max(axis=0)
        c = (lo + hi) / 2
        if origin == "bottom":
            c[1] = hi[1]  # the lowest point (largest y: Y is down) goes to y = 0
        v = v - c
    mesh = trimesh.Trimesh(v, f, process=False)
    ctx.mesh_cache[key] = (mesh, uv, file_mat)
    return mesh, uv, file_mat


def _check_sidecars(p: Path, ctx: SceneContext, where: str) -> None:
    """Refuse mesh files whose own references (glTF buffers / images, OBJ mtllib and MTL
    texture maps) leave the scene folder, unless ``allow_outside``."""
    if ctx.allow_outside:
        return
    refs: list[tuple[Path, str]] = []
    suffix = p.suffix.lower()
    try:
        if suffix == ".gltf":
            doc = json.loads(p.read_text(encoding="utf-8"))
            for sec in ("buffers", "images"):
                for item in doc.get(sec, []) or []:
                    uri = item.get("uri") if isinstance(item, dict) else None
                    if isinstance(uri, str) and not uri.startswith("data:"):
                        refs.append((p.parent, urllib.parse.unquote(uri)))
        elif suffix == ".obj":
            for line in p.read_text(encoding="utf-8", errors="replace").splitlines():
                if line.startswith("mtllib"):
                    for name in line.split()[1:]:
                        refs.append((p.parent, name))
            for base, name in list(refs):
                mtl = (base / name).resolve()
                if mtl.is_file() and resolves_inside(ctx.base, mtl):
                    for line in mtl.read_text(encoding="utf-8", errors="replace").splitlines():
                        parts = line.split()
                        if parts and (parts[0].startswith("map_") or parts[0] in ("bump", "disp", "decal", "refl")):
                            refs.append((mtl.parent, parts[-1]))
    except (OSError, ValueError) as e:
        raise ctx.err(where, f"cannot read {str(p)!r}: {e}") from None
    for base, r in refs:
        if Path(r).is_absolute() or not resolves_inside(ctx.base, base / r):
            raise ctx.err(
                where,
                f"{p.name} references {r!r}, outside the scene file's folder (pass allow_outside=True to permit it)",
            )
