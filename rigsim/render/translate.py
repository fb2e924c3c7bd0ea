"""`scenes.Scene` -> Mitsuba scene, via `mi.load_dict` (no XML), in the RIG frame.

The renderer works in the rig frame of the frame being rendered: every vertex, light and environment
orientation is mapped by world_to_rig = inverse(scene.rig_to_world) here, once. The sensor's ray
table and every ground-truth ray cast then use the contract's rig-frame rays directly.

Translation rules (scenes.model documents the source conventions):

* meshes: `mi.Mesh` filled from the trimesh arrays (float64 transform, then float32), with per-vertex
  UVs and shading normals when the object has them; objects with an `analytic` description use
  Mitsuba's exact `sphere` / `rectangle` / `cube` (its `to_world` = world_to_rig @ to_world @ matrix);
* materials: diffuse -> `diffuse`; plastic -> `plastic` / `roughplastic` (GGX); conductor ->
  `conductor` / `roughconductor` (metal preset, tint); dielectric -> `dielectric` / `roughdielectric`;
  principled -> `principled` (base colour, roughness or a raw roughness bitmap, metallic, specular);
  thindielectric -> `thindielectric` (window panes); emissive -> black `diffuse` plus an `area`
  emitter. A material with a `bump` texture (and bump_scale > 0) wraps its BSDF in `bumpmap`
  (height = the texture's red channel, raw). `two_sided` wraps the BSDF in `twosided`;
  for an emissive two-sided object (Mitsuba's area lights emit from the front only) a second,
  flipped copy of the shape, BACK_OFFSET_M behind it, carries the back emitter (same object in the
  ground truth);
* textures: sRGB uint8 -> linear float32 (`scenes.textures.srgb_to_linear`) in a `bitmap` with
  `raw: true`, bilinear, wrap 'repeat'; a Texture shared by several materials is uploaded once;
* lights: sun -> `directional` (direction of travel = -direction towards the sun); environment image ->
  `envmap` (image x radiance), orientation below; constant environment -> `constant`; point -> `point`;
  sunsky -> `sunsky` (its local frame has +Z up, measured: zenith deep blue, black below the horizon;
  to_world = rig rotation @ SUNSKY_LOCAL_TO_SCENE, and its `sun_direction` is given in the rig frame,
  which Mitsuba maps into that local frame).

Environment orientation: Mitsuba's envmap looks up uv = (atan2(x, -z) / 2pi, acos(y) / pi) in its
local frame; the scene ERP convention has u = (lambda + pi) / 2pi with lambda from +Z towards +X and
row 0 looking up (-Y). local = diag(-1, -1, 1) @ scene direction maps one onto the other (tested).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np
import trimesh

from scenes import (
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
from scenes.textures import srgb_to_linear

ENVMAP_LOCAL_TO_SCENE = np.diag([-1.0, -1.0, 1.0, 1.0])
"""Mitsuba envmap local frame -> scene ERP frame (see the module docstring)."""

SUNSKY_LOCAL_TO_SCENE = np.array([[1.0, 0, 0, 0], [0, 0, -1.0, 0], [0, 1.0, 0, 0], [0, 0, 0, 1.0]])
"""Mitsuba sunsky local frame (+Z up) -> scene frame (up is -Y): a quarter turn about X (+Z -> -Y)."""

BACK_OFFSET_M = 1e-4
"""Distance between a two-sided emitter and its flipped back copy (0.1 mm). Coincident copies z-fight:
measured, 13 % of the pixels seeing such a panel from behind hit the front copy and came out black."""


def _analytic_back_offset(kind: str, to_rig: np.ndarray) -> np.ndarray:
    """Canonical-space transform that moves an analytic shape's back copy BACK_OFFSET_M behind it:
    a rectangle (z = 0, normal +z) moves to z < 0; a sphere or cube shrinks towards its centre."""
    scales = np.linalg.norm(to_rig[:3, :3], axis=0)  # world length of each canonical unit axis
    m = np.eye(4)
    if kind == "rectangle":
        m[2, 3] = -BACK_OFFSET_M / scales[2]
    else:
        m[:3, :3] *= 1.0 - BACK_OFFSET_M / scales.min()
    return m


@dataclass
class ShapeTable:
    """Maps the shape Mitsuba reports for a hit back to the scene object (index into scene.objects).

    instance_id, semantic_code: (n_objects,) uint16; thin_tag: (n_objects,) bool (tag 'thin').
    registry_lut: JIT variants: object index by Dr.Jit shape-registry id (-1 = none; id 0 = miss).
    by_shape_id: scalar variant: object index by Mitsuba shape id string.
    """

    names: list[str]
    instance_id: np.ndarray
    semantic_code: np.ndarray
    thin_tag: np.ndarray
    registry_lut: np.ndarray = field(default_factory=lambda: np.full(1, -1, np.int32))
    by_shape_id: dict[str, int] = field(default_factory=dict)

    @classmethod
    def from_scene(cls, scene: Scene) -> ShapeTable:
        return cls(
            names=[o.name for o in scene.objects],
            instance_id=np.array([o.instance_id for o in scene.objects], dtype=np.uint16),
            semantic_code=np.array([o.semantic_code for o in scene.objects], dtype=np.uint16),
            thin_tag=np.array(["thin" in o.tags for o in scene.objects], dtype=bool),
        )

    def lookup(self, object_index: np.ndarray, values: np.ndarray, miss_value=0) -> np.ndarray:
        """values[object_index] with `miss_value` where object_index < 0."""
        out = np.full(object_index.shape, miss_value, dtype=values.dtype)
        hit = object_index >= 0
        out[hit] = values[object_index[hit]]
        return out


@dataclass
class MitsubaScene:
    """A translated scene: the Mitsuba scene, the shape table and the frame it lives in."""

    scene: Any
    table: ShapeTable
    world_to_rig: np.ndarray
    film_gain: float
    source: Scene


def _shape_key(i: int, back: bool = False) -> str:
    return f"obj{i:05d}" + ("_back" if back else "")


def _rgb(value) -> dict[str, Any]:
    return {"type": "rgb", "value": [float(v) for v in value]}


class _Translator:
    def __init__(self, mi, scene: Scene, use_analytic: bool) -> None:
        self.mi = mi
        self.scene = scene
        self.use_analytic = use_analytic
        self.world_to_rig = np.linalg.inv(scene.rig_to_world)
        self._textures: dict[tuple[int, bool], Any] = {}
        self._bsdfs: dict[str, Any] = {}
        self._normal_maps: dict[tuple[int, float], Any] = {}

    # -- materials ---------------------------------------------------------------------------------
    def reflectance(self, mat: Material, obj: SceneObject) -> Any:
        if mat.texture is None:
            return _rgb(mat.albedo)
        self._needs_uv(obj, mat)
        return self.bitmap(mat.texture, colour=True)

    def bitmap(self, tex: Texture, colour: bool) -> Any:
        """A Mitsuba bitmap of `tex`, uploaded once: colour textures sRGB-decoded to linear RGB, data
        textures (roughness, height) as the raw red channel / 255."""
        key = (id(tex), colour)
        if key not in self._textures:
            if colour:
                data = np.ascontiguousarray(srgb_to_linear(tex.image), dtype=np.float32)
            else:
                data = np.ascontiguousarray(tex.image[..., :1], dtype=np.float32) / np.float32(255.0)
            self._textures[key] = self.mi.load_dict(
                {
                    "type": "bitmap",
                    "bitmap": self.mi.Bitmap(data),
                    "raw": True,
                    "filter_type": "bilinear",
                    "wrap_mode": "repeat",
                }
            )
        return self._textures[key]

    def normal_map(self, height: Texture, scale: float) -> Any:
        """A tangent-space normal map (raw bitmap, uploaded once) from a height texture: the slope along
        each texture axis is scale * resolution / 2 times the height difference per texel (wrapping)."""
        key = (id(height), scale)
        if key not in self._normal_maps:
            h = height.image[..., 0].astype(np.float32) / np.float32(255.0)
            k = np.float32(scale * h.shape[1] / 2.0)
            du = (np.roll(h, -1, axis=1) - np.roll(h, 1, axis=1)) * np.float32(0.5) * k
            dv = (np.roll(h, -1, axis=0) - np.roll(h, 1, axis=0)) * np.float32(0.5) * k
            n = np.stack([-du, dv, np.ones_like(h)], axis=-1)
            n /= np.linalg.norm(n, axis=-1, keepdims=True)
            data = np.ascontiguousarray(n * np.float32(0.5) + np.float32(0.5), dtype=np.float32)
            self._normal_maps[key] = self.mi.load_dict(
                {
                    "type": "bitmap",
                    "bitmap": self.mi.Bitmap(data),
                    "raw": True,
                    "filter_type": "bilinear",
                    "wrap_mode": "repeat",
                }
            )
        return self._normal_maps[key]

    def _needs_uv(self, obj: SceneObject, mat: Material) -> None:
        if obj.uv is None and not (self.use_analytic and obj.analytic):
            raise SceneError(f"object {obj.name!r}: material {mat.name!r} is textured but the object has no UVs")

    def bsdf(self, obj: SceneObject) -> dict[str, Any]:
        mat = obj.material
        rough = mat.roughness > 0
        if mat.kind == "diffuse":
            d: dict[str, Any] = {"type": "diffuse", "reflectance": self.reflectance(mat, obj)}
        elif mat.kind == "plastic":
            d = {
                "type": "roughplastic" if rough else "plastic",
                "diffuse_reflectance": self.reflectance(mat, obj),
                "int_ior": mat.ior,
                "ext_ior": 1.0,
            }
            if rough:
                d.update(distribution="ggx", alpha=mat.roughness)
        elif mat.kind == "conductor":
            d = {
                "type": "roughconductor" if rough else "conductor",
                "material": mat.metal,
                "specular_reflectance": _rgb(mat.specular_tint),
            }
            if rough:
                d.update(distribution="ggx", alpha=mat.roughness)
        elif mat.kind == "dielectric":
            d = {"type": "roughdielectric" if rough else "dielectric", "int_ior": mat.ior, "ext_ior": 1.0}
            if rough:
                d.update(distribution="ggx", alpha=mat.roughness)
            return d  # a dielectric is two-sided by nature
        elif mat.kind == "principled":
            if mat.roughness_texture is not None:
                self._needs_uv(obj, mat)
                roughness: Any = self.bitmap(mat.roughness_texture, colour=False)
            else:
                roughness = mat.roughness
            d = {
                "type": "principled",
                "base_color": self.reflectance(mat, obj),
                "roughness": roughness,
                "metallic": mat.metallic,
                "specular": mat.specular,
            }
        elif mat.kind == "thindielectric":
            return {"type": "thindielectric", "int_ior": mat.ior, "ext_ior": 1.0}
        elif mat.kind == "emissive":
            d = {"type": "diffuse", "reflectance": _rgb((0.0, 0.0, 0.0))}
        else:  # scenes.Material validates kind; this guards a future kind the renderer does not know
            raise SceneError(f"object {obj.name!r}: material kind {mat.kind!r} is not supported by rigsim.render")
        if mat.bump is not None and mat.bump_scale > 0 and mat.kind != "emissive":
            self._needs_uv(obj, mat)
            d = {"type": "normalmap", "normalmap": self.normal_map(mat.bump, mat.bump_scale), "bsdf": d}
        if mat.two_sided and mat.kind != "emissive":
            d = {"type": "twosided", "bsdf": d}
        return d

    # -- shapes ------------------------------------------------------------------------------------
    def loaded_bsdf(self, obj: SceneObject) -> Any:
        """The Mitsuba BSDF of obj's material, shared by every object with an equal material (Mitsuba's
        roughplastic precomputes tables for ~70 ms per instance; urban has 77 objects, 16 materials)."""
        key = obj.material.digest()
        if key not in self._bsdfs:
            self._bsdfs[key] = self.mi.load_dict(self.bsdf(obj))
        return self._bsdfs[key]

    def shape(self, i: int, obj: SceneObject, back: bool) -> Any:
        mi = self.mi
        bsdf = self.loaded_bsdf(obj)
        emitter = None
        if obj.material.kind == "emissive":
            emitter = mi.load_dict({"type": "area", "radiance": _rgb(obj.material.emission)})
        key = _shape_key(i, back)
        if self.use_analytic and obj.analytic is not None:
            kind = obj.analytic.get("type")
            if kind not in ("sphere", "rectangle", "cube"):
                raise SceneError(f"object {obj.name!r}: analytic type must be sphere, rectangle or cube, got {kind!r}")
            to_rig = self.world_to_rig @ obj.to_world @ np.asarray(obj.analytic.get("matrix", np.eye(4)), np.float64)
            if back:
                to_rig = to_rig @ _analytic_back_offset(kind, to_rig)
            d = {
                "type": kind,
                "id": key,
                "to_world": mi.ScalarTransform4f(to_rig.tolist()),
                "flip_normals": bool(obj.analytic.get("flip_normals", False)) != back,
                "bsdf": bsdf,
            }
            if emitter is not None:
                d["emitter"] = emitter
            return mi.load_dict(d)
        to_rig = self.world_to_rig @ obj.to_world
        verts = np.asarray(obj.mesh.vertices, np.float64) @ to_rig[:3, :3].T + to_rig[:3, 3]
        faces = np.asarray(obj.mesh.faces, np.int64)
        if len(faces) == 0:
            return None
        if back:
            faces = faces[:, ::-1]
            # behind the front copy by BACK_OFFSET_M, along the (area-weighted) vertex normals, so that a ray
            # from either side meets the copy that emits towards it first (coincident copies z-fight)
            verts = verts - BACK_OFFSET_M * trimesh.Trimesh(verts, faces[:, ::-1], process=False).vertex_normals
        props = mi.Properties()
        props["bsdf"] = bsdf
        if emitter is not None:
            props["emitter"] = emitter
        has_normals = obj.normals is not None
        has_uv = obj.uv is not None
        mesh = mi.Mesh(
            key, len(verts), len(faces), props=props, has_vertex_normals=has_normals, has_vertex_texcoords=has_uv
        )
        params = mi.traverse(mesh)
        params["vertex_positions"] = np.ascontiguousarray(verts, np.float32).ravel()
        params["faces"] = np.ascontiguousarray(faces, np.uint32).ravel()
        if has_normals:
            # normals transform with the inverse transpose; row vectors: n @ inv(M)
            n = np.asarray(obj.normals, np.float64) @ np.linalg.inv(to_rig[:3, :3])
            n /= np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-30)
            params["vertex_normals"] = np.ascontiguousarray(-n if back else n, np.float32).ravel()
        if has_uv:
            params["vertex_texcoords"] = np.ascontiguousarray(obj.uv, np.float32).ravel()
        params.update()
        return mesh

    # -- lights ------------------------------------------------------------------------------------
    def light(self, light) -> dict[str, Any]:
        r = self.world_to_rig[:3, :3]
        if isinstance(light, SunLight):
            travel = -(r @ np.asarray(light.direction, np.float64))
            return {"type": "directional", "direction": travel.tolist(), "irradiance": _rgb(light.irradiance)}
        if isinstance(light, SunSkyLight):
            rot = np.eye(4)
            rot[:3, :3] = r
            return {
                "type": "sunsky",
                "sun_direction": (r @ np.asarray(light.sun_direction, np.float64)).tolist(),
                "turbidity": light.turbidity,
                "albedo": _rgb(light.ground_albedo),
                "sun_scale": light.sun_scale,
                "sky_scale": light.sky_scale,
                "to_world": self.mi.ScalarTransform4f((rot @ SUNSKY_LOCAL_TO_SCENE).tolist()),
            }
        if isinstance(light, PointLight):
            pos = self.world_to_rig[:3, :3] @ np.asarray(light.position) + self.world_to_rig[:3, 3]
            return {"type": "point", "position": pos.tolist(), "intensity": _rgb(light.intensity)}
        if isinstance(light, EnvironmentLight):
            if light.image is None:
                return {"type": "constant", "radiance": _rgb(light.radiance)}
            image = np.ascontiguousarray(light.image * np.asarray(light.radiance, np.float32), np.float32)
            rot = np.eye(4)
            rot[:3, :3] = r
            return {
                "type": "envmap",
                "bitmap": self.mi.Bitmap(image),
                "to_world": self.mi.ScalarTransform4f((rot @ ENVMAP_LOCAL_TO_SCENE).tolist()),
            }
        raise SceneError(f"scene {self.scene.name!r}: unsupported light {type(light).__name__}")

    def build(self) -> tuple[dict[str, Any], list[tuple[str, int]]]:
        d: dict[str, Any] = {"type": "scene"}
        keys: list[tuple[str, int]] = []
        for i, obj in enumerate(self.scene.objects):
            backs = [False, True] if (obj.material.kind == "emissive" and obj.material.two_sided) else [False]
            for back in backs:
                shape = self.shape(i, obj, back)
                if shape is not None:
                    d[_shape_key(i, back)] = shape
                    keys.append((_shape_key(i, back), i))
        envs = [li for li in self.scene.lights if isinstance(li, (EnvironmentLight, SunSkyLight))]
        if len(envs) > 1:
            raise SceneError(
                f"scene {self.scene.name!r}: Mitsuba allows one environment light (an environment "
                f"or a sunsky), got {len(envs)}"
            )
        for j, light in enumerate(self.scene.lights):
            d[f"light{j:03d}"] = self.light(light)
        return d, keys


def scene_to_mitsuba(scene: Scene, use_analytic: bool = True) -> MitsubaScene:
    """Translate `scene` (see the module docstring) and load it in the active Mitsuba variant."""
    from .variant import mitsuba

    mi = mitsuba()
    tr = _Translator(mi, scene, use_analytic)
    d, keys = tr.build()
    mi_scene = mi.load_dict(d)
    table = ShapeTable.from_scene(scene)
    key_to_obj = dict(keys)
    if mi.variant().startswith("scalar"):
        table.by_shape_id = {s.id(): key_to_obj[s.id()] for s in mi_scene.shapes() if s.id() in key_to_obj}
    else:
        import drjit as dr

        pairs = []
        for s in mi_scene.shapes():
            if s.id() in key_to_obj:
                reg = int(np.asarray(dr.reinterpret_array(mi.UInt32, mi.ShapePtr(s)))[0])
                pairs.append((reg, key_to_obj[s.id()]))
        lut = np.full(max([p[0] for p in pairs], default=0) + 1, -1, dtype=np.int32)
        for reg, idx in pairs:
            lut[reg] = idx
        table.registry_lut = lut
    return MitsubaScene(mi_scene, table, tr.world_to_rig, scene.film_gain, scene)


__all__ = ["MitsubaScene", "ShapeTable", "scene_to_mitsuba", "ENVMAP_LOCAL_TO_SCENE", "SUNSKY_LOCAL_TO_SCENE"]
