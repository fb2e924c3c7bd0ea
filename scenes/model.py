"""Renderer-agnostic scene model: plain dataclasses that any renderer can translate.

Everything here is plain data (numpy arrays, floats, tuples, strings). There is no
rendering code and no Mitsuba import: ``rigsim.render`` translates a :class:`Scene`.

Conventions (project-wide)
--------------------------
* Frame: X right, Y **down**, Z forward (OmniMVS rig convention); "up" is ``-Y``.
  Units are metres.  World frame == rig frame unless :attr:`Scene.rig_to_world` says
  otherwise; generators put the rig at the world origin (identity), so floors are at
  positive ``y`` (e.g. ``y = +1.6`` for a rig 1.6 m above the ground).
* Geometry: :attr:`SceneObject.mesh` is in **object space** (metres, generator scales are
  baked into the vertices); :attr:`SceneObject.to_world` (4x4 float64, affine, det > 0)
  maps it to the world.  Meshes are built with ``process=False`` and their vertices are
  deliberately *unwelded* at UV seams, so never call ``merge_vertices`` on them in place.
  Faces are counter-clockwise seen from the side their normal points to (trimesh's
  convention); closed objects have outward normals, except objects tagged
  ``"enclosure"`` (rooms/boxes/spheres the rig sits inside), whose normals point inwards.
* UVs: explicit per-vertex array :attr:`SceneObject.uv` (V, 2) float32, **image-space
  convention**: ``u`` grows to the right along a texture row, ``v`` grows *downwards*;
  ``(u, v)`` samples texel ``(row = v * H, col = u * W)`` of ``Texture.image`` (row 0 is
  the first array row = the top of an image file).  This is Mitsuba's and glTF's
  convention; an OBJ writer must store ``1 - v``.  UVs may leave [0, 1]: textures
  **repeat** (wrap mode "repeat").
* Textures: :attr:`Texture.image` is ``(H, W, 3) uint8`` **sRGB-encoded** (like an image
  file).  Use :func:`scenes.textures.srgb_to_linear` to get linear float albedo.
* Colours in materials and lights are **linear RGB** tuples.
* Light units: sun ``irradiance`` in W m^-2 on a surface facing the sun (per RGB
  channel); environment ``radiance`` and emissive ``emission`` in W m^-2 sr^-1; point
  light ``intensity`` in W sr^-1.  Generators use a "relative" scale where a sun
  irradiance of pi makes a white Lambertian surface facing the sun have radiance 1.
* Sun direction: unit vector in the world frame pointing **from the scene towards the
  sun** (so a noon sun is ``(0, -1, 0)``).  Mitsuba's ``directional`` emitter wants the
  opposite (direction of travel).
* Environment images: equirectangular (ERP) ``(H, W, 3) float32`` linear radiance.
  Column ``c`` is longitude ``lambda = -pi + (c + 0.5) * 2 pi / W`` measured from +Z
  towards +X (centre column looks forward, +Z); row ``r`` is latitude
  ``phi = -pi/2 + (r + 0.5) * pi / H`` with row 0 looking up (-Y).  The direction is
  ``(cos phi sin lambda, sin phi, cos phi cos lambda)``; see
  :func:`scenes.textures.erp_directions`.  These are *texel centres* of a texture
  covering the whole sphere (u = (lambda + pi) / 2 pi, v = (phi + pi/2) / pi), as an
  environment map is sampled; the ground-truth ERP grids of ``rigsim.erp`` (end rows on
  the poles, no half-pixel offset) are a different, sampling-grid convention.
* Area lights are geometry: objects whose material has ``kind == "emissive"`` (they are
  seen by the cameras and belong in depth / instance ground truth).  :meth:`Scene.area_lights`
  lists them; :func:`scenes.geometry.make_area_light` builds a rectangle one.
* ``instance_id``: 1..65535, unique per scene, 0 is reserved for sky / miss.
  ``semantic_class``: a key of :data:`SEMANTIC_CLASSES` (stable uint16 codes, 0 = none/sky).
"""

from __future__ import annotations

import hashlib
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any, Union

import numpy as np
import trimesh

from omnicore.errors import UserError
from omnicore.files import canonical_json

__all__ = [
    "SEMANTIC_CLASSES",
    "MATERIAL_KINDS",
    "KNOWN_TAGS",
    "SceneError",
    "Texture",
    "Material",
    "SunLight",
    "EnvironmentLight",
    "PointLight",
    "SunSkyLight",
    "Light",
    "SceneObject",
    "Scene",
]


class SceneError(UserError, ValueError):
    """A scene, scene file, generator parameter or object is invalid.

    The message always names the offending object / file / field and says what was
    expected.
    """


#: Fixed semantic vocabulary -> stable uint16 code (0 = none / sky / miss).  Append new
#: classes at the end only: codes are stored in datasets.
SEMANTIC_CLASSES: dict[str, int] = {
    "none": 0,
    "wall": 1,
    "floor": 2,
    "ceiling": 3,
    "door": 4,
    "window": 5,
    "furniture": 6,
    "light": 7,
    "building": 8,
    "road": 9,
    "sidewalk": 10,
    "road_marking": 11,
    "pole": 12,
    "sign": 13,
    "vegetation": 14,
    "vehicle": 15,
    "ground": 16,
    "object": 17,
    "thin": 18,
    "glass": 19,
    "mirror": 20,
    "enclosure": 21,
    "fence": 22,
    "decoration": 23,
    "other": 24,
}

#: Material kinds understood by the renderer.
MATERIAL_KINDS = ("diffuse", "plastic", "conductor", "dielectric", "emissive", "principled", "thindielectric")

#: Tags with a defined meaning (objects may carry others; unknown tags are kept as-is).
KNOWN_TAGS = frozenset(
    {
        "thin",  # structures thinner than a few pixels at typical distances
        "textureless",  # deliberately uniform colour: matching fails there
        "glass",  # transparent / refractive
        "mirror",  # specular reflector
        "occluder",  # placed to occlude part of one camera's view
        "enclosure",  # closed shell around the rig, inward normals
        "self_occlusion",  # cameras see different faces of it
        "emissive",  # area light
        "glossy",  # strong specular reflections
        "around_origin",  # closed object deliberately enclosing the rig origin: ERP ground truth not scoreable
    }
)

_RGB = tuple[float, float, float]


def _rgb(value: Any, what: str, *, nonneg: bool = True) -> _RGB:
    """Coerce a scalar or 3-sequence to a float RGB tuple, or raise SceneError."""
    arr = np.asarray(value, dtype=np.float64)
    if arr.ndim == 0:
        arr = np.repeat(arr, 3)
    if arr.shape != (3,) or not np.all(np.isfinite(arr)):
        raise SceneError(f"{what}: expected a finite RGB triple (or scalar), got {value!r}")
    if nonneg and np.any(arr < 0):
        raise SceneError(f"{what}: expected non-negative RGB values, got {value!r}")
    return (float(arr[0]), float(arr[1]), float(arr[2]))


def _unit3(value: Any, what: str) -> tuple[float, float, float]:
    """A non-zero finite 3-vector normalised to unit length, or SceneError naming ``what``."""
    d = np.asarray(value, dtype=np.float64)
    n = float(np.linalg.norm(d)) if d.shape == (3,) else 0.0
    if d.shape != (3,) or not np.isfinite(n) or n < 1e-9:
        raise SceneError(f"{what} must be a non-zero 3-vector, got {value!r}")
    d = d / n
    return (float(d[0]), float(d[1]), float(d[2]))


def _sha(*chunks: bytes) -> str:
    h = hashlib.sha256()
    for c in chunks:
        h.update(len(c).to_bytes(8, "little"))
        h.update(c)
    return h.hexdigest()


def _canon_floats(a: np.ndarray, decimals: int = 9) -> bytes:
    """Bytes of float64 values rounded to ``decimals`` (and -0.0 folded into 0.0).

    Rounding keeps the hash stable against last-bit differences between BLAS builds
    when transforms are applied, while remaining far below any geometric tolerance.
    """
    r = np.round(np.asarray(a, dtype=np.float64), decimals) + 0.0
    return np.ascontiguousarray(r).tobytes()


def _json_bytes(obj: Any) -> bytes:
    return canonical_json(obj, compact=True).encode()


@dataclass(frozen=True, eq=False)
class Texture:
    """A texture image.

    Attributes:
        image: ``(H, W, 3) uint8`` sRGB-encoded colour (row 0 = top).  Stored read-only so
            several materials can share one array safely.
        name: free-form label (e.g. ``"bricks"``).
        spec: how it was made (procedural kind and parameters, or the source file); for
            provenance only, not used by renderers and not hashed.
    """

    image: np.ndarray = field(repr=False)
    name: str = ""
    spec: Mapping[str, Any] | None = field(default=None, repr=False)

    def __post_init__(self) -> None:
        img = np.asarray(self.image)
        if img.ndim != 3 or img.shape[2] != 3 or img.dtype != np.uint8:
            raise SceneError(
                f"texture {self.name!r}: expected an (H, W, 3) uint8 sRGB array, "
                f"got shape {img.shape} dtype {img.dtype}"
            )
        if img.shape[0] < 1 or img.shape[1] < 1:
            raise SceneError(f"texture {self.name!r}: empty image")
        img = np.ascontiguousarray(img)
        img.setflags(write=False)
        object.__setattr__(self, "image", img)

    @property
    def resolution(self) -> tuple[int, int]:
        """(height, width) in texels."""
        return int(self.image.shape[0]), int(self.image.shape[1])

    def digest(self) -> str:
        """SHA-256 over shape and texel bytes (cached)."""
        d = self.__dict__.get("_digest")
        if d is None:
            d = _sha(str(self.image.shape).encode(), self.image.tobytes())
            object.__setattr__(self, "_digest", d)
        return d

    def summary(self) -> dict[str, Any]:
        """The texture in a material's plain-data view: its digest and array shape."""
        return {"digest": self.digest(), "shape": list(self.image.shape)}

    def mean_linear(self) -> _RGB:
        """Mean linear-RGB colour (useful as a fallback albedo)."""
        from .textures import srgb_to_linear

        m = srgb_to_linear(self.image).reshape(-1, 3).mean(axis=0)
        return (float(m[0]), float(m[1]), float(m[2]))


@dataclass(frozen=True, eq=False)
class Material:
    """A surface material (one per object).

    Attributes:
        name: label, for humans and debugging.
        kind: one of :data:`MATERIAL_KINDS`:
            ``diffuse`` (Lambertian: albedo / texture),
            ``plastic`` (rough dielectric coating over a diffuse base: albedo / texture,
            roughness, ior),
            ``conductor`` (rough metal: ``metal`` preset, roughness, specular_tint),
            ``dielectric`` (glass: ior, roughness; needs a closed mesh),
            ``emissive`` (area light: ``emission`` radiance; albedo is ignored),
            ``principled`` (Disney-style principled BSDF: albedo / texture as base colour,
            roughness or ``roughness_texture``, ``metallic``, ``specular``),
            ``thindielectric`` (a thin glass sheet such as a window pane: reflects like
            glass of ``ior`` and lets light through undeflected; works on open sheets).
        albedo: linear RGB diffuse reflectance in [0, 1] (diffuse, plastic), used when
            ``texture`` is None.
        texture: diffuse reflectance texture (sRGB uint8); replaces ``albedo``.  The object
            must then carry UVs.
        roughness: GGX alpha (0 = perfectly smooth) for plastic / conductor / dielectric.
        ior: interior index of refraction (exterior is air, 1.0) for plastic / dielectric.
        metal: Mitsuba-style conductor preset name (``"Al"``, ``"Cu"``, ``"Au"``, ``"Ag"``,
            ``"Cr"``, ...) or ``"none"`` for an ideal mirror (reflectance 1).
        specular_tint: linear RGB multiplier on the conductor's reflectance.
        emission: linear RGB radiance (W m^-2 sr^-1) emitted by ``emissive`` surfaces,
            from the front side (or both sides if ``two_sided``).
        two_sided: shade / emit on both sides of the surface (open sheets, area lights).
        metallic: principled only: 0 = dielectric base, 1 = metal.
        specular: principled only: strength of the dielectric specular lobe (0.5 = ior 1.5).
        roughness_texture: principled only: per-texel roughness (the texture's red channel
            read as raw values / 255, not sRGB-decoded); replaces ``roughness``.
        bump: optional height texture (red channel, raw / 255) perturbing the shading
            normal (Mitsuba ``bumpmap``); needs UVs like ``texture``.
        bump_scale: strength of ``bump`` (Mitsuba's ``scale``; 0 disables it).
    """

    name: str = "default"
    kind: str = "diffuse"
    albedo: _RGB = (0.5, 0.5, 0.5)
    texture: Texture | None = None
    roughness: float = 0.0
    ior: float = 1.5
    metal: str = "Al"
    specular_tint: _RGB = (1.0, 1.0, 1.0)
    emission: _RGB = (0.0, 0.0, 0.0)
    two_sided: bool = False
    metallic: float = 0.0
    specular: float = 0.5
    roughness_texture: Texture | None = None
    bump: Texture | None = None
    bump_scale: float = 0.0

    def __post_init__(self) -> None:
        if self.kind not in MATERIAL_KINDS:
            raise SceneError(f"material {self.name!r}: kind must be one of {MATERIAL_KINDS}, got {self.kind!r}")
        object.__setattr__(self, "albedo", _rgb(self.albedo, f"material {self.name!r}: albedo"))
        object.__setattr__(self, "specular_tint", _rgb(self.specular_tint, f"material {self.name!r}: specular_tint"))
        object.__setattr__(self, "emission", _rgb(self.emission, f"material {self.name!r}: emission"))
        if max(self.albedo) > 1.0:
            raise SceneError(f"material {self.name!r}: albedo must be in [0, 1], got {self.albedo}")
        for tname in ("texture", "roughness_texture", "bump"):
            t = getattr(self, tname)
            if t is not None and not isinstance(t, Texture):
                raise SceneError(f"material {self.name!r}: {tname} must be a scenes.Texture")
        for fname in ("metallic", "specular"):
            v = getattr(self, fname)
            if not (isinstance(v, (int, float)) and np.isfinite(v) and 0.0 <= v <= 1.0):
                raise SceneError(f"material {self.name!r}: {fname} must be in [0, 1], got {v!r}")
            object.__setattr__(self, fname, float(v))
        if not (isinstance(self.bump_scale, (int, float)) and np.isfinite(self.bump_scale) and self.bump_scale >= 0):
            raise SceneError(f"material {self.name!r}: bump_scale must be >= 0, got {self.bump_scale!r}")
        object.__setattr__(self, "bump_scale", float(self.bump_scale))
        if not (np.isfinite(self.roughness) and 0.0 <= self.roughness <= 1.0):
            raise SceneError(f"material {self.name!r}: roughness must be in [0, 1], got {self.roughness}")
        if not (np.isfinite(self.ior) and 1.0 <= self.ior <= 4.0):
            raise SceneError(f"material {self.name!r}: ior must be in [1, 4], got {self.ior}")
        if self.kind == "emissive" and max(self.emission) <= 0:
            raise SceneError(f"material {self.name!r}: an emissive material needs emission > 0")
        object.__setattr__(self, "roughness", float(self.roughness))
        object.__setattr__(self, "ior", float(self.ior))
        object.__setattr__(self, "two_sided", bool(self.two_sided))

    @property
    def is_textured(self) -> bool:
        """True when any texture (colour, roughness or bump) needs UVs."""
        return (
            self.texture is not None
            or self.roughness_texture is not None
            or (self.bump is not None and self.bump_scale > 0)
        )

    def to_dict(self) -> dict[str, Any]:
        """Plain-data view (textures replaced by digest and shape).  The fields added with the
        principled kind appear only when they differ from their defaults, so the digests of
        materials that do not use them are unchanged."""
        d = self._base_dict()
        for fname, default in (("metallic", 0.0), ("specular", 0.5), ("bump_scale", 0.0)):
            if getattr(self, fname) != default:
                d[fname] = getattr(self, fname)
        for tname in ("roughness_texture", "bump"):
            t = getattr(self, tname)
            if t is not None:
                d[tname] = t.summary()
        return d

    def _base_dict(self) -> dict[str, Any]:
        return {
            "name": self.name,
            "kind": self.kind,
            "albedo": self.albedo,
            "texture": None if self.texture is None else self.texture.summary(),
            "roughness": self.roughness,
            "ior": self.ior,
            "metal": self.metal,
            "specular_tint": self.specular_tint,
            "emission": self.emission,
            "two_sided": self.two_sided,
        }

    def digest(self) -> str:
        return _sha(_json_bytes(self.to_dict()))


@dataclass(frozen=True)
class SunLight:
    """A distant directional light (delta light; the disc size is informational).

    Attributes:
        direction: world-frame unit vector pointing from the scene **towards** the sun.
        irradiance: linear RGB irradiance, W m^-2, on a surface facing the sun.
        angular_diameter_deg: apparent diameter of the sun disc (0.53 for the real sun).
    """

    direction: tuple[float, float, float]
    irradiance: _RGB = (np.pi, np.pi, np.pi)
    angular_diameter_deg: float = 0.53
    kind: str = field(default="sun", init=False)

    def __post_init__(self) -> None:
        object.__setattr__(self, "direction", _unit3(self.direction, "sun light: direction"))
        object.__setattr__(self, "irradiance", _rgb(self.irradiance, "sun light: irradiance"))

    def to_dict(self) -> dict[str, Any]:
        return {
            "kind": self.kind,
            "direction": self.direction,
            "irradiance": self.irradiance,
            "angular_diameter_deg": float(self.angular_diameter_deg),
        }


@dataclass(frozen=True, eq=False)
class EnvironmentLight:
    """Light arriving from infinitely far away in every direction (sky / constant).

    Radiance seen in direction ``d`` is ``radiance * image(d)`` if ``image`` is given,
    else the constant ``radiance``.

    Attributes:
        radiance: linear RGB radiance W m^-2 sr^-1 (constant), or multiplier of ``image``.
        image: optional ``(H, W, 3) float32`` linear-radiance ERP image (see the module
            docstring for the ERP convention: centre column looks along +Z, row 0 up -Y).
        name: label ("sky", "constant", ...).
    """

    radiance: _RGB = (1.0, 1.0, 1.0)
    image: np.ndarray | None = field(default=None, repr=False)
    name: str = "environment"
    kind: str = field(default="environment", init=False)

    def __post_init__(self) -> None:
        object.__setattr__(self, "radiance", _rgb(self.radiance, "environment light: radiance"))
        if self.image is not None:
            img = np.ascontiguousarray(self.image, dtype=np.float32)
            if img.ndim != 3 or img.shape[2] != 3 or img.shape[1] != 2 * img.shape[0]:
                raise SceneError(f"environment light {self.name!r}: image must be (H, 2H, 3) float32, got {img.shape}")
            if not np.all(np.isfinite(img)) or np.any(img < 0):
                raise SceneError(f"environment light {self.name!r}: image must be finite and >= 0")
            img.setflags(write=False)
            object.__setattr__(self, "image", img)

    def to_dict(self) -> dict[str, Any]:
        return {
            "kind": self.kind,
            "name": self.name,
            "radiance": self.radiance,
            "image": None
            if self.image is None
            else {"shape": list(self.image.shape), "digest": _sha(self.image.tobytes())},
        }


@dataclass(frozen=True)
class PointLight:
    """An isotropic point light.

    Attributes:
        position: world position, metres.
        intensity: linear RGB radiant intensity, W sr^-1.
    """

    position: tuple[float, float, float]
    intensity: _RGB = (1.0, 1.0, 1.0)
    kind: str = field(default="point", init=False)

    def __post_init__(self) -> None:
        p = np.asarray(self.position, dtype=np.float64)
        if p.shape != (3,) or not np.all(np.isfinite(p)):
            raise SceneError(f"point light: position must be a finite 3-vector, got {self.position!r}")
        object.__setattr__(self, "position", (float(p[0]), float(p[1]), float(p[2])))
        object.__setattr__(self, "intensity", _rgb(self.intensity, "point light: intensity"))

    def to_dict(self) -> dict[str, Any]:
        return {"kind": self.kind, "position": self.position, "intensity": self.intensity}


@dataclass(frozen=True)
class SunSkyLight:
    """A physically based sun and clear sky (Hosek-Wilkie sky with a sun disc, Mitsuba's
    ``sunsky``): the sky's colour and brightness follow the sun's elevation and the haze.

    Attributes:
        sun_direction: world-frame unit vector pointing **towards** the sun (above the
            horizon: its -Y component must be > 0).
        turbidity: haze, 1 (very clear) .. 10 (hazy).
        ground_albedo: linear RGB albedo of the ground assumed by the sky model.
        sun_scale, sky_scale: multipliers of the sun's and the sky's radiance.
    """

    sun_direction: tuple[float, float, float]
    turbidity: float = 3.0
    ground_albedo: _RGB = (0.3, 0.3, 0.3)
    sun_scale: float = 1.0
    sky_scale: float = 1.0
    kind: str = field(default="sunsky", init=False)

    def __post_init__(self) -> None:
        d = _unit3(self.sun_direction, "sunsky light: sun_direction")
        if -d[1] <= 0:
            raise SceneError(f"sunsky light: the sun must be above the horizon (up is -Y), got {self.sun_direction!r}")
        object.__setattr__(self, "sun_direction", d)
        if not (np.isfinite(self.turbidity) and 1.0 <= self.turbidity <= 10.0):
            raise SceneError(f"sunsky light: turbidity must be in [1, 10], got {self.turbidity!r}")
        for f in ("sun_scale", "sky_scale"):
            v = getattr(self, f)
            if not (np.isfinite(v) and v >= 0):
                raise SceneError(f"sunsky light: {f} must be >= 0, got {v!r}")
            object.__setattr__(self, f, float(v))
        alb = _rgb(self.ground_albedo, "sunsky light: ground_albedo")
        if max(alb) > 1:
            raise SceneError(f"sunsky light: ground_albedo must be in [0, 1], got {self.ground_albedo!r}")
        object.__setattr__(self, "ground_albedo", alb)
        object.__setattr__(self, "turbidity", float(self.turbidity))

    def to_dict(self) -> dict[str, Any]:
        return {
            "kind": self.kind,
            "sun_direction": self.sun_direction,
            "turbidity": self.turbidity,
            "ground_albedo": self.ground_albedo,
            "sun_scale": self.sun_scale,
            "sky_scale": self.sky_scale,
        }


Light = Union[SunLight, EnvironmentLight, PointLight, SunSkyLight]  # noqa: UP007  (a runtime alias)


@dataclass(eq=False)
class SceneObject:
    """One object of a scene: a mesh with a transform, material, ids and tags.

    Attributes:
        name: unique within the scene (used in error messages).
        mesh: ``trimesh.Trimesh`` in object space (metres), built with ``process=False``.
            Vertices are duplicated at UV seams (do not merge them in place).
        material: the surface material.
        instance_id: 1..65535, unique within the scene (0 is reserved for sky / miss).
        semantic_class: a key of :data:`SEMANTIC_CLASSES`.
        to_world: ``(4, 4) float64`` object -> world affine transform, det > 0.
        tags: e.g. ``{"thin"}``, ``{"textureless"}``, ``{"glass"}``, ``{"mirror"}``,
            ``{"occluder"}``, ``{"enclosure"}`` (see :data:`KNOWN_TAGS`).
        uv: ``(V, 2) float32`` per-vertex texture coordinates (image-space convention,
            v down, wrap = repeat), or None.  Required when ``material.texture`` is set.
        normals: optional ``(V, 3) float32`` unit per-vertex shading normals in object
            space (smooth objects such as spheres); None = use flat face normals.
        watertight: promise that the mesh is closed and consistently wound once
            coincident vertices are welded, with outward normals (inward if tagged
            ``"enclosure"``).  Checked by :func:`scenes.validate.validate_scene`.
        analytic: optional exact shape the renderer may use instead of the mesh:
            ``{"type": "sphere" | "rectangle" | "cube", "matrix": 4x4 nested list,
            "flip_normals": bool}`` where ``matrix`` maps Mitsuba's canonical shape (unit
            sphere at the origin; rectangle [-1,1]^2 in z=0 with normal +z; cube [-1,1]^3)
            to **object** space, so its world transform is ``to_world @ matrix``.  The
            mesh remains the reference for validation (it approximates the shape).
            Analytic shapes use their own UV parametrisation.
    """

    name: str
    mesh: trimesh.Trimesh
    material: Material
    instance_id: int
    semantic_class: str = "object"
    to_world: np.ndarray = field(default_factory=lambda: np.eye(4), repr=False)
    tags: frozenset[str] = frozenset()
    uv: np.ndarray | None = field(default=None, repr=False)
    normals: np.ndarray | None = field(default=None, repr=False)
    watertight: bool = False
    analytic: dict[str, Any] | None = None

    def __post_init__(self) -> None:
        if not isinstance(self.mesh, trimesh.Trimesh):
            raise SceneError(f"object {self.name!r}: mesh must be a trimesh.Trimesh, got {type(self.mesh).__name__}")
        if not isinstance(self.material, Material):
            raise SceneError(f"object {self.name!r}: material must be a scenes.Material")
        self.to_world = np.array(self.to_world, dtype=np.float64)
        if self.to_world.shape != (4, 4):
            raise SceneError(f"object {self.name!r}: to_world must be 4x4, got shape {self.to_world.shape}")
        if isinstance(self.tags, str):
            raise SceneError(f"object {self.name!r}: tags must be a set of strings, not a string")
        self.tags = frozenset(str(t) for t in self.tags)
        if self.uv is not None:
            self.uv = np.ascontiguousarray(self.uv, dtype=np.float32)
        if self.normals is not None:
            self.normals = np.ascontiguousarray(self.normals, dtype=np.float32)
        self.instance_id = int(self.instance_id)

    @property
    def semantic_code(self) -> int:
        """uint16 code of :attr:`semantic_class` in :data:`SEMANTIC_CLASSES`."""
        try:
            return SEMANTIC_CLASSES[self.semantic_class]
        except KeyError:
            raise SceneError(
                f"object {self.name!r}: unknown semantic class {self.semantic_class!r}; "
                f"expected one of {sorted(SEMANTIC_CLASSES)}"
            ) from None

    def world_vertices(self) -> np.ndarray:
        """(V, 3) float64 vertices in the world frame."""
        v = np.asarray(self.mesh.vertices, dtype=np.float64)
        return v @ self.to_world[:3, :3].T + self.to_world[:3, 3]

    def world_mesh(self) -> trimesh.Trimesh:
        """A new ``Trimesh`` in world coordinates (same vertex order, ``process=False``)."""
        return trimesh.Trimesh(self.world_vertices(), np.asarray(self.mesh.faces), process=False)

    def world_bounds(self) -> np.ndarray:
        """(2, 3) world axis-aligned bounding box."""
        v = self.world_vertices()
        return np.stack([v.min(axis=0), v.max(axis=0)])

    def geometry_digest(self) -> str:
        """SHA-256 over world-space geometry, UVs, normals, ids, class and tags."""
        parts = [
            self.name.encode(),
            str(self.instance_id).encode(),
            self.semantic_class.encode(),
            _json_bytes(sorted(self.tags)),
            str(bool(self.watertight)).encode(),
            _json_bytes(self.analytic),
            _canon_floats(self.world_vertices()),
            np.ascontiguousarray(np.asarray(self.mesh.faces, dtype=np.int64)).tobytes(),
            b"" if self.uv is None else _canon_floats(self.uv, 6),
            b"" if self.normals is None else _canon_floats(self.normals, 6),
        ]
        return _sha(*parts)

    def memory_bytes(self) -> int:
        """Approximate bytes held by geometry arrays (textures not included)."""
        n = self.mesh.vertices.nbytes + self.mesh.faces.nbytes
        n += 0 if self.uv is None else self.uv.nbytes
        n += 0 if self.normals is None else self.normals.nbytes
        return int(n)


@dataclass(eq=False)
class Scene:
    """A complete scene: objects, lights, rig placement, bounds and exposure.

    Attributes:
        name: label (generator name, file stem, ...).
        objects: the objects; order is stable and part of the content hash.
        lights: non-geometric lights (sun, environment, point).  Area lights are
            emissive objects (see :meth:`area_lights`).
        rig_to_world: ``(4, 4) float64`` rigid transform from the rig frame to the world
            frame (identity for all generators: the rig is at the world origin).
        bounds: ``(2, 3)`` world AABB (min, max) in metres that all geometry lies in.
        film_gain: linear exposure multiplier applied to rendered radiance before
            quantisation (urban weathers change it).
        metadata: free-form provenance (generator name, params, source file).  Not hashed.
    """

    name: str
    objects: list[SceneObject] = field(default_factory=list)
    lights: list[Light] = field(default_factory=list)
    rig_to_world: np.ndarray = field(default_factory=lambda: np.eye(4))
    bounds: np.ndarray = field(default_factory=lambda: np.array([[-1e3] * 3, [1e3] * 3]))
    film_gain: float = 1.0
    metadata: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        self.rig_to_world = np.array(self.rig_to_world, dtype=np.float64)
        self.bounds = np.array(self.bounds, dtype=np.float64)
        self.film_gain = float(self.film_gain)
        self.objects = list(self.objects)
        self.lights = list(self.lights)

    # ----------------------------------------------------------------- queries
    def object(self, name: str) -> SceneObject:
        """The object called ``name`` (SceneError if absent)."""
        for o in self.objects:
            if o.name == name:
                return o
        raise SceneError(f"scene {self.name!r}: no object named {name!r}")

    def objects_with_tag(self, tag: str) -> list[SceneObject]:
        return [o for o in self.objects if tag in o.tags]

    def area_lights(self) -> list[SceneObject]:
        """Objects with an emissive material."""
        return [o for o in self.objects if o.material.kind == "emissive"]

    def instance_table(self) -> dict[int, tuple[str, str, int]]:
        """instance_id -> (object name, semantic class, semantic code)."""
        return {o.instance_id: (o.name, o.semantic_class, o.semantic_code) for o in self.objects}

    def textures(self) -> list[Texture]:
        """Distinct texture objects used by the scene (shared arrays counted once)."""
        seen: dict[int, Texture] = {}
        for o in self.objects:
            for t in (o.material.texture, o.material.roughness_texture, o.material.bump):
                if t is not None:
                    seen.setdefault(id(t), t)
        return list(seen.values())

    def memory_bytes(self) -> int:
        """Approximate memory of geometry + textures + environment images, in bytes."""
        n = sum(o.memory_bytes() for o in self.objects)
        n += sum(t.image.nbytes for t in self.textures())
        n += sum(li.image.nbytes for li in self.lights if isinstance(li, EnvironmentLight) and li.image is not None)
        return int(n)

    def world_bounds(self) -> np.ndarray:
        """(2, 3) AABB of all object geometry in the world frame."""
        if not self.objects:
            return np.zeros((2, 3))
        b = np.stack([o.world_bounds() for o in self.objects])
        return np.stack([b[:, 0].min(axis=0), b[:, 1].max(axis=0)])

    def camera_centres_world(self, centres_rig: np.ndarray) -> np.ndarray:
        """Map ``(N, 3)`` camera centres from the rig frame to the world frame."""
        c = np.asarray(centres_rig, dtype=np.float64).reshape(-1, 3)
        return c @ self.rig_to_world[:3, :3].T + self.rig_to_world[:3, 3]

    def n_faces(self) -> int:
        return int(sum(len(o.mesh.faces) for o in self.objects))

    def summary(self) -> str:
        """One-paragraph human summary."""
        cls: dict[str, int] = {}
        for o in self.objects:
            cls[o.semantic_class] = cls.get(o.semantic_class, 0) + 1
        lights = ", ".join(li.kind for li in self.lights) or "none"
        return (
            f"scene {self.name!r}: {len(self.objects)} objects ({self.n_faces()} faces; "
            + ", ".join(f"{k}={v}" for k, v in sorted(cls.items()))
            + f"), lights: {lights}, area lights: {len(self.area_lights())}, "
            f"film_gain={self.film_gain:g}, memory={self.memory_bytes() / 2**20:.1f} MiB"
        )

    # ----------------------------------------------------------------- hashing
    def hash_parts(self) -> dict[str, str]:
        """SHA-256 digests of the scene's parts.

        Keys: ``geometry`` (world geometry, UVs, ids, classes, tags, bounds),
        ``materials`` (materials and textures, per object), ``lights``, ``rig``
        (rig_to_world) and ``film`` (film_gain).
        """
        geo = _sha(
            _canon_floats(self.bounds),
            *[o.geometry_digest().encode() for o in self.objects],
        )
        mats = _sha(*[(o.name + ":" + o.material.digest()).encode() for o in self.objects])
        lights = _sha(*[_json_bytes(li.to_dict()) for li in self.lights])
        rig = _sha(_canon_floats(self.rig_to_world))
        film = _sha(repr(float(self.film_gain)).encode())
        return {"geometry": geo, "materials": mats, "lights": lights, "rig": rig, "film": film}

    def geometry_hash(self) -> str:
        """Hex SHA-256 of the geometry part only (see :meth:`hash_parts`)."""
        return self.hash_parts()["geometry"]

    def content_hash(self) -> str:
        """Hex SHA-256 over geometry, materials, textures, lights, rig and exposure.

        Stable across runs and processes for identical content (floats are rounded to
        1e-9 before hashing; metadata is not hashed).
        """
        parts = self.hash_parts()
        return _sha(*[f"{k}={parts[k]}".encode() for k in sorted(parts)])
