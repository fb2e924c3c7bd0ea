"""``house``: OmniHouse-like furnished interiors of several connected rooms.

The house is a grid of 1-2 columns by 1-3+ rows of rooms (``n_rooms_*``); when it has three or
more rows, a middle row may be a narrow corridor (``corridor_probability``) that runs through the
wall between the columns. Every interior wall has a door opening (with casings) into each room it
separates, so all rooms are connected; the exterior walls have framed windows with thin glass
panes (daylight from a physically based sun and sky, Mitsuba's ``sunsky``, and a grass ground
outside) and a front door opening. Each room has a wood, tile or carpet floor (one of two floor
materials of the house), plaster walls and ceiling (:mod:`scenes.materials`), 1-3 emissive
ceiling panels, and furniture built from primitives (tables, chairs, shelves with books, beds,
sofas, cabinets, floor lamps with glowing bulbs) placed on a 2D footprint plan per room (against
walls or free-standing, no overlaps, doorways kept free); rugs and pictures hang in the rig's room.
The rig is put at a plausible height (``rig_height_*``) on a free spot of the largest room whose
horizontal distance to every wall and footprint is at least ``rig_radius_m + clearance_m + 0.15``
m, so it sees into the neighbouring rooms through the doors. The world is the rig frame: the floor
is at ``y = +rig height``.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .. import geometry as g
from ..materials import TILE_M, make_material
from ..model import Material, Scene, SceneError, SunSkyLight
from ..registry import GeneratorParams, param, register_generator
from ._common import SceneBuilder, bounds_around, sun_direction

WALL_T = 0.15  # wall thickness, m
#: film gain: maps the interior's radiance (ceiling panels, daylight through the windows) to an
#: exposure like OmniHouse's (mean sRGB luma of the valid pixels, measured in bench/bench_realism.py)
FILM_GAIN = 2.0


@dataclass(frozen=True)
class HouseParams(GeneratorParams):
    n_rooms_min: int = param(2, "minimum number of rooms (a grid of 1-2 columns)", min=1, max=12)
    n_rooms_max: int = param(4, "maximum number of rooms", min=1, max=12)
    corridor_probability: float = param(0.5, "probability that a middle row (3+ rows) is a corridor", min=0.0, max=1.0)
    room_width_min_m: float = param(3.5, "minimum room width (X), m", min=2.5)
    room_width_max_m: float = param(9.0, "maximum room width (X), m", min=2.5)
    room_depth_min_m: float = param(3.5, "minimum room depth (Z), m", min=2.5)
    room_depth_max_m: float = param(9.0, "maximum room depth (Z), m", min=2.5)
    room_height_min_m: float = param(2.5, "minimum floor-to-ceiling height, m", min=1.5)
    room_height_max_m: float = param(4.0, "maximum floor-to-ceiling height, m", min=1.5)
    rig_height_min_m: float = param(1.2, "minimum rig height above the floor, m", min=0.1)
    rig_height_max_m: float = param(1.8, "maximum rig height above the floor, m", min=0.1)
    rig_ceiling_gap_m: float = param(
        1.2, "the rig stays at least this far below the ceiling (lowered if needed, not below the minimum), m", min=0.0
    )
    rig_keep_m: float = param(
        1.3,
        "least horizontal distance from the rig centre to walls and furniture footprints, m "
        "(at least rig_radius_m + clearance_m + 0.15)",
        min=0.0,
    )
    rig_heading: bool = param(True, "turn the rig to a random heading (false: axes along the walls)")
    n_furniture_min: int = param(1, "minimum number of furniture pieces attempted per room", min=0, max=60)
    n_furniture_max: int = param(
        10,
        "maximum number of furniture pieces attempted per room (each house draws its own density: a per-house "
        "maximum between the two, then each room's count up to it)",
        min=0,
        max=60,
    )
    n_windows_max: int = param(6, "maximum number of windows (at least one)", min=1, max=12)
    door: bool = param(True, "cut a front door opening in an exterior wall")
    n_ceiling_lights_max: int = param(3, "maximum number of ceiling lights (at least one)", min=1, max=9)
    n_pictures_max: int = param(3, "maximum number of pictures on the walls", min=0, max=12)
    textureless_fraction: float = param(0.2, "share of deliberately textureless surfaces", min=0.0, max=1.0)
    texture_res: int = param(512, "procedural texture resolution, texels per side", min=64, max=2048)

    def __post_init__(self) -> None:
        super().__post_init__()
        for a in ("room_width", "room_depth", "room_height", "rig_height"):
            if getattr(self, f"{a}_min_m") > getattr(self, f"{a}_max_m"):
                raise SceneError(f"generator 'house': {a}_min_m must be <= {a}_max_m")
        if self.n_rooms_min > self.n_rooms_max:
            raise SceneError("generator 'house': n_rooms_min must be <= n_rooms_max")
        if self.n_furniture_min > self.n_furniture_max:
            raise SceneError("generator 'house': n_furniture_min must be <= n_furniture_max")
        keep = max(self.rig_radius_m + self.clearance_m + 0.15, self.rig_keep_m)
        if min(self.room_width_min_m, self.room_depth_min_m) < 2 * keep + 0.1:
            raise SceneError(
                f"generator 'house': rooms narrower than {2 * keep + 0.1:.2f} m cannot hold the rig "
                "with its clearance; raise room_width_min_m / room_depth_min_m"
            )
        if self.room_height_min_m - self.rig_height_max_m < self.clearance_m + 0.1:
            raise SceneError(
                "generator 'house': room_height_min_m - rig_height_max_m must exceed clearance_m + 0.1 "
                "(ceiling lights hang below the ceiling)"
            )
        if self.rig_height_min_m < self.clearance_m + 0.05:
            raise SceneError("generator 'house': rig_height_min_m must exceed clearance_m + 0.05 (the floor)")


# ------------------------------------------------------------------ primitives in room units
def _bx(x0: float, x1: float, v0: float, v1: float, z0: float, z1: float):
    """Box spanning x0..x1, heights v0..v1 above the floor (y = -v), z0..z1."""
    return g.box([x1 - x0, v1 - v0, z1 - z0], [(x0 + x1) / 2, -(v0 + v1) / 2, (z0 + z1) / 2])


def _wall_pieces(length: float, height: float, openings: list[tuple[float, float, float, float]]):
    """Closed boxes making a wall (local: u along +x, heights v up, thickness w = 0..T
    along +z) with rectangular ``openings`` (u0, u1, v0, v1).  Pieces above/below an
    opening overlap the neighbouring full-height pieces by 1 cm so no two pieces share
    vertices (the union stays a set of closed, consistently wound components)."""
    pieces, u = [], 0.0
    for u0, u1, v0, v1 in sorted(openings):
        if u0 - u > 1e-6:
            pieces.append(_bx(u, u0, 0, height, 0, WALL_T))
        if v0 > 1e-6:
            pieces.append(_bx(u0 - 0.01, u1 + 0.01, 0, v0, 0.001, WALL_T - 0.001))
        if height - v1 > 1e-6:
            pieces.append(_bx(u0 - 0.01, u1 + 0.01, v1, height, 0.001, WALL_T - 0.001))
        u = u1
    if length - u > 1e-6:
        pieces.append(_bx(u, length, 0, height, 0, WALL_T))
    return g.concat(pieces)


def _table(rng):
    w, d, h = rng.uniform(0.8, 1.8), rng.uniform(0.6, 1.0), rng.uniform(0.7, 0.78)
    parts = [_bx(-w / 2, w / 2, h - 0.04, h, -d / 2, d / 2)]
    lx, lz = w / 2 - 0.08, d / 2 - 0.08
    for sx in (-1, 1):
        for sz in (-1, 1):
            parts.append(_bx(sx * lx - 0.025, sx * lx + 0.025, 0, h - 0.02, sz * lz - 0.025, sz * lz + 0.025))
    return g.concat(parts), (w / 2, d / 2)


def _chair(rng):
    s, sh = rng.uniform(0.42, 0.5), rng.uniform(0.43, 0.48)
    parts = [_bx(-s / 2, s / 2, sh - 0.04, sh, -s / 2, s / 2)]
    lx = s / 2 - 0.04
    for sx in (-1, 1):
        for sz in (-1, 1):
            parts.append(_bx(sx * lx - 0.018, sx * lx + 0.018, 0, sh - 0.02, sz * lx - 0.018, sz * lx + 0.018))
    parts.append(
        _bx(
            -s / 2 + 0.005,
            s / 2 - 0.005,
            sh - 0.03,
            sh + rng.uniform(0.4, 0.55),
            -s / 2 + 0.005,
            -s / 2 + 0.045,
        )
    )
    return g.concat(parts), (s / 2, s / 2)


def _shelf(rng):
    w, d, h = rng.uniform(0.6, 1.2), rng.uniform(0.3, 0.4), rng.uniform(1.2, 2.0)
    parts = [
        _bx(-w / 2, -w / 2 + 0.02, 0, h, -d / 2, d / 2),
        _bx(w / 2 - 0.02, w / 2, 0, h, -d / 2, d / 2),
        _bx(-w / 2 + 0.005, w / 2 - 0.005, 0.005, h - 0.005, -d / 2, -d / 2 + 0.012),
    ]
    n = int(rng.integers(3, 7))
    levels = np.linspace(0.05, h - 0.03, n)
    for v in levels:
        parts.append(_bx(-w / 2 + 0.01, w / 2 - 0.01, v, v + 0.02, -d / 2 + 0.006, d / 2 - 0.01))
    books = []
    for v0, v1 in zip(levels[:-1], levels[1:]):
        x = -w / 2 + 0.03
        while True:
            bw = rng.uniform(0.02, 0.06)
            if x + bw > w / 2 - 0.03:
                break
            bh = min(rng.uniform(0.15, 0.3), (v1 - v0) - 0.04)
            if bh > 0.05 and rng.random() < 0.8:
                bd = rng.uniform(0.15, d - 0.05)
                books.append(_bx(x, x + bw - 0.003, v0 + 0.02, v0 + 0.02 + bh, -d / 2 + 0.02, -d / 2 + 0.02 + bd))
            x += bw
    return g.concat(parts), (w / 2, d / 2), (g.concat(books) if books else None)


def _bed(rng):
    w, ln = rng.uniform(0.9, 1.8), rng.uniform(1.9, 2.1)
    frame = g.concat(
        [
            _bx(-w / 2, w / 2, 0, 0.35, -ln / 2 + 0.03, ln / 2),
            _bx(-w / 2 - 0.02, w / 2 + 0.02, 0, rng.uniform(0.8, 1.1), -ln / 2, -ln / 2 + 0.06),
        ]
    )
    bedding = g.concat(
        [
            _bx(-w / 2 + 0.02, w / 2 - 0.02, 0.3, 0.55, -ln / 2 + 0.08, ln / 2 - 0.02),
            _bx(-w / 2 + 0.1, w / 2 - 0.1, 0.52, 0.65, -ln / 2 + 0.12, -ln / 2 + 0.5),
        ]
    )
    return frame, bedding, (w / 2 + 0.02, ln / 2)


def _sofa(rng):
    w, d = rng.uniform(1.4, 2.4), rng.uniform(0.8, 1.0)
    parts = [
        _bx(-w / 2 + 0.15, w / 2 - 0.15, 0, 0.45, -d / 2 + 0.18, d / 2),
        _bx(-w / 2 + 0.01, w / 2 - 0.01, 0.05, 0.85, -d / 2, -d / 2 + 0.2),
        _bx(-w / 2, -w / 2 + 0.17, 0.05, 0.65, -d / 2 + 0.01, d / 2 - 0.01),
        _bx(w / 2 - 0.17, w / 2, 0.05, 0.65, -d / 2 + 0.01, d / 2 - 0.01),
    ]
    return g.concat(parts), (w / 2, d / 2)


def _cabinet(rng):
    w, d, h = rng.uniform(0.6, 1.6), rng.uniform(0.4, 0.6), rng.uniform(0.5, 1.2)
    parts = [_bx(-w / 2, w / 2, 0, h, -d / 2, d / 2)]
    n = max(1, int(w / 0.5))
    for k in range(n):
        x = -w / 2 + (k + 0.5) * w / n
        parts.append(_bx(x - 0.06, x + 0.06, h * 0.75 - 0.01, h * 0.75 + 0.01, d / 2 - 0.005, d / 2 + 0.02))
    return g.concat(parts), (w / 2, d / 2 + 0.02)


def _lamp(rng):
    h = rng.uniform(1.4, 1.75)
    r = rng.uniform(0.16, 0.24)
    base = g.transformed(g.cylinder(0.15, 0.03, 24), g.translation([0, -0.015, 0]))
    pole = g.transformed(g.cylinder(0.012, h - 0.02, 12), g.translation([0, -(h - 0.02) / 2 - 0.01, 0]))
    shade = g.transformed(g.cylinder(r, 0.28, 32), g.translation([0, -h - 0.1, 0]))
    bulb = g.transformed(g.sphere(0.05, 2), g.translation([0, -h + 0.1, 0]))
    return g.concat([base, pole, shade]), bulb, (r, r)


WALL_FURNITURE = ("shelf", "bed", "sofa", "cabinet")
FREE_FURNITURE = ("table", "chair", "chair", "lamp", "table")


def _rect_of(cx: float, cz: float, hx: float, hz: float, quarter: int) -> tuple[float, float, float, float]:
    if quarter % 2:
        hx, hz = hz, hx
    return (cx - hx, cx + hx, cz - hz, cz + hz)


def _overlap(a, b, gap: float = 0.05) -> bool:
    return not (a[1] + gap <= b[0] or b[1] + gap <= a[0] or a[3] + gap <= b[2] or b[3] + gap <= a[2])


def _point_rect_dist(x: float, z: float, r) -> float:
    dx = max(r[0] - x, 0.0, x - r[1])
    dz = max(r[2] - z, 0.0, z - r[3])
    return float(np.hypot(dx, dz))


def _place(rng, plan, kind, mesh, extra, hx, hz, wall_kind, room, walls_of_room, door_zones):
    """Try to put one piece into ``room`` = (x0, x1, z0, z1); appends to ``plan`` on success."""
    x0, x1, z0, z1 = room
    W, D = x1 - x0, z1 - z0
    for _ in range(30):
        if wall_kind:
            k = walls_of_room[int(rng.integers(len(walls_of_room)))]
            quarter = [2, 3, 0, 1][k]  # back of the piece (local -z) against wall k (N, E, S, W)
            if k in (0, 2):
                if W / 2 <= hx:
                    continue
                cx = float(rng.uniform(x0 + hx, x1 - hx))
                cz = (z1 - hz - 0.005) if k == 0 else (z0 + hz + 0.005)
            else:
                if D / 2 <= hx:
                    continue
                cz = float(rng.uniform(z0 + hx, z1 - hx))
                cx = (x1 - hz - 0.005) if k == 1 else (x0 + hz + 0.005)
        else:
            quarter = int(rng.integers(4))
            ex, ez = (hz, hx) if quarter % 2 else (hx, hz)
            if W / 2 - ex - 0.05 <= 0 or D / 2 - ez - 0.05 <= 0:
                return
            cx = float(rng.uniform(x0 + ex + 0.05, x1 - ex - 0.05))
            cz = float(rng.uniform(z0 + ez + 0.05, z1 - ez - 0.05))
        rect = _rect_of(cx, cz, hx, hz, quarter)
        if rect[0] < x0 - 1e-6 or rect[1] > x1 + 1e-6 or rect[2] < z0 - 1e-6 or rect[3] > z1 + 1e-6:
            continue
        if any(_overlap(rect, dz, 0.0) for dz in door_zones):
            continue
        if any(_overlap(rect, q[-1]) for q in plan):
            continue
        plan.append((kind, cx, cz, quarter, mesh, extra, rect))
        return


def _piece(rng, kind):
    """(mesh, extra mesh or None, (half width, half depth)) of a furniture piece."""
    extra = None
    if kind == "table":
        mesh, h = _table(rng)
    elif kind == "chair":
        mesh, h = _chair(rng)
    elif kind == "shelf":
        mesh, h, extra = _shelf(rng)
    elif kind == "bed":
        mesh, extra, h = _bed(rng)
    elif kind == "sofa":
        mesh, h = _sofa(rng)
    elif kind == "cabinet":
        mesh, h = _cabinet(rng)
    else:
        mesh, extra, h = _lamp(rng)
    return mesh, extra, h


def _casing(u0: float, u1: float, v1: float, t: float):
    """Door casing (architrave) boxes around an opening u0..u1 x 0..v1, on both wall faces."""
    c, d = 0.07, 0.015
    parts = []
    for w0, w1 in ((-d, 0.0), (t, t + d)):
        parts += [
            _bx(u0 - c, u0, 0.0, v1 + c, w0, w1),
            _bx(u1, u1 + c, 0.0, v1 + c, w0, w1),
            _bx(u0 + 0.001, u1 - 0.001, v1, v1 + c, w0, w1),
        ]
    return g.concat(parts)


@dataclass
class _House:
    """The house of one scene as its sections see it (house frame: X, Z horizontal, Y down, the floor at y = 0;
    world = rig frame through `T`). The first fields are set by `generate_house`, the others by the sections
    that draw them (floor plan, furniture plan, rig spot) for the later ones."""

    p: HouseParams
    rng: np.random.Generator
    b: SceneBuilder
    res: int
    H: float
    h_rig: float
    keep: float
    heading: float
    furniture_cap: int
    rooms: dict = field(default_factory=dict)
    walls: list = field(default_factory=list)
    doors: list = field(default_factory=list)
    door_zones: list = field(default_factory=list)
    corridor: int = -1
    W: float = 0.0
    D: float = 0.0
    xb: np.ndarray | None = None
    zb: np.ndarray | None = None
    rig_room: tuple[int, int] = (0, 0)
    plan: list = field(default_factory=list)
    T: np.ndarray | None = None
    rx0: float = 0.0
    rx1: float = 0.0
    rz0: float = 0.0
    rz1: float = 0.0


def _floor_plan(c: _House) -> None:
    """The grid of rooms (count, columns, widths, depths, maybe a corridor row), the exterior and interior walls with a door into every room they separate, the windows and the front door."""
    p, rng, H = c.p, c.rng, c.H
    # ---- floor plan: a grid of n_x columns x n_z rows of rooms; maybe one row is a corridor
    n_rooms = int(rng.integers(p.n_rooms_min, p.n_rooms_max + 1))
    n_x = 1 if n_rooms < 2 or rng.random() < 0.4 else 2
    n_z = max(1, int(np.ceil(n_rooms / n_x)))
    widths = [float(rng.uniform(p.room_width_min_m, p.room_width_max_m)) for _ in range(n_x)]
    depths = [float(rng.uniform(p.room_depth_min_m, p.room_depth_max_m)) for _ in range(n_z)]
    corridor = -1
    if n_z >= 3 and rng.random() < p.corridor_probability:
        corridor = int(rng.integers(1, n_z - 1))
        depths[corridor] = float(rng.uniform(1.3, 1.8))
    W, D = sum(widths), sum(depths)
    xb = np.concatenate([[0.0], np.cumsum(widths)]) - W / 2
    zb = np.concatenate([[0.0], np.cumsum(depths)]) - D / 2
    rooms = {}  # (ix, iz) -> rect (x0, x1, z0, z1), inner faces of the walls
    for ix in range(n_x):
        for iz in range(n_z):
            x0 = xb[ix] + (WALL_T / 2 if ix > 0 else 0.0)
            x1 = xb[ix + 1] - (WALL_T / 2 if ix < n_x - 1 else 0.0)
            z0 = zb[iz] + (WALL_T / 2 if iz > 0 else 0.0)
            z1 = zb[iz + 1] - (WALL_T / 2 if iz < n_z - 1 else 0.0)
            rooms[(ix, iz)] = (x0, x1, z0, z1)

    # walls: (name, length, local->room transform, openings); local u along +x, thickness 0..T along +z
    walls = [
        ["north", W + 2 * WALL_T, g.translation([-W / 2 - WALL_T, 0, D / 2]), []],
        ["east", D, g.translation([W / 2, 0, D / 2]) @ g.rotation_y(np.pi / 2), []],
        ["south", W + 2 * WALL_T, g.translation([W / 2 + WALL_T, 0, -D / 2]) @ g.rotation_y(np.pi), []],
        ["west", D, g.translation([-W / 2, 0, -D / 2]) @ g.rotation_y(-np.pi / 2), []],
    ]
    doors = []  # (wall index, u0) of every door opening (0.9 x 2.05 m)
    door_zones = []  # room-plane rectangles in front of / behind each door, kept free of furniture

    def door_in(k: int, lo: float, hi: float) -> None:
        if hi - lo < 1.1:
            return
        u0 = float(rng.uniform(lo + 0.1, hi - 1.0))
        walls[k][3].append((u0, u0 + 0.9, 0.0, 2.05))
        doors.append((k, u0))
        m = walls[k][2]
        pts = np.array(
            [m[:3, :3] @ np.array([u, 0, w]) + m[:3, 3] for u in (u0, u0 + 0.9) for w in (-0.9, WALL_T + 0.9)]
        )
        door_zones.append((pts[:, 0].min(), pts[:, 0].max(), pts[:, 2].min(), pts[:, 2].max()))

    # interior walls between columns (along Z, one door per row) and between rows (along X, one door
    # per column unless both rooms belong to the corridor)
    for ix in range(1, n_x):
        x = xb[ix]
        k = len(walls)
        walls.append(
            [
                f"inner_x{ix}",
                D - 0.002,
                g.translation([x + WALL_T / 2, 0, -D / 2 + 0.001]) @ g.rotation_y(-np.pi / 2),
                [],
            ]
        )
        for iz in range(n_z):
            if iz != corridor:
                door_in(k, zb[iz] - zb[0] + 0.15, zb[iz + 1] - zb[0] - 0.15)
        if corridor >= 0:  # the corridor passes through this wall: one opening over its width
            lo_u, hi_u = zb[corridor] - zb[0] + 0.05, zb[corridor + 1] - zb[0] - 0.05
            walls[k][3].append((lo_u, hi_u, 0.0, 2.05))
    for iz in range(1, n_z):
        z = zb[iz]
        for ix in range(n_x):
            x0 = xb[ix] + (WALL_T / 2 if ix > 0 else 0.0) + 0.001
            x1 = xb[ix + 1] - (WALL_T / 2 if ix < n_x - 1 else 0.0) - 0.001
            k = len(walls)
            walls.append([f"inner_z{iz}_{ix}", x1 - x0, g.translation([x0, 0, z - WALL_T / 2]), []])
            door_in(k, 0.15, x1 - x0 - 0.15)
    # windows on the exterior walls, away from the interior walls' ends
    for _ in range(int(rng.integers(1, p.n_windows_max + 1))):
        k = int(rng.integers(4))
        ln = walls[k][1]
        ww, wh = float(rng.uniform(0.9, 1.8)), float(rng.uniform(1.0, 1.6))
        sill = float(rng.uniform(0.6, 1.0))
        wh = min(wh, H - 0.25 - sill)
        lo = WALL_T + 0.3 if k in (0, 2) else 0.3
        if ln - 2 * lo < ww or wh < 0.4:
            continue
        u0 = float(rng.uniform(lo, ln - lo - ww))
        cand = (u0, u0 + ww, sill, sill + wh)
        cuts = (xb[1:-1] - xb[0] + WALL_T) if k in (0, 2) else (zb[1:-1] - zb[0])
        if k in (0, 2):
            cuts = (W + 2 * WALL_T) - cuts if k == 0 else cuts
        if any(cand[0] - 0.3 < c < cand[1] + 0.3 for c in cuts):
            continue
        if all(cand[1] + 0.25 <= o[0] or o[1] + 0.25 <= cand[0] for o in walls[k][3]):
            walls[k][3].append(cand)
    if p.door:  # the front door, in an exterior wall
        k = int(rng.integers(4))
        ln = walls[k][1]
        lo = WALL_T + 0.2 if k in (0, 2) else 0.2
        u0 = float(rng.uniform(lo, ln - lo - 0.9))
        if all(u0 + 0.9 + 0.2 <= o[0] or o[1] + 0.2 <= u0 for o in walls[k][3]):
            walls[k][3].append((u0, u0 + 0.9, 0.0, 2.05))
            m = walls[k][2]
            pts = np.array([m[:3, :3] @ np.array([u, 0, w]) + m[:3, 3] for u in (u0, u0 + 0.9) for w in (0.0, -0.9)])
            door_zones.append((pts[:, 0].min(), pts[:, 0].max(), pts[:, 2].min(), pts[:, 2].max()))
            doors.append((k, u0))
    c.rooms = rooms
    c.walls = walls
    c.doors = doors
    c.door_zones = door_zones
    c.corridor = corridor
    c.W = W
    c.D = D
    c.xb = xb
    c.zb = zb


def _furniture_plan(c: _House) -> None:
    """The rig's room (the largest that is not the corridor) and every room's furniture footprints (count up to the house's own maximum, kind, piece, placement)."""
    p, rng, furniture_cap, rooms, door_zones, corridor = c.p, c.rng, c.furniture_cap, c.rooms, c.door_zones, c.corridor
    # ---- the rig's room: the largest room that is not the corridor
    cands = [key for key in rooms if key[1] != corridor]
    rig_room = max(cands, key=lambda key: (rooms[key][1] - rooms[key][0]) * (rooms[key][3] - rooms[key][2]))

    # ---- furniture plan per room (2D footprints in the house's XZ plane)
    plan = []
    for key, room in rooms.items():
        if key[1] == corridor:
            continue
        x0, x1, z0, z1 = room
        # walls of this room that are free to lean furniture against: all four (N, E, S, W)
        n_furn = int(rng.integers(p.n_furniture_min, furniture_cap + 1))
        for _ in range(n_furn):
            wall_kind = rng.random() < 0.5
            kind = (WALL_FURNITURE if wall_kind else FREE_FURNITURE)[int(rng.integers(4 if wall_kind else 5))]
            mesh, extra, (hx, hz) = _piece(rng, kind)
            _place(rng, plan, kind, mesh, extra, hx, hz, wall_kind, room, (0, 1, 2, 3), door_zones)
    c.rig_room = rig_room
    c.plan = plan


def _rig_spot(c: _House) -> None:
    """A free spot for the rig in its room, `keep` from the walls and every footprint (pieces nearest the room centre dropped until one is found); the house-to-world transform `T`."""
    rng, h_rig, keep, heading, rooms, rig_room, plan = c.rng, c.h_rig, c.keep, c.heading, c.rooms, c.rig_room, c.plan
    # ---- rig spot in its room: far enough from walls and every footprint (remove pieces if needed)
    rx0, rx1, rz0, rz1 = rooms[rig_room]
    spot = None
    while spot is None:
        for _ in range(300):
            x = float(rng.uniform(rx0 + keep, rx1 - keep))
            z = float(rng.uniform(rz0 + keep, rz1 - keep))
            if all(_point_rect_dist(x, z, q[-1]) >= keep for q in plan):
                spot = (x, z)
                break
        if spot is None:  # crowded: drop the piece nearest to the room centre and retry
            cx, cz = (rx0 + rx1) / 2, (rz0 + rz1) / 2
            j = int(np.argmin([_point_rect_dist(cx, cz, q[-1]) for q in plan]))
            plan.pop(j)
    px, pz = spot
    T = g.rotation_y(-heading) @ g.translation([-px, h_rig, -pz])  # house frame -> world (rig) frame
    c.T = T
    c.rx0 = rx0
    c.rx1 = rx1
    c.rz0 = rz0
    c.rz1 = rz1


def _shell(c: _House) -> None:
    """Wall paint, ceiling and two floor materials; the walls, a floor per room and the ceiling."""
    rng, b, res, H, rooms, walls, W, D, rig_room, T = (
        c.rng,
        c.b,
        c.res,
        c.H,
        c.rooms,
        c.walls,
        c.W,
        c.D,
        c.rig_room,
        c.T,
    )
    # ---- materials: one wall paint and ceiling for the house, a floor per room
    wall_mat = make_material("plaster", rng, res, "wall_paint", tint=(1.12, 1.12, 1.14))
    ceil_mat = make_material("plaster", rng, res, "ceiling", tint=(1.2, 1.2, 1.2))
    floor_kinds = ("wood_floor", "wood_floor", "tiles", "fabric")
    floor_mats = [
        make_material(floor_kinds[int(rng.integers(len(floor_kinds)))], rng, res, f"floor_{i}") for i in range(2)
    ]
    for name, ln, m, openings in walls:
        b.add(f"wall_{name}", _wall_pieces(ln, H, openings), wall_mat, "wall", T @ m, tile_m=TILE_M["plaster"])
    for i, (key, (x0, x1, z0, z1)) in enumerate(rooms.items()):
        fm = floor_mats[int(rng.integers(len(floor_mats)))]
        name = "floor" if key == rig_room else f"floor_{i}"
        b.add(
            name,
            _bx(x0 - WALL_T / 2, x1 + WALL_T / 2, -0.1, 0.0, z0 - WALL_T / 2, z1 + WALL_T / 2),
            fm,
            "floor",
            T,
            tile_m=TILE_M[fm.texture.spec["material"]] if fm.texture is not None else 1.0,
        )
    b.add(
        "ceiling",
        _bx(-W / 2 - WALL_T, W / 2 + WALL_T, H, H + 0.1, -D / 2 - WALL_T, D / 2 + WALL_T),
        ceil_mat,
        "ceiling",
        T,
        tile_m=TILE_M["plaster"],
    )


def _openings(c: _House) -> None:
    """Door casings, window frames and thin glass panes."""
    rng, b, walls, doors, T = c.rng, c.b, c.walls, c.doors, c.T
    # ---- door casings, front door leaf, windows
    casing_mat = Material("casing_paint", kind="principled", roughness=0.35, albedo=(0.75, 0.74, 0.71))
    cas = [g.transformed(_casing(u0, u0 + 0.9, 2.05, WALL_T), walls[k][2]) for k, u0 in doors]
    if cas:
        b.add("door_casings", g.concat(cas), casing_mat, "door", T)
    frame_mat = Material("window_frame", kind="principled", roughness=0.35, albedo=(0.8, 0.8, 0.78))
    glass_mat = make_material("glass", rng)
    wi = 0
    for _, _, m, openings in walls:
        for u0, u1, v0, v1 in openings:
            if v0 <= 0:  # a door
                continue
            f = 0.05
            frame = g.concat(
                [
                    _bx(u0, u0 + f, v0, v1, 0.04, 0.11),
                    _bx(u1 - f, u1, v0, v1, 0.04, 0.11),
                    _bx(u0 + f + 0.001, u1 - f - 0.001, v0, v0 + f, 0.04, 0.11),
                    _bx(u0 + f + 0.001, u1 - f - 0.001, v1 - f, v1, 0.04, 0.11),
                ]
            )
            b.add(f"window_{wi}_frame", frame, frame_mat, "window", T @ m)
            pane = _bx(u0 + f + 0.002, u1 - f - 0.002, v0 + f + 0.002, v1 - f - 0.002, 0.07, 0.08)
            b.add(f"window_{wi}_glass", pane, glass_mat, "glass", T @ m, tags={"glass"})
            wi += 1


def _furniture(c: _House) -> None:
    """The furniture objects of the plan (their materials first), with books, bedding and lamp bulbs."""
    rng, b, plan, T = c.rng, c.b, c.plan, c.T
    # ---- furniture objects (wood, fabric, painted metal from the materials library)
    woods = [make_material("wood_floor", rng, 256, f"wood_{i}") for i in range(2)]
    fabrics = [make_material("fabric", rng, 256, f"fabric_{i}") for i in range(3)]
    metal = make_material("painted_metal", rng, 256, "furniture_metal")
    for i, (kind, cx, cz, quarter, mesh, extra, _) in enumerate(plan):
        m = T @ g.translation([cx, 0, cz]) @ g.rotation_y(quarter * np.pi / 2)
        if kind in ("table", "chair", "shelf", "cabinet"):
            mat = woods[int(rng.integers(len(woods)))] if rng.random() < 0.8 else metal
        elif kind == "lamp":
            mat = metal
        else:
            mat = fabrics[int(rng.integers(len(fabrics)))]
        b.add(
            f"{kind}_{i}",
            mesh,
            mat,
            "furniture",
            m,
            tags={"thin"} if kind == "lamp" else (),
            tile_m=float(rng.uniform(0.6, 1.2)),
        )
        if extra is not None:
            if kind == "shelf":
                b.add(
                    f"{kind}_{i}_books",
                    extra,
                    b.material(f"books_{i}", kinds=("stripes",), textured=True),
                    "decoration",
                    m,
                    tile_m=0.3,
                )
            elif kind == "bed":
                b.add(
                    f"{kind}_{i}_bedding",
                    extra,
                    fabrics[int(rng.integers(len(fabrics)))],
                    "furniture",
                    m,
                    tile_m=float(rng.uniform(0.3, 1.0)),
                )
            else:  # lamp bulb
                b.add(
                    f"{kind}_{i}_bulb",
                    extra,
                    Material(f"bulb_{i}", kind="emissive", emission=(12.0, 10.8, 8.4)),
                    "light",
                    m,
                    smooth=True,
                )


def _decoration(c: _House) -> None:
    """A rug in the rig's room (maybe) and pictures on the walls."""
    p, rng, b, H, walls, T, rx0, rx1, rz0, rz1 = c.p, c.rng, c.b, c.H, c.walls, c.T, c.rx0, c.rx1, c.rz0, c.rz1
    # ---- rugs and pictures (in the rig's room)
    W0, D0 = rx1 - rx0, rz1 - rz0
    if rng.random() < 0.6:
        rw, rd = float(rng.uniform(1.0, min(3.0, W0 - 0.4))), float(rng.uniform(0.8, min(2.5, D0 - 0.4)))
        rx = float(rng.uniform(rx0 + rw / 2 + 0.1, rx1 - rw / 2 - 0.1))
        rz = float(rng.uniform(rz0 + rd / 2 + 0.1, rz1 - rd / 2 - 0.1))
        b.add(
            "rug",
            _bx(rx - rw / 2, rx + rw / 2, 0.0, 0.01, rz - rd / 2, rz + rd / 2),
            make_material("fabric", rng, 256, "rug"),
            "decoration",
            T,
            tile_m=0.5,
        )
    for j in range(int(rng.integers(0, p.n_pictures_max + 1))):
        k = int(rng.integers(4))
        ln = walls[k][1]
        pw, ph = float(rng.uniform(0.3, 1.0)), float(rng.uniform(0.3, 0.8))
        lo = WALL_T + 0.2 if k in (0, 2) else 0.2
        if ln - 2 * lo < pw:
            continue
        u0 = float(rng.uniform(lo, ln - lo - pw))
        v0 = float(rng.uniform(1.1, max(1.11, min(1.8, H - 0.2 - ph))))
        if any(not (u0 + pw + 0.05 <= o[0] or o[1] + 0.05 <= u0) for o in walls[k][3]):
            continue
        b.add(
            f"picture_{j}",
            _bx(u0, u0 + pw, v0, v0 + ph, -0.02, 0.0),
            b.material(f"picture_{j}", kinds=("blobs", "perlin", "marble"), textured=True),
            "decoration",
            T @ walls[k][2],
            mapping="planar",
            axis="z",
            tile_m=max(pw, ph),
        )


def _ceiling_lights(c: _House) -> None:
    """Emissive ceiling panels, 1 to n_ceiling_lights_max per room (one in the corridor)."""
    p, rng, b, H, rooms, corridor, T = c.p, c.rng, c.b, c.H, c.rooms, c.corridor, c.T
    # ---- ceiling lights: one or more emissive panels per room
    emission = tuple(float(x) for x in np.array([4.2, 4.1, 3.9]) * rng.uniform(0.8, 1.2))
    light_mat = Material("ceiling_light", kind="emissive", emission=emission)
    c = 0
    for key, (x0, x1, z0, z1) in rooms.items():
        n_l = 1 if key[1] == corridor else int(rng.integers(1, p.n_ceiling_lights_max + 1))
        nx = max(1, int(round(np.sqrt(n_l * (x1 - x0) / (z1 - z0)))))
        nz = int(np.ceil(n_l / nx))
        for ix in range(nx):
            for iz in range(nz):
                x = x0 + (ix + 0.5) * (x1 - x0) / nx
                z = z0 + (iz + 0.5) * (z1 - z0) / nz
                b.add(
                    f"ceiling_light_{c}",
                    _bx(x - 0.45, x + 0.45, H - 0.03, H - 0.001, z - 0.3, z + 0.3),
                    light_mat,
                    "light",
                    T,
                )
                c += 1


def _outdoors(c: _House) -> None:
    """Grass half a metre below the floor and a physically based sun and sky."""
    rng, b, T = c.rng, c.b, c.T
    # ---- outdoors: grass half a metre below the floor, physically based sun and sky
    b.add(
        "ground",
        _bx(-60, 60, -0.7, -0.5, -60, 60),
        make_material("grass", rng, 256, "ground"),
        "ground",
        T,
        tile_m=TILE_M["grass"],
    )
    sun_el, sun_az = float(rng.uniform(15, 60)), float(rng.uniform(0, 360))
    b.lights.append(SunSkyLight(tuple(sun_direction(sun_el, sun_az)), turbidity=float(rng.uniform(2.5, 4.0))))


@register_generator(
    "house",
    HouseParams,
    "OmniHouse-like furnished interior: several rooms connected by doors (sometimes a corridor), "
    "windows with daylight, ceiling lights, furniture; rig in the largest room",
)
def generate_house(p: HouseParams, rng: np.random.Generator) -> Scene:
    """The house's own draws (ceiling height, rig height, heading, furniture density), then the sections in
    this order: floor plan, furniture plan, rig spot, shell, openings, furniture, decoration, ceiling lights,
    outdoors (each draws from the one stream in its own order)."""
    b = SceneBuilder("house", rng, p.texture_res, p.textureless_fraction)
    res = p.texture_res
    H = float(rng.uniform(p.room_height_min_m, p.room_height_max_m))
    h_rig = float(rng.uniform(p.rig_height_min_m, p.rig_height_max_m))
    h_rig = max(min(h_rig, H - p.rig_ceiling_gap_m), p.rig_height_min_m)
    keep = max(p.rig_radius_m + p.clearance_m + 0.15, p.rig_keep_m)
    heading = float(rng.uniform(0.0, 2 * np.pi))  # drawn either way: the stream order stays the same
    heading = heading if p.rig_heading else 0.0
    furniture_cap = int(rng.integers(p.n_furniture_min, p.n_furniture_max + 1))

    c = _House(p, rng, b, res, H, h_rig, keep, heading, furniture_cap)
    for section in (
        _floor_plan,
        _furniture_plan,
        _rig_spot,
        _shell,
        _openings,
        _furniture,
        _decoration,
        _ceiling_lights,
        _outdoors,
    ):
        section(c)
    rooms, W, D, rx0, rx1, rz0, rz1 = c.rooms, c.W, c.D, c.rx0, c.rx1, c.rz0, c.rz1
    return b.build(
        bounds_around(b.objects, 1.0),
        FILM_GAIN,
        {
            "rig_radius_m": p.rig_radius_m,
            "clearance_m": p.clearance_m,
            "room_size_m": (rx1 - rx0, H, rz1 - rz0),
            "house_size_m": (W, H, D),
            "n_rooms": len(rooms),
            "rig_height_m": h_rig,
            "rig_heading_deg": float(np.degrees(heading)),
        },
    )
