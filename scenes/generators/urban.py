"""``urban``: a street canyon under three weathers (Sunny / Cloudy / Sunset).

A straight street along Z: worn asphalt with patches and cracks, lane markings (dashed centre
line, edge or parking lines, sometimes a zebra crossing), concrete curbs and paved sidewalks,
rows of buildings on both sides (brick, concrete-panel or plaster facades from
:mod:`scenes.materials`; a grid of framed windows with sills whose glass panes reflect the sky and
show a dim interior behind them, a door, shop windows on some ground floors, floor ledges and a
roof cornice; occasional alleys), cross buildings closing both ends, street furniture (lamp posts,
signs on poles, traffic lights at the crossing, bins, benches, bollards), trees (bark trunk, leaf
canopy of several clumps, grass pit) and parked cars with glass cabins along the curbs plus a few
cars in the lanes. The rig stands in the road at ``rig_height`` above the asphalt (world = rig
frame, so the road surface is at ``y = +rig height``).

Lighting: ``sunny`` and ``sunset`` use a physically based sun and sky (Mitsuba's ``sunsky``: the
sky's colour follows the sun's elevation, 35-65 degrees for sunny, 3-10 for sunset, with soft sky
shadows); ``cloudy`` uses an overcast sky (CIE overcast luminance, grey) with no sun.

``weather`` changes **only** the lights and ``film_gain``: the layout, materials and textures are
drawn before the lights, and the lights use a separate random stream, so the three weathers of one
seed share the geometry and materials exactly (like OmniMVS's Sunny / Cloudy / Sunset). Street
furniture that would come within ``clearance_m`` of a camera is left out.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from .. import geometry as g
from ..materials import TILE_M, make_material, palette_colour
from ..model import EnvironmentLight, Material, Scene, SceneError, SunSkyLight
from ..registry import GeneratorParams, param, register_generator
from ..textures import parse_color, sky_image, srgb_to_linear
from ..validate import default_rig_centres, min_distance_to_points
from ._common import SceneBuilder, bounds_around, sun_direction

WEATHERS = ("sunny", "cloudy", "sunset")
CURB = 0.15  # sidewalk height above the road, m
CURB_W = 0.2  # width of the curb stones, m

#: film gain per weather: maps the sunsky's physical radiance (and the overcast sky's) to the
#: exposure of the OmniMVS frames (measured: mean sRGB luma of the valid pixels near the Sunny frame's)
FILM_GAIN = {"sunny": 9.0, "cloudy": 1.2, "sunset": 16.0}

_CAR_COLOURS = ("#d9d9d6", "#a7a9ab", "#1f2124", "#5b5e62", "#23324a", "#7a1e1e", "#e3e0d8", "#3b4d3c")


@dataclass(frozen=True)
class UrbanParams(GeneratorParams):
    weather: str = param("sunny", "lighting: sunny, cloudy or sunset (same layout for a seed)", choices=WEATHERS)
    street_length_m: float = param(120.0, "length of the street between the end buildings, m", min=20.0)
    road_width_min_m: float = param(7.0, "minimum road width (kerb to kerb), m", min=3.0)
    road_width_max_m: float = param(14.0, "maximum road width, m", min=3.0)
    sidewalk_width_min_m: float = param(2.0, "minimum sidewalk width, m", min=0.5)
    sidewalk_width_max_m: float = param(5.0, "maximum sidewalk width, m", min=0.5)
    building_height_min_m: float = param(9.0, "minimum building height, m (three storeys)", min=2.0)
    building_height_max_m: float = param(40.0, "maximum building height, m", min=2.0)
    building_width_min_m: float = param(6.0, "minimum building frontage, m", min=2.0)
    building_width_max_m: float = param(20.0, "maximum building frontage, m", min=2.0)
    lamp_spacing_m: float = param(20.0, "distance between street lamps along each side, m", min=4.0)
    tree_probability: float = param(0.5, "probability of a tree between two lamps", min=0.0, max=1.0)
    parked_car_probability: float = param(0.5, "probability that a parking slot is occupied", min=0.0, max=1.0)
    lane_cars_max: int = param(3, "maximum number of cars in the driving lanes", min=0, max=50)
    n_signs_max: int = param(4, "maximum number of traffic signs", min=0, max=50)
    n_furniture_max: int = param(12, "maximum number of bins, benches and bollard rows", min=0, max=100)
    rig_height_min_m: float = param(1.4, "minimum rig height above the road, m", min=0.2)
    rig_height_max_m: float = param(3.0, "maximum rig height above the road, m", min=0.2)
    rig_heading: bool = param(True, "turn the rig to a random heading (false: facing along the street)")
    rig_travel_m: float = param(30.0, "the rig stands up to this far from the street's middle, along it, m", min=0.0)
    setback_max_m: float = param(4.0, "largest setback of a building behind the sidewalk, m", min=0.0)
    intersection_probability: float = param(
        0.3, "probability of a cross street (a 8-16 m gap in both rows of buildings, 18 m deep)", min=0.0, max=1.0
    )
    square_probability: float = param(
        0.2, "probability of an open square (a 15-35 m gap on one side, buildings 8-18 m back)", min=0.0, max=1.0
    )
    textureless_fraction: float = param(
        0.1, "share of facades painted in one flat colour (deliberately textureless)", min=0.0, max=1.0
    )
    texture_res: int = param(512, "procedural texture resolution, texels per side", min=64, max=2048)

    def __post_init__(self) -> None:
        super().__post_init__()
        for a in ("road_width", "sidewalk_width", "building_height", "building_width", "rig_height"):
            if getattr(self, f"{a}_min_m") > getattr(self, f"{a}_max_m"):
                raise SceneError(f"generator 'urban': {a}_min_m must be <= {a}_max_m")
        if self.rig_height_min_m < self.clearance_m + 0.05:
            raise SceneError("generator 'urban': rig_height_min_m must exceed clearance_m + 0.05 (the road)")


def _lin(srgb) -> tuple[float, float, float]:
    """Linear RGB albedo of an sRGB colour."""
    c = srgb_to_linear(np.asarray(srgb, dtype=np.float32))
    return (float(c[0]), float(c[1]), float(c[2]))


def _bx(x0, x1, v0, v1, z0, z1):
    """Box spanning x0..x1, heights v0..v1 above the road (y = -v), z0..z1."""
    return g.box([x1 - x0, v1 - v0, z1 - z0], [(x0 + x1) / 2, -(v0 + v1) / 2, (z0 + z1) / 2])


class _Facade:
    """Collects boxes given in facade coordinates (u along the facade, v up from the road, w out of
    the wall) and turns them into street-frame boxes. The facade lies at ``plane`` on the axis
    across ``axis`` ("z": a facade along the street, "x": a facade across it), facing ``side``."""

    def __init__(self, plane: float, side: int, axis: str) -> None:
        self.plane, self.side, self.axis = plane, side, axis
        self.groups: dict[str, list[tuple[float, ...]]] = {}

    def add(self, group: str, u0, u1, v0, v1, w0, w1) -> None:
        self.groups.setdefault(group, []).append((u0, u1, v0, v1, w0, w1))

    def mesh(self, group: str):
        b = np.asarray(self.groups.get(group, []), dtype=np.float64)
        if len(b) == 0:
            return None
        p = self.plane + self.side * b[:, 4:6]
        across = np.stack([p.min(axis=1), p.max(axis=1)], axis=1)
        along = b[:, 0:2]
        x = along if self.axis == "x" else across
        z = across if self.axis == "x" else along
        mins = np.stack([x[:, 0], -b[:, 3], z[:, 0]], axis=1)
        maxs = np.stack([x[:, 1], -b[:, 2], z[:, 1]], axis=1)
        return g.boxes(mins, maxs)


def _dress_facade(rng, f: _Facade, u0: float, u1: float, height: float, shop: bool) -> None:
    """Windows (frame, mullion, sill, glass, interior), door, ledges and cornice of one facade."""
    fh = rng.uniform(3.0, 3.6)  # floor height
    cs = rng.uniform(2.2, 4.0)  # window column spacing
    ww = rng.uniform(0.9, cs - 0.7)
    wh = rng.uniform(1.2, min(1.9, fh - 0.7))
    fr = rng.uniform(0.05, 0.09)  # frame width
    depth = rng.uniform(0.06, 0.12)  # frame protrudes this far; glass sits 3 cm out of the wall
    ledges = rng.random() < 0.5
    n_cols = int((u1 - u0 - 0.6) // cs)
    n_rows = int((height - 1.0) // fh)
    off = u0 + (u1 - u0 - n_cols * cs) / 2 if n_cols > 0 else u0
    door_col = int(rng.integers(n_cols)) if n_cols > 0 else -1
    for r in range(n_rows):
        base = (r * fh + 0.9) if r > 0 or not shop else 0.35
        top = base + (wh if r > 0 or not shop else min(fh - 0.6, 2.9))
        if top > height - 0.5:
            break
        for c in range(n_cols):
            a0 = off + c * cs + (cs - ww) / 2
            a1 = a0 + ww
            b0, b1 = base, top
            if r == 0 and c == door_col:  # the door: a recessed leaf with its own frame
                a0, a1 = off + c * cs + cs / 2 - 0.55, off + c * cs + cs / 2 + 0.55
                b0, b1 = CURB, CURB + 2.3
                f.add("door", a0 + fr, a1 - fr, b0, b1 - fr, 0.0, 0.03)
            else:
                f.add("interior", a0 + fr, a1 - fr, b0 + fr, b1 - fr, 0.0, 0.01)
                f.add("glass", a0 + fr, a1 - fr, b0 + fr, b1 - fr, 0.03, 0.035)
                f.add("trim", a0 - 0.05, a1 + 0.05, b0 - 0.07, b0, 0.0, depth + 0.06)  # sill
                if a1 - a0 > 1.5:  # mullion
                    mid = (a0 + a1) / 2
                    f.add("frame", mid - fr / 2, mid + fr / 2, b0 + fr, b1 - fr, 0.0, depth * 0.8)
            f.add("frame", a0, a0 + fr, b0, b1, 0.0, depth)
            f.add("frame", a1 - fr, a1, b0, b1, 0.0, depth)
            # horizontal bars 1 mm short of the uprights, so no two bars share a corner vertex
            f.add("frame", a0 + fr + 0.001, a1 - fr - 0.001, b1 - fr, b1, 0.0, depth)
            if not (r == 0 and c == door_col):
                f.add("frame", a0 + fr + 0.001, a1 - fr - 0.001, b0, b0 + fr, 0.0, depth)
        if ledges and r > 0:
            f.add("trim", u0, u1, r * fh - 0.12, r * fh, 0.0, 0.07)
    f.add("trim", u0, u1, height - 0.35, height, 0.0, 0.3)  # cornice at the roof line
    f.add("trim", u0, u1, CURB - 0.05, CURB + 0.4, 0.0, 0.04)  # plinth


def _car(rng):
    L, W = rng.uniform(3.8, 4.8), rng.uniform(1.7, 1.9)
    top = rng.uniform(0.95, 1.1)
    hc = rng.uniform(0.42, 0.55)
    body = g.concat(
        [
            _bx(-W / 2, W / 2, 0.3, top, -L / 2, L / 2),
            _bx(-W / 2 + 0.12, W / 2 - 0.12, top + hc - 0.06, top + hc, -L * 0.22, L * 0.17),
        ]
    )
    cabin = _bx(-W / 2 + 0.08, W / 2 - 0.08, top - 0.02, top + hc - 0.055, -L * 0.27, L * 0.22)
    r = rng.uniform(0.3, 0.35)
    wheels = [
        g.transformed(g.cylinder(r, 0.22, 20, axis="x"), g.translation([sx * (W / 2 - 0.09), -r, sz * (L / 2 - 0.8)]))
        for sx in (-1, 1)
        for sz in (-1, 1)
    ]
    return body, cabin, g.concat(wheels)


def _tree(rng):
    th = rng.uniform(2.6, 4.0)
    trunk = g.transformed(
        g.cylinder(rng.uniform(0.12, 0.2), th + 0.3, 12), g.translation([0, -(th + 0.3) / 2 + 0.1, 0])
    )
    R = rng.uniform(1.2, 2.2)
    blobs = []
    for _ in range(int(rng.integers(3, 6))):
        s = g.sphere(1.0, 2)
        r = R * rng.uniform(0.55, 0.8)
        v = np.asarray(s.vertices) * r * rng.uniform(0.85, 1.15, (len(s.vertices), 1))
        off = rng.normal(0, 0.35 * R, 3) * np.array([1.0, 0.5, 1.0])
        v = v + off + np.array([0.0, -(th + 0.6 * R), 0.0])
        blobs.append(type(s)(v, s.faces, process=False))
    return trunk, g.concat(blobs)


def _lamp(rng, side):
    """Street lamp standing at the local origin (base on the sidewalk), arm over the road
    (towards -side)."""
    h = rng.uniform(5.0, 8.0)
    hx = -side * rng.uniform(1.0, 2.0)
    pole = g.transformed(g.cylinder(0.07, h, 12), g.translation([0, -h / 2 + 0.1, 0]))
    base = g.transformed(g.cylinder(0.13, 0.5, 12), g.translation([0, -0.25 + 0.05, 0]))
    arm = _bx(min(0.0, hx) - 0.02, max(0.0, hx) + 0.02, h - 0.35, h - 0.25, -0.04, 0.04)
    head = _bx(hx - 0.3, hx + 0.3, h - 0.45, h - 0.3, -0.13, 0.13)
    return g.concat([pole, base, arm, head])


def _traffic_light(rng, side):
    h = rng.uniform(2.6, 3.2)
    pole = g.transformed(g.cylinder(0.06, h, 12), g.translation([0, -h / 2 + 0.1, 0]))
    box = _bx(-0.16, 0.16, h - 0.9, h, -0.15, 0.15)
    lamps = g.concat(
        [
            g.transformed(
                g.cylinder(0.09, 0.04, 16, axis="z"), g.translation([0, -(h - 0.15 - 0.3 * k), -side * 0.0 - 0.17])
            )
            for k in range(3)
        ]
    )
    return g.concat([pole, box]), lamps


def _bench(rng):
    L = rng.uniform(1.5, 2.2)
    seat = g.concat([_bx(-0.22, 0.22, 0.42, 0.46, -L / 2, L / 2), _bx(-0.24, -0.2, 0.46, 0.85, -L / 2, L / 2)])
    legs = g.concat([_bx(-0.2, 0.2, 0.0, 0.42, z - 0.03, z + 0.03) for z in (-L / 2 + 0.15, L / 2 - 0.15)])
    return seat, legs


def _sign_texture(rng, res):
    """A traffic-sign face: white with a red or blue border and a dark symbol bar (sRGB uint8)."""
    from ..model import Texture

    y, x = (np.arange(res) + 0.5) / res, (np.arange(res) + 0.5) / res
    d = np.maximum(np.abs(y[:, None] - 0.5), np.abs(x[None, :] - 0.5))
    border = np.array([0.7, 0.08, 0.08]) if rng.random() < 0.6 else np.array([0.05, 0.25, 0.6])
    img = np.ones((res, res, 3)) * 0.92
    img[d > 0.38] = border
    bar = (np.abs(y[:, None] - 0.5) < 0.08) & (np.abs(x[None, :] - 0.5) < 0.25)
    img[bar] = 0.1 if rng.random() < 0.5 else border
    return Texture((img * 255 + 0.5).astype(np.uint8), name="sign")


@dataclass
class _Street:
    """The street of one scene as its sections see it (street frame: X across, Y down, Z along; world = rig
    frame through `T`). Set up by `generate_urban`; `zc`, `glass`, `cross`, `square` and `pole_mat` are set
    by the sections that draw them (markings, buildings, lamps) for the later ones."""

    p: UrbanParams
    rng: np.random.Generator
    light_rng: np.random.Generator
    b: SceneBuilder
    res: int
    L: float
    Wr: float
    Ws: float
    h_rig: float
    parking: bool
    park_w: float
    rig_x: float
    rig_z: float
    heading: float
    occupancy: float
    T: np.ndarray
    clear: Callable[[Any], bool]
    end: float
    deep: float
    zc: float | None = None
    glass: Material | None = None
    cross: bool = False
    square: bool = False
    pole_mat: Material | None = None


def _ground(c: _Street) -> None:
    """Asphalt, sidewalks (one slab each side, deep enough under every building), curbs and the paving of the cross streets at both ends: three materials."""
    rng, b, res, Wr, Ws, T, end, deep = c.rng, c.b, c.res, c.Wr, c.Ws, c.T, c.end, c.deep
    # ---- ground: asphalt, curbs, paving
    big = min(2 * res, 1024)
    road_mat = make_material("asphalt", rng, big, "asphalt")
    side_mat = make_material("paving", rng, big, "paving")
    curb_mat = make_material("concrete", rng, res, "curb_concrete", tint=(1.08, 1.08, 1.08))
    b.add("road", _bx(-Wr / 2, Wr / 2, -0.3, 0.0, -end, end), road_mat, "road", T, tile_m=TILE_M["asphalt"])
    for s, nm in ((-1, "left"), (1, "right")):
        x0, x1 = sorted((s * (Wr / 2 + CURB_W), s * (Wr / 2 + Ws + deep)))
        b.add(
            f"sidewalk_{nm}",
            _bx(x0, x1, -0.3, CURB, -end - deep, end + deep),
            side_mat,
            "sidewalk",
            T,
            tile_m=TILE_M["paving"],
        )
        c0, c1 = sorted((s * Wr / 2, s * (Wr / 2 + CURB_W)))
        b.add(f"curb_{nm}", _bx(c0, c1, -0.3, CURB + 0.005, -end, end), curb_mat, "sidewalk", T, tile_m=1.0)
    for nm, z0, z1 in (("crossing_street", end, end + deep), ("crossing_street_back", -end - deep, -end)):
        b.add(
            nm,
            _bx(-Wr / 2 + 0.001, Wr / 2 - 0.001, -0.3, CURB, z0, z1),
            side_mat,
            "sidewalk",
            T,
            tile_m=TILE_M["paving"],
        )


def _markings(c: _Street) -> None:
    """Dashed centre line, edge or parking lines, maybe a zebra crossing (its position is `zc`, None without one), in one object; then the paint material."""
    rng, b, res, L, Wr, parking, park_w, T, end = c.rng, c.b, c.res, c.L, c.Wr, c.parking, c.park_w, c.T, c.end
    # ---- road markings (one object, worn white paint, 4 mm proud of the asphalt)
    marks = []
    z = -end + float(rng.uniform(0, 6))
    while z + 3 < end:
        marks.append(((-0.06, -0.005, z), (0.06, 0.004, z + 3.0)))
        z += 9.0
    line_x = Wr / 2 - (park_w if parking else 0.3)
    for s in (-1, 1):
        marks.append(((s * line_x - 0.06, -0.005, -end), (s * line_x + 0.06, 0.004, end)))
    zc = None
    if rng.random() < 0.6:
        zc = float(rng.uniform(6, max(6.0, L / 3))) * (1 if rng.random() < 0.5 else -1)
        x = -Wr / 2 + 0.5
        while x + 0.5 < Wr / 2 - 0.4:
            marks.append(((x, -0.004, zc), (x + 0.5, 0.005, zc + 3.0)))
            x += 1.0
    lo_m = np.array([[m[0][0], -m[1][1], m[0][2]] for m in marks])
    hi_m = np.array([[m[1][0], -m[0][1], m[1][2]] for m in marks])
    paint = make_material("plaster", rng, res, "road_paint", tint=(1.25, 1.25, 1.25))
    b.add("road_markings", g.boxes(lo_m, hi_m), paint, "road_marking", T, tile_m=2.0)
    c.zc = zc


def _buildings(c: _Street) -> None:
    """Six facade styles (materials), the window glass, the gaps (a cross street, an open square), both rows of buildings along the street (frontage, setback, depth, height, style, facade dressing, alleys) and the end buildings across it."""
    p, rng, b, res, L, Wr, Ws, T, end = c.p, c.rng, c.b, c.res, c.L, c.Wr, c.Ws, c.T, c.end
    # ---- buildings: a pool of facade styles shared by the buildings keeps build time and memory low
    styles = []
    for k in range(6):
        kind = ("brick", "concrete", "plaster", "brick", "plaster", "concrete")[k]
        if rng.random() < p.textureless_fraction:
            wall = Material(
                f"facade_{k}_paint", kind="principled", roughness=0.8, albedo=_lin(palette_colour("plaster", rng))
            )
        else:
            wall = make_material(kind, rng, res, f"facade_{k}")
        frame = Material(
            f"frame_{k}",
            kind="principled",
            roughness=0.4,
            albedo=_lin(palette_colour("painted_metal" if rng.random() < 0.5 else "tiles", rng)),
        )
        interior = make_material(
            ("fabric", "plaster")[int(rng.integers(2))], rng, 256, f"interior_{k}", tint=(0.3, 0.28, 0.26)
        )
        trim = make_material("concrete", rng, 256, f"trim_{k}", tint=(1.1, 1.1, 1.1))
        door = make_material("painted_metal", rng, 256, f"door_{k}")
        styles.append((kind, wall, frame, interior, trim, door))
    glass = make_material("glass", rng)
    nb = 0

    def building(x0, x1, z0, z1, height, facade_axis, plane, side):
        nonlocal nb
        kind, wall, frame, interior, trim, door = styles[int(rng.integers(len(styles)))]
        b.add(
            f"building_{nb}",
            _bx(x0, x1, CURB - 0.05, height, z0, z1),
            wall,
            "building",
            T,
            tile_m=TILE_M[kind] * float(rng.uniform(0.9, 1.2)),
        )
        u0, u1 = (z0, z1) if facade_axis == "z" else (x0, x1)
        f = _Facade(plane, side, facade_axis)
        _dress_facade(rng, f, u0, u1, height, shop=bool(rng.random() < 0.35))
        for group, mat, cls, tags in (
            ("frame", frame, "window", ()),
            ("glass", glass, "glass", {"glass"}),
            ("interior", interior, "window", ()),
            ("trim", trim, "building", ()),
            ("door", door, "door", ()),
        ):
            m = f.mesh(group)
            if m is not None:
                b.add(f"building_{nb}_{group}", m, mat, cls, T, tags=tags, tile_m=1.5)
        nb += 1

    # gaps in the rows: a cross street (both sides) and an open square (one side, buildings far back)
    gaps: list[tuple[int, float, float, float]] = []  # (side, z0, z1, extra setback of the buildings there)
    cross = rng.random() < p.intersection_probability
    z_cross, w_cross = float(rng.uniform(-L / 3, L / 3)), float(rng.uniform(8.0, 16.0))
    square = rng.random() < p.square_probability
    side_sq, z_sq = (1 if rng.random() < 0.5 else -1), float(rng.uniform(-L / 3, L / 3))
    w_sq, back_sq = float(rng.uniform(15.0, 35.0)), float(rng.uniform(8.0, 18.0))
    if cross:
        gaps += [(s, z_cross - w_cross / 2, z_cross + w_cross / 2, 18.0) for s in (-1, 1)]  # 18 m down it
    if square:
        gaps.append((side_sq, z_sq - w_sq / 2, z_sq + w_sq / 2, back_sq))

    def extra_setback(side: int, z0: float, z1: float) -> float:
        return max([e for s_, a, b_, e in gaps if s_ == side and a < z1 and z0 < b_], default=0.0)

    for s in (-1, 1):
        z = -L / 2
        while L / 2 - z > 0.5:
            w = min(float(rng.uniform(p.building_width_min_m, p.building_width_max_m)), L / 2 - z)
            setback = float(rng.uniform(0, p.setback_max_m)) if rng.random() < 0.5 else 0.0
            depth = float(rng.uniform(8, 16))
            height = float(rng.uniform(p.building_height_min_m, p.building_height_max_m))
            extra = extra_setback(s, z, z + w)
            if extra > 0:  # the buildings beyond a gap: the upper half of the height range
                height = max(height, p.building_height_max_m - height + p.building_height_min_m)
            xf = s * (Wr / 2 + Ws + setback + extra)
            x0, x1 = sorted((xf, xf + s * depth))
            building(x0, x1, z, z + w, height, "z", xf, -s)
            z += w
            if rng.random() < 0.2:
                z += float(rng.uniform(1.0, 4.0))  # an alley
    span = Wr / 2 + Ws + p.setback_max_m + (34.0 if (cross or square) else 16.0)
    for s in (-1, 1):
        x = -span
        while span - x > 0.5:
            w = min(float(rng.uniform(p.building_width_min_m, p.building_width_max_m)), span - x)
            zf = s * (end + float(rng.uniform(0, 0.5)))
            z0, z1 = sorted((zf, zf + s * float(rng.uniform(8, 16))))
            building(
                x, x + w, z0, z1, float(rng.uniform(p.building_height_min_m, p.building_height_max_m)), "x", zf, -s
            )
            x += w
    c.glass = glass
    c.cross = cross
    c.square = square


def _lamps_and_trees(c: _Street) -> None:
    """Street lamps every lamp_spacing_m on both sides and trees between them (their materials first)."""
    p, rng, b, res, L, Wr, Ws, T, clear = c.p, c.rng, c.b, c.res, c.L, c.Wr, c.Ws, c.T, c.clear
    # ---- street lamps, trees
    pole_mat = make_material("painted_metal", rng, 256, "pole_paint")
    bark = make_material("bark", rng, res, "bark")
    leaves = make_material("leaves", rng, res, "leaves")
    grass = make_material("grass", rng, 256, "grass")
    n_lamp = n_tree = 0
    for s in (-1, 1):
        z0 = -L / 2 + float(rng.uniform(0, p.lamp_spacing_m))
        for zl in np.arange(z0, L / 2, p.lamp_spacing_m):
            m = g.transformed(_lamp(rng, s), g.translation([s * (Wr / 2 + 0.5), -CURB, zl]))
            if clear(m):
                b.add(f"lamp_{n_lamp}", m, pole_mat, "pole", T, tags={"thin"}, tile_m=1.0)
                n_lamp += 1
            if Ws >= 2.4 and rng.random() < p.tree_probability and zl + p.lamp_spacing_m / 2 < L / 2:
                trunk, canopy = _tree(rng)
                xt, zt = s * (Wr / 2 + CURB_W + Ws / 2), zl + p.lamp_spacing_m / 2
                mt = g.translation([xt, -CURB, zt])
                trunk, canopy = g.transformed(trunk, mt), g.transformed(canopy, mt)
                pit = _bx(xt - 0.6, xt + 0.6, CURB, CURB + 0.02, zt - 0.6, zt + 0.6)
                if clear(trunk) and clear(canopy):
                    b.add(
                        f"tree_{n_tree}_trunk",
                        trunk,
                        bark,
                        "vegetation",
                        T,
                        mapping="cylindrical",
                        tile_m=TILE_M["bark"],
                    )
                    b.add(f"tree_{n_tree}_canopy", canopy, leaves, "vegetation", T, tile_m=TILE_M["leaves"])
                    b.add(f"tree_{n_tree}_pit", pit, grass, "vegetation", T, tile_m=TILE_M["grass"])
                    n_tree += 1
    c.pole_mat = pole_mat


def _furniture(c: _Street) -> None:
    """Traffic signs, the traffic lights at the zebra crossing, bins, benches and bollard rows (those within clearance of a camera are left out)."""
    p, rng, b, L, Wr, Ws, T, clear, zc, pole_mat = c.p, c.rng, c.b, c.L, c.Wr, c.Ws, c.T, c.clear, c.zc, c.pole_mat
    # ---- signs, traffic lights, bins, benches, bollards
    sign_face = Material("sign_face", kind="principled", roughness=0.3, texture=_sign_texture(rng, 128))
    steel = Material("steel", kind="conductor", metal="Al", roughness=0.25)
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
        mt = g.translation([s * (Wr / 2 + 0.35), -CURB, zs])
        pole, plate = g.transformed(pole, mt), g.transformed(plate, mt)
        if clear(pole) and clear(plate):
            b.add(f"sign_{k}_pole", pole, steel, "pole", T, tags={"thin"})
            b.add(f"sign_{k}", plate, sign_face, "sign", T, tags={"thin"}, mapping="fit", axis="z")
    if zc is not None:
        lamp_mat = Material("signal_lamps", kind="principled", roughness=0.2, albedo=(0.6, 0.3, 0.05))
        for k, s in enumerate((-1, 1)):
            body, lamps = _traffic_light(rng, s)
            mt = g.translation([s * (Wr / 2 + 0.4), -CURB, zc - s * 1.0]) @ g.rotation_y(0.0 if s > 0 else np.pi)
            body, lamps = g.transformed(body, mt), g.transformed(lamps, mt)
            if clear(body) and clear(lamps):
                b.add(f"traffic_light_{k}", body, pole_mat, "pole", T, tags={"thin"}, tile_m=1.0)
                b.add(f"traffic_light_{k}_lamps", lamps, lamp_mat, "pole", T, tags={"thin"})
    bin_mat = make_material("painted_metal", rng, 256, "bin_paint")
    wood = make_material("wood_floor", rng, 256, "bench_wood")
    for k in range(int(rng.integers(0, p.n_furniture_max + 1))):
        s = 1 if rng.random() < 0.5 else -1
        zf = float(rng.uniform(-L / 2 + 3, L / 2 - 3))
        kind = ("bin", "bench", "bollards")[int(rng.integers(3))]
        if kind == "bin":
            m = g.transformed(g.cylinder(0.25, 0.9, 20), g.translation([s * (Wr / 2 + 0.6), -CURB - 0.45, zf]))
            if clear(m):
                b.add(f"bin_{k}", m, bin_mat, "object", T, mapping="cylindrical", tile_m=1.0)
        elif kind == "bench" and Ws > 2.0:
            seat, legs = _bench(rng)
            mt = g.translation([s * (Wr / 2 + CURB_W + Ws - 0.6), -CURB, zf]) @ g.rotation_y(0.0 if s > 0 else np.pi)
            seat, legs = g.transformed(seat, mt), g.transformed(legs, mt)
            if clear(seat) and clear(legs):
                b.add(f"bench_{k}", seat, wood, "object", T, tile_m=1.0)
                b.add(f"bench_{k}_legs", legs, pole_mat, "object", T, tile_m=1.0)
        elif kind == "bollards":
            row = [
                g.transformed(
                    g.cylinder(0.09, 0.9, 16), g.translation([s * (Wr / 2 + 0.45), -CURB - 0.45, zf + 1.5 * i])
                )
                for i in range(int(rng.integers(2, 6)))
            ]
            m = g.concat(row)
            if clear(m):
                b.add(f"bollards_{k}", m, steel, "pole", T, tags={"thin"})


def _cars(c: _Street) -> None:
    """Parked cars along the curbs (occupancy drawn per street) and cars in the lanes."""
    p, rng, b, L, Wr, parking, park_w, occupancy, T, clear, glass = (
        c.p,
        c.rng,
        c.b,
        c.L,
        c.Wr,
        c.parking,
        c.park_w,
        c.occupancy,
        c.T,
        c.clear,
        c.glass,
    )
    # ---- cars
    rubber = Material("tyre_rubber", kind="principled", albedo=(0.025, 0.025, 0.025), roughness=0.7)
    n_car = 0

    def car(cx, cz, yaw):
        nonlocal n_car
        body, cabin, wheels = _car(rng)
        m = g.translation([cx, 0, cz]) @ g.rotation_y(yaw)
        body, cabin, wheels = g.transformed(body, m), g.transformed(cabin, m), g.transformed(wheels, m)
        col = _CAR_COLOURS[int(rng.integers(len(_CAR_COLOURS)))]
        paint = Material(
            f"car_paint_{n_car}",
            kind="principled",
            metallic=float(rng.uniform(0.0, 0.6)),
            roughness=float(rng.uniform(0.15, 0.35)),
            albedo=_lin(parse_color(col)),
        )
        if clear(body) and clear(cabin) and clear(wheels):
            b.add(f"car_{n_car}_body", body, paint, "vehicle", T, tags={"glossy"})
            b.add(f"car_{n_car}_glass", cabin, glass, "glass", T, tags={"glass"})
            b.add(f"car_{n_car}_wheels", wheels, rubber, "vehicle", T)
            n_car += 1

    if parking:
        for s in (-1, 1):
            zc2 = -L / 2 + float(rng.uniform(2, 6))
            while zc2 < L / 2 - 3:
                if rng.random() < occupancy:
                    car(s * (Wr / 2 - 1.1), zc2, 0.0 if rng.random() < 0.5 else np.pi)
                zc2 += float(rng.uniform(5.5, 7.0))
    lane_lo, lane_hi = -Wr / 2 + park_w + 1.0, Wr / 2 - park_w - 1.0
    for _ in range(int(rng.integers(0, p.lane_cars_max + 1))):
        zc2 = float(rng.uniform(8, max(8.0, L / 2 - 5))) * (1 if rng.random() < 0.5 else -1)
        cx = float(rng.uniform(lane_lo, lane_hi)) if lane_hi > lane_lo else 0.0
        car(cx, zc2, float(rng.normal(0, 0.05)) + (0 if cx > 0 else np.pi))


def _weather(c: _Street) -> None:
    """The lights from the separate light stream: sun and sky (sunny, sunset) or an overcast sky (cloudy)."""
    p, light_rng, b = c.p, c.light_rng, c.b
    # ---- weather: only lights and exposure (from the separate light stream)
    azimuth, u = float(light_rng.uniform(0, 360)), float(light_rng.random())
    haze = float(light_rng.uniform(0, 1))
    if p.weather == "sunny":
        sdir = sun_direction(35 + 30 * u, azimuth)
        b.lights.append(SunSkyLight(tuple(sdir), turbidity=5.5 + 2.5 * haze, ground_albedo=(0.25, 0.25, 0.25)))
    elif p.weather == "cloudy":
        # CIE overcast sky: L(elevation) = L_zenith (1 + 2 sin(elevation)) / 3, neutral grey
        zen = np.array([1.0, 1.0, 1.04]) * (0.9 + 0.2 * haze)
        sky = sky_image(64, zenith=tuple(zen), horizon=tuple(zen / 3), ground=(0.1, 0.1, 0.1), horizon_sharpness=1.0)
        b.lights.append(EnvironmentLight(radiance=(1.0, 1.0, 1.0), image=sky, name="sky_cloudy"))
    else:  # sunset
        sdir = sun_direction(3 + 7 * u, azimuth)
        b.lights.append(SunSkyLight(tuple(sdir), turbidity=3.5 + 2.0 * haze, ground_albedo=(0.25, 0.25, 0.25)))


@register_generator(
    "urban",
    UrbanParams,
    "street canyon: brick/concrete/plaster facades with framed glass windows, worn asphalt, curbs, "
    "paving, street furniture, trees, cars; weather=sunny|cloudy|sunset shares the layout",
)
def generate_urban(p: UrbanParams, rng: np.random.Generator) -> Scene:
    """The light stream's seed, the street's own draws (road and sidewalk widths, rig height, lateral
    position, heading, position along the street, parking occupancy), then the sections in this order:
    ground, markings, buildings, lamps and trees, furniture, cars, weather (the light stream only)."""
    # A separate stream for the lights, drawn first, so the weather cannot perturb the layout.
    light_rng = np.random.default_rng(int(rng.integers(2**63)))
    b = SceneBuilder(f"urban_{p.weather}", rng, p.texture_res, p.textureless_fraction)
    res = p.texture_res
    L = p.street_length_m
    Wr = float(rng.uniform(p.road_width_min_m, p.road_width_max_m))
    Ws = float(rng.uniform(p.sidewalk_width_min_m, p.sidewalk_width_max_m))
    h_rig = float(rng.uniform(p.rig_height_min_m, p.rig_height_max_m))
    parking = Wr >= 9.0
    park_w = 2.2 if parking else 0.0
    keep = p.rig_radius_m + p.clearance_m + 0.2
    lo, hi = -Wr / 2 + park_w + keep, Wr / 2 - park_w - keep
    rig_x = float(rng.uniform(lo, hi)) if hi > lo else 0.0
    heading = float(rng.uniform(0.0, 2 * np.pi))
    heading = heading if p.rig_heading else 0.0
    rig_z = float(rng.uniform(-1.0, 1.0)) * min(p.rig_travel_m, max(p.street_length_m / 2 - 15.0, 0.0))
    occupancy = float(np.clip(rng.uniform(0.0, 2.0) * p.parked_car_probability, 0.0, 1.0))
    rig_pose = g.translation([rig_x, -h_rig, rig_z]) @ g.rotation_y(heading)  # rig frame -> street frame
    T = np.linalg.inv(rig_pose)  # street frame -> world (rig) frame
    centres_street = default_rig_centres(p.rig_radius_m) @ rig_pose[:3, :3].T + rig_pose[:3, 3]
    margin = p.clearance_m + 0.05

    def clear(mesh) -> bool:
        d = min_distance_to_points(mesh.vertices, mesh.faces, centres_street, cutoff=margin)
        return bool(d.min() >= margin)

    end = L / 2 + 10.0  # cross street of 10 m before the end buildings
    deep = 30.0 + 18.0 + p.setback_max_m + 16.0  # paving under every building, the far ones of a gap too

    c = _Street(
        p,
        rng,
        light_rng,
        b,
        res,
        L,
        Wr,
        Ws,
        h_rig,
        parking,
        park_w,
        rig_x,
        rig_z,
        heading,
        occupancy,
        T,
        clear,
        end,
        deep,
    )
    for section in (_ground, _markings, _buildings, _lamps_and_trees, _furniture, _cars, _weather):
        section(c)
    cross, square = c.cross, c.square
    return b.build(
        bounds_around(b.objects, 1.0),
        FILM_GAIN[p.weather],
        {
            "rig_radius_m": p.rig_radius_m,
            "clearance_m": p.clearance_m,
            "weather": p.weather,
            "road_width_m": Wr,
            "rig_height_m": h_rig,
            "rig_heading_deg": float(np.degrees(heading)),
            "rig_street_position_m": (rig_x, rig_z),
            "cross_street": bool(cross),
            "square": bool(square),
        },
    )
