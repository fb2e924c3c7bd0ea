"""``urban``: a street canyon under three weathers (Sunny / Cloudy / Sunset).

A straight street along Z: asphalt road with road markings (dashed centre line, edge or
parking lines, sometimes a zebra crossing), raised sidewalks, rows of box buildings on
both sides (random widths / heights / set-backs, textured facades with a grid of glossy
windows, occasional alleys), cross buildings closing both ends, street lamps, signs,
trees (trunk + noisy canopy), parked cars along the curbs and a few cars in the lanes.
The rig stands in the road at ``rig_height`` above the asphalt (world = rig frame, so
the road surface is at ``y = +rig height``).

``weather`` changes **only** the sun, the sky and ``film_gain``: the layout, materials
and textures are drawn before the lights, and the lights use a separate random stream,
so the three weathers of one seed share the geometry exactly (like OmniMVS's
Sunny / Cloudy / Sunset).  Street furniture that would come within ``clearance_m`` of a
camera is left out.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .. import geometry as g
from ..model import EnvironmentLight, Material, Scene, SceneError, SunLight
from ..registry import param, register_generator
from ..textures import make_texture, sky_image
from ..validate import default_rig_centres, min_distance_to_points
from ._common import SceneBuilder, bounds_around, sun_direction

WEATHERS = ("sunny", "cloudy", "sunset")
CURB = 0.15  # sidewalk height above the road, m


@dataclass
class UrbanParams:
    weather: str = param(
        "sunny", "lighting: sunny, cloudy or sunset (same layout for a seed)", choices=WEATHERS
    )
    street_length_m: float = param(120.0, "length of the street between the end buildings, m", min=20.0)
    road_width_min_m: float = param(7.0, "minimum road width (kerb to kerb), m", min=3.0)
    road_width_max_m: float = param(14.0, "maximum road width, m", min=3.0)
    sidewalk_width_min_m: float = param(2.0, "minimum sidewalk width, m", min=0.5)
    sidewalk_width_max_m: float = param(5.0, "maximum sidewalk width, m", min=0.5)
    building_height_min_m: float = param(6.0, "minimum building height, m", min=2.0)
    building_height_max_m: float = param(40.0, "maximum building height, m", min=2.0)
    building_width_min_m: float = param(6.0, "minimum building frontage, m", min=2.0)
    building_width_max_m: float = param(20.0, "maximum building frontage, m", min=2.0)
    lamp_spacing_m: float = param(20.0, "distance between street lamps along each side, m", min=4.0)
    tree_probability: float = param(0.5, "probability of a tree between two lamps", min=0.0, max=1.0)
    parked_car_probability: float = param(
        0.5, "probability that a parking slot is occupied", min=0.0, max=1.0
    )
    lane_cars_max: int = param(3, "maximum number of cars in the driving lanes", min=0, max=50)
    n_signs_max: int = param(4, "maximum number of traffic signs", min=0, max=50)
    rig_height_min_m: float = param(1.5, "minimum rig height above the road, m", min=0.2)
    rig_height_max_m: float = param(2.2, "maximum rig height above the road, m", min=0.2)
    textureless_fraction: float = param(0.1, "share of deliberately textureless surfaces", min=0.0, max=1.0)
    texture_res: int = param(256, "procedural texture resolution, texels per side", min=8, max=2048)
    rig_radius_m: float = param(0.6, "radius of the camera square around the rig centre, m", min=0.0)
    clearance_m: float = param(0.3, "minimum distance from any camera centre to geometry, m", min=0.0)

    def __post_init__(self) -> None:
        for a in ("road_width", "sidewalk_width", "building_height", "building_width", "rig_height"):
            if getattr(self, f"{a}_min_m") > getattr(self, f"{a}_max_m"):
                raise SceneError(f"generator 'urban': {a}_min_m must be <= {a}_max_m")
        if self.rig_height_min_m < self.clearance_m + 0.05:
            raise SceneError("generator 'urban': rig_height_min_m must exceed clearance_m + 0.05 (the road)")


def _bx(x0, x1, v0, v1, z0, z1):
    """Box spanning x0..x1, heights v0..v1 above the road (y = -v), z0..z1."""
    return g.box([x1 - x0, v1 - v0, z1 - z0], [(x0 + x1) / 2, -(v0 + v1) / 2, (z0 + z1) / 2])


def _windows_on_facade(rng, u0, u1, height, plane, side, axis):
    """Grid of window boxes on a vertical facade.

    The facade spans ``u0..u1`` along the horizontal ``axis`` ("z" or "x") at
    ``plane`` (the other horizontal coordinate); ``side`` = -1/+1 is the direction the
    facade faces.  Windows protrude 3 cm and sink 5 cm into the wall.
    """
    fh = rng.uniform(3.0, 3.6)
    cs = rng.uniform(2.2, 4.0)
    ww = rng.uniform(0.8, cs - 0.7)
    wh = rng.uniform(1.1, min(1.8, fh - 0.6))
    n_cols = int((u1 - u0 - 0.6) // cs)
    n_rows = int((height - 1.0) // fh)
    if n_cols < 1 or n_rows < 1:
        return None
    off = u0 + (u1 - u0 - n_cols * cs) / 2
    a, bb = plane + side * 0.03, plane - side * 0.05
    lo, hi = min(a, bb), max(a, bb)
    boxes = []
    for r in range(n_rows):
        v0 = 0.9 + r * fh
        if v0 + wh > height - 0.5:
            break
        for c in range(n_cols):
            c0 = off + c * cs + (cs - ww) / 2
            if axis == "z":
                boxes.append(_bx(lo, hi, v0, v0 + wh, c0, c0 + ww))
            else:
                boxes.append(_bx(c0, c0 + ww, v0, v0 + wh, lo, hi))
    return g.concat(boxes) if boxes else None


def _car(rng):
    L, W = rng.uniform(3.8, 4.8), rng.uniform(1.7, 1.9)
    top = rng.uniform(1.0, 1.15)
    body = g.concat(
        [
            _bx(-W / 2, W / 2, 0.3, top, -L / 2, L / 2),
            _bx(-W / 2 + 0.06, W / 2 - 0.06, top - 0.02, top + rng.uniform(0.4, 0.55), -L * 0.27, L * 0.22),
        ]
    )
    r = rng.uniform(0.3, 0.35)
    wheels = [
        g.transformed(
            g.cylinder(r, 0.22, 20, axis="x"), g.translation([sx * (W / 2 - 0.09), -r, sz * (L / 2 - 0.8)])
        )
        for sx in (-1, 1)
        for sz in (-1, 1)
    ]
    return body, g.concat(wheels), L


def _tree(rng):
    th = rng.uniform(2.6, 4.0)
    trunk = g.transformed(
        g.cylinder(rng.uniform(0.12, 0.2), th + 0.3, 12), g.translation([0, -(th + 0.3) / 2 + 0.1, 0])
    )
    R = rng.uniform(1.2, 2.2)
    canopy = g.sphere(1.0, 2)
    v = np.asarray(canopy.vertices) * R * rng.uniform(0.8, 1.2, (len(canopy.vertices), 1))
    v[:, 1] *= rng.uniform(0.7, 1.0)
    canopy = g.transformed(
        type(canopy)(v, canopy.faces, process=False), g.translation([0, -(th + 0.7 * R), 0])
    )
    return trunk, canopy


def _lamp(rng, side):
    """Street lamp standing at the local origin (base on the sidewalk), arm over the road
    (towards -side)."""
    h = rng.uniform(5.0, 8.0)
    hx = -side * rng.uniform(1.0, 2.0)
    pole = g.transformed(g.cylinder(0.07, h, 12), g.translation([0, -h / 2 + 0.1, 0]))
    arm = _bx(min(0.0, hx) - 0.02, max(0.0, hx) + 0.02, h - 0.35, h - 0.25, -0.04, 0.04)
    head = _bx(hx - 0.25, hx + 0.25, h - 0.45, h - 0.3, -0.12, 0.12)
    return g.concat([pole, arm, head])


@register_generator(
    "urban",
    UrbanParams,
    "street canyon with buildings, sidewalks, markings, poles, signs, trees, "
    "cars; weather=sunny|cloudy|sunset shares the layout",
)
def generate_urban(p: UrbanParams, rng: np.random.Generator) -> Scene:
    # A separate stream for the lights, drawn first, so the weather cannot perturb the layout.
    light_rng = np.random.default_rng(int(rng.integers(2**63)))
    b = SceneBuilder(f"urban_{p.weather}", rng, p.texture_res, p.textureless_fraction)
    L = p.street_length_m
    Wr = float(rng.uniform(p.road_width_min_m, p.road_width_max_m))
    Ws = float(rng.uniform(p.sidewalk_width_min_m, p.sidewalk_width_max_m))
    h_rig = float(rng.uniform(p.rig_height_min_m, p.rig_height_max_m))
    parking = Wr >= 9.0
    park_w = 2.2 if parking else 0.0
    keep = p.rig_radius_m + p.clearance_m + 0.2
    lo, hi = -Wr / 2 + park_w + keep, Wr / 2 - park_w - keep
    rig_x = float(rng.uniform(lo, hi)) if hi > lo else 0.0
    T = g.translation([-rig_x, h_rig, 0.0])  # street frame -> world (rig) frame
    centres_street = default_rig_centres(p.rig_radius_m) + np.array([rig_x, -h_rig, 0.0])
    margin = p.clearance_m + 0.05

    def clear(mesh) -> bool:
        d = min_distance_to_points(mesh.vertices, mesh.faces, centres_street, cutoff=margin)
        return bool(d.min() >= margin)

    end = L / 2 + 10.0  # cross street of 10 m before the end buildings
    deep = 30.0
    # realistic palettes for the large surfaces (random palettes elsewhere)
    grey = float(rng.uniform(0.12, 0.3))
    road_mat = Material(
        "asphalt",
        texture=make_texture(
            "noise",
            p.texture_res,
            rng,
            name="asphalt",
            cells=int(rng.integers(8, 33)),
            octaves=4,
            colors=([grey * 0.6] * 3, [min(1.0, grey * 1.8)] * 3),
        ),
    )
    pave = float(rng.uniform(0.45, 0.75))
    side_mat = Material(
        "pavement",
        texture=make_texture(
            ("tiles", "bricks")[int(rng.integers(2))],
            p.texture_res,
            rng,
            name="pavement",
            colors=([pave, pave * 0.97, pave * 0.93], [pave * 0.55] * 3),
        ),
    )
    b.add(
        "road",
        _bx(-Wr / 2, Wr / 2, -0.3, 0.0, -end, end),
        road_mat,
        "road",
        T,
        tile_m=float(rng.uniform(2, 5)),
    )
    for s, nm in ((-1, "left"), (1, "right")):
        x0, x1 = sorted((s * Wr / 2, s * (Wr / 2 + Ws + deep)))
        b.add(
            f"sidewalk_{nm}",
            _bx(x0, x1, -0.3, CURB, -end - deep, end + deep),
            side_mat,
            "sidewalk",
            T,
            tile_m=float(rng.uniform(1, 3)),
        )
    b.add(
        "crossing_street",
        _bx(-Wr / 2 + 0.001, Wr / 2 - 0.001, -0.3, CURB, end, end + deep),
        side_mat,
        "sidewalk",
        T,
        tile_m=2.0,
    )
    b.add(
        "crossing_street_back",
        _bx(-Wr / 2 + 0.001, Wr / 2 - 0.001, -0.3, CURB, -end - deep, -end),
        side_mat,
        "sidewalk",
        T,
        tile_m=2.0,
    )

    # ---- road markings (one object, white, 4 mm proud of the asphalt)
    marks = []
    z = -end + float(rng.uniform(0, 6))
    while z + 3 < end:
        marks.append(_bx(-0.06, 0.06, -0.005, 0.004, z, z + 3.0))
        z += 9.0
    line_x = Wr / 2 - (park_w if parking else 0.3)
    for s in (-1, 1):
        marks.append(_bx(s * line_x - 0.06, s * line_x + 0.06, -0.005, 0.004, -end, end))
    if rng.random() < 0.5:
        zc = float(rng.uniform(6, max(6.0, L / 3))) * (1 if rng.random() < 0.5 else -1)
        x = -Wr / 2 + 0.5
        while x + 0.5 < Wr / 2 - 0.4:
            marks.append(_bx(x, x + 0.5, -0.004, 0.005, zc, zc + 3.0))
            x += 1.0
    b.add(
        "road_markings", g.concat(marks), Material("road_paint", albedo=(0.8, 0.8, 0.78)), "road_marking", T
    )

    # ---- buildings along both sides, with window grids
    win_mat = Material("window_glass", kind="plastic", albedo=(0.02, 0.025, 0.03), roughness=0.02, ior=1.5)
    nb = 0

    # a pool of facade materials shared by the buildings keeps build time and memory low
    facades = [
        b.material(f"facade_{k}", kinds=("bricks", "noise", "perlin", "tiles", "stripes", "marble"))
        for k in range(8)
    ]

    def building(x0, x1, z0, z1, height, facade_axis, plane, side):
        nonlocal nb
        mat = facades[int(rng.integers(len(facades)))]
        b.add(
            f"building_{nb}",
            _bx(x0, x1, CURB - 0.05, height, z0, z1),
            mat,
            "building",
            T,
            tile_m=float(rng.uniform(2.0, 5.0)),
        )
        u0, u1 = (z0, z1) if facade_axis == "z" else (x0, x1)
        wins = _windows_on_facade(rng, u0, u1, height, plane, side, facade_axis)
        if wins is not None:
            b.add(f"building_{nb}_windows", wins, win_mat, "window", T, tags={"glossy"})
        nb += 1

    for s in (-1, 1):
        z = -L / 2
        while L / 2 - z > 0.5:
            w = min(float(rng.uniform(p.building_width_min_m, p.building_width_max_m)), L / 2 - z)
            setback = float(rng.uniform(0, 1.0)) if rng.random() < 0.4 else 0.0
            depth = float(rng.uniform(8, 16))
            height = float(rng.uniform(p.building_height_min_m, p.building_height_max_m))
            xf = s * (Wr / 2 + Ws + setback)
            x0, x1 = sorted((xf, xf + s * depth))
            building(x0, x1, z, z + w, height, "z", xf, -s)
            z += w
            if rng.random() < 0.2:
                z += float(rng.uniform(1.0, 4.0))  # an alley
    span = Wr / 2 + Ws + 16.0
    for s in (-1, 1):
        x = -span
        while span - x > 0.5:
            w = min(float(rng.uniform(p.building_width_min_m, p.building_width_max_m)), span - x)
            zf = s * (end + float(rng.uniform(0, 0.5)))
            z0, z1 = sorted((zf, zf + s * float(rng.uniform(8, 16))))
            building(
                x,
                x + w,
                z0,
                z1,
                float(rng.uniform(p.building_height_min_m, p.building_height_max_m)),
                "x",
                zf,
                -s,
            )
            x += w

    # ---- street lamps, trees, signs
    pole_mat = b.material(
        "lamp_paint", kind="plastic", textured=False, roughness=0.3, albedo=(0.05, 0.06, 0.06)
    )
    n_lamp = n_tree = 0
    bark = Material(
        "bark",
        texture=make_texture(
            "wood", p.texture_res, rng, name="bark", rings=12, colors=("#2e2118", "#6b5443")
        ),
    )
    leaves = Material(
        "leaves",
        texture=make_texture(
            "noise", p.texture_res, rng, name="leaves", cells=16, colors=("#1f3d14", "#7da346")
        ),
    )
    for s in (-1, 1):
        z0 = -L / 2 + float(rng.uniform(0, p.lamp_spacing_m))
        zs = np.arange(z0, L / 2, p.lamp_spacing_m)
        for zl in zs:
            m = g.transformed(_lamp(rng, s), g.translation([s * (Wr / 2 + 0.4), -CURB, zl]))
            if clear(m):
                b.add(f"lamp_{n_lamp}", m, pole_mat, "pole", T, tags={"thin"})
                n_lamp += 1
            if Ws >= 2.4 and rng.random() < p.tree_probability and zl + p.lamp_spacing_m / 2 < L / 2:
                trunk, canopy = _tree(rng)
                mt = g.translation([s * (Wr / 2 + Ws / 2), -CURB, zl + p.lamp_spacing_m / 2])
                trunk, canopy = g.transformed(trunk, mt), g.transformed(canopy, mt)
                if clear(trunk) and clear(canopy):
                    b.add(
                        f"tree_{n_tree}_trunk",
                        trunk,
                        bark,
                        "vegetation",
                        T,
                        mapping="cylindrical",
                        tile_m=0.5,
                    )
                    b.add(f"tree_{n_tree}_canopy", canopy, leaves, "vegetation", T, tile_m=1.0)
                    n_tree += 1
    sign_mat = b.material("signs", kinds=("stripes", "checker"), textured=True)
    for k in range(int(rng.integers(0, p.n_signs_max + 1))):
        s = 1 if rng.random() < 0.5 else -1
        zs = float(rng.uniform(-L / 2 + 5, L / 2 - 5))
        if abs((zs - (-L / 2)) % p.lamp_spacing_m) < 1.5:
            zs += 2.0
        hs = float(rng.uniform(2.2, 2.8))
        pole = g.transformed(g.cylinder(0.035, hs, 12), g.translation([0, -hs / 2 + 0.1, 0]))
        if rng.random() < 0.5:
            plate = g.transformed(g.cylinder(0.3, 0.03, 24, axis="z"), g.translation([0, -hs + 0.05, 0.045]))
        else:
            plate = _bx(-0.3, 0.3, hs - 0.35, hs + 0.25, 0.03, 0.06)
        m = g.transformed(g.concat([pole, plate]), g.translation([s * (Wr / 2 + 0.3), -CURB, zs]))
        if clear(m):
            b.add(f"sign_{k}", m, sign_mat, "sign", T, tags={"thin"}, mapping="planar", axis="z", tile_m=0.6)

    # ---- cars
    rubber = Material("tyre_rubber", albedo=(0.03, 0.03, 0.03))
    n_car = 0

    def car(cx, cz, yaw):
        nonlocal n_car
        body, wheels, _ = _car(rng)
        m = g.translation([cx, 0, cz]) @ g.rotation_y(yaw)
        body, wheels = g.transformed(body, m), g.transformed(wheels, m)
        paint = b.material(
            f"car_paint_{n_car}",
            kind="plastic",
            textured=bool(rng.random() < 0.15),
            kinds=("stripes", "noise"),
            roughness=float(rng.uniform(0.03, 0.2)),
        )
        if clear(body) and clear(wheels):
            b.add(f"car_{n_car}_body", body, paint, "vehicle", T, tags={"glossy"})
            b.add(f"car_{n_car}_wheels", wheels, rubber, "vehicle", T)
            n_car += 1

    if parking:
        for s in (-1, 1):
            zc = -L / 2 + float(rng.uniform(2, 6))
            while zc < L / 2 - 3:
                if rng.random() < p.parked_car_probability:
                    car(s * (Wr / 2 - 1.1), zc, 0.0 if rng.random() < 0.5 else np.pi)
                zc += float(rng.uniform(5.5, 7.0))
    lane_lo, lane_hi = -Wr / 2 + park_w + 1.0, Wr / 2 - park_w - 1.0
    for _ in range(int(rng.integers(0, p.lane_cars_max + 1))):
        zc = float(rng.uniform(8, max(8.0, L / 2 - 5))) * (1 if rng.random() < 0.5 else -1)
        cx = float(rng.uniform(lane_lo, lane_hi)) if lane_hi > lane_lo else 0.0
        car(cx, zc, float(rng.normal(0, 0.05)) + (0 if cx > 0 else np.pi))

    # ---- weather: only lights and exposure (from the separate light stream)
    azimuth, u = float(light_rng.uniform(0, 360)), float(light_rng.random())
    if p.weather == "sunny":
        sdir = sun_direction(35 + 30 * u, azimuth)
        b.lights.append(SunLight(tuple(sdir), (np.pi * 1.0, np.pi * 0.96, np.pi * 0.9)))
        sky = sky_image(
            64,
            zenith=(0.08, 0.16, 0.45),
            horizon=(0.4, 0.5, 0.7),
            ground=(0.12, 0.11, 0.1),
            sun_direction=sdir,
            glow=(0.6, 0.55, 0.45),
            glow_exponent=32,
        )
        gain = 1.0
    elif p.weather == "cloudy":
        sdir = sun_direction(35 + 30 * u, azimuth)
        sky = sky_image(
            64,
            zenith=(0.7, 0.72, 0.76),
            horizon=(0.55, 0.57, 0.6),
            ground=(0.12, 0.12, 0.12),
            sun_direction=sdir,
            glow=(0.15, 0.15, 0.15),
            glow_exponent=4,
            horizon_sharpness=0.8,
        )
        gain = 1.4
    else:  # sunset
        sdir = sun_direction(2 + 8 * u, azimuth)
        b.lights.append(SunLight(tuple(sdir), (np.pi * 0.75, np.pi * 0.38, np.pi * 0.14)))
        sky = sky_image(
            64,
            zenith=(0.05, 0.07, 0.18),
            horizon=(0.7, 0.38, 0.18),
            ground=(0.06, 0.05, 0.05),
            sun_direction=sdir,
            glow=(2.5, 1.1, 0.35),
            glow_exponent=12,
        )
        gain = 2.2
    b.lights.append(EnvironmentLight(radiance=(1.0, 1.0, 1.0), image=sky, name=f"sky_{p.weather}"))
    return b.build(
        bounds_around(b.objects, 1.0),
        gain,
        {
            "rig_radius_m": p.rig_radius_m,
            "clearance_m": p.clearance_m,
            "weather": p.weather,
            "road_width_m": Wr,
            "rig_height_m": h_rig,
        },
    )
