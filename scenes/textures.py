"""Procedural textures, colour-space helpers and sky (environment) images.

All procedural textures are square, **tileable** (they repeat seamlessly, because UVs
wrap) and fully determined by the ``numpy.random.Generator`` passed in.  They are
returned as ``(res, res, 3) uint8`` sRGB-encoded images (see :class:`scenes.Texture`).

Kinds (``make_texture(kind, res, rng, **params)``):

=========  =====================================================================
noise      multi-octave value noise, colourised between two colours
perlin     multi-octave gradient (Perlin-style) noise, colourised
checker    checkerboard with ``n`` squares per side
stripes    stripes (vertical / horizontal / diagonal), optionally noisy
bricks     running-bond bricks with mortar joints and per-brick colour variation
tiles      square tiles with grout
wood       wood grain: noisy rings plus fine fibres
marble     veined marble (sine of turbulence)
blobs      random image of soft coloured blobs on a background
=========  =====================================================================

Colours passed to texture functions are sRGB triples in [0, 1] (or ``"#rrggbb"``).
"""

from __future__ import annotations

import colorsys
import inspect
from collections.abc import Callable, Sequence
from typing import Any

import matplotlib.colors as mcolors
import numpy as np

from .model import SceneError, Texture

__all__ = [
    "TEXTURE_KINDS",
    "make_texture",
    "random_texture",
    "random_color",
    "parse_color",
    "srgb_to_linear",
    "linear_to_srgb",
    "erp_directions",
    "sky_image",
    "value_noise",
    "perlin_noise",
    "atlas",
]

_ColorLike = Sequence[float] | str


# --------------------------------------------------------------------------- colour
def srgb_to_linear(img: np.ndarray) -> np.ndarray:
    """sRGB-encoded image (uint8 0..255 or float 0..1) -> linear float32 in [0, 1]."""
    x = np.asarray(img)
    x = x.astype(np.float32) / 255.0 if x.dtype == np.uint8 else x.astype(np.float32)
    return np.where(x <= 0.04045, x / 12.92, ((x + 0.055) / 1.055) ** 2.4).astype(np.float32)


def linear_to_srgb(img: np.ndarray) -> np.ndarray:
    """Linear float image in [0, 1] -> sRGB-encoded uint8."""
    x = np.clip(np.asarray(img, dtype=np.float32), 0.0, 1.0)
    y = np.where(x <= 0.0031308, x * 12.92, 1.055 * np.power(x, 1 / 2.4) - 0.055)
    return np.clip(np.round(y * 255.0), 0, 255).astype(np.uint8)


def parse_color(c: _ColorLike, what: str = "colour") -> np.ndarray:
    """A matplotlib colour (``"#rrggbb"``, a name such as ``"tan"``, or an (r, g, b)
    sequence in [0, 1]) -> float64 (3,) sRGB."""
    if isinstance(c, str):
        try:
            return np.array(mcolors.to_rgb(c.strip()), dtype=np.float64)
        except ValueError:
            raise SceneError(f"{what}: expected '#rrggbb' or a colour name, got {c!r}") from None
    try:
        arr = np.asarray(c, dtype=np.float64)
    except (TypeError, ValueError):
        arr = np.zeros(0)
    if arr.shape != (3,) or not np.all(np.isfinite(arr)) or arr.min() < 0 or arr.max() > 1:
        raise SceneError(f"{what}: expected an RGB triple in [0, 1] or '#rrggbb', got {c!r}")
    return arr


def _hsv(h: float, s: float, v: float) -> np.ndarray:
    return np.array(colorsys.hsv_to_rgb(h, s, v))


def random_color(
    rng: np.random.Generator, sat: tuple[float, float] = (0.15, 0.85), val: tuple[float, float] = (0.2, 0.95)
) -> np.ndarray:
    """A random sRGB colour (float64 (3,)) from uniform hue / saturation / value ranges."""
    return _hsv(float(rng.random()), float(rng.uniform(*sat)), float(rng.uniform(*val)))


def _contrasting(rng: np.random.Generator, c: np.ndarray, min_dv: float = 0.25) -> np.ndarray:
    """A second colour whose brightness differs from ``c`` by at least ``min_dv``."""
    v = float(c.max())
    v2 = v - rng.uniform(min_dv, 0.6) if v > 0.55 else v + rng.uniform(min_dv, 0.6)
    v2 = float(np.clip(v2, 0.05, 1.0))
    h = float(rng.random()) if rng.random() < 0.5 else None
    if h is None:  # same hue family, different brightness
        return np.clip(c * (v2 / max(v, 1e-3)), 0, 1)
    return _hsv(h, float(rng.uniform(0.1, 0.9)), v2)


def _colourise(s: np.ndarray, colors: Sequence[_ColorLike]) -> np.ndarray:
    """Map a scalar field in [0, 1] through a piecewise-linear sRGB palette -> uint8."""
    pal = np.stack([parse_color(c, "texture colour") for c in colors]).astype(np.float32)
    if len(pal) == 1:
        pal = np.stack([pal[0], pal[0]])
    if len(pal) == 2:  # the common case, without per-texel palette gathers
        t = np.clip(s, 0.0, 1.0).astype(np.float32)[..., None]
        # t in [0, 1] keeps the value in [0.5, 255.5): truncating after +0.5 rounds
        return (pal[0] * 255.0 + 0.5 + t * ((pal[1] - pal[0]) * 255.0)).astype(np.uint8)
    x = np.clip(s, 0.0, 1.0) * (len(pal) - 1)
    i = np.minimum(x.astype(np.int64), len(pal) - 2)
    f = (x - i)[..., None]
    out = pal[i] * (1 - f) + pal[i + 1] * f
    return np.clip(np.round(out * 255.0), 0, 255).astype(np.uint8)


def _to_u8(img: np.ndarray) -> np.ndarray:
    """Float image in [0, 1] (clipped) -> uint8 (rounded)."""
    return (np.clip(img, 0.0, 1.0).astype(np.float32) * 255.0 + 0.5).astype(np.uint8)


def _grid(res: int, scale: float = 1.0) -> tuple[np.ndarray, np.ndarray]:
    """Broadcastable texel-centre coordinates ``(y (res, 1), x (1, res))`` in [0, scale)."""
    t = (np.arange(res, dtype=np.float32) * (scale / res)).astype(np.float32)
    return t[:, None], t[None, :]


def _normalise(x: np.ndarray) -> np.ndarray:
    lo, hi = float(x.min()), float(x.max())
    return ((x - lo) / (hi - lo)).astype(np.float32) if hi > lo else np.zeros_like(x, dtype=np.float32)


# --------------------------------------------------------------------------- noise fields
def _fade(t: np.ndarray) -> np.ndarray:
    return t * t * t * (t * (t * 6 - 15) + 10)


def _lattice(res: int, cells: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    t = np.arange(res, dtype=np.float64) * cells / res
    i0 = np.floor(t).astype(np.int64) % cells
    return i0, (i0 + 1) % cells, t - np.floor(t)


def value_noise(
    res: int,
    rng: np.random.Generator,
    cells: int | tuple[int, int] = 4,
    octaves: int = 4,
    persistence: float = 0.5,
) -> np.ndarray:
    """Tileable multi-octave value noise, ``(res, res) float32`` normalised to [0, 1].

    ``cells`` is the lattice size of the first octave, or ``(rows, cols)`` for anisotropic
    noise (e.g. ``(64, 4)``: fine across, stretched along the rows, like wood grain)."""
    cy0, cx0 = (int(cells), int(cells)) if np.isscalar(cells) else (int(cells[0]), int(cells[1]))
    total = np.zeros((res, res), dtype=np.float32)
    amp = 1.0
    for o in range(max(1, octaves)):
        cy, cx = cy0 * 2**o, cx0 * 2**o
        if max(cy, cx) > res:
            break
        g = rng.random((cy, cx)).astype(np.float32)
        iy0, iy1, fy = _lattice(res, cy)
        ix0, ix1, fx = _lattice(res, cx)
        wy, wx = _fade(fy).astype(np.float32), _fade(fx).astype(np.float32)
        rows = g[:, ix0] * (1 - wx)[None, :] + g[:, ix1] * wx[None, :]  # (cy, res): separable interpolation
        total += amp * (rows[iy0] * (1 - wy)[:, None] + rows[iy1] * wy[:, None])
        amp *= persistence
    return _normalise(total)


def perlin_noise(
    res: int, rng: np.random.Generator, cells: int = 4, octaves: int = 4, persistence: float = 0.5
) -> np.ndarray:
    """Tileable multi-octave gradient noise, ``(res, res) float32`` normalised to [0, 1]."""
    total = np.zeros((res, res), dtype=np.float32)
    amp = 1.0
    for o in range(max(1, octaves)):
        c = int(cells) * 2**o
        if c > res:
            break
        ang = rng.random((c, c)) * 2 * np.pi
        gx, gy = np.cos(ang).astype(np.float32), np.sin(ang).astype(np.float32)
        i0, i1, f = _lattice(res, c)
        f = f.astype(np.float32)
        u = _fade(f)
        # the gradient-noise blend is separable: first along x on the (c, res) lattice rows
        # (gx . dx terms in A, gy terms in B), then along y
        A = gx[:, i0] * (f * (1 - u)) + gx[:, i1] * ((f - 1) * u)
        B = gy[:, i0] * (1 - u) + gy[:, i1] * u
        fy, v = f[:, None], u[:, None]
        total += amp * ((A[i0] + B[i0] * fy) * (1 - v) + (A[i1] + B[i1] * (fy - 1)) * v)
        amp *= persistence
    return _normalise(total)


# --------------------------------------------------------------------------- patterns
def _tex_noise(
    res: int,
    rng: np.random.Generator,
    colors: Sequence[_ColorLike] = ("#303030", "#d0d0d0"),
    cells: int = 4,
    octaves: int = 5,
    persistence: float = 0.55,
) -> np.ndarray:
    return _colourise(value_noise(res, rng, cells, octaves, persistence), colors)


def _tex_perlin(
    res: int,
    rng: np.random.Generator,
    colors: Sequence[_ColorLike] = ("#203040", "#e0d0b0"),
    cells: int = 4,
    octaves: int = 5,
    persistence: float = 0.5,
) -> np.ndarray:
    return _colourise(perlin_noise(res, rng, cells, octaves, persistence), colors)


def _tex_checker(
    res: int,
    rng: np.random.Generator,
    colors: Sequence[_ColorLike] = ("#202020", "#e0e0e0"),
    n: int = 8,
    noise: float = 0.0,
) -> np.ndarray:
    idx = (np.arange(res) * int(n)) // res
    s = ((idx[:, None] + idx[None, :]) % 2).astype(np.float32)
    if noise > 0:
        s = np.clip(s + noise * (value_noise(res, rng, 8, 4) - 0.5), 0, 1)
    return _colourise(s, colors)


def _tex_stripes(
    res: int,
    rng: np.random.Generator,
    colors: Sequence[_ColorLike] = ("#202020", "#e0e0e0"),
    n: int = 8,
    direction: str = "vertical",
    duty: float = 0.5,
    noise: float = 0.0,
) -> np.ndarray:
    y, x = _grid(res)
    if direction == "vertical":
        t = x * n
    elif direction == "horizontal":
        t = y * n
    elif direction == "diagonal":
        t = (x + y) * n
    else:
        raise SceneError(f"stripes texture: direction must be vertical|horizontal|diagonal, got {direction!r}")
    if noise > 0:
        t = t + noise * (value_noise(res, rng, 4, 3) - 0.5)
    s = ((t % 1.0) < duty).astype(np.float32)
    return _colourise(np.broadcast_to(s, (res, res)), colors)


def _tex_bricks(
    res: int,
    rng: np.random.Generator,
    colors: Sequence[_ColorLike] = ("#8c3b2a", "#cfc8b8"),
    rows: int = 8,
    cols: int = 4,
    mortar: float = 0.08,
    variation: float = 0.15,
    noise: float = 0.15,
) -> np.ndarray:
    rows = max(2, int(rows) // 2 * 2)  # even, so the half-brick offset tiles vertically
    brick = parse_color(colors[0], "bricks colour")
    mortar_c = parse_color(colors[1] if len(colors) > 1 else "#c8c8c8", "bricks mortar colour")
    yy, xx = _grid(res)
    r = yy * rows
    row = np.floor(r).astype(np.int64)
    c = xx * cols + 0.5 * (row % 2)
    col = np.floor(c).astype(np.int64) % cols
    fy, fx = r - row, c - np.floor(c)
    mort_x = mortar * 0.5 * (rows / cols)  # keep joints equally wide in both directions
    is_mortar = (fy < mortar * 0.5) | (fy > 1 - mortar * 0.5) | (fx < mort_x * 0.5) | (fx > 1 - mort_x * 0.5)
    tint = 1.0 + variation * (rng.random((rows, cols)) * 2 - 1)
    n = value_noise(res, rng, 16, 3)[..., None]
    img = brick[None, None, :] * tint[row, col][..., None] * (1 + noise * (n - 0.5) * 2)
    img = np.where(is_mortar[..., None], mortar_c[None, None, :] * (1 + 0.5 * noise * (n - 0.5)), img)
    return _to_u8(img)


def _tex_tiles(
    res: int,
    rng: np.random.Generator,
    colors: Sequence[_ColorLike] = ("#d8d8d0", "#505050"),
    n: int = 4,
    grout: float = 0.04,
    variation: float = 0.08,
) -> np.ndarray:
    tile_c = parse_color(colors[0], "tiles colour")
    grout_c = parse_color(colors[1] if len(colors) > 1 else "#404040", "tiles grout colour")
    yy, xx = _grid(res, n)
    iy, ix = np.floor(yy).astype(np.int64), np.floor(xx).astype(np.int64)
    fy, fx = yy - iy, xx - ix
    g = grout * 0.5
    is_grout = (fy < g) | (fy > 1 - g) | (fx < g) | (fx > 1 - g)
    tint = 1.0 + variation * (rng.random((n, n)) * 2 - 1)
    img = tile_c[None, None, :] * tint[iy % n, ix % n][..., None]
    img = np.where(is_grout[..., None], grout_c[None, None, :], img)
    return _to_u8(img)


def _tex_wood(
    res: int,
    rng: np.random.Generator,
    colors: Sequence[_ColorLike] = ("#5a3518", "#b07a45"),
    rings: int = 6,
    turbulence: float = 0.6,
    fibres: float = 0.25,
) -> np.ndarray:
    y, _ = _grid(res)
    warp = value_noise(res, rng, 2, 3)
    t = (y + turbulence * (warp - 0.5) / max(rings, 1)) * rings
    s = np.abs(np.sin(np.pi * t)) ** 0.6
    # fibres: high-frequency noise stretched along u (the grain direction)
    fib = value_noise(res, rng, 32, 2)
    fib = 0.5 * (fib + np.roll(fib, res // 64 + 1, axis=1))
    s = np.clip((1 - fibres) * s + fibres * fib, 0, 1)
    return _colourise(s, colors)


def _tex_marble(
    res: int,
    rng: np.random.Generator,
    colors: Sequence[_ColorLike] = ("#f0f0ec", "#606070"),
    veins: int = 4,
    turbulence: float = 4.0,
) -> np.ndarray:
    yy, xx = _grid(res)
    n = perlin_noise(res, rng, 4, 5)
    s = 0.5 + 0.5 * np.sin(2 * np.pi * (veins * (xx + yy) + turbulence * n))
    return _colourise(s**3, colors)


def _tex_blobs(
    res: int,
    rng: np.random.Generator,
    colors: Sequence[_ColorLike] | None = None,
    n_blobs: int = 40,
    radius: tuple[float, float] = (0.02, 0.12),
    background: _ColorLike | None = None,
) -> np.ndarray:
    bg = random_color(rng) if background is None else parse_color(background, "blobs background")
    # blobs are smooth: paint them at <= 128 texels and upsample (keeps this kind fast)
    lo_res = min(res, 128)
    img = np.broadcast_to(bg, (lo_res, lo_res, 3)).astype(np.float32).copy()
    pal = None if colors is None else [parse_color(c, "blobs colour") for c in colors]
    for _ in range(int(n_blobs)):
        cx, cy = rng.random(2)
        r = float(rng.uniform(*radius))
        col = random_color(rng) if pal is None else pal[int(rng.integers(len(pal)))]
        # only a window of +-3 r around the centre is affected; indices wrap (tileable)
        half = min(int(np.ceil(3 * r * lo_res)), (lo_res - 1) // 2)
        offs = np.arange(-half, half + 1)
        xs = (int(cx * lo_res) + offs) % lo_res
        ys = (int(cy * lo_res) + offs) % lo_res
        dx = (int(cx * lo_res) + offs + 0.5) / lo_res - cx
        dy = (int(cy * lo_res) + offs + 0.5) / lo_res - cy
        a = np.exp(-(dy[:, None] ** 2 + dx[None, :] ** 2) / (r * r))
        a = np.clip(a * 1.5, 0, 1).astype(np.float32)[..., None]
        win = np.ix_(ys, xs)
        img[win] = img[win] * (1 - a) + col.astype(np.float32)[None, None, :] * a
    out = _to_u8(img)
    if lo_res != res:
        from PIL import Image

        out = np.asarray(Image.fromarray(out).resize((res, res), Image.BICUBIC))
    return out


_KINDS: dict[str, Callable[..., np.ndarray]] = {
    "noise": _tex_noise,
    "perlin": _tex_perlin,
    "checker": _tex_checker,
    "stripes": _tex_stripes,
    "bricks": _tex_bricks,
    "tiles": _tex_tiles,
    "wood": _tex_wood,
    "marble": _tex_marble,
    "blobs": _tex_blobs,
}

#: Names of the procedural texture kinds.
TEXTURE_KINDS: tuple[str, ...] = tuple(_KINDS)


def texture_params(kind: str) -> dict[str, Any]:
    """Parameter names (other than res, rng) and defaults of a texture kind."""
    if kind not in _KINDS:
        raise SceneError(f"unknown procedural texture {kind!r}; expected one of {list(_KINDS)}")
    sig = inspect.signature(_KINDS[kind])
    return {k: p.default for k, p in sig.parameters.items() if k not in ("res", "rng")}


def make_texture(kind: str, res: int, rng: np.random.Generator, name: str | None = None, **params: Any) -> Texture:
    """Generate a procedural :class:`Texture` of ``res x res`` texels.

    Args:
        kind: one of :data:`TEXTURE_KINDS`.
        res: resolution in texels (8..4096).
        rng: source of randomness (the texture is a pure function of its state).
        name: label (defaults to ``kind``).
        **params: kind-specific parameters (see :func:`texture_params`); unknown names
            raise :class:`SceneError`.
    """
    allowed = texture_params(kind)
    for k in params:
        if k not in allowed:
            raise SceneError(f"procedural texture {kind!r}: unknown parameter {k!r}; expected one of {sorted(allowed)}")
    res = int(res)
    if not 8 <= res <= 4096:
        raise SceneError(f"procedural texture {kind!r}: resolution must be in 8..4096, got {res}")
    try:
        img = _KINDS[kind](res, rng, **params)
    except SceneError:
        raise
    except (TypeError, ValueError, IndexError) as e:
        raise SceneError(f"procedural texture {kind!r}: bad parameters {params!r}: {e}") from e
    spec = {"procedural": kind, "resolution": res, **{k: v for k, v in params.items()}}
    return Texture(img, name=name or kind, spec=spec)


def random_texture(
    rng: np.random.Generator, res: int = 256, kinds: Sequence[str] | None = None, name: str | None = None
) -> Texture:
    """A texture of a random kind with random colours and parameters.

    ``kinds`` restricts the choice (default: all kinds).  Deterministic for the rng state.
    """
    kinds = list(kinds or TEXTURE_KINDS)
    kind = kinds[int(rng.integers(len(kinds)))]
    c0 = random_color(rng)
    c1 = _contrasting(rng, c0)
    cols = [c0.tolist(), c1.tolist()]
    p: dict[str, Any]
    if kind == "noise":
        p = {"colors": cols, "cells": int(rng.integers(2, 9)), "octaves": int(rng.integers(3, 7))}
    elif kind == "perlin":
        p = {"colors": cols, "cells": int(rng.integers(2, 9)), "octaves": int(rng.integers(3, 7))}
    elif kind == "checker":
        p = {"colors": cols, "n": int(rng.choice([4, 6, 8, 12, 16])), "noise": float(rng.uniform(0, 0.4))}
    elif kind == "stripes":
        p = {
            "colors": cols,
            "n": int(rng.integers(3, 17)),
            "direction": str(rng.choice(["vertical", "horizontal", "diagonal"])),
            "duty": float(rng.uniform(0.3, 0.7)),
            "noise": float(rng.uniform(0, 0.5)),
        }
    elif kind == "bricks":
        p = {
            "colors": [
                random_color(rng, (0.3, 0.8), (0.3, 0.7)).tolist(),
                random_color(rng, (0, 0.2), (0.6, 0.9)).tolist(),
            ],
            "rows": int(rng.integers(4, 17)),
            "cols": int(rng.integers(2, 9)),
        }
    elif kind == "tiles":
        p = {"colors": cols, "n": int(rng.integers(2, 9)), "grout": float(rng.uniform(0.02, 0.08))}
    elif kind == "wood":
        base = _hsv(float(rng.uniform(0.04, 0.11)), float(rng.uniform(0.4, 0.8)), float(rng.uniform(0.25, 0.5)))
        light = np.clip(base * rng.uniform(1.6, 2.4), 0, 1)
        p = {"colors": [base.tolist(), light.tolist()], "rings": int(rng.integers(3, 12))}
    elif kind == "marble":
        p = {"colors": [c0.tolist(), c1.tolist()], "veins": int(rng.integers(1, 6))}
    else:  # blobs
        p = {"n_blobs": int(rng.integers(15, 60))}
    return make_texture(kind, res, rng, name=name, **p)


def atlas(textures: Sequence[np.ndarray], grid: tuple[int, int]) -> np.ndarray:
    """Tile equally sized uint8 images row-major into a ``grid = (rows, cols)`` atlas."""
    rows, cols = grid
    if len(textures) != rows * cols:
        raise SceneError(f"atlas: need {rows * cols} images, got {len(textures)}")
    h, w = textures[0].shape[:2]
    out = np.zeros((rows * h, cols * w, 3), dtype=np.uint8)
    for k, t in enumerate(textures):
        r, c = divmod(k, cols)
        out[r * h : (r + 1) * h, c * w : (c + 1) * w] = t
    return out


# --------------------------------------------------------------------------- environment
def erp_directions(height: int, width: int | None = None) -> np.ndarray:
    """Unit directions ``(H, W, 3)`` of ERP texel centres (project ERP convention).

    Longitude ``lambda = -pi + (c + 0.5) 2pi/W`` from +Z towards +X, latitude
    ``phi = -pi/2 + (r + 0.5) pi/H`` (row 0 looks up, -Y);
    ``d = (cos phi sin lambda, sin phi, cos phi cos lambda)``.
    """
    width = 2 * height if width is None else width
    lam = -np.pi + (np.arange(width) + 0.5) * 2 * np.pi / width
    phi = -np.pi / 2 + (np.arange(height) + 0.5) * np.pi / height
    cp = np.cos(phi)[:, None]
    return np.stack(
        [
            cp * np.sin(lam)[None, :],
            np.broadcast_to(np.sin(phi)[:, None], (height, width)),
            cp * np.cos(lam)[None, :],
        ],
        axis=-1,
    )


def sky_image(
    height: int = 64,
    zenith: Sequence[float] = (0.15, 0.3, 0.8),
    horizon: Sequence[float] = (0.7, 0.8, 1.0),
    ground: Sequence[float] = (0.2, 0.18, 0.15),
    sun_direction: Sequence[float] | None = None,
    glow: Sequence[float] = (0.0, 0.0, 0.0),
    glow_exponent: float = 8.0,
    horizon_sharpness: float = 0.4,
) -> np.ndarray:
    """An HDR-like gradient sky as an ERP ``(H, 2H, 3) float32`` linear-radiance image.

    Radiance (W m^-2 sr^-1) blends from ``horizon`` to ``zenith`` with elevation
    (``sin(elev) ** horizon_sharpness``); below the horizon it fades to ``ground``.  An
    optional glow of peak ``glow`` and falloff ``cos(angle) ** glow_exponent`` surrounds
    ``sun_direction`` (unit vector towards the sun; the sun itself is a SunLight).
    """
    d = erp_directions(height)
    elev = -d[..., 1]  # sin(elevation): "up" is -Y
    z, h, g = (np.asarray(c, dtype=np.float64) for c in (zenith, horizon, ground))
    t_up = np.clip(elev, 0, 1) ** horizon_sharpness
    sky = h * (1 - t_up[..., None]) + z * t_up[..., None]
    t_dn = np.clip(-elev * 6.0, 0, 1)[..., None]  # quick fade to the ground below the horizon
    img = np.where((elev >= 0)[..., None], sky, h * (1 - t_dn) + g * t_dn)
    if sun_direction is not None and max(glow) > 0:
        s = np.asarray(sun_direction, dtype=np.float64)
        s = s / np.linalg.norm(s)
        c = np.clip(d @ s, 0, 1) ** glow_exponent
        img = img + c[..., None] * np.asarray(glow, dtype=np.float64) * (elev >= -0.02)[..., None]
    return img.astype(np.float32)
