"""Shared machinery for the built-in generators: a scene builder and small helpers."""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from typing import Any

import numpy as np
import trimesh

from ..geometry import flip, textured
from ..model import Light, Material, Scene, SceneError, SceneObject, Texture
from ..textures import random_color, random_texture, srgb_to_linear


class SceneBuilder:
    """Accumulates objects with unique names and sequential instance ids (1, 2, ...).

    Args:
        name: scene name.
        rng: the generator's random source (consumed in a fixed order => determinism).
        texture_res: procedural texture resolution (texels per side).
        textureless_fraction: probability that :meth:`material` returns an untextured
            (uniform colour) material, tagged ``textureless`` by :meth:`add`.
    """

    def __init__(
        self, name: str, rng: np.random.Generator, texture_res: int = 256, textureless_fraction: float = 0.0
    ) -> None:
        self.name = name
        self.rng = rng
        self.texture_res = int(texture_res)
        self.textureless_fraction = float(textureless_fraction)
        self.objects: list[SceneObject] = []
        self.lights: list[Light] = []
        self._names: set[str] = set()

    # ----------------------------------------------------------------- materials
    def texture(self, kinds: Sequence[str] | None = None, res: int | None = None, name: str | None = None) -> Texture:
        return random_texture(self.rng, res or self.texture_res, kinds, name=name)

    def material(
        self,
        name: str,
        kind: str = "diffuse",
        kinds: Sequence[str] | None = None,
        textured: bool | None = None,
        res: int | None = None,
        **kw: Any,
    ) -> Material:
        """A random material: textured with a random texture of ``kinds`` unless the
        textureless lottery (``textureless_fraction``) or ``textured=False`` says otherwise."""
        if textured is None:
            textured = bool(self.rng.random() >= self.textureless_fraction)
        if kind in ("diffuse", "plastic") and textured:
            return Material(name=name, kind=kind, texture=self.texture(kinds, res, name=name), **kw)
        if kind in ("diffuse", "plastic") and "albedo" not in kw:
            kw["albedo"] = tuple(float(x) for x in srgb_to_linear(random_color(self.rng)))
        return Material(name=name, kind=kind, **kw)

    # ----------------------------------------------------------------- objects
    def next_id(self) -> int:
        n = len(self.objects) + 1
        if n > 65535:
            raise SceneError(f"scene {self.name!r}: more than 65535 objects")
        return n

    def add(
        self,
        name: str,
        mesh: trimesh.Trimesh,
        material: Material,
        semantic_class: str,
        to_world: np.ndarray | None = None,
        tags: Iterable[str] = (),
        mapping: str = "box",
        tile_m: float = 1.0,
        axis: str = "y",
        smooth: bool = False,
        watertight: bool = True,
        inward: bool = False,
        analytic: dict[str, Any] | None = None,
    ) -> SceneObject:
        """Add an object; computes UVs when the material is textured.

        ``inward`` flips the winding (for enclosures the rig sits inside).
        """
        if name in self._names:
            raise SceneError(f"scene {self.name!r}: duplicate object name {name!r}")
        self._names.add(name)
        tags = set(tags)
        if inward:
            mesh = flip(mesh)
            tags.add("enclosure")
        uv = normals = None
        if material.is_textured:
            mesh, uv, normals = textured(mesh, mapping, tile_m, axis, smooth)
        elif smooth:
            normals = np.asarray(mesh.vertex_normals, dtype=np.float32)
        if material.kind in ("diffuse", "plastic", "principled") and not material.is_textured:
            tags.add("textureless")
        if material.kind == "emissive":
            tags.add("emissive")
        obj = SceneObject(
            name=name,
            mesh=mesh,
            material=material,
            instance_id=self.next_id(),
            semantic_class=semantic_class,
            to_world=np.eye(4) if to_world is None else to_world,
            tags=frozenset(tags),
            uv=uv,
            normals=normals,
            watertight=watertight,
            analytic=analytic,
        )
        self.objects.append(obj)
        return obj

    def build(
        self,
        bounds: np.ndarray | Sequence[Sequence[float]],
        film_gain: float = 1.0,
        metadata: dict[str, Any] | None = None,
    ) -> Scene:
        return Scene(
            name=self.name,
            objects=self.objects,
            lights=self.lights,
            bounds=np.asarray(bounds),
            film_gain=film_gain,
            metadata=dict(metadata or {}),
        )


def loguniform(rng: np.random.Generator, lo: float, hi: float) -> float:
    return float(np.exp(rng.uniform(np.log(lo), np.log(hi))))


def bounds_around(objects: Sequence[SceneObject], margin: float = 1.0) -> np.ndarray:
    """World AABB of ``objects`` grown by ``margin`` metres."""
    b = np.stack([o.world_bounds() for o in objects])
    return np.stack([b[:, 0].min(axis=0) - margin, b[:, 1].max(axis=0) + margin])


def unit(v: Sequence[float]) -> np.ndarray:
    a = np.asarray(v, dtype=np.float64)
    return a / np.linalg.norm(a)


def sun_direction(elevation_deg: float, azimuth_deg: float) -> np.ndarray:
    """Unit vector towards the sun: azimuth from +Z towards +X, elevation above the
    horizon (up is -Y)."""
    e, a = np.radians(elevation_deg), np.radians(azimuth_deg)
    return np.array([np.cos(e) * np.sin(a), -np.sin(e), np.cos(e) * np.cos(a)])
