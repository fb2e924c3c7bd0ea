"""``things``: OmniThings-like crowded random objects around the rig, in a varying enclosure.

Every frame draws a new world: an enclosure (a box, an ellipsoid or a vertical cylinder; its nearest
wall ``enclosure_distance_min_m``..``enclosure_distance_max_m`` from the rig, log-uniform, with random
proportions, a random offset of its centre from the rig and a random yaw), and ``n_objects_min``..
``n_objects_max`` random objects (boxes, spheres / ellipsoids, cylinders, capsules, cones, tori, random
convex hulls, extruded star prisms; a share ``thin_fraction`` of thin rods and plates) in random
directions (uniform on the sphere). Each object's near side is drawn between ``distance_min_m`` (set it
to the rig's min depth: nearer surfaces are invalid ground truth) and the enclosure wall in its
direction, uniformly in inverse depth by default (``distance_sampling``), so the objects cover the whole
inverse-depth range of the rig; its size is ``size_ratio_min``..``size_ratio_max`` times that distance
(at most ``size_max_m``, and shrunk to stay ``enclosure_margin_m`` inside the wall), so near and far
objects subtend similar angles and crowd the view like OmniThings (defaults: objects cover about two
thirds of the valid ERP pixels, measured in docs/scenes.md). Random procedural textures (a share deliberately
textureless or glossy). Lit by a point light at the rig centre plus 1-3 random point lights (the
enclosure is closed, so environment light would not reach inside).

Random streams, in this order: the generator's stream gives first the seed of an appearance stream
(materials, textures, light intensities), then the enclosure (:func:`_draw_enclosure`), then the
objects one by one (:func:`_draw_object`: kind, shape, direction, distance, size, orientation), then
the light positions. The appearance stream alone feeds the materials, so ``texture_res`` and the
textureless / glossy draws never move the geometry.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .. import geometry as g
from ..model import PointLight, Scene, SceneError
from ..registry import GeneratorParams, param, register_generator
from ..validate import leaves_bounds
from ._common import SceneBuilder, loguniform

SHAPES = ("box", "sphere", "cylinder", "capsule", "cone", "torus", "hull", "extrusion")
ENCLOSURES = ("box", "ellipsoid", "cylinder")


@dataclass(frozen=True)
class ThingsParams(GeneratorParams):
    n_objects_min: int = param(60, "minimum number of objects", min=0, max=2000)
    n_objects_max: int = param(100, "maximum number of objects", min=0, max=2000)
    distance_min_m: float = param(
        1.65,
        "nearest distance of an object's surface from the rig centre, m (set it to the rig's min depth: "
        "the omnimvs-urban rig's is 1.65; raised to keep clearance_m from every camera)",
        min=0.0,
    )
    distance_sampling: str = param(
        "inverse",
        "distribution of the object distances between distance_min_m and the wall",
        choices=("inverse", "log", "uniform"),
    )
    size_ratio_min: float = param(0.5, "smallest object size (largest extent) over its distance", min=0.01, max=4.0)
    size_ratio_max: float = param(2.0, "largest object size (largest extent) over its distance", min=0.01, max=4.0)
    size_max_m: float = param(8.0, "largest object size (largest extent), m", min=0.01)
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
    enclosure_shapes: str = param(
        "all", "comma-separated subset of " + ",".join(ENCLOSURES) + " (or 'all'): the enclosure's shape per frame"
    )
    enclosure_distance_min_m: float = param(6.0, "nearest possible distance of the enclosure wall, m", min=1.0)
    enclosure_distance_max_m: float = param(40.0, "farthest nearest-wall distance of the enclosure, m", min=1.0)
    enclosure_margin_m: float = param(0.5, "gap kept between every object and the enclosure wall, m", min=0.0)

    def __post_init__(self) -> None:
        super().__post_init__()
        if self.n_objects_min > self.n_objects_max:
            raise self.fail("n_objects_min must be <= n_objects_max")
        if self.size_ratio_min > self.size_ratio_max:
            raise self.fail("size_ratio_min must be <= size_ratio_max")
        if self.enclosure_distance_min_m > self.enclosure_distance_max_m:
            raise self.fail("enclosure_distance_min_m must be <= enclosure_distance_max_m")
        if self.distance_min_m + self.enclosure_margin_m >= self.enclosure_distance_min_m:
            raise self.fail("distance_min_m + enclosure_margin_m must be < enclosure_distance_min_m")
        for key, names in (("shapes", SHAPES), ("enclosure_shapes", ENCLOSURES)):
            value = getattr(self, key)
            if value != "all":
                bad = [s for s in value.split(",") if s.strip() not in names]
                if bad or not value.strip():
                    raise self.fail(
                        f"parameter '{key}': unknown shape(s) {bad}; expected a comma-separated subset of "
                        f"{list(names)} or 'all'"
                    )

    def shape_list(self) -> list[str]:
        return list(SHAPES) if self.shapes == "all" else [s.strip() for s in self.shapes.split(",")]

    def enclosure_list(self) -> list[str]:
        if self.enclosure_shapes == "all":
            return list(ENCLOSURES)
        return [s.strip() for s in self.enclosure_shapes.split(",")]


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


def _sample_distance(p: ThingsParams, lo: float, hi: float, rng: np.random.Generator) -> float:
    """One distance in [lo, hi] m, distributed as ``distance_sampling`` says (one draw)."""
    u = float(rng.random())
    if p.distance_sampling == "uniform":
        return lo + u * (hi - lo)
    if p.distance_sampling == "log":
        return float(np.exp(np.log(lo) + u * (np.log(hi) - np.log(lo))))
    return float(1.0 / (1.0 / hi + u * (1.0 / lo - 1.0 / hi)))


@dataclass(frozen=True)
class _Enclosure:
    """The enclosure of one frame: shape, half extents (semi-axes) in its own frame, its centre and yaw
    relative to the rig (world = rig frame)."""

    kind: str
    half_m: np.ndarray  # (3,)
    centre_m: np.ndarray  # (3,)
    yaw_rad: float

    def to_world(self) -> np.ndarray:
        return g.translation(self.centre_m) @ g.rotation_y(self.yaw_rad)

    def reach_m(self, direction: np.ndarray) -> float:
        """Distance from the rig centre along the unit ``direction`` to the (ideal) wall."""
        r = g.rotation_y(-self.yaw_rad)[:3, :3]
        o, u = r @ (-self.centre_m), r @ direction
        h = self.half_m
        if self.kind == "box":
            with np.errstate(divide="ignore"):
                t = np.where(u != 0, (np.sign(u) * h - o) / u, np.inf)
            return float(t.min())
        if self.kind == "ellipsoid":
            a, b = u / h, o / h
            qa, qb, qc = a @ a, 2 * a @ b, b @ b - 1.0
            return float((-qb + np.sqrt(qb * qb - 4 * qa * qc)) / (2 * qa))
        # vertical cylinder: radius h[0], half height h[1]
        a2 = u[0] ** 2 + u[2] ** 2
        t_side = np.inf
        if a2 > 0:
            qb, qc = 2 * (o[0] * u[0] + o[2] * u[2]), o[0] ** 2 + o[2] ** 2 - h[0] ** 2
            t_side = (-qb + np.sqrt(qb * qb - 4 * a2 * qc)) / (2 * a2)
        t_cap = (np.sign(u[1]) * h[1] - o[1]) / u[1] if u[1] != 0 else np.inf
        return float(min(t_side, t_cap))

    def mesh(self):
        """Outward closed mesh in the enclosure's frame (the builder flips it inwards). The ellipsoid and
        the cylinder are inscribed polyhedra: their walls lie at most ~1.2 % inside the ideal surface."""
        if self.kind == "box":
            return g.box(2 * self.half_m)
        if self.kind == "ellipsoid":
            return g.transformed(g.sphere(1.0, 4), g.scaling(self.half_m))
        return g.cylinder(float(self.half_m[0]), 2 * float(self.half_m[1]), 64)


INSCRIBED = 0.985
"""Walls of the meshed ellipsoid / cylinder lie at least this fraction of the ideal reach away."""


def _draw_enclosure(p: ThingsParams, rng: np.random.Generator) -> _Enclosure:
    """Shape, nearest-wall distance D (log-uniform), proportions (each half extent D x 1-2), centre offset
    (up to 60 % of the slack per axis) and yaw: six draws, then three, three and one."""
    kinds = p.enclosure_list()
    kind = kinds[int(rng.integers(len(kinds)))]
    d = loguniform(rng, p.enclosure_distance_min_m, p.enclosure_distance_max_m)
    half = d * rng.uniform(1.0, 2.0, 3)
    if kind == "cylinder":
        half[2] = half[0]
    offset = rng.uniform(-0.6, 0.6, 3) * (half - d)
    if kind == "cylinder":
        offset[2] = rng.uniform(-0.6, 0.6) * (half[0] - d) * 0.7  # keep the horizontal offset inside
        offset[0] *= 0.7
    yaw = float(rng.uniform(0.0, 2 * np.pi))
    return _Enclosure(kind, half, offset, yaw)


def _draw_object(p: ThingsParams, enclosure: _Enclosure, keep_out_m: float, rng: np.random.Generator):
    """One object: (kind, centred mesh, uv mapping, smooth, to_world, tags), or None when the enclosure
    leaves no room in its direction. Draws, in order: thin?, (rod?), kind, shape parameters, direction,
    distance, size ratio, rotation; every object draws the same kinds of values whatever it becomes."""
    thin = bool(rng.random() < p.thin_fraction)
    rod = bool(rng.random() < 0.6)
    shapes = p.shape_list()
    kind = shapes[int(rng.integers(len(shapes)))]
    if thin and rod:
        mesh = g.cylinder(float(rng.uniform(0.004, 0.03)), 1.0, 12)
        kind, mapping, smooth = "rod", "cylindrical", False
    elif thin:
        mesh = g.box([1.0, rng.uniform(0.004, 0.02), rng.uniform(0.15, 1.0)])
        kind, mapping, smooth = "plate", "box", False
    else:
        mesh, mapping, smooth = _random_shape(kind, 1.0, rng)
    direction = rng.normal(size=3)
    direction /= np.linalg.norm(direction)
    near_lo = max(p.distance_min_m, keep_out_m)
    far = enclosure.reach_m(direction) * INSCRIBED - p.enclosure_margin_m
    near = _sample_distance(p, near_lo, max(far, near_lo), rng)
    ratio = loguniform(rng, p.size_ratio_min, p.size_ratio_max)
    rot = g.random_rotation(rng)
    if far <= near_lo:
        return None
    r_unit = float(np.linalg.norm(mesh.vertices, axis=1).max())  # bounding radius at size 1
    # thin rods and plates: their length is the size, their thickness stays in metres
    size = min(ratio * near, p.size_max_m, (far - near) / (2 * r_unit))
    if size <= 0.01:
        return None
    if kind in ("rod", "plate"):
        v = np.asarray(mesh.vertices) * np.array([size, 1.0, size]) if kind == "plate" else None
        if kind == "rod":
            v = np.asarray(mesh.vertices) * np.array([1.0, size, 1.0])
        mesh = type(mesh)(v, mesh.faces, process=False)
    else:
        mesh = g.transformed(mesh, g.scaling(size))
    r_bound = float(np.linalg.norm(mesh.vertices, axis=1).max())
    to_world = g.translation(direction * (near + r_bound)) @ rot
    tags = {"thin"} if thin else set()
    return kind, mesh, mapping, smooth, to_world, tags


@register_generator(
    "things",
    ThingsParams,
    "OmniThings-like crowd: 60-100 random textured objects spread over the whole inverse-depth range, "
    "in an enclosure whose shape and distance vary per frame",
)
def generate_things(p: ThingsParams, rng: np.random.Generator) -> Scene:
    look = np.random.default_rng(int(rng.integers(2**63)))  # appearance stream, drawn first
    b = SceneBuilder("things", look, p.texture_res, p.textureless_fraction)
    enclosure = _draw_enclosure(p, rng)
    keep_out = p.rig_radius_m + p.clearance_m + 0.02
    scene_bounds = _scene_bounds(enclosure)
    n = int(rng.integers(p.n_objects_min, p.n_objects_max + 1))
    for i in range(n):
        drawn = _draw_object(p, enclosure, keep_out, rng)
        if drawn is None or not _inside(drawn[1], drawn[4], scene_bounds):
            continue
        kind, mesh, mapping, smooth, to_world, tags = drawn
        _add_object(b, p, f"{kind}_{i}", kind, mesh, mapping, smooth, to_world, tags)
    enc_mat = b.material("enclosure", textured=True, res=min(2 * p.texture_res, 1024))
    b.add(
        "enclosure",
        enclosure.mesh(),
        enc_mat,
        "enclosure",
        enclosure.to_world(),
        tile_m=float(look.uniform(2.0, 8.0)),
        inward=True,
    )
    _add_lights(b, enclosure, look, rng)
    return b.build(
        scene_bounds,  # bounds_around([enc], SCENE_MARGIN_M), to the bit
        1.0,
        {
            "rig_radius_m": p.rig_radius_m,
            "clearance_m": p.clearance_m,
            "enclosure": enclosure.kind,
            "enclosure_half_m": [float(x) for x in enclosure.half_m],
        },
    )


SCENE_MARGIN_M = 1.0
"""The scene bounds are the enclosure's world box grown by this much."""


def _scene_bounds(enclosure: _Enclosure) -> np.ndarray:
    """(2, 3) world bounds of the scene: the enclosure's world box grown by SCENE_MARGIN_M, known before any
    object is drawn (the scene is built with them)."""
    v = np.asarray(g.transformed(enclosure.mesh(), enclosure.to_world()).vertices)
    return np.stack([v.min(axis=0) - SCENE_MARGIN_M, v.max(axis=0) + SCENE_MARGIN_M])


def _inside(mesh, to_world: np.ndarray, bounds: np.ndarray) -> bool:
    """Whether an object stays inside the scene bounds. An object is placed by its bounding sphere along one
    direction, and where that direction meets a wall obliquely the sphere can cross the wall beside it: the
    part beyond the wall is hidden from the rig (the enclosure is closed), but one reaching past the margin
    would make the scene invalid (the validator's own test, `leaves_bounds`), so such an object is left out.
    No random number is drawn here, so every scene that was valid before keeps its bytes."""
    return not leaves_bounds(np.asarray(g.transformed(mesh, to_world).vertices), bounds)


def _add_object(b: SceneBuilder, p: ThingsParams, name, kind, mesh, mapping, smooth, to_world, tags) -> None:
    """Material (appearance stream: glossy?, roughness, texture) and the object itself."""
    look = b.rng
    glossy = bool(look.random() < p.glossy_fraction)
    kw = {"roughness": float(look.uniform(0.05, 0.4))} if glossy else {}
    mat = b.material(name, kind="plastic" if glossy else "diffuse", **kw)
    thin = "thin" in tags
    if glossy:
        tags = tags | {"glossy"}
    extent = float(np.ptp(mesh.bounds, 0).max())
    b.add(
        name,
        mesh,
        mat,
        "thin" if thin else "object",
        to_world,
        tags,
        mapping=mapping,
        tile_m=float(look.uniform(0.2, 1.0)) * (1.0 if thin else max(1.0, extent)),
        smooth=smooth,
    )


def _add_lights(b: SceneBuilder, enclosure: _Enclosure, look: np.random.Generator, rng: np.random.Generator) -> None:
    """A "headlight" at the rig centre and 1-3 random ones inside the enclosure (relative units: a white
    surface at distance D from a light of intensity pi D^2 has radiance ~1). Count and positions from the
    geometry stream (its last draws), intensities from the appearance stream."""
    d = float(enclosure.half_m.min())
    b.lights.append(PointLight((0.0, 0.0, 0.0), (np.pi * 25.0,) * 3))
    for _ in range(int(rng.integers(1, 4))):
        local = rng.uniform(-0.5, 0.5, 3) * enclosure.half_m
        pos = enclosure.to_world() @ np.append(local, 1.0)
        b.lights.append(PointLight(tuple(pos[:3]), (float(np.pi * d * d * look.uniform(0.1, 0.4)),) * 3))
