"""``things``: OmniThings-like random object clutter around the rig.

10-40 random objects (boxes, spheres / ellipsoids, cylinders, capsules, cones, tori,
random convex hulls, extruded star prisms, thin rods and plates) at random directions
(uniform on the sphere) and distances 0.5-20 m, random sizes and orientations, random
procedural textures (a share deliberately textureless or glossy), inside a large
textured box enclosure.  Each object's distance is raised when needed so that its
surface stays ``clearance_m`` away from every camera of a rig of radius
``rig_radius_m``.  Lit by a point light at the rig centre plus 1-3 random point lights
(the enclosure is closed, so environment light would not reach inside).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .. import geometry as g
from ..model import PointLight, Scene, SceneError
from ..registry import GeneratorParams, param, register_generator
from ._common import SceneBuilder, bounds_around, loguniform

SHAPES = ("box", "sphere", "cylinder", "capsule", "cone", "torus", "hull", "extrusion")


@dataclass(frozen=True)
class ThingsParams(GeneratorParams):
    n_objects_min: int = param(10, "minimum number of objects", min=0, max=2000)
    n_objects_max: int = param(40, "maximum number of objects", min=0, max=2000)
    distance_min_m: float = param(
        0.5,
        "nearest object-centre distance from the rig centre, m (raised per object "
        "to keep clearance_m from every camera)",
        min=0.0,
    )
    distance_max_m: float = param(20.0, "farthest object-centre distance from the rig centre, m", min=0.1)
    distance_sampling: str = param(
        "log", "distance distribution between min and max", choices=("log", "inverse", "uniform")
    )
    size_min_m: float = param(0.3, "smallest object size (largest extent), m", min=0.01)
    size_max_m: float = param(4.0, "largest object size (largest extent), m", min=0.01)
    shapes: str = param(
        "all",
        "comma-separated subset of " + ",".join(SHAPES) + " (or 'all'); thin rods and "
        "plates are controlled by thin_fraction",
    )
    thin_fraction: float = param(0.15, "share of thin rods and plates among the objects", min=0.0, max=1.0)
    textureless_fraction: float = param(
        0.15, "share of deliberately textureless (uniform colour) objects", min=0.0, max=1.0
    )
    glossy_fraction: float = param(0.15, "share of rough-plastic (glossy) objects", min=0.0, max=1.0)
    enclosure_margin_m: float = param(5.0, "gap between the farthest object and the enclosure walls, m", min=0.5)

    def __post_init__(self) -> None:
        super().__post_init__()
        if self.n_objects_min > self.n_objects_max:
            raise SceneError("generator 'things': n_objects_min must be <= n_objects_max")
        if self.distance_min_m > self.distance_max_m:
            raise SceneError("generator 'things': distance_min_m must be <= distance_max_m")
        if self.size_min_m > self.size_max_m:
            raise SceneError("generator 'things': size_min_m must be <= size_max_m")
        if self.shapes != "all":
            bad = [s for s in self.shapes.split(",") if s.strip() not in SHAPES]
            if bad or not self.shapes.strip():
                raise SceneError(
                    f"generator 'things': parameter 'shapes': unknown shape(s) {bad}; expected a "
                    f"comma-separated subset of {list(SHAPES)} or 'all'"
                )

    def shape_list(self) -> list[str]:
        return list(SHAPES) if self.shapes == "all" else [s.strip() for s in self.shapes.split(",")]


def _fit(mesh, size: float):
    """Centre the bounding box on the origin and scale the largest extent to ``size``."""
    b = mesh.bounds
    mesh = g.transformed(mesh, g.translation(-(b[0] + b[1]) / 2))
    return g.transformed(mesh, g.scaling(size / float(np.ptp(b, axis=0).max())))


def _random_shape(kind: str, size: float, rng: np.random.Generator):
    """(welded mesh, uv mapping, smooth) for one random solid of largest extent ``size``."""
    if kind == "box":
        return _fit(g.box(rng.uniform(0.25, 1.0, 3)), size), "box", False
    if kind == "sphere":
        m = g.transformed(g.sphere(1.0, 3), g.scaling(rng.uniform(0.5, 1.0, 3)))
        return _fit(m, size), "spherical", True
    if kind == "cylinder":
        return _fit(g.cylinder(rng.uniform(0.15, 0.6), 1.0, 32), size), "cylindrical", False
    if kind == "capsule":
        return _fit(g.capsule(rng.uniform(0.15, 0.5), rng.uniform(0.2, 1.0)), size), "cylindrical", True
    if kind == "cone":
        return _fit(g.cone(rng.uniform(0.2, 0.6), 1.0, 32), size), "cylindrical", False
    if kind == "torus":
        return _fit(g.torus(1.0, rng.uniform(0.15, 0.5), 32, 16), size), "box", True
    if kind == "hull":
        pts = rng.normal(size=(int(rng.integers(8, 30)), 3)) * rng.uniform(0.4, 1.0, 3)
        return _fit(g.convex_hull(pts), size), "box", False
    if kind == "extrusion":
        n = int(rng.integers(3, 9))
        radii = np.tile([1.0, rng.uniform(0.35, 0.8)], n) * rng.uniform(0.85, 1.0, 2 * n)
        return _fit(g.extrude_star(radii, rng.uniform(0.2, 1.0)), size), "box", False
    raise SceneError(f"generator 'things': unknown shape {kind!r}")


def _sample_distance(p: ThingsParams, rng: np.random.Generator) -> float:
    lo, hi = max(p.distance_min_m, 1e-3), p.distance_max_m
    if p.distance_sampling == "uniform":
        return float(rng.uniform(lo, hi))
    if p.distance_sampling == "inverse":
        return float(1.0 / rng.uniform(1.0 / hi, 1.0 / lo))
    return loguniform(rng, lo, hi)


@register_generator(
    "things",
    ThingsParams,
    "OmniThings-like clutter: 10-40 random textured objects at 0.5-20 m inside a textured enclosure",
)
def generate_things(p: ThingsParams, rng: np.random.Generator) -> Scene:
    b = SceneBuilder("things", rng, p.texture_res, p.textureless_fraction)
    shapes = p.shape_list()
    n = int(rng.integers(p.n_objects_min, p.n_objects_max + 1))
    keep_out = p.rig_radius_m + p.clearance_m + 0.02
    for i in range(n):
        thin = bool(rng.random() < p.thin_fraction)
        tags: set[str] = set()
        if thin:
            tags.add("thin")
            if rng.random() < 0.6:  # rod
                mesh = g.cylinder(float(rng.uniform(0.004, 0.03)), float(rng.uniform(0.5, 3.0)), 12)
                kind, mapping, smooth = "rod", "cylindrical", False
            else:  # plate
                mesh = g.box([rng.uniform(0.3, 2.0), rng.uniform(0.004, 0.02), rng.uniform(0.3, 2.0)])
                kind, mapping, smooth = "plate", "box", False
        else:
            kind = shapes[int(rng.integers(len(shapes)))]
            mesh, mapping, smooth = _random_shape(kind, loguniform(rng, p.size_min_m, p.size_max_m), rng)
        rot = g.random_rotation(rng)
        direction = rng.normal(size=3)
        direction /= np.linalg.norm(direction)
        r_bound = float(np.linalg.norm(mesh.vertices, axis=1).max())
        # push the object out until no camera can be within clearance of it
        d = max(_sample_distance(p, rng), keep_out + r_bound)
        to_world = g.translation(direction * d) @ rot
        glossy = bool(rng.random() < p.glossy_fraction)
        kw = {"roughness": float(rng.uniform(0.05, 0.4))} if glossy else {}
        mat = b.material(f"{kind}_{i}", kind="plastic" if glossy else "diffuse", **kw)
        if glossy:
            tags.add("glossy")
        b.add(
            f"{kind}_{i}",
            mesh,
            mat,
            "thin" if thin else "object",
            to_world,
            tags,
            mapping=mapping,
            tile_m=float(rng.uniform(0.2, 1.0)) * (1.0 if thin else max(1.0, float(np.ptp(mesh.bounds, 0).max()))),
            smooth=smooth,
        )

    # enclosure: at least distance_max + margin, and clear of every object by the margin
    reach = np.full(3, p.distance_max_m)
    if b.objects:
        wb = bounds_around(b.objects, 0.0)
        reach = np.maximum(reach, np.abs(wb).max(axis=0))
    half = (reach + p.enclosure_margin_m) * rng.uniform(1.0, 1.4, 3)
    enc_mat = b.material("enclosure", textured=True, res=min(2 * p.texture_res, 1024))
    enc = b.add("enclosure", g.box(2 * half), enc_mat, "enclosure", tile_m=float(rng.uniform(2.0, 8.0)), inward=True)

    # lights: a "headlight" at the rig centre and 1-3 random ones (relative units: a white
    # surface at distance D from a light of intensity pi*D^2 has radiance ~1)
    ref = 0.5 * p.distance_max_m
    b.lights.append(PointLight((0.0, 0.0, 0.0), (np.pi * 25.0,) * 3))
    for _ in range(int(rng.integers(1, 4))):
        pos = rng.uniform(-0.8, 0.8, 3) * half
        b.lights.append(PointLight(tuple(pos), (float(np.pi * ref * ref * rng.uniform(0.3, 1.0)),) * 3))
    return b.build(bounds_around([enc], 1.0), 1.0, {"rig_radius_m": p.rig_radius_m, "clearance_m": p.clearance_m})
