"""Textures and materials of a scene file: procedural, image files, the material library and mesh-file
materials."""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from omnicore.errors import show

from ..materials import MATERIALS, make_material
from ..model import (
    MATERIAL_KINDS,
    Material,
    SceneError,
    Texture,
)
from ..textures import TEXTURE_KINDS, make_texture, srgb_to_linear
from .context import SceneContext
from .schema import (
    MATERIAL_KEYS,
)


def build_texture(spec: Any, ctx: SceneContext, where: str) -> Texture:
    if isinstance(spec, str):
        if spec not in ctx.texture_specs:
            raise ctx.err(where, f"unknown texture {spec!r}; defined textures: {sorted(ctx.texture_specs) or 'none'}")
        if spec not in ctx.textures:
            ctx.textures[spec] = build_texture(ctx.texture_specs[spec], ctx, f"textures.{spec}")
        return ctx.textures[spec]
    if not isinstance(spec, Mapping):
        raise ctx.err(where, f"expected a texture name or a mapping with 'procedural' or 'file', got {show(spec)}")
    d = dict(spec)
    if ("procedural" in d) == ("file" in d):
        raise ctx.err(where, "a texture needs exactly one of 'procedural: KIND' or 'file: PATH'")
    if "file" in d:
        ctx.keys(d, ("file", "max_resolution"), where)
        p = ctx.path(d["file"], f"{where}.file")
        img = _load_image(p, ctx, f"{where}.file")
        if "max_resolution" in d:
            mr = int(ctx.num(d["max_resolution"], f"{where}.max_resolution", lo=8, integer=True))
            img = _shrink(img, mr)
        return Texture(img, name=p.stem, spec={"file": str(p)})
    kind = ctx.string(d["procedural"], f"{where}.procedural", TEXTURE_KINDS)
    allowed = _tex_params(kind)
    ctx.keys(d, ("procedural", "resolution", "seed") + allowed, where)
    params = {k: v for k, v in d.items() if k not in ("procedural", "resolution", "seed")}
    res = int(ctx.num(d.get("resolution", 256), f"{where}.resolution", lo=8, hi=4096, integer=True))
    if "seed" in d:
        rng = np.random.default_rng(int(ctx.num(d["seed"], f"{where}.seed", lo=0, integer=True)))
    else:
        rng = np.random.default_rng(int(ctx.rng.integers(2**63)))
    try:
        return make_texture(kind, res, rng, **params)
    except SceneError as e:
        raise ctx.err(where, str(e)) from None


def _tex_params(kind: str) -> tuple[str, ...]:
    from ..textures import texture_params

    return tuple(texture_params(kind))


def _load_image(p: Path, ctx: SceneContext, where: str) -> np.ndarray:
    from PIL import Image

    try:
        with Image.open(p) as im:
            if im.mode in ("I;16", "I;16B", "I;16L", "I"):
                a = np.asarray(im, dtype=np.float64)
                a = np.clip(a / max(a.max(), 1.0) * 255.0, 0, 255).astype(np.uint8)
                return np.repeat(a[..., None], 3, axis=2)
            return np.asarray(im.convert("RGB"), dtype=np.uint8).copy()
    except (OSError, ValueError) as e:
        raise ctx.err(where, f"cannot read image {str(p)!r}: {e}") from None


def _shrink(img: np.ndarray, max_res: int) -> np.ndarray:
    from PIL import Image

    h, w = img.shape[:2]
    if max(h, w) <= max_res:
        return img
    s = max_res / max(h, w)
    return np.asarray(Image.fromarray(img).resize((max(1, round(w * s)), max(1, round(h * s))), Image.LANCZOS))


def build_material(spec: Any, ctx: SceneContext, where: str, name: str) -> Material:
    if isinstance(spec, str):
        if spec not in ctx.material_specs:
            raise ctx.err(
                where, f"unknown material {spec!r}; defined materials: {sorted(ctx.material_specs) or 'none'}"
            )
        if spec not in ctx.materials:
            ctx.materials[spec] = build_material(ctx.material_specs[spec], ctx, f"materials.{spec}", spec)
        return ctx.materials[spec]
    d = ctx.keys(spec, MATERIAL_KEYS, where)
    if "library" in d:  # a procedural material of scenes.materials, drawn from the file's random stream
        extra = sorted(set(d) - {"library", "resolution"})
        if extra:
            raise ctx.err(where, f"a 'library' material takes only 'resolution', got {extra}")
        lib = ctx.string(d["library"], f"{where}.library", MATERIALS)
        res = int(ctx.num(d.get("resolution", 512), f"{where}.resolution", lo=64, hi=4096, integer=True))
        return make_material(lib, ctx.rng, res, label=name)
    kind = ctx.string(d.get("type", "diffuse"), f"{where}.type", MATERIAL_KINDS)
    kw: dict[str, Any] = {"name": name, "kind": kind}
    if "albedo" in d:
        kw["albedo"] = ctx.rgb(d["albedo"], f"{where}.albedo")
        if max(kw["albedo"]) > 1:
            raise ctx.err(f"{where}.albedo", "albedo must be in [0, 1]")
    if "texture" in d:
        kw["texture"] = build_texture(d["texture"], ctx, f"{where}.texture")
    for k, lo, hi in (("roughness", 0.0, 1.0), ("ior", 1.0, 4.0), ("metallic", 0.0, 1.0), ("specular", 0.0, 1.0)):
        if k in d:
            kw[k] = ctx.num(d[k], f"{where}.{k}", lo=lo, hi=hi)
    if "metal" in d:
        kw["metal"] = ctx.string(d["metal"], f"{where}.metal")
    for k in ("specular_tint", "emission"):
        if k in d:
            kw[k] = ctx.rgb(d[k], f"{where}.{k}")
    if "two_sided" in d:
        kw["two_sided"] = ctx.boolean(d["two_sided"], f"{where}.two_sided")
    if kind == "emissive" and "emission" not in d:
        raise ctx.err(where, "an emissive material needs 'emission' (linear RGB radiance)")
    try:
        return Material(**kw)
    except SceneError as e:
        raise ctx.err(where, str(e)) from None


def file_material(file_mat: Any, name: str) -> Material:
    """Best-effort conversion of a trimesh material (from OBJ/MTL or glTF) to ours."""
    img = None
    albedo = (0.5, 0.5, 0.5)
    if file_mat is not None:
        pil = getattr(file_mat, "baseColorTexture", None) or getattr(file_mat, "image", None)
        if pil is not None:
            img = np.asarray(pil.convert("RGB"), dtype=np.uint8).copy()
        col = getattr(file_mat, "baseColorFactor", None)
        if col is None:
            col = getattr(file_mat, "diffuse", None)
        if col is not None and img is None:
            c = np.asarray(col, dtype=np.float64)[:3]
            c = c / 255.0 if c.max() > 1.0 else c
            albedo = tuple(float(x) for x in srgb_to_linear(np.clip(c, 0, 1)))
    if img is not None:
        return Material(name=name, texture=Texture(img, name=f"{name}_file_texture", spec={"from_mesh_file": True}))
    return Material(name=name, albedo=albedo)
