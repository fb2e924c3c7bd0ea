"""The YAML scene format for users' own scenes (``docs/scene-format.md`` documents it).

:func:`load_scene_file` reads a file with ``yaml.safe_load`` only, checks every key and
type (unknown keys, bad types, missing files and paths escaping the scene's folder raise
:class:`SceneError` naming the file and the key path, e.g.
``scene.yaml: objects[2].transform.rotate_deg: expected 3 numbers``), resolves
randomisation specs (``{uniform: [a, b]}``, ``{normal: [mu, sigma]}``,
``{loguniform: [a, b]}``, ``{randint: [lo, hi]}``, ``{choice: [...]}``) with the ``rng``
passed in, so one file generates many frames, and returns a validated :class:`Scene`.

Mesh files (OBJ, PLY, STL, GLB / glTF, ...) are loaded with trimesh; ``units`` and
``up_axis`` convert them into the project frame (metres, Y down).  The whole file may be
authored in another up-axis convention with the top-level ``up_axis``.
"""

from __future__ import annotations

import difflib
import json
import urllib.parse
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np
import trimesh
import yaml

from . import geometry as g
from .materials import MATERIALS, make_material
from .model import (
    MATERIAL_KINDS,
    SEMANTIC_CLASSES,
    EnvironmentLight,
    Material,
    PointLight,
    Scene,
    SceneError,
    SceneObject,
    SunLight,
    SunSkyLight,
    Texture,
)
from .textures import TEXTURE_KINDS, make_texture, parse_color, sky_image, srgb_to_linear
from .validate import default_rig_centres, validate_scene

__all__ = ["SCENE_FORMAT_VERSION", "UP_AXES", "UNITS", "load_scene_file", "load_scene_dict", "up_axis_matrix"]

SCENE_FORMAT_VERSION = "omnirig-scene/1"

#: file-frame -> project-frame rotations (project: X right, Y down, Z forward)
UP_AXES: dict[str, np.ndarray] = {
    "-y": np.eye(3),  # the project frame itself
    "+y": np.diag([1.0, -1.0, -1.0]),  # Y up, Z towards the viewer (OpenGL / glTF / OBJ)
    "+z": np.array([[1.0, 0, 0], [0, 0, -1.0], [0, 1.0, 0]]),  # Z up, Y forward (Blender, many STL)
    "-z": np.array([[1.0, 0, 0], [0, 0, 1.0], [0, -1.0, 0]]),  # Z down, Y backward
}

#: length units -> metres
UNITS = {"m": 1.0, "cm": 0.01, "mm": 0.001, "km": 1000.0, "in": 0.0254, "ft": 0.3048}

RANDOM_KEYS = ("uniform", "loguniform", "normal", "randint", "choice")

_TOP_KEYS = (
    "format",
    "name",
    "description",
    "up_axis",
    "bounds",
    "film_gain",
    "rig",
    "textures",
    "materials",
    "objects",
    "lights",
    "validate",
)
_SHAPE_KEYS = {
    "box": ("size",),
    "sphere": ("radius", "subdivisions"),
    "cylinder": ("radius", "height", "sections"),
    "capsule": ("radius", "height"),
    "cone": ("radius", "height", "sections"),
    "torus": ("major_radius", "minor_radius"),
    "plane": ("size",),
    "mesh": ("file", "units", "up_axis", "origin"),
}
_OBJECT_KEYS = (
    "name",
    "shape",
    "transform",
    "material",
    "semantic_class",
    "tags",
    "instance_id",
    "uv_mapping",
    "uv_axis",
    "uv_scale_m",
    "smooth",
    "watertight",
    "repeat",
    "probability",
)
_MATERIAL_KEYS = (
    "type",
    "albedo",
    "texture",
    "roughness",
    "ior",
    "metal",
    "specular_tint",
    "emission",
    "two_sided",
    "metallic",
    "specular",
    "library",
    "resolution",
)
_LIGHT_KEYS = {
    "sun": ("type", "direction", "elevation_deg", "azimuth_deg", "irradiance", "angular_diameter_deg"),
    "environment": ("type", "radiance", "sky"),
    "point": ("type", "position", "intensity"),
    "sunsky": (
        "type",
        "direction",
        "elevation_deg",
        "azimuth_deg",
        "turbidity",
        "ground_albedo",
        "sun_scale",
        "sky_scale",
    ),
    "area": ("type", "name", "size", "transform", "radiance", "two_sided", "instance_id", "probability"),
}
_SKY_KEYS = ("zenith", "horizon", "ground", "sun_direction", "glow", "glow_exponent", "resolution")
_RIG_KEYS = ("transform", "radius_m", "clearance_m", "camera_centres")
_TRANSFORM_KEYS = ("translate", "rotate_deg", "scale", "matrix")
_UV_MAPPINGS = ("auto", "box", "planar", "fit", "cylindrical", "spherical", "file")


def up_axis_matrix(up_axis: str) -> np.ndarray:
    """3x3 rotation from a frame whose up is ``up_axis`` into the project frame."""
    if up_axis not in UP_AXES:
        raise SceneError(f"up_axis must be one of {list(UP_AXES)}, got {up_axis!r}")
    return UP_AXES[up_axis]


class _Ctx:
    def __init__(self, source: str, base_dir: Path, allow_outside: bool, rng: np.random.Generator) -> None:
        self.source = source
        self.base = Path(base_dir).resolve()
        self.allow_outside = allow_outside
        self.rng = rng
        self.A = np.eye(4)
        self.textures: dict[str, Texture] = {}
        self.texture_specs: dict[str, Any] = {}
        self.materials: dict[str, Material] = {}
        self.material_specs: dict[str, Any] = {}
        self.mesh_cache: dict[tuple, tuple] = {}

    def err(self, where: str, msg: str) -> SceneError:
        return SceneError(f"{self.source}: {where}: {msg}" if where else f"{self.source}: {msg}")

    # ---------------------------------------------------------------- typed readers
    def keys(self, d: Any, allowed: tuple[str, ...], where: str, required: tuple[str, ...] = ()) -> dict:
        if not isinstance(d, Mapping):
            raise self.err(where, f"expected a mapping (key: value), got {_show(d)}")
        for k in d:
            if k not in allowed:
                close = difflib.get_close_matches(str(k), allowed, n=1)
                hint = f" (did you mean {close[0]!r}?)" if close else ""
                raise self.err(where, f"unknown key {k!r}{hint}; allowed keys: {', '.join(allowed)}")
        for k in required:
            if k not in d:
                raise self.err(where, f"missing required key {k!r}")
        return dict(d)

    def num(
        self,
        v: Any,
        where: str,
        lo: float | None = None,
        hi: float | None = None,
        integer: bool = False,
        positive: bool = False,
    ) -> float:
        if isinstance(v, bool) or not isinstance(v, (int, float)):
            raise self.err(where, f"expected {'an integer' if integer else 'a number'}, got {_show(v)}")
        if integer and not float(v).is_integer():
            raise self.err(where, f"expected an integer, got {_show(v)}")
        x = float(v)
        if not np.isfinite(x):
            raise self.err(where, f"expected a finite number, got {_show(v)}")
        if positive and x <= 0:
            raise self.err(where, f"expected a number > 0, got {_show(v)}")
        if lo is not None and x < lo:
            raise self.err(where, f"expected a number >= {lo}, got {_show(v)}")
        if hi is not None and x > hi:
            raise self.err(where, f"expected a number <= {hi}, got {_show(v)}")
        return int(x) if integer else x

    def vec(self, v: Any, n: int, where: str, positive: bool = False, broadcast: bool = False) -> np.ndarray:
        if broadcast and isinstance(v, (int, float)) and not isinstance(v, bool):
            v = [v] * n
        if not isinstance(v, (list, tuple)) or len(v) != n:
            raise self.err(where, f"expected a list of {n} numbers, got {_show(v)}")
        return np.array([self.num(x, f"{where}[{i}]", positive=positive) for i, x in enumerate(v)])

    def rgb(self, v: Any, where: str) -> tuple[float, float, float]:
        """Linear RGB: a scalar, [r, g, b] (linear), or '#rrggbb' (sRGB, converted)."""
        if isinstance(v, str):
            try:
                c = srgb_to_linear(parse_color(v))
            except SceneError:
                raise self.err(where, f"expected '#rrggbb' (sRGB) or [r, g, b] (linear), got {_show(v)}") from None
            return tuple(float(x) for x in c)
        a = self.vec(v, 3, where, broadcast=True)
        if np.any(a < 0):
            raise self.err(where, f"expected non-negative values, got {_show(v)}")
        return (float(a[0]), float(a[1]), float(a[2]))

    def string(self, v: Any, where: str, choices: tuple[str, ...] | None = None) -> str:
        if not isinstance(v, str):
            raise self.err(where, f"expected a string, got {_show(v)}")
        if choices is not None and v not in choices:
            close = difflib.get_close_matches(v, choices, n=1)
            hint = f" (did you mean {close[0]!r}?)" if close else ""
            raise self.err(where, f"expected one of {', '.join(choices)}, got {v!r}{hint}")
        return v

    def boolean(self, v: Any, where: str) -> bool:
        if not isinstance(v, bool):
            raise self.err(where, f"expected true or false, got {_show(v)}")
        return v

    def path(self, v: Any, where: str) -> Path:
        s = self.string(v, where)
        p = Path(s)
        full = (self.base / p).resolve()
        if not self.allow_outside:
            if p.is_absolute():
                raise self.err(
                    where,
                    f"absolute path {s!r} is not allowed; use a path relative to the scene "
                    "file's folder (or pass allow_outside=True)",
                )
            if not full.is_relative_to(self.base):
                raise self.err(
                    where,
                    f"path {s!r} escapes the scene file's folder {str(self.base)!r} "
                    "(pass allow_outside=True to permit it)",
                )
        if not full.is_file():
            raise self.err(where, f"file not found: {s!r} (resolved to {str(full)!r})")
        return full

    def transform(self, v: Any, where: str) -> np.ndarray:
        """File-frame 4x4 from {translate, rotate_deg, scale} (T @ R @ S) or {matrix}."""
        if v is None:
            return np.eye(4)
        d = self.keys(v, _TRANSFORM_KEYS, where)
        if "matrix" in d:
            if len(d) > 1:
                raise self.err(where, "'matrix' cannot be combined with translate / rotate_deg / scale")
            m = d["matrix"]
            if not isinstance(m, list) or len(m) != 4:
                raise self.err(f"{where}.matrix", f"expected a 4x4 list of numbers, got {_show(m)}")
            mm = np.stack([self.vec(r, 4, f"{where}.matrix[{i}]") for i, r in enumerate(m)])
            if not np.allclose(mm[3], [0, 0, 0, 1]) or np.linalg.det(mm[:3, :3]) <= 0:
                raise self.err(f"{where}.matrix", "expected an affine matrix (last row 0 0 0 1) with det > 0")
            return mm
        t = self.vec(d.get("translate", [0, 0, 0]), 3, f"{where}.translate")
        r = self.vec(d.get("rotate_deg", [0, 0, 0]), 3, f"{where}.rotate_deg")
        s = self.vec(d.get("scale", 1.0), 3, f"{where}.scale", positive=True, broadcast=True)
        return g.translation(t) @ g.euler_deg(*r) @ g.scaling(s)

    def to_world(self, m_file: np.ndarray) -> np.ndarray:
        """File-frame transform -> project world transform (object spaces use project axes)."""
        return self.A @ m_file @ self.A.T


def _show(v: Any) -> str:
    s = repr(v)
    return (s[:60] + "...") if len(s) > 63 else s


# ---------------------------------------------------------------------- randomisation
def _resolve(node: Any, ctx: _Ctx, where: str) -> Any:
    """Replace randomisation specs by samples (depth-first, in document order)."""
    if isinstance(node, Mapping):
        if len(node) == 1:
            ((k, arg),) = node.items()
            if k in RANDOM_KEYS:
                return _sample(k, arg, ctx, f"{where}.{k}" if where else k)
        return {k: _resolve(v, ctx, f"{where}.{k}" if where else str(k)) for k, v in node.items()}
    if isinstance(node, list):
        return [_resolve(v, ctx, f"{where}[{i}]") for i, v in enumerate(node)]
    return node


def _sample(kind: str, arg: Any, ctx: _Ctx, where: str) -> Any:
    rng = ctx.rng
    if kind == "choice":
        if not isinstance(arg, list) or not arg:
            raise ctx.err(where, f"expected a non-empty list of options, got {_show(arg)}")
        i = int(rng.integers(len(arg)))
        return _resolve(arg[i], ctx, f"{where}[{i}]")
    if not isinstance(arg, list) or len(arg) != 2:
        raise ctx.err(where, f"expected [low, high] (or [mean, std] for normal), got {_show(arg)}")
    a, b = arg
    if isinstance(a, list) or isinstance(b, list):
        if not (isinstance(a, list) and isinstance(b, list) and len(a) == len(b)):
            raise ctx.err(where, "vector bounds must be two lists of equal length")
        return [_sample(kind, [x, y], ctx, f"{where}[{i}]") for i, (x, y) in enumerate(zip(a, b))]
    a = ctx.num(a, f"{where}[0]", integer=kind == "randint")
    b = ctx.num(b, f"{where}[1]", integer=kind == "randint")
    if kind == "normal":
        if b < 0:
            raise ctx.err(where, "the standard deviation must be >= 0")
        return float(rng.normal(a, b))
    if b < a:
        raise ctx.err(where, f"expected low <= high, got [{a}, {b}]")
    if kind == "uniform":
        return float(rng.uniform(a, b))
    if kind == "loguniform":
        if a <= 0:
            raise ctx.err(where, "loguniform bounds must be > 0")
        return float(np.exp(rng.uniform(np.log(a), np.log(b))))
    return int(rng.integers(int(a), int(b) + 1))  # randint, inclusive


# ---------------------------------------------------------------------- textures / materials
def _texture(spec: Any, ctx: _Ctx, where: str) -> Texture:
    if isinstance(spec, str):
        if spec not in ctx.texture_specs:
            raise ctx.err(where, f"unknown texture {spec!r}; defined textures: {sorted(ctx.texture_specs) or 'none'}")
        if spec not in ctx.textures:
            ctx.textures[spec] = _texture(ctx.texture_specs[spec], ctx, f"textures.{spec}")
        return ctx.textures[spec]
    if not isinstance(spec, Mapping):
        raise ctx.err(where, f"expected a texture name or a mapping with 'procedural' or 'file', got {_show(spec)}")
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
    from .textures import texture_params

    return tuple(texture_params(kind))


def _load_image(p: Path, ctx: _Ctx, where: str) -> np.ndarray:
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


def _material(spec: Any, ctx: _Ctx, where: str, name: str) -> Material:
    if isinstance(spec, str):
        if spec not in ctx.material_specs:
            raise ctx.err(
                where, f"unknown material {spec!r}; defined materials: {sorted(ctx.material_specs) or 'none'}"
            )
        if spec not in ctx.materials:
            ctx.materials[spec] = _material(ctx.material_specs[spec], ctx, f"materials.{spec}", spec)
        return ctx.materials[spec]
    d = ctx.keys(spec, _MATERIAL_KEYS, where)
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
        kw["texture"] = _texture(d["texture"], ctx, f"{where}.texture")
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


# ---------------------------------------------------------------------- objects
def _primitive(shape: str, d: dict, ctx: _Ctx, where: str):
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


def _load_mesh(d: dict, ctx: _Ctx, where: str):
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


def _check_sidecars(p: Path, ctx: _Ctx, where: str) -> None:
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
                if mtl.is_file() and mtl.is_relative_to(ctx.base):
                    for line in mtl.read_text(encoding="utf-8", errors="replace").splitlines():
                        parts = line.split()
                        if parts and (parts[0].startswith("map_") or parts[0] in ("bump", "disp", "decal", "refl")):
                            refs.append((mtl.parent, parts[-1]))
    except (OSError, ValueError) as e:
        raise ctx.err(where, f"cannot read {str(p)!r}: {e}") from None
    for base, r in refs:
        if Path(r).is_absolute() or not (base / r).resolve().is_relative_to(ctx.base):
            raise ctx.err(
                where,
                f"{p.name} references {r!r}, outside the scene file's folder (pass allow_outside=True to permit it)",
            )


def _file_material(file_mat: Any, name: str) -> Material:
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


def _object(d: dict, ctx: _Ctx, where: str, name: str, ids: _Ids, objects: list[SceneObject]) -> None:
    shape = ctx.string(d.get("shape"), f"{where}.shape", tuple(_SHAPE_KEYS)) if "shape" in d else None
    if shape is None:
        raise ctx.err(where, f"missing required key 'shape' (one of {', '.join(_SHAPE_KEYS)})")
    allowed = _OBJECT_KEYS + _SHAPE_KEYS[shape]
    for k in d:
        if k not in allowed:
            other = [s for s, ks in _SHAPE_KEYS.items() if k in ks]
            if other:
                raise ctx.err(
                    where,
                    f"key {k!r} is not valid for shape {shape!r} (it belongs to "
                    f"{', '.join(other)}); allowed: {', '.join(_SHAPE_KEYS[shape])}",
                )
            ctx.keys({k: None}, allowed, where)  # raises "unknown key" with a suggestion
    uv_file = None
    file_mat = None
    if shape == "mesh":
        mesh, uv_file, file_mat = _load_mesh(d, ctx, where)
        default_map, smooth, closed = ("file" if uv_file is not None else "box"), False, None
    else:
        mesh, default_map, smooth, closed = _primitive(shape, d, ctx, where)
    # material
    if d.get("material") == "file":
        if shape != "mesh":
            raise ctx.err(f"{where}.material", "'file' (use the mesh file's own material) needs shape 'mesh'")
        mat = _file_material(file_mat, f"{name}_material")
    elif "material" in d:
        mat = _material(d["material"], ctx, f"{where}.material", f"{name}_material")
    else:
        mat = Material(name="default_grey")
    cls = ctx.string(d.get("semantic_class", "object"), f"{where}.semantic_class", tuple(SEMANTIC_CLASSES)[1:])
    tags = d.get("tags", [])
    if not isinstance(tags, list) or not all(isinstance(t, str) and t for t in tags):
        raise ctx.err(f"{where}.tags", f"expected a list of strings, got {_show(tags)}")
    tags = set(tags)
    smooth = ctx.boolean(d["smooth"], f"{where}.smooth") if "smooth" in d else smooth
    mapping = ctx.string(d.get("uv_mapping", "auto"), f"{where}.uv_mapping", _UV_MAPPINGS)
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


class _Ids:
    """Instance ids: explicit ones first (collected up front), then the lowest free ids."""

    def __init__(self, reserved: set[int]) -> None:
        self.reserved = reserved
        self.used: set[int] = set()
        self.next = 1

    def take(self, explicit: Any, ctx: _Ctx, where: str) -> int:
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


# ---------------------------------------------------------------------- lights
def _sun_direction(d: dict, ctx: _Ctx, where: str) -> np.ndarray:
    """The direction towards the sun of a sun / sunsky light: 'direction' (file frame) or
    'elevation_deg' / 'azimuth_deg' (always the project frame, azimuth from +Z towards +X)."""
    if "direction" in d:
        if "elevation_deg" in d or "azimuth_deg" in d:
            raise ctx.err(where, "give either 'direction' or 'elevation_deg'/'azimuth_deg', not both")
        direction = ctx.A[:3, :3] @ ctx.vec(d["direction"], 3, f"{where}.direction")
        if np.linalg.norm(direction) < 1e-9:
            raise ctx.err(f"{where}.direction", "must not be the zero vector")
        return direction
    el = np.radians(ctx.num(d.get("elevation_deg", 45.0), f"{where}.elevation_deg", lo=-90, hi=90))
    az = np.radians(ctx.num(d.get("azimuth_deg", 0.0), f"{where}.azimuth_deg"))
    return np.array([np.cos(el) * np.sin(az), -np.sin(el), np.cos(el) * np.cos(az)])


def _light(
    d: Any, ctx: _Ctx, where: str, ids: _Ids, objects: list[SceneObject], lights: list, n_area: list[int]
) -> None:
    if not isinstance(d, Mapping):
        raise ctx.err(where, f"expected a mapping, got {_show(d)}")
    typ = ctx.string(d.get("type"), f"{where}.type", tuple(_LIGHT_KEYS)) if "type" in d else None
    if typ is None:
        raise ctx.err(where, f"missing required key 'type' (one of {', '.join(_LIGHT_KEYS)})")
    d = ctx.keys(d, _LIGHT_KEYS[typ], where)
    R = ctx.A[:3, :3]
    if typ == "sun":
        direction = _sun_direction(d, ctx, where)
        irr = ctx.rgb(d.get("irradiance", np.pi), f"{where}.irradiance")
        ang = ctx.num(d.get("angular_diameter_deg", 0.53), f"{where}.angular_diameter_deg", lo=0, hi=90)
        lights.append(SunLight(tuple(direction), irr, ang))
    elif typ == "environment":
        rad = ctx.rgb(d.get("radiance", 1.0), f"{where}.radiance")
        img = None
        if "sky" in d:
            s = ctx.keys(d["sky"], _SKY_KEYS, f"{where}.sky")
            kw: dict[str, Any] = {}
            for k in ("zenith", "horizon", "ground", "glow"):
                if k in s:
                    kw[k] = ctx.rgb(s[k], f"{where}.sky.{k}")
            if "sun_direction" in s:
                kw["sun_direction"] = R @ ctx.vec(s["sun_direction"], 3, f"{where}.sky.sun_direction")
            if "glow_exponent" in s:
                kw["glow_exponent"] = ctx.num(s["glow_exponent"], f"{where}.sky.glow_exponent", positive=True)
            res = int(ctx.num(s.get("resolution", 64), f"{where}.sky.resolution", lo=4, hi=2048, integer=True))
            img = sky_image(res, **kw)
        lights.append(EnvironmentLight(rad, img, name="sky" if img is not None else "constant"))
    elif typ == "sunsky":
        direction = _sun_direction(d, ctx, where)
        kw = {
            "turbidity": ctx.num(d.get("turbidity", 3.0), f"{where}.turbidity", lo=1, hi=10),
            "sun_scale": ctx.num(d.get("sun_scale", 1.0), f"{where}.sun_scale", lo=0),
            "sky_scale": ctx.num(d.get("sky_scale", 1.0), f"{where}.sky_scale", lo=0),
        }
        if "ground_albedo" in d:
            kw["ground_albedo"] = ctx.rgb(d["ground_albedo"], f"{where}.ground_albedo")
        try:
            lights.append(SunSkyLight(tuple(direction), **kw))
        except SceneError as e:
            raise ctx.err(where, str(e)) from None
    elif typ == "point":
        pos = R @ ctx.vec(d.get("position", [0, 0, 0]), 3, f"{where}.position")
        lights.append(PointLight(tuple(pos), ctx.rgb(d.get("intensity", 1.0), f"{where}.intensity")))
    else:  # area: an emissive rectangle object
        if "probability" in d and ctx.rng.random() >= ctx.num(d["probability"], f"{where}.probability", lo=0, hi=1):
            return
        name = ctx.string(d.get("name", f"area_light_{n_area[0]}"), f"{where}.name")
        n_area[0] += 1
        w, h = ctx.vec(d.get("size", [1.0, 1.0]), 2, f"{where}.size", positive=True)
        rad = ctx.rgb(d.get("radiance", 1.0), f"{where}.radiance")
        if max(rad) <= 0:
            raise ctx.err(f"{where}.radiance", "must be > 0")
        # the rectangle emits along its local +Y (down) before the transform: a ceiling light
        # needs only a translation
        m = ctx.to_world(ctx.transform(d.get("transform"), f"{where}.transform")) @ g.rotation_x(-np.pi / 2)
        two = ctx.boolean(d.get("two_sided", False), f"{where}.two_sided")
        iid = ids.take(d.get("instance_id"), ctx, f"{where}.instance_id")
        objects.append(g.make_area_light(name, w, h, m, rad, iid, two))


# ---------------------------------------------------------------------- entry points
def load_scene_file(
    path: str | Path,
    rng: np.random.Generator | int | None = None,
    allow_outside: bool = False,
    *,
    validate: bool = True,
) -> Scene:
    """Load a YAML scene file (``yaml.safe_load``) into a validated :class:`Scene`.

    Args:
        path: the ``.yaml`` file.  Relative paths inside it resolve against its folder.
        rng: randomness for ``{uniform: ...}``-style specs and unseeded procedural
            textures (a Generator, an int seed, or None = seed 0).
        allow_outside: allow absolute paths and paths leaving the file's folder.
        validate: run :func:`scenes.validate_scene` with the file's ``rig`` settings.
    """
    p = Path(path)
    if not p.is_file():
        raise SceneError(f"{p}: scene file not found")
    try:
        data = yaml.safe_load(p.read_text(encoding="utf-8"))
    except yaml.YAMLError as e:
        raise SceneError(f"{p}: not valid YAML: {e}") from None
    except UnicodeDecodeError as e:
        raise SceneError(f"{p}: not a UTF-8 text file: {e}") from None
    return load_scene_dict(data, p.parent, rng, allow_outside, source=str(p), name=p.stem, validate=validate)


def load_scene_dict(
    data: Any,
    base_dir: str | Path = ".",
    rng: np.random.Generator | int | None = None,
    allow_outside: bool = False,
    *,
    source: str = "<scene>",
    name: str = "scene",
    validate: bool = True,
) -> Scene:
    """Build a :class:`Scene` from an already-parsed scene document (see :func:`load_scene_file`)."""
    from .registry import as_rng

    ctx = _Ctx(source, Path(base_dir), allow_outside, as_rng(rng))
    if data is None:
        raise ctx.err("", "the scene file is empty")
    top = ctx.keys(data, _TOP_KEYS, "", required=("format",))
    fmt = top["format"]
    if fmt != SCENE_FORMAT_VERSION:
        raise ctx.err("format", f"expected {SCENE_FORMAT_VERSION!r}, got {_show(fmt)}")
    up = ctx.string(top.get("up_axis", "-y"), "up_axis", tuple(UP_AXES))
    ctx.A = np.eye(4)
    ctx.A[:3, :3] = UP_AXES[up]
    scene_name = ctx.string(top.get("name", name), "name")

    # everything except the object list is resolved once, in document order
    for k in ("rig", "bounds", "film_gain", "lights"):
        if k in top:
            top[k] = _resolve(top[k], ctx, k)
    # named textures / materials are resolved lazily: unused ones cost nothing
    tex = top.get("textures", {}) or {}
    if not isinstance(tex, Mapping):
        raise ctx.err("textures", f"expected a mapping of name: texture spec, got {_show(tex)}")
    ctx.texture_specs = {str(k): _resolve(v, ctx, f"textures.{k}") for k, v in tex.items()}
    mats = top.get("materials", {}) or {}
    if not isinstance(mats, Mapping):
        raise ctx.err("materials", f"expected a mapping of name: material spec, got {_show(mats)}")
    ctx.material_specs = {str(k): _resolve(v, ctx, f"materials.{k}") for k, v in mats.items()}

    rig = ctx.keys(top.get("rig", {}) or {}, _RIG_KEYS, "rig")
    radius = ctx.num(rig.get("radius_m", 0.6), "rig.radius_m", lo=0)
    clearance = ctx.num(rig.get("clearance_m", 0.3), "rig.clearance_m", lo=0)
    if "camera_centres" in rig:
        cc = rig["camera_centres"]
        if not isinstance(cc, list) or not cc:
            raise ctx.err("rig.camera_centres", f"expected a list of [x, y, z] (rig frame), got {_show(cc)}")
        centres = np.stack([ctx.vec(c, 3, f"rig.camera_centres[{i}]") for i, c in enumerate(cc)])
    else:
        centres = default_rig_centres(radius)
    rig_m = ctx.to_world(ctx.transform(rig.get("transform"), "rig.transform"))
    if not np.allclose(rig_m[:3, :3].T @ rig_m[:3, :3], np.eye(3), atol=1e-9):
        raise ctx.err("rig.transform", "the rig transform must be rigid (no scale)")

    objs_raw = top.get("objects", []) or []
    if not isinstance(objs_raw, list):
        raise ctx.err("objects", f"expected a list of objects, got {_show(objs_raw)}")
    reserved = set()
    for o in objs_raw:
        if (
            isinstance(o, Mapping)
            and isinstance(o.get("instance_id"), int)
            and not isinstance(o.get("instance_id"), bool)
        ):
            reserved.add(int(o["instance_id"]))
    lights_raw = top.get("lights", []) or []
    if not isinstance(lights_raw, list):
        raise ctx.err("lights", f"expected a list of lights, got {_show(lights_raw)}")
    for li in lights_raw:
        if isinstance(li, Mapping) and isinstance(li.get("instance_id"), int):
            reserved.add(int(li["instance_id"]))
    ids = _Ids(reserved)
    objects: list[SceneObject] = []
    names: set[str] = set()
    for i, o in enumerate(objs_raw):
        where = f"objects[{i}]"
        if not isinstance(o, Mapping):
            raise ctx.err(where, f"expected a mapping, got {_show(o)}")
        base_name = o.get("name")
        if base_name is None:
            raise ctx.err(where, "missing required key 'name' (a non-empty string)")
        if not isinstance(base_name, str) or not base_name:
            raise ctx.err(f"{where}.name", f"expected a non-empty string, got {_show(base_name)}")
        where = f"objects[{i}] ({base_name})"
        repeat = _resolve(o.get("repeat", 1), ctx, f"{where}.repeat")
        n_rep = int(ctx.num(repeat, f"{where}.repeat", lo=0, hi=100000, integer=True))
        if n_rep > 1 and "instance_id" in o:
            raise ctx.err(where, "'instance_id' cannot be combined with 'repeat' > 1")
        for r in range(n_rep):
            body = _resolve({k: v for k, v in o.items() if k != "repeat"}, ctx, where)
            if "probability" in body:
                prob = ctx.num(body["probability"], f"{where}.probability", lo=0, hi=1)
                if ctx.rng.random() >= prob:
                    continue
            nm = base_name if n_rep == 1 else f"{base_name}_{r}"
            if nm in names:
                raise ctx.err(where, f"duplicate object name {nm!r}")
            names.add(nm)
            _object(body, ctx, where, nm, ids, objects)

    lights: list = []
    n_area = [0]
    for i, li in enumerate(lights_raw):
        _light(li, ctx, f"lights[{i}]", ids, objects, lights, n_area)
    if len({o.name for o in objects}) != len(objects):
        dup = sorted({o.name for o in objects if sum(p.name == o.name for p in objects) > 1})
        raise ctx.err("lights", f"area light name(s) {dup} clash with object names")

    film_gain = ctx.num(top.get("film_gain", 1.0), "film_gain", positive=True)
    if "bounds" in top:
        bd = top["bounds"]
        if not isinstance(bd, list) or len(bd) != 2:
            raise ctx.err("bounds", f"expected [[xmin, ymin, zmin], [xmax, ymax, zmax]], got {_show(bd)}")
        lo, hi = ctx.vec(bd[0], 3, "bounds[0]"), ctx.vec(bd[1], 3, "bounds[1]")
        if np.any(lo >= hi):
            raise ctx.err("bounds", "each minimum must be smaller than the maximum")
        corners = np.array([[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for z in (lo[2], hi[2])])
        cw = corners @ ctx.A[:3, :3].T
        bounds = np.stack([cw.min(axis=0), cw.max(axis=0)])
    else:
        bounds = np.array([[-1e4] * 3, [1e4] * 3])
    do_validate = ctx.boolean(top.get("validate", True), "validate") and validate
    scene = Scene(
        name=scene_name,
        objects=objects,
        lights=lights,
        rig_to_world=rig_m,
        bounds=bounds,
        film_gain=film_gain,
        metadata={
            "source": source,
            "rig_radius_m": radius,
            "clearance_m": clearance,
            "camera_centres": centres.tolist(),
            "up_axis": up,
            "description": top.get("description", ""),
        },
    )
    if do_validate:
        try:
            validate_scene(scene, centres, clearance)
        except SceneError as e:
            raise SceneError(f"{source}: {e}") from None
    return scene
