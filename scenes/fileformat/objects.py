"""Scene objects: shape, material, semantic class, tags, uv mapping, transform and instance id."""

from __future__ import annotations

from typing import Any

import numpy as np

from omnicore.errors import show

from .. import geometry as g
from ..model import (
    SEMANTIC_CLASSES,
    Material,
    SceneObject,
)
from .appearance import build_material, file_material
from .context import SceneContext
from .meshes import load_mesh, primitive_mesh
from .schema import (
    OBJECT_KEYS,
    SHAPE_KEYS,
    UV_MAPPINGS,
)


def build_object(
    d: dict, ctx: SceneContext, where: str, name: str, ids: InstanceIds, objects: list[SceneObject]
) -> None:
    shape = ctx.string(d.get("shape"), f"{where}.shape", tuple(SHAPE_KEYS)) if "shape" in d else None
    if shape is None:
        raise ctx.err(where, f"missing required key 'shape' (one of {', '.join(SHAPE_KEYS)})")
    allowed = OBJECT_KEYS + SHAPE_KEYS[shape]
    for k in d:
        if k not in allowed:
            other = [s for s, ks in SHAPE_KEYS.items() if k in ks]
            if other:
                raise ctx.err(
                    where,
                    f"key {k!r} is not valid for shape {shape!r} (it belongs to "
                    f"{', '.join(other)}); allowed: {', '.join(SHAPE_KEYS[shape])}",
                )
            ctx.keys({k: None}, allowed, where)  # raises "unknown key" with a suggestion
    uv_file = None
    file_mat = None
    if shape == "mesh":
        mesh, uv_file, file_mat = load_mesh(d, ctx, where)
        default_map, smooth, closed = ("file" if uv_file is not None else "box"), False, None
    else:
        mesh, default_map, smooth, closed = primitive_mesh(shape, d, ctx, where)
    # material
    if d.get("material") == "file":
        if shape != "mesh":
            raise ctx.err(f"{where}.material", "'file' (use the mesh file's own material) needs shape 'mesh'")
        mat = file_material(file_mat, f"{name}build_material")
    elif "material" in d:
        mat = build_material(d["material"], ctx, f"{where}.material", f"{name}build_material")
    else:
        mat = Material(name="default_grey")
    cls = ctx.string(d.get("semantic_class", "object"), f"{where}.semantic_class", tuple(SEMANTIC_CLASSES)[1:])
    tags = d.get("tags", [])
    if not isinstance(tags, list) or not all(isinstance(t, str) and t for t in tags):
        raise ctx.err(f"{where}.tags", f"expected a list of strings, got {show(tags)}")
    tags = set(tags)
    smooth = ctx.boolean(d["smooth"], f"{where}.smooth") if "smooth" in d else smooth
    mapping = ctx.string(d.get("uv_mapping", "auto"), f"{where}.uv_mapping", UV_MAPPINGS)
    tile = ctx.num(d.get("uv_scale_m", 1.0), f"{where}.uv_scale_m", positive=True)
    axis = ctx.string(d.get("uv_axis", "y"), f"{where}.uv_axis", ("x", "y", "z"))
    if mapping == "auto":
        mapping = default_map
    if default_map == "planar_y" and "uv_axis" not in d:
        axis = "y"
    if mapping == "planar_y":
        mapping = "planar"
    uv = normals = None
    if mat.texture is not None:
        if mapping == "file":
            if uv_file is None:
                raise ctx.err(f"{where}.uv_mapping", "'file' needs a mesh file with texture coordinates")
            uv = uv_file.astype(np.float32)
            if smooth:
                normals = np.asarray(mesh.vertex_normals, dtype=np.float32)
        else:
            mesh, uv, normals = g.textured(mesh, mapping, tile, axis, smooth)
    elif smooth:
        normals = np.asarray(mesh.vertex_normals, dtype=np.float32)
    if "watertight" in d:
        watertight = ctx.boolean(d["watertight"], f"{where}.watertight")
    elif closed is None:  # mesh file: promise only what holds
        w = g.weld(mesh)
        watertight = bool(w.is_watertight and w.is_winding_consistent and w.volume > 0)
    else:
        watertight = closed
    iid = ids.take(d.get("instance_id"), ctx, f"{where}.instance_id")
    m = ctx.to_world(ctx.transform(d.get("transform"), f"{where}.transform"))
    if mat.kind in ("diffuse", "plastic") and mat.texture is None:
        tags.add("textureless")
    objects.append(
        SceneObject(
            name=name,
            mesh=mesh,
            material=mat,
            instance_id=iid,
            semantic_class=cls,
            to_world=m,
            tags=frozenset(tags),
            uv=uv,
            normals=normals,
            watertight=watertight,
        )
    )


class InstanceIds:
    """Instance ids: explicit ones first (collected up front), then the lowest free ids."""

    def __init__(self, reserved: set[int]) -> None:
        self.reserved = reserved
        self.used: set[int] = set()
        self.next = 1

    def take(self, explicit: Any, ctx: SceneContext, where: str) -> int:
        if explicit is not None:
            i = int(ctx.num(explicit, where, lo=1, hi=65535, integer=True))
            if i in self.used:
                raise ctx.err(where, f"instance_id {i} is used twice")
            self.used.add(i)
            return i
        while self.next in self.reserved or self.next in self.used:
            self.next += 1
        if self.next > 65535:
            raise ctx.err(where, "more than 65535 objects")
        self.used.add(self.next)
        return self.next
