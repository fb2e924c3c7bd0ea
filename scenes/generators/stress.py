"""``stress``: parameterised visibility-conflict scenes for wide-baseline fisheye rigs.

Inside a textured box room (an enclosure), each feature can be switched on or off and
swept through its parameters:

* **thin poles** (``poles``): vertical floor-to-ceiling cylinders of diameter
  ``pole_diameter_m`` at horizontal distance ``pole_distance_m`` on the bisector between
  adjacent cameras ``k`` and ``k+1`` for each ``k`` in ``pole_pairs`` (optionally turned
  off the bisector by ``pole_azimuth_offset_deg``).  Provokes occlusion leakage.
* **faces object** (``faces_object``): a cube whose six faces carry six different
  procedural textures (a 2x3 atlas), either *inside* the rig baseline
  (``faces_object_distance_m = 0``: at the rig centre, sized automatically to keep
  ``clearance_m`` from every camera) or just outside it (distance > 0 at
  ``faces_object_azimuth_deg``).  Different cameras see different faces: self-occlusion.
* **fence / lattice** (``fence``): a grid of thin bars in front of the room wall.
* **near occluder** (``near_occluder``): a box ``occluder_distance_m`` in front of camera
  ``occluder_camera`` along its outward axis, seen by that camera only.
* **mirror** (``mirror``) and **glass pane** (``glass``, with a textured box behind it):
  non-Lambertian surfaces whose apparent depth differs between cameras.

Azimuths are measured from +Z (front) towards +X (right); distances from the rig centre
in metres.  The rig sits ``floor_distance_m`` above the floor.

**Layout per frame** (``layout``). With ``layout: random`` (the default) every frame draws the room and
the features' positions, sizes and azimuths (:func:`draw_layout`, its ranges in :data:`RANDOM_RANGES`),
so that no two frames share the ground truth and a blind per-pixel prior cannot memorise it; the
switches (``poles``, ``fence``, ...), ``pole_pairs``, the pole diameter, the fence bars and the
thicknesses stay the ones given (they are what a sweep varies). The drawn values are recorded in
``scene.metadata["layout"]``. With ``layout: fixed`` the parameters are used exactly as given, the same
scene in every frame (for sweeps).

**Scoreable by default.** The default faces cube stands outside the baseline
(``faces_object_distance_m`` 3 m). The cube *inside* the baseline (``faces_object_distance_m: 0``) is
an explicit option that is not scoreable: it encloses the rig origin, where the ERP ground truth is
taken, so the ERP ground truth is the inside of the cube, nearer than any rig's min depth (99.98 % of
the pixels invalid with the omnimvs-urban rig); ``rigsim preview`` then shows nothing but the cube. Use
it for the per-camera images and the fisheye ground truth only.

Random stream order: the layout draws (random mode only, in the order of :func:`draw_layout`), then the
room texture, the pole texture, the cube's atlas, the fence, occluder and behind-glass materials, each
feature's ``jitter_m`` draw following its material.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any

import numpy as np

from .. import geometry as g
from ..model import Material, PointLight, Scene, SceneError, Texture
from ..registry import GeneratorParams, param, register_generator
from ..textures import atlas, random_texture
from ..validate import default_rig_centres
from ._common import SceneBuilder, bounds_around


@dataclass(frozen=True)
class StressParams(GeneratorParams):
    layout: str = param(
        "random",
        "random: the room and the features' positions, sizes and azimuths drawn per frame (documented ranges); "
        "fixed: exactly the parameters below, the same scene every frame",
        choices=("random", "fixed"),
    )
    room_half_size_m: float = param(8.0, "half width of the square room around the rig, m", min=2.0)
    room_height_m: float = param(5.0, "floor-to-ceiling height, m", min=1.0)
    floor_distance_m: float = param(1.5, "rig height above the floor, m", min=0.1)
    poles: bool = param(True, "add thin vertical poles on camera bisectors")
    pole_distance_m: float = param(2.0, "horizontal distance of each pole axis from the rig centre, m", min=0.0)
    pole_diameter_m: float = param(0.02, "pole diameter, m", min=0.0005)
    pole_pairs: str = param("0", "comma-separated camera-pair indices k (bisector of cameras k and k+1), e.g. '0,2'")
    pole_azimuth_offset_deg: float = param(0.0, "rotate the poles off the bisector by this azimuth, degrees")
    pole_textured: bool = param(True, "stripe-textured poles (false: uniform colour)")
    faces_object: bool = param(True, "add a cube with a different texture on each face")
    faces_object_distance_m: float = param(
        3.0,
        "distance of the cube centre from the rig centre, m (0 = inside the baseline, around the rig origin: "
        "not scoreable, the ERP ground truth is then the cube's inside)",
        min=0.0,
    )
    faces_object_azimuth_deg: float = param(45.0, "azimuth of the cube centre when the distance is > 0, degrees")
    faces_object_size_m: float = param(
        0.0,
        "cube edge length (0 = automatic: largest that keeps the clearance at the centre, 0.5 m outside), m",
        min=0.0,
    )
    faces_object_yaw_deg: float = param(0.0, "rotation of the cube about the vertical axis, degrees")
    fence: bool = param(True, "add a fence / lattice of thin bars")
    fence_distance_m: float = param(3.0, "distance from the rig centre to the fence plane, m", min=0.0)
    fence_azimuth_deg: float = param(180.0, "azimuth of the fence centre, degrees")
    fence_width_m: float = param(4.0, "fence width, m", min=0.05)
    fence_height_m: float = param(2.5, "fence height above the floor, m", min=0.05)
    fence_bar_thickness_m: float = param(0.03, "bar thickness, m", min=0.001)
    fence_spacing_m: float = param(0.15, "distance between bar centres, m", min=0.005)
    fence_lattice: bool = param(True, "horizontal bars at the same spacing (false: rails at top and bottom only)")
    near_occluder: bool = param(True, "add an occluder close to one camera")
    occluder_camera: int = param(
        3, "index of the camera the occluder sits in front of (0 front, 1 right, 2 back, 3 left)", min=0
    )
    occluder_distance_m: float = param(0.45, "distance from that camera centre to the occluder's near face, m", min=0.0)
    occluder_size_m: float = param(0.3, "occluder cube edge, m", min=0.01)
    mirror: bool = param(True, "add a mirror (ideal conductor)")
    mirror_distance_m: float = param(4.0, "distance from the rig centre to the mirror surface, m", min=0.0)
    mirror_azimuth_deg: float = param(90.0, "azimuth of the mirror centre, degrees")
    mirror_size_m: tuple[float, float] = param((2.0, 2.0), "mirror width and height, m")
    glass: bool = param(True, "add a glass pane (dielectric) with a textured box behind it")
    glass_distance_m: float = param(2.5, "distance from the rig centre to the pane, m", min=0.0)
    glass_azimuth_deg: float = param(-60.0, "azimuth of the pane centre, degrees")
    glass_size_m: tuple[float, float] = param((1.5, 2.0), "pane width and height, m")
    glass_thickness_m: float = param(0.01, "pane thickness, m", min=0.001)
    jitter_m: float = param(0.0, "random displacement (std, m) of feature positions, for variety", min=0.0)

    def __post_init__(self) -> None:
        super().__post_init__()
        if not 0 <= self.occluder_camera <= 3:
            raise SceneError("generator 'stress': occluder_camera must be 0..3 (default rig)")
        try:
            ks = [int(k) for k in self.pole_pairs.split(",") if k.strip()]
        except ValueError:
            raise SceneError(
                f"generator 'stress': pole_pairs must be comma-separated integers 0..3, got {self.pole_pairs!r}"
            ) from None
        if any(not 0 <= k <= 3 for k in ks):
            raise SceneError(f"generator 'stress': pole_pairs entries must be 0..3, got {self.pole_pairs!r}")
        if self.floor_distance_m >= self.room_height_m:
            raise SceneError("generator 'stress': floor_distance_m must be < room_height_m")
        if min(self.mirror_size_m) <= 0 or min(self.glass_size_m) <= 0:
            raise SceneError("generator 'stress': mirror_size_m and glass_size_m must be positive")

    def pole_pair_list(self) -> list[int]:
        return [int(k) for k in self.pole_pairs.split(",") if k.strip()]


RANDOM_RANGES: dict[str, tuple[float, float]] = {
    "room_half_size_m": (5.0, 12.0),
    "room_height_m": (3.5, 7.0),
    "floor_distance_m": (1.2, 2.0),
    "pole_distance_m": (1.8, 5.0),
    "pole_azimuth_offset_deg": (-25.0, 25.0),
    "layout_azimuth_deg": (0.0, 360.0),
    "feature_azimuth_jitter_deg": (-20.0, 20.0),
    "faces_object_distance_m": (2.8, 5.0),
    "faces_object_size_m": (0.4, 1.2),
    "faces_object_yaw_deg": (0.0, 90.0),
    "fence_distance_m": (2.5, 6.0),
    "fence_width_m": (2.0, 6.0),
    "fence_height_m": (1.5, 3.5),
    "occluder_distance_m": (0.35, 0.8),
    "occluder_size_m": (0.15, 0.45),
    "mirror_distance_m": (3.0, 7.0),
    "mirror_size_m": (1.0, 3.0),
    "glass_distance_m": (2.0, 5.0),
    "glass_size_m": (1.0, 2.5),
}
"""Ranges (uniform) of the per-frame layout draws of `layout: random`. The features sit at the azimuths
layout + (0, 135, 225, 300) degrees (cube, fence, mirror, glass), each jittered by
feature_azimuth_jitter_deg; the occluder's camera is drawn among the four; distances are capped to keep
every feature 0.5 m or more inside the room, heights to stay below the ceiling."""


def draw_layout(p: StressParams, rng: np.random.Generator) -> tuple[StressParams, dict[str, Any]]:
    """The parameters of one random frame (and the drawn values): 24 uniform draws and one integer, in the
    order of `RANDOM_RANGES` (room, poles, azimuths, cube, fence, occluder, mirror, glass). Every frame
    draws all of them, whichever features are switched on, so the stream order never depends on them."""

    def u(key: str) -> float:
        lo, hi = RANDOM_RANGES[key]
        return float(rng.uniform(lo, hi))

    R, H, floor = u("room_half_size_m"), u("room_height_m"), u("floor_distance_m")
    inner = R - 0.5
    pole_d, pole_off = u("pole_distance_m"), u("pole_azimuth_offset_deg")
    base = u("layout_azimuth_deg")
    az = [base + off + u("feature_azimuth_jitter_deg") for off in (0.0, 135.0, 225.0, 300.0)]
    az = [float((a + 180.0) % 360.0 - 180.0) for a in az]
    cube_d, cube_s, cube_yaw = u("faces_object_distance_m"), u("faces_object_size_m"), u("faces_object_yaw_deg")
    fence_d, fence_w, fence_h = u("fence_distance_m"), u("fence_width_m"), u("fence_height_m")
    occ_cam = int(rng.integers(4))
    occ_d, occ_s = u("occluder_distance_m"), u("occluder_size_m")
    mirror_d, mirror_w, mirror_h = u("mirror_distance_m"), u("mirror_size_m"), u("mirror_size_m")
    glass_d, glass_w, glass_h = u("glass_distance_m"), u("glass_size_m"), u("glass_size_m")
    values = {
        "room_half_size_m": R,
        "room_height_m": H,
        "floor_distance_m": floor,
        "pole_distance_m": min(pole_d, inner),
        "pole_azimuth_offset_deg": pole_off,
        "faces_object_distance_m": min(cube_d, inner - cube_s),
        "faces_object_azimuth_deg": az[0],
        "faces_object_size_m": cube_s,
        "faces_object_yaw_deg": cube_yaw,
        "fence_distance_m": min(fence_d, inner - 0.5),
        "fence_azimuth_deg": az[1],
        "fence_width_m": fence_w,
        "fence_height_m": min(fence_h, H - 0.3),
        "occluder_camera": occ_cam,
        "occluder_distance_m": occ_d,
        "occluder_size_m": occ_s,
        "mirror_distance_m": min(mirror_d, inner),
        "mirror_azimuth_deg": az[2],
        "mirror_size_m": (mirror_w, min(mirror_h, H - 0.3)),
        "glass_distance_m": min(glass_d, inner - 2.1),
        "glass_azimuth_deg": az[3],
        "glass_size_m": (glass_w, min(glass_h, H - 0.3)),
    }
    return dataclasses.replace(p, layout="fixed", **values), values


def _azimuth_dir(deg: float) -> np.ndarray:
    a = np.radians(deg)
    return np.array([np.sin(a), 0.0, np.cos(a)])


@dataclass
class _Stage:
    """What every section of the stress scene needs: the builder, the (drawn) parameters, the random stream,
    the camera centres, the room's floor, ceiling and middle heights (y, down positive) and half size."""

    b: SceneBuilder
    p: StressParams
    rng: np.random.Generator
    centres: np.ndarray
    y_floor: float
    y_ceil: float
    y_mid: float
    R: float

    def jit(self) -> np.ndarray:
        """A feature's horizontal jitter: jitter_m standard deviation (three draws), none when jitter_m is 0."""
        if self.p.jitter_m <= 0:
            return np.zeros(3)
        j = self.rng.normal(0, self.p.jitter_m, 3)
        j[1] = 0.0
        return j


def _room(c: _Stage) -> None:
    """The textured room (the enclosure): one texture draw."""
    b, p, y_mid, R = c.b, c.p, c.y_mid, c.R
    room = g.box([2 * R, p.room_height_m, 2 * R], [0, y_mid, 0])
    b.add(
        "room",
        room,
        b.material("room", textured=True, kinds=("bricks", "tiles", "noise", "blobs", "checker")),
        "enclosure",
        tile_m=2.0,
        inward=True,
    )


def _poles(c: _Stage) -> None:
    """Thin poles on the bisectors of the camera pairs in pole_pairs: the pole texture, then a jitter per pole."""
    b, p, centres, jit, y_mid = c.b, c.p, c.centres, c.jit, c.y_mid
    pole_mat = (
        b.material("pole", textured=True, kinds=("stripes",))
        if p.pole_textured
        else Material("pole", albedo=(0.6, 0.1, 0.1))
    )
    for k in p.pole_pair_list():
        d = centres[k] + centres[(k + 1) % 4]
        az = np.degrees(np.arctan2(d[0], d[2])) + p.pole_azimuth_offset_deg
        pos = _azimuth_dir(az) * p.pole_distance_m + jit()
        mesh = g.cylinder(p.pole_diameter_m / 2, p.room_height_m - 0.002, 16)
        b.add(
            f"pole_{k}",
            mesh,
            pole_mat,
            "pole",
            g.translation([pos[0], y_mid, pos[2]]),
            tags={"thin"},
            mapping="cylindrical",
            tile_m=0.25,
        )


def _faces_cube(c: _Stage) -> None:
    """The cube with six textures (inside the baseline around the origin, or outside it): its jitter, the atlas permutation and six textures."""
    b, p, rng, jit = c.b, c.p, c.rng, c.jit
    yaw = g.rotation_y(np.radians(p.faces_object_yaw_deg))
    if p.faces_object_distance_m <= 0:
        pos = np.zeros(3)
        if p.faces_object_size_m > 0:
            size = p.faces_object_size_m
        else:
            # largest cube (half edge a) at the centre whose support towards each
            # camera stays clearance_m (+1 cm) short of the camera centre
            ps = np.radians(p.faces_object_yaw_deg)
            support = abs(np.cos(ps)) + abs(np.sin(ps))
            a = (p.rig_radius_m - p.clearance_m - 0.01) / support
            if a <= 0.01:
                raise SceneError(
                    f"generator 'stress': no cube fits inside the baseline: rig_radius_m={p.rig_radius_m} "
                    f"leaves no room for clearance_m={p.clearance_m}; set faces_object_distance_m > 0"
                )
            size = 2 * a
    else:
        pos = _azimuth_dir(p.faces_object_azimuth_deg) * p.faces_object_distance_m + jit()
        size = p.faces_object_size_m or 0.5
    kinds = ["checker", "stripes", "bricks", "blobs", "wood", "perlin"]
    sub = np.asarray(rng.permutation(len(kinds)))
    tiles = [random_texture(rng, p.texture_res, [kinds[i]]).image for i in sub]
    tex = Texture(atlas(tiles, (2, 3)), name="faces_atlas", spec={"atlas": [kinds[i] for i in sub]})
    b.add(
        "faces_cube",
        g.box([size, size, size]),
        Material("faces_cube", texture=tex),
        "object",
        g.translation(pos) @ yaw,
        tags={"self_occlusion", "around_origin"} if p.faces_object_distance_m <= 0 else {"self_occlusion"},
        mapping="atlas",
    )


def _fence(c: _Stage) -> None:
    """The fence / lattice of thin bars: its jitter."""
    b, p, jit, y_floor = c.b, c.p, c.jit, c.y_floor
    t, sp = p.fence_bar_thickness_m, p.fence_spacing_m
    w, h = p.fence_width_m, p.fence_height_m
    bars = []
    n_v = max(1, int(w // sp) + 1)
    for i in range(n_v):
        x = -w / 2 + i * (w / max(n_v - 1, 1)) if n_v > 1 else 0.0
        bars.append(g.box([t, h, t], [x, -h / 2, 0.0]))
    rails = np.arange(t, h, sp) if p.fence_lattice else np.array([min(0.1, h / 4), h - min(0.1, h / 4)])
    for v in rails:
        bars.append(g.box([w + t, t * 0.8, t * 1.2], [0.0, -v, 0.0]))  # offset depth: no shared vertices
    direction = _azimuth_dir(p.fence_azimuth_deg)
    pos = direction * p.fence_distance_m + jit()
    m = g.translation([pos[0], y_floor - 0.001, pos[2]]) @ g.rotation_y(np.radians(p.fence_azimuth_deg))
    b.add(
        "fence",
        g.concat(bars),
        b.material("fence", textured=False, albedo=(0.7, 0.7, 0.72)),
        "fence",
        m,
        tags={"thin"},
    )


def _near_occluder(c: _Stage) -> None:
    """The box in front of one camera: its jitter, then its texture."""
    b, p, centres, jit = c.b, c.p, c.centres, c.jit
    k = p.occluder_camera
    out = centres[k] / max(np.linalg.norm(centres[k]), 1e-9) if p.rig_radius_m > 0 else np.array([0, 0, 1.0])
    s = p.occluder_size_m
    pos = centres[k] + out * (p.occluder_distance_m + s / 2) + jit()
    m = g.translation(pos) @ g.rotation_y(np.arctan2(out[0], out[2]))
    b.add(
        "near_occluder",
        g.box([s, s, s]),
        b.material("occluder", textured=True),
        "object",
        m,
        tags={"occluder"},
        tile_m=s,
    )


def _mirror(c: _Stage) -> None:
    """The mirror (ideal conductor): its jitter."""
    b, p, jit = c.b, c.p, c.jit
    mw, mh = p.mirror_size_m
    d = _azimuth_dir(p.mirror_azimuth_deg)
    pos = d * (p.mirror_distance_m + 0.01) + jit()
    m = g.translation(pos) @ g.rotation_y(np.radians(p.mirror_azimuth_deg))
    b.add(
        "mirror",
        g.box([mw, mh, 0.02]),
        Material("mirror", kind="conductor", metal="none"),
        "mirror",
        m,
        tags={"mirror"},
    )


def _glass(c: _Stage) -> None:
    """The glass pane and the textured box behind it: the pane's jitter, then the box's texture."""
    b, p, jit, R = c.b, c.p, c.jit, c.R
    gw, gh = p.glass_size_m
    d = _azimuth_dir(p.glass_azimuth_deg)
    th = p.glass_thickness_m
    pos = d * (p.glass_distance_m + th / 2) + jit()
    rot = g.rotation_y(np.radians(p.glass_azimuth_deg))
    b.add(
        "glass_pane",
        g.box([gw, gh, th]),
        Material("glass", kind="dielectric", ior=1.5),
        "glass",
        g.translation(pos) @ rot,
        tags={"glass"},
    )
    behind = d * min(p.glass_distance_m + 1.5, R - 0.6)
    b.add(
        "behind_glass",
        g.box([0.6, 0.6, 0.6]),
        b.material("behind_glass", textured=True),
        "object",
        g.translation(behind) @ rot,
        tile_m=0.6,
    )


def _lights(c: _Stage) -> None:
    """Four point lights under the ceiling (no draws)."""
    b, y_ceil, R = c.b, c.y_ceil, c.R
    for sx in (-1, 1):
        for sz in (-1, 1):
            b.lights.append(PointLight((sx * R / 2, y_ceil + 0.5, sz * R / 2), (np.pi * R * R / 2,) * 3))


@register_generator(
    "stress",
    StressParams,
    "visibility-conflict scenes: thin poles on camera bisectors, "
    "multi-texture cube inside/outside the baseline, fences, near occluders, mirrors, glass",
)
def generate_stress(p: StressParams, rng: np.random.Generator) -> Scene:
    """The layout (random mode), then the sections in this order, each consuming the stream as its docstring
    says: room, poles, faces cube, fence, near occluder, mirror, glass, lights."""
    drawn: dict[str, Any] | None = None
    if p.layout == "random":
        p, drawn = draw_layout(p, rng)
    b = SceneBuilder("stress", rng, p.texture_res, 0.0)
    y_floor, y_ceil = p.floor_distance_m, p.floor_distance_m - p.room_height_m
    c = _Stage(
        b, p, rng, default_rig_centres(p.rig_radius_m), y_floor, y_ceil, 0.5 * (y_floor + y_ceil), p.room_half_size_m
    )
    _room(c)
    for on, section in (
        (p.poles, _poles),
        (p.faces_object, _faces_cube),
        (p.fence, _fence),
        (p.near_occluder, _near_occluder),
        (p.mirror, _mirror),
        (p.glass, _glass),
    ):
        if on:
            section(c)
    _lights(c)
    meta: dict[str, Any] = {"rig_radius_m": p.rig_radius_m, "clearance_m": p.clearance_m}
    if drawn is not None:
        meta["layout"] = {k: list(v) if isinstance(v, tuple) else v for k, v in drawn.items()}
    return b.build(bounds_around(b.objects, 1.0), 1.0, meta)
