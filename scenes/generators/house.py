"""``house``: OmniHouse-like furnished rooms.

One rectangular room per scene: walls (with a door opening and its door leaf, swung
outwards, and 0-3 windows with frames and glass panes), floor, ceiling, 1-3 emissive
ceiling lights, furniture built from primitives (tables, chairs, shelves with books,
beds, sofas, cabinets, floor lamps), rugs and pictures, and an outdoor ground below the
windows lit by a gradient sky (plus, sometimes, a sun).  Furniture is placed on a 2D
footprint plan (against walls or free-standing, no overlaps); the rig is then put at a
plausible height (``rig_height_*``) on a free spot whose horizontal distance to every
wall and footprint is at least ``rig_radius_m + clearance_m + 0.15`` m.  The world is
the rig frame: the floor is at ``y = +rig height``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .. import geometry as g
from ..model import EnvironmentLight, Material, Scene, SceneError, SunLight
from ..registry import param, register_generator
from ..textures import sky_image
from ._common import SceneBuilder, bounds_around, sun_direction

WALL_T = 0.15  # wall thickness, m


@dataclass
class HouseParams:
    room_width_min_m: float = param(3.5, "minimum room width (X), m", min=2.5)
    room_width_max_m: float = param(8.0, "maximum room width (X), m", min=2.5)
    room_depth_min_m: float = param(3.5, "minimum room depth (Z), m", min=2.5)
    room_depth_max_m: float = param(9.0, "maximum room depth (Z), m", min=2.5)
    room_height_min_m: float = param(2.4, "minimum floor-to-ceiling height, m", min=1.5)
    room_height_max_m: float = param(3.2, "maximum floor-to-ceiling height, m", min=1.5)
    rig_height_min_m: float = param(1.0, "minimum rig height above the floor, m", min=0.1)
    rig_height_max_m: float = param(1.7, "maximum rig height above the floor, m", min=0.1)
    n_furniture_min: int = param(4, "minimum number of furniture pieces attempted", min=0, max=60)
    n_furniture_max: int = param(10, "maximum number of furniture pieces attempted", min=0, max=60)
    n_windows_max: int = param(3, "maximum number of windows", min=0, max=8)
    door: bool = param(True, "cut a door opening with a door leaf")
    n_ceiling_lights_max: int = param(3, "maximum number of ceiling lights (at least one)", min=1, max=9)
    n_pictures_max: int = param(3, "maximum number of pictures on the walls", min=0, max=12)
    textureless_fraction: float = param(0.2, "share of deliberately textureless surfaces", min=0.0, max=1.0)
    texture_res: int = param(256, "procedural texture resolution, texels per side", min=8, max=2048)
    rig_radius_m: float = param(0.6, "radius of the camera square around the rig centre, m", min=0.0)
    clearance_m: float = param(0.3, "minimum distance from any camera centre to geometry, m", min=0.0)

    def __post_init__(self) -> None:
        for a in ("room_width", "room_depth", "room_height", "rig_height"):
            if getattr(self, f"{a}_min_m") > getattr(self, f"{a}_max_m"):
                raise SceneError(f"generator 'house': {a}_min_m must be <= {a}_max_m")
        if self.n_furniture_min > self.n_furniture_max:
            raise SceneError("generator 'house': n_furniture_min must be <= n_furniture_max")
        keep = self.rig_radius_m + self.clearance_m + 0.15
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
            parts.append(
                _bx(sx * lx - 0.018, sx * lx + 0.018, 0, sh - 0.02, sz * lx - 0.018, sz * lx + 0.018)
            )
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
                books.append(
                    _bx(x, x + bw - 0.003, v0 + 0.02, v0 + 0.02 + bh, -d / 2 + 0.02, -d / 2 + 0.02 + bd)
                )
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


@register_generator(
    "house",
    HouseParams,
    "OmniHouse-like furnished room: walls with door and windows, floor, "
    "ceiling lights, primitive furniture; rig on a free spot",
)
def generate_house(p: HouseParams, rng: np.random.Generator) -> Scene:
    b = SceneBuilder("house", rng, p.texture_res, p.textureless_fraction)
    W = float(rng.uniform(p.room_width_min_m, p.room_width_max_m))
    D = float(rng.uniform(p.room_depth_min_m, p.room_depth_max_m))
    H = float(rng.uniform(p.room_height_min_m, p.room_height_max_m))
    h_rig = float(rng.uniform(p.rig_height_min_m, p.rig_height_max_m))
    keep = p.rig_radius_m + p.clearance_m + 0.15

    # walls: (name, length, local->room transform); interior face at local w = 0
    walls = [
        ("north", W + 2 * WALL_T, g.translation([-W / 2 - WALL_T, 0, D / 2])),
        ("east", D, g.translation([W / 2, 0, D / 2]) @ g.rotation_y(np.pi / 2)),
        ("south", W + 2 * WALL_T, g.translation([W / 2 + WALL_T, 0, -D / 2]) @ g.rotation_y(np.pi)),
        ("west", D, g.translation([-W / 2, 0, -D / 2]) @ g.rotation_y(-np.pi / 2)),
    ]
    openings: dict[int, list[tuple[float, float, float, float]]] = {k: [] for k in range(4)}
    door_info = None
    if p.door:
        k = int(rng.integers(4))
        ln = walls[k][1]
        lo = WALL_T + 0.2 if k in (0, 2) else 0.2
        u0 = float(rng.uniform(lo, ln - lo - 0.9))
        openings[k].append((u0, u0 + 0.9, 0.0, 2.05))
        door_info = (k, u0, float(rng.uniform(0.0, np.radians(80))))
    for _ in range(int(rng.integers(0, p.n_windows_max + 1))):
        k = int(rng.integers(4))
        ln = walls[k][1]
        ww, wh = float(rng.uniform(0.8, 1.6)), float(rng.uniform(0.9, 1.5))
        sill = float(rng.uniform(0.7, 1.0))
        wh = min(wh, H - 0.25 - sill)
        lo = WALL_T + 0.3 if k in (0, 2) else 0.3
        if ln - 2 * lo < ww or wh < 0.4:
            continue
        u0 = float(rng.uniform(lo, ln - lo - ww))
        cand = (u0, u0 + ww, sill, sill + wh)
        if all(cand[1] + 0.25 <= o[0] or o[1] + 0.25 <= cand[0] for o in openings[k]):
            openings[k].append(cand)

    # ---- furniture plan (2D footprints in the room's XZ plane)
    plan = []  # (kind, cx, cz, quarter, meshes..., rect)
    n_furn = int(rng.integers(p.n_furniture_min, p.n_furniture_max + 1))
    door_zone = None
    if door_info is not None:
        k, u0, _ = door_info
        m = walls[k][2]
        pts = [m[:3, :3] @ np.array([u, 0, w]) + m[:3, 3] for u in (u0, u0 + 0.9) for w in (0.0, -0.9)]
        pts = np.array(pts)
        door_zone = (pts[:, 0].min(), pts[:, 0].max(), pts[:, 2].min(), pts[:, 2].max())
    for _ in range(n_furn):
        wall_kind = rng.random() < 0.5
        kind = (WALL_FURNITURE if wall_kind else FREE_FURNITURE)[int(rng.integers(5 if not wall_kind else 4))]
        extra = None
        if kind == "table":
            mesh, (hx, hz) = _table(rng)
        elif kind == "chair":
            mesh, (hx, hz) = _chair(rng)
        elif kind == "shelf":
            mesh, (hx, hz), extra = _shelf(rng)
        elif kind == "bed":
            mesh, extra, (hx, hz) = _bed(rng)
        elif kind == "sofa":
            mesh, (hx, hz) = _sofa(rng)
        elif kind == "cabinet":
            mesh, (hx, hz) = _cabinet(rng)
        else:
            mesh, extra, (hx, hz) = _lamp(rng)
        placed = None
        for _ in range(30):
            if wall_kind:
                k = int(rng.integers(4))
                # back of the piece (local -z) against wall k; quarter turns about Y
                quarter = [2, 3, 0, 1][k]
                ext_u = hx
                if k in (0, 2):
                    cx = float(rng.uniform(-W / 2 + ext_u, W / 2 - ext_u)) if W / 2 > ext_u else None
                    cz = (D / 2 - hz - 0.005) * (1 if k == 0 else -1)
                else:
                    cz = float(rng.uniform(-D / 2 + ext_u, D / 2 - ext_u)) if D / 2 > ext_u else None
                    cx = (W / 2 - hz - 0.005) * (1 if k == 1 else -1)
                if cx is None or cz is None:
                    continue
            else:
                quarter = int(rng.integers(4))
                ex, ez = (hz, hx) if quarter % 2 else (hx, hz)
                if W / 2 - ex - 0.05 <= 0 or D / 2 - ez - 0.05 <= 0:
                    break
                cx = float(rng.uniform(-W / 2 + ex + 0.05, W / 2 - ex - 0.05))
                cz = float(rng.uniform(-D / 2 + ez + 0.05, D / 2 - ez - 0.05))
            rect = _rect_of(cx, cz, hx, hz, quarter)
            if (
                rect[0] < -W / 2 - 1e-6
                or rect[1] > W / 2 + 1e-6
                or rect[2] < -D / 2 - 1e-6
                or rect[3] > D / 2 + 1e-6
            ):
                continue
            if door_zone is not None and _overlap(rect, door_zone, 0.0):
                continue
            if any(_overlap(rect, q[-1]) for q in plan):
                continue
            placed = (kind, cx, cz, quarter, mesh, extra, rect)
            break
        if placed is not None:
            plan.append(placed)

    # ---- rig spot: far enough from walls and every footprint (remove pieces if needed)
    spot = None
    while spot is None:
        for _ in range(300):
            x = float(rng.uniform(-W / 2 + keep, W / 2 - keep))
            z = float(rng.uniform(-D / 2 + keep, D / 2 - keep))
            if all(_point_rect_dist(x, z, q[-1]) >= keep for q in plan):
                spot = (x, z)
                break
        if spot is None:  # crowded: drop the piece nearest to the room centre and retry
            j = int(np.argmin([_point_rect_dist(0.0, 0.0, q[-1]) for q in plan]))
            plan.pop(j)
    px, pz = spot
    T = g.translation([-px, h_rig, -pz])  # room frame -> world (rig) frame

    # ---- materials (walls share one, floor / ceiling one each)
    wall_mat = b.material("wall_paint", kinds=("noise", "perlin", "stripes", "blobs", "marble", "bricks"))
    floor_mat = b.material("floor", kinds=("wood", "tiles", "checker", "marble", "noise"))
    ceil_mat = b.material(
        "ceiling",
        kinds=("noise", "perlin", "tiles"),
        textured=bool(rng.random() < 0.5 * (1 - p.textureless_fraction)),
    )
    for k, (name, ln, m) in enumerate(walls):
        b.add(
            f"wall_{name}",
            _wall_pieces(ln, H, openings[k]),
            wall_mat,
            "wall",
            T @ m,
            tile_m=float(rng.uniform(0.8, 2.0)),
        )
    b.add(
        "floor",
        _bx(-W / 2 - WALL_T, W / 2 + WALL_T, -0.1, 0.0, -D / 2 - WALL_T, D / 2 + WALL_T),
        floor_mat,
        "floor",
        T,
        tile_m=float(rng.uniform(0.8, 2.5)),
    )
    b.add(
        "ceiling",
        _bx(-W / 2 - WALL_T, W / 2 + WALL_T, H, H + 0.1, -D / 2 - WALL_T, D / 2 + WALL_T),
        ceil_mat,
        "ceiling",
        T,
        tile_m=float(rng.uniform(1.0, 3.0)),
    )

    # ---- door leaf and windows
    frame_mat = Material("window_frame", albedo=(0.8, 0.8, 0.78))
    glass_mat = Material("window_glass", kind="dielectric", ior=1.5)
    if door_info is not None:
        k, u0, ang = door_info
        door_mat = b.material("door", kinds=("wood", "noise", "stripes"))
        leaf = _bx(0.0, 0.88, 0.0, 2.03, 0.0, 0.04)
        m = walls[k][2] @ g.translation([u0 + 0.01, -0.005, WALL_T]) @ g.rotation_y(-ang)
        b.add("door", leaf, door_mat, "door", T @ m, tile_m=1.0)
    wi = 0
    for k, (_, _, m) in enumerate(walls):
        for u0, u1, v0, v1 in openings[k]:
            if v0 <= 0:  # the door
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

    # ---- furniture objects
    for i, (kind, cx, cz, quarter, mesh, extra, _) in enumerate(plan):
        m = T @ g.translation([cx, 0, cz]) @ g.rotation_y(quarter * np.pi / 2)
        if kind in ("table", "chair", "shelf", "cabinet"):
            mat = b.material(f"{kind}_{i}", kinds=("wood", "noise", "marble"))
        else:
            mat = b.material(f"{kind}_{i}", kinds=("noise", "perlin", "stripes", "checker", "blobs"))
        b.add(
            f"{kind}_{i}",
            mesh,
            mat,
            "furniture",
            m,
            tags={"thin"} if kind == "lamp" else (),
            tile_m=float(rng.uniform(0.3, 1.0)),
        )
        if extra is not None:
            if kind == "shelf":
                b.add(
                    f"{kind}_{i}_books",
                    extra,
                    b.material(f"books_{i}", kinds=("blobs", "stripes"), textured=True),
                    "decoration",
                    m,
                    tile_m=0.3,
                )
            elif kind == "bed":
                b.add(
                    f"{kind}_{i}_bedding",
                    extra,
                    b.material(f"bedding_{i}", kinds=("stripes", "checker", "blobs", "perlin")),
                    "furniture",
                    m,
                    tile_m=float(rng.uniform(0.3, 1.0)),
                )
            else:  # lamp bulb
                b.add(
                    f"{kind}_{i}_bulb",
                    extra,
                    Material(f"bulb_{i}", kind="emissive", emission=(6.0, 5.4, 4.2)),
                    "light",
                    m,
                    smooth=True,
                )

    # ---- rugs and pictures
    if rng.random() < 0.6:
        rw, rd = float(rng.uniform(1.0, min(3.0, W - 0.4))), float(rng.uniform(0.8, min(2.5, D - 0.4)))
        rx, rz = (
            float(rng.uniform(-W / 2 + rw / 2 + 0.1, W / 2 - rw / 2 - 0.1)),
            float(rng.uniform(-D / 2 + rd / 2 + 0.1, D / 2 - rd / 2 - 0.1)),
        )
        b.add(
            "rug",
            _bx(rx - rw / 2, rx + rw / 2, 0.0, 0.01, rz - rd / 2, rz + rd / 2),
            b.material("rug", kinds=("stripes", "checker", "blobs", "tiles"), textured=True),
            "decoration",
            T,
            tile_m=max(rw, rd),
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
        if any(not (u0 + pw + 0.05 <= o[0] or o[1] + 0.05 <= u0) for o in openings[k]):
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

    # ---- ceiling lights (emissive boxes just below the ceiling)
    n_l = int(rng.integers(1, p.n_ceiling_lights_max + 1))
    nx = max(1, int(round(np.sqrt(n_l * W / D))))
    nz = int(np.ceil(n_l / nx))
    emission = tuple(float(x) for x in np.array([5.0, 4.8, 4.3]) * rng.uniform(0.7, 1.3))
    light_mat = Material("ceiling_light", kind="emissive", emission=emission)
    c = 0
    for ix in range(nx):
        for iz in range(nz):
            if c == n_l:
                break
            x = -W / 2 + (ix + 0.5) * W / nx
            z = -D / 2 + (iz + 0.5) * D / nz
            b.add(
                f"ceiling_light_{c}",
                _bx(x - 0.25, x + 0.25, H - 0.03, H - 0.001, z - 0.25, z + 0.25),
                light_mat,
                "light",
                T,
            )
            c += 1

    # ---- outdoors: ground half a metre below the floor, sky (and maybe a sun)
    ground_mat = b.material("ground", kinds=("noise", "perlin"), textured=True)
    b.add("ground", _bx(-60, 60, -0.7, -0.5, -60, 60), ground_mat, "ground", T, tile_m=4.0)
    sun_el, sun_az = float(rng.uniform(15, 60)), float(rng.uniform(0, 360))
    sdir = sun_direction(sun_el, sun_az)
    b.lights.append(
        EnvironmentLight(
            radiance=(1.0, 1.0, 1.0),
            image=sky_image(32, zenith=(0.3, 0.45, 0.9), horizon=(0.9, 0.95, 1.0), ground=(0.25, 0.22, 0.2)),
            name="sky",
        )
    )
    if rng.random() < 0.5:
        b.lights.append(SunLight(tuple(sdir), (np.pi * 1.0, np.pi * 0.95, np.pi * 0.85)))
    scene = b.build(
        bounds_around(b.objects, 1.0),
        1.0,
        {
            "rig_radius_m": p.rig_radius_m,
            "clearance_m": p.clearance_m,
            "room_size_m": (W, H, D),
            "rig_height_m": h_rig,
        },
    )
    return scene
