"""A small library of procedural, physically based materials for realistic scenes.

Each material is a :class:`scenes.Material` of kind ``principled`` (Mitsuba's principled BSDF) with
a tileable colour texture drawn from a realistic palette, a height texture for bump mapping (mortar
joints, panel seams, cracks, grain) and a roughness that suits the surface; glass is a
``thindielectric`` pane (reflects the sky, lets you see what is behind it) and chrome a rough
``conductor``. Everything is a pure function of the ``numpy.random.Generator`` passed in.

    mat = make_material("brick", rng, res=512)          # a Material
    MATERIALS                                            # the names

Names (``make_material(name, rng, res, **options)``):

=============  ===============================================================================
brick          running-bond bricks (reds, browns, buff), recessed mortar, soot and wear
concrete       concrete panels with seams and rain streaks (warm and cool greys)
plaster        rendered facade, fine grain and blotches (cream, off-white, beige, pale tints)
painted_metal  painted steel (dark green, grey, anthracite, black), slight orange peel
asphalt        asphalt with aggregate speckle, tyre wear, patches and cracks
paving         square / rectangular paving slabs with joints and per-slab tone
grass          short grass, two greens with dry patches
bark           vertical bark furrows (greys and browns)
leaves         a leaf canopy: clumps of greens with dark gaps
wood_floor     wooden floor planks with staggered joints and grain
tiles          ceramic tiles with grout
fabric         woven fabric (muted colours)
glass          a window pane (thindielectric)
chrome         polished chrome (rough conductor, Cr)
=============  ===============================================================================

UV scale: textures repeat every ``tile_m`` metres (the generator's choice); the sizes below say
how many bricks, slabs or planks one repeat holds, so :data:`TILE_M` gives the matching repeat
size in metres.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from .model import Material, SceneError, Texture
from .textures import parse_color
from .textures import value_noise as _value_noise

__all__ = ["MATERIALS", "TILE_M", "make_material", "palette_colour"]

#: Suggested texture repeat in metres per material (UV ``tile_m``).
TILE_M: dict[str, float] = {
    "brick": 1.6,  # 24 courses of 65 mm brick + 10 mm joint in 1.6 m (rounded), 6 bricks across
    "concrete": 3.0,  # 2 x 2 panels of 1.5 m
    "plaster": 2.5,
    "painted_metal": 1.0,
    "asphalt": 4.0,
    "paving": 1.2,  # 4 x 4 slabs of 30 cm
    "grass": 1.5,
    "bark": 0.6,
    "leaves": 1.2,
    "wood_floor": 1.8,  # 10 planks of 18 cm
    "tiles": 1.2,  # 4 x 4 tiles of 30 cm
    "fabric": 0.3,
    "glass": 1.0,
    "chrome": 1.0,
}

_PALETTES: dict[str, list[str]] = {
    "brick": ["#8e4b38", "#9a5a44", "#7b3f31", "#a46b50", "#6f4639", "#b38a67", "#8a6a55"],
    "mortar": ["#b7afa2", "#a59e92", "#c4bdb0"],
    "concrete": ["#a7a49d", "#b6b2a9", "#9a978f", "#aeaba6", "#c0bab0"],
    "plaster": ["#d8cdb6", "#e2dccf", "#c9b99c", "#cfc2ae", "#b9b3a7", "#d4bfa6", "#c2c6bf"],
    "painted_metal": ["#2f4a3a", "#4b5054", "#25282b", "#5d6266", "#3b4a5c", "#6b5d4f"],
    "asphalt": ["#5e5e5b", "#575856", "#64625e"],
    "paving": ["#a19b91", "#9a958e", "#b0a99c", "#8f8a83", "#aaa59f"],
    "grass": ["#4b6a2d", "#5b7a35", "#6e8240"],
    "bark": ["#4b4038", "#5a5047", "#3f362f", "#6a6057"],
    "leaves": ["#3d5a27", "#4a6b2c", "#55702f", "#2f4a22", "#667a35"],
    "wood_floor": ["#8a5c38", "#a0724a", "#6f4a2e", "#b38a5e", "#7d5a3f"],
    "tiles": ["#d9d6cf", "#c8c4ba", "#a9aba7", "#e4e1da", "#b5a999", "#8e9a9b"],
    "fabric": ["#6b6f73", "#7a6a5a", "#4f5b66", "#8a7f70", "#5e6b57", "#8c5f55", "#40444a"],
}


def palette_colour(group: str, rng: np.random.Generator) -> np.ndarray:
    """A colour (float64 (3,) sRGB in [0, 1]) of the named palette, picked by ``rng``."""
    pal = _PALETTES[group]
    return parse_color(pal[int(rng.integers(len(pal)))], f"palette {group}")


# ----------------------------------------------------------------------------- helpers
def value_noise(res: int, rng: np.random.Generator, cells, octaves: int = 4, persistence: float = 0.5) -> np.ndarray:
    """:func:`scenes.textures.value_noise` with the lattice clamped to half the resolution, so that
    low-resolution textures keep their finest octave instead of coming out blank."""
    cy, cx = (cells, cells) if np.isscalar(cells) else cells
    lim = max(1, res // 2)
    return _value_noise(res, rng, (min(int(cy), lim), min(int(cx), lim)), octaves, persistence)


def _u8(img: np.ndarray) -> np.ndarray:
    return (np.clip(img, 0.0, 1.0) * 255.0 + 0.5).astype(np.uint8)


def _tex(img: np.ndarray, name: str, spec: dict) -> Texture:
    return Texture(_u8(img), name=name, spec=spec)


def _height(h: np.ndarray, name: str, spec: dict) -> Texture:
    h = np.clip(h, 0.0, 1.0)
    return Texture(_u8(np.repeat(h[..., None], 3, axis=2)), name=f"{name}_height", spec=spec)


def _coords(res: int) -> tuple[np.ndarray, np.ndarray]:
    t = (np.arange(res, dtype=np.float32) + 0.5) / res
    return t[:, None], t[None, :]


def _grid_cells(res: int, rows: int, cols: int, stagger: float = 0.0):
    """Per-texel (row index, col index, fy, fx) of a rows x cols cell grid, odd rows shifted by
    ``stagger`` cells (running bond). fy, fx in [0, 1) inside the cell."""
    y, x = _coords(res)
    r = y * rows
    row = np.floor(r).astype(np.int64)
    c = x * cols + stagger * (row % 2)
    col = np.floor(c).astype(np.int64) % cols
    return row % rows, col, r - np.floor(r), c - np.floor(c)


def _joint(fy: np.ndarray, fx: np.ndarray, wy: float, wx: float) -> np.ndarray:
    """1 inside a joint of half-widths (wy, wx) (cell fractions) at the cell border, smooth edge."""
    dy = np.minimum(fy, 1 - fy) / max(wy, 1e-6)
    dx = np.minimum(fx, 1 - fx) / max(wx, 1e-6)
    d = np.minimum(dy, dx)
    return np.clip(1.5 - d, 0.0, 1.0)


def _tone(base: np.ndarray, factor: np.ndarray) -> np.ndarray:
    return base[None, None, :] * factor[..., None]


# ----------------------------------------------------------------------------- materials
def _brick(res, rng, rows=24, cols=6):
    row, col, fy, fx = _grid_cells(res, rows, cols, 0.5)
    n_cells = rng.random((rows, cols))
    pal = np.stack([palette_colour("brick", rng) for _ in range(3)])
    which = (n_cells * 3).astype(np.int64) % 3
    cell_col = pal[which[row, col]] * (0.85 + 0.3 * rng.random((rows, cols)))[row, col][..., None]
    grain = value_noise(res, rng, 64, 3)
    soot = value_noise(res, rng, 3, 4)
    mortar = palette_colour("mortar", rng)
    j = _joint(fy, fx, 0.07, 0.07 * cols / rows * 1.0)
    img = cell_col * (0.94 + 0.12 * grain)[..., None]
    img = img * (1 - j[..., None]) + _tone(mortar, 0.9 + 0.2 * grain) * j[..., None]
    img *= (0.8 + 0.3 * soot)[..., None]
    h = (1 - 0.8 * j) * (0.85 + 0.15 * grain)
    return img, h, 0.85, 0.004


def _concrete(res, rng, panels=2):
    row, col, fy, fx = _grid_cells(res, panels, panels)
    base = palette_colour("concrete", rng)
    fine = value_noise(res, rng, 48, 3)
    blotch = value_noise(res, rng, 4, 5)
    streak = value_noise(res, rng, (2, 48), 3)  # long along rows -> vertical streaks
    y, _ = _coords(res)
    tone = 0.9 + 0.15 * rng.random((panels, panels))[row, col]
    img = _tone(base, tone * (0.9 + 0.12 * fine) * (0.88 + 0.2 * blotch) * (1 - 0.18 * streak * (fy**0.5)))
    j = _joint(fy, fx, 0.006, 0.006)
    img *= (1 - 0.55 * j)[..., None]
    pores = (value_noise(res, rng, 64, 1) > 0.85).astype(np.float32)
    img *= (1 - 0.08 * pores)[..., None]
    h = (1 - j) * (0.9 + 0.1 * fine) - 0.2 * pores
    return img, h, 0.8, 0.003


def _plaster(res, rng):
    base = palette_colour("plaster", rng)
    fine = value_noise(res, rng, 128, 2)
    mid = value_noise(res, rng, 16, 3)
    blotch = value_noise(res, rng, 3, 4)
    dirt = value_noise(res, rng, (1, 24), 3)
    y, _ = _coords(res)
    img = _tone(base, (0.9 + 0.1 * fine) * (0.9 + 0.14 * mid) * (0.85 + 0.2 * blotch) * (1 - 0.15 * dirt * y))
    h = 0.6 * fine + 0.4 * mid
    return img, h, 0.9, 0.0015


def _painted_metal(res, rng):
    base = palette_colour("painted_metal", rng)
    peel = value_noise(res, rng, 48, 2)
    wear = value_noise(res, rng, 4, 4)
    img = _tone(base, (0.94 + 0.08 * peel) * (0.9 + 0.15 * wear))
    return img, peel, 0.35, 0.0008


def _asphalt(res, rng):
    base = palette_colour("asphalt", rng)
    fine = value_noise(res, rng, 96, 2)
    agg = value_noise(res, rng, 128, 1)
    stones = np.clip((agg - 0.6) * 3, 0, 1)
    mid = value_noise(res, rng, 8, 4)
    wear = value_noise(res, rng, (1, 6), 3)  # tyre tracks along the road (rows = along the street)
    img = _tone(base, (0.92 + 0.12 * fine) * (0.85 + 0.3 * mid) * (0.9 + 0.2 * wear))
    img = img * (1 - 0.15 * stones[..., None]) + 0.15 * stones[..., None] * np.array([0.5, 0.49, 0.47])
    h = 0.5 * fine + 0.5 * stones
    # patches: darker, smoother rectangles of newer asphalt
    y, x = _coords(res)
    for _ in range(int(rng.integers(1, 4))):
        cy, cx, hh, hw = rng.uniform(0, 1), rng.uniform(0, 1), rng.uniform(0.05, 0.2), rng.uniform(0.05, 0.25)
        dy = np.abs(((y - cy + 0.5) % 1.0) - 0.5)
        dx = np.abs(((x - cx + 0.5) % 1.0) - 0.5)
        m = ((dy < hh) & (dx < hw)).astype(np.float32)
        img = img * (1 - 0.25 * m[..., None])
        h = h * (1 - 0.5 * m)
    # cracks: the thin zero set of a low-frequency noise
    crack = np.abs(value_noise(res, rng, 5, 3) - 0.5)
    c = np.clip(1 - crack / 0.006, 0, 1) * (value_noise(res, rng, 3, 2) > 0.55)
    img *= (1 - 0.6 * c)[..., None]
    h = h * (1 - 0.7 * c)
    return img, h, 0.9, 0.003


def _paving(res, rng, rows=4, cols=4):
    stagger = 0.5 if rng.random() < 0.5 else 0.0
    row, col, fy, fx = _grid_cells(res, rows, cols, stagger)
    base = palette_colour("paving", rng)
    tone = (0.85 + 0.25 * rng.random((rows, cols)))[row, col]
    fine = value_noise(res, rng, 64, 2)
    stains = value_noise(res, rng, 4, 4)
    img = _tone(base, tone * (0.94 + 0.1 * fine) * (0.85 + 0.25 * stains))
    j = _joint(fy, fx, 0.012, 0.012)
    img = img * (1 - 0.55 * j[..., None])
    h = (1 - j) * (0.85 + 0.15 * fine)
    return img, h, 0.85, 0.003


def _grass(res, rng):
    c0, c1 = palette_colour("grass", rng), palette_colour("grass", rng)
    blades = value_noise(res, rng, (160, 48), 2)
    clumps = value_noise(res, rng, 12, 3)
    dry = value_noise(res, rng, 4, 3)
    t = np.clip(0.5 * blades + 0.5 * clumps, 0, 1)[..., None]
    img = c0 * (1 - t) + c1 * t
    dryc = np.array([0.55, 0.5, 0.33])
    dm = np.clip((dry - 0.6) * 2.5, 0, 1)[..., None]
    img = (img * (1 - dm) + dryc * dm) * (0.7 + 0.5 * blades)[..., None]
    return img, blades, 0.95, 0.003


def _bark(res, rng):
    base = palette_colour("bark", rng)
    furrows = value_noise(res, rng, (6, 40), 3)  # long along rows: vertical furrows on a trunk
    fine = value_noise(res, rng, 128, 2)
    lich = value_noise(res, rng, 6, 3)
    ridges = np.clip((furrows - 0.35) * 2.2, 0, 1)
    img = _tone(base, (0.55 + 0.6 * ridges) * (0.85 + 0.2 * fine))
    lm = np.clip((lich - 0.7) * 3, 0, 1)[..., None]
    img = img * (1 - 0.5 * lm) + 0.5 * lm * np.array([0.45, 0.5, 0.38])
    return img, 0.7 * ridges + 0.3 * fine, 0.95, 0.006


def _leaves(res, rng):
    cols = np.stack([palette_colour("leaves", rng) for _ in range(3)])
    clumps = value_noise(res, rng, 24, 4, 0.6)
    leaf = value_noise(res, rng, 96, 2)
    t = np.clip(clumps * 2.99, 0, 2.99)
    i = t.astype(np.int64)
    img = cols[i] * (0.6 + 0.6 * leaf)[..., None]
    gap = np.clip((0.32 - clumps) * 5, 0, 1)
    img *= (1 - 0.75 * gap)[..., None]
    return img, 0.5 * clumps + 0.5 * leaf, 0.7, 0.004


def _wood_floor(res, rng, planks=10):
    y, x = _coords(res)
    row = np.floor(y * planks).astype(np.int64) % planks
    offs = rng.random(planks)
    seg = x + offs[row]
    fx = seg - np.floor(seg)
    fy = y * planks - np.floor(y * planks)
    pal = np.stack([palette_colour("wood_floor", rng) for _ in range(2)])
    pl = rng.random((planks, 2))
    seg_id = np.floor(seg).astype(np.int64) % 2
    tone = 0.8 + 0.35 * pl[row, seg_id]
    grain = value_noise(res, rng, (96, 4), 3)  # fine across the planks, stretched along them
    fibres = value_noise(res, rng, (256, 16), 1)
    base = pal[(pl[row, seg_id] > 0.5).astype(np.int64)]
    img = base * (tone * (0.8 + 0.3 * grain) * (0.92 + 0.12 * fibres))[..., None]
    j = np.maximum(_joint(fy, np.full_like(fx, 0.5), 0.03, 1e-6), _joint(np.full_like(fy, 0.5), fx, 1e-6, 0.003))
    img *= (1 - 0.6 * j)[..., None]
    return img, (1 - j) * (0.9 + 0.1 * grain), 0.45, 0.002


def _tiles(res, rng, n=4):
    row, col, fy, fx = _grid_cells(res, n, n)
    base = palette_colour("tiles", rng)
    tone = (0.93 + 0.1 * rng.random((n, n)))[row, col]
    fine = value_noise(res, rng, 64, 2)
    img = _tone(base, tone * (0.96 + 0.06 * fine))
    grout = parse_color(["#8c8880", "#5c5a56", "#c9c5bc"][int(rng.integers(3))], "grout")
    j = _joint(fy, fx, 0.015, 0.015)
    img = img * (1 - j[..., None]) + grout * j[..., None]
    return img, 1 - j, 0.15, 0.002


def _fabric(res, rng):
    base = palette_colour("fabric", rng)
    y, x = _coords(res)
    k = 2 * np.pi * 96
    weave = 0.5 + 0.25 * np.sin(k * x) * np.sign(np.sin(k * y / 2)) + 0.25 * np.sin(k * y)
    slub = value_noise(res, rng, (192, 12), 2)
    folds = value_noise(res, rng, 4, 3)
    img = _tone(base, (0.85 + 0.2 * weave) * (0.9 + 0.15 * slub) * (0.85 + 0.25 * folds))
    return img, 0.7 * weave + 0.3 * slub, 0.95, 0.001


_BUILDERS: dict[str, Callable[..., tuple[np.ndarray, np.ndarray, float, float]]] = {
    "brick": _brick,
    "concrete": _concrete,
    "plaster": _plaster,
    "painted_metal": _painted_metal,
    "asphalt": _asphalt,
    "paving": _paving,
    "grass": _grass,
    "bark": _bark,
    "leaves": _leaves,
    "wood_floor": _wood_floor,
    "tiles": _tiles,
    "fabric": _fabric,
}

#: Names understood by :func:`make_material`.
MATERIALS: tuple[str, ...] = (*_BUILDERS, "glass", "chrome")


def make_material(
    name: str,
    rng: np.random.Generator,
    res: int = 512,
    label: str | None = None,
    tint: tuple[float, float, float] | None = None,
) -> Material:
    """A procedural physically based material of kind ``name`` (see :data:`MATERIALS`).

    Args:
        name: the material kind.
        rng: the only source of randomness (the result is a pure function of its state).
        res: texture resolution in texels per side (64..4096).
        label: the Material's name (default ``name``).
        tint: optional sRGB multiplier (3 values in [0, 1]) applied to the colour texture.
    """
    label = label or name
    if name == "glass":
        return Material(label, kind="thindielectric", ior=1.5)
    if name == "chrome":
        return Material(label, kind="conductor", metal="Cr", roughness=0.04)
    if name not in _BUILDERS:
        raise SceneError(f"unknown material {name!r}; expected one of {list(MATERIALS)}")
    res = int(res)
    if not 64 <= res <= 4096:
        raise SceneError(f"material {name!r}: resolution must be in 64..4096, got {res}")
    img, h, roughness, bump = _BUILDERS[name](res, rng)
    if tint is not None:
        img = img * np.asarray(tint, dtype=np.float64)[None, None, :]
    spec = {"material": name, "resolution": res}
    return Material(
        label,
        kind="principled",
        texture=_tex(img, label, spec),
        roughness=roughness,
        specular=0.5,
        bump=_height(h, label, spec),
        bump_scale=bump,
    )
