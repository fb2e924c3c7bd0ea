"""``analytic``: spheres, planes and boxes at exact distances, for the renderer's tests.

Shapes (``shape``):

* ``sphere``: the rig at the centre of an inward-facing sphere of radius
  ``sphere_radius_m`` (depth from the rig centre is exactly the radius).
* ``box``: an inward-facing box room with half extents ``box_half_extents_m`` centred on
  the rig.
* ``planes``: an open floor plane ``floor_distance_m`` below the rig (y = +d) and a wall
  plane ``wall_distance_m`` in front (z = +d), both facing the rig, lit by a constant
  environment.
* ``spheres``: a solid sphere (``object_sphere_*``) inside the inward sphere.

Every object carries an ``analytic`` description (Mitsuba canonical shape + matrix) so a
renderer can use the exact surface; the meshes approximate them (icospheres with
``subdivisions``; boxes and planes are exact).  Textures are checkerboards (or uniform
grey with ``textured=false``) whose two colours are drawn from the rng: the geometry is the
same for every seed, the appearance is not.  Interiors are lit by a point light at the rig centre
(intensity ``pi R^2`` so a white wall at distance R has radiance ~1).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .. import geometry as g
from ..model import EnvironmentLight, Material, PointLight, Scene, SceneError
from ..registry import GeneratorParams, param, register_generator
from ..textures import make_texture, random_color
from ._common import SceneBuilder, bounds_around


@dataclass(frozen=True)
class AnalyticParams(GeneratorParams):
    shape: str = param("sphere", "which analytic scene", choices=("sphere", "box", "planes", "spheres"))
    sphere_radius_m: float = param(5.0, "radius of the enclosing sphere, m", min=0.01)
    box_half_extents_m: tuple[float, float, float] = param((4.0, 2.0, 6.0), "half extents (x, y, z) of the box room, m")
    floor_distance_m: float = param(1.5, "distance from the rig centre down to the floor plane, m", min=0.0)
    wall_distance_m: float = param(3.0, "distance from the rig centre to the wall plane in front, m", min=0.0)
    plane_size_m: float = param(40.0, "side length of each plane, m", min=0.01)
    object_sphere_center_m: tuple[float, float, float] = param((0.0, 0.0, 3.0), "centre of the solid sphere, m")
    object_sphere_radius_m: float = param(1.0, "radius of the solid sphere, m", min=0.001)
    subdivisions: int = param(5, "icosphere subdivisions of the sphere meshes (5 = 20480 faces)", min=1, max=7)
    textured: bool = param(True, "checkerboard textures (false: uniform grey)")
    checks: int = param(16, "checkerboard squares around a sphere / across a plane", min=1, max=256)
    texture_res: int = param(256, "texture resolution, texels per side", min=8, max=4096)

    def __post_init__(self) -> None:
        super().__post_init__()
        if min(self.box_half_extents_m) <= 0:
            raise SceneError("generator 'analytic': box_half_extents_m must be positive")


def _sphere_analytic(center, radius: float, flip: bool) -> dict:
    m = g.translation(center) @ g.scaling(radius)
    return {"type": "sphere", "matrix": m.tolist(), "flip_normals": bool(flip)}


@register_generator("analytic", AnalyticParams, "exact spheres, planes and boxes at known distances (renderer tests)")
def generate_analytic(p: AnalyticParams, rng: np.random.Generator) -> Scene:
    b = SceneBuilder(f"analytic_{p.shape}", rng, p.texture_res, 0.0)

    def mat(name: str) -> Material:
        if not p.textured:
            return Material(name, albedo=(0.5, 0.5, 0.5))
        # 2 squares per texture tile: the tile count below is checks / 2.  The colours come
        # from the rng (the geometry never does), so seeds differ only in appearance.
        c0 = random_color(rng, (0.0, 0.8), (0.1, 0.35))
        c1 = random_color(rng, (0.0, 0.8), (0.7, 0.95))
        tex = make_texture("checker", p.texture_res, rng, name=name, n=2, colors=(c0.tolist(), c1.tolist()))
        return Material(name, texture=tex)

    R = p.sphere_radius_m
    if p.shape in ("sphere", "spheres"):
        tile = 2 * np.pi * R / max(p.checks / 2, 1)
        b.add(
            "sphere",
            g.sphere(R, p.subdivisions),
            mat("sphere"),
            "enclosure",
            mapping="spherical",
            tile_m=tile,
            smooth=True,
            inward=True,
            analytic=_sphere_analytic((0, 0, 0), R, True),
        )
        ref = R
    if p.shape == "spheres":
        r, c = p.object_sphere_radius_m, np.asarray(p.object_sphere_center_m)
        if np.linalg.norm(c) + r >= R:
            raise SceneError("generator 'analytic': the object sphere must lie inside the enclosing sphere")
        tile = 2 * np.pi * r / max(p.checks / 2, 1)
        b.add(
            "object_sphere",
            g.sphere(r, p.subdivisions),
            mat("object_sphere"),
            "object",
            g.translation(c),
            mapping="spherical",
            tile_m=tile,
            smooth=True,
            analytic=_sphere_analytic((0, 0, 0), r, False),
        )
    if p.shape == "box":
        he = np.asarray(p.box_half_extents_m)
        # the mesh is the canonical cube [-1, 1]^3; the half extents live in to_world
        b.add(
            "box",
            g.box([2.0, 2.0, 2.0]),
            mat("box"),
            "enclosure",
            g.scaling(he),
            tile_m=4.0 / max(p.checks / 2, 1),
            inward=True,
            analytic={"type": "cube", "matrix": np.eye(4).tolist(), "flip_normals": True},
        )
        ref = float(he.max())
    if p.shape == "planes":
        s = p.plane_size_m / 2
        tile = 2.0 / max(p.checks / 2, 1)
        rect = {"type": "rectangle", "matrix": np.eye(4).tolist(), "flip_normals": False}
        floor = g.translation([0, p.floor_distance_m, 0]) @ g.rotation_x(np.pi / 2) @ g.scaling([s, s, 1])
        wall = g.translation([0, 0, p.wall_distance_m]) @ g.rotation_y(np.pi) @ g.scaling([s, s, 1])
        b.add(
            "floor_plane",
            g.rectangle(2, 2),
            mat("floor_plane"),
            "floor",
            floor,
            mapping="planar",
            axis="z",
            tile_m=tile,
            watertight=False,
            analytic=rect,
        )
        b.add(
            "wall_plane",
            g.rectangle(2, 2),
            mat("wall_plane"),
            "wall",
            wall,
            mapping="planar",
            axis="z",
            tile_m=tile,
            watertight=False,
            analytic=rect,
        )
        b.lights.append(EnvironmentLight((1.0, 1.0, 1.0), name="constant"))
    else:
        b.lights.append(PointLight((0.0, 0.0, 0.0), (float(np.pi * ref * ref),) * 3))
    return b.build(
        bounds_around(b.objects, 1.0),
        1.0,
        {"rig_radius_m": p.rig_radius_m, "clearance_m": p.clearance_m, "shape": p.shape},
    )
