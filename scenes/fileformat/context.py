"""Reading one scene document: the typed readers (numbers, vectors, colours, strings, paths, transforms) that name
the file and the key path in every error."""

from __future__ import annotations

import difflib
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from omnicore.errors import show
from omnicore.files import resolves_inside

from .. import geometry as g
from ..model import (
    Material,
    SceneError,
    Texture,
)
from ..textures import parse_color, srgb_to_linear
from .schema import (
    TRANSFORM_KEYS,
)


class SceneContext:
    def __init__(self, source: str, base_dir: Path, allow_outside: bool, rng: np.random.Generator) -> None:
        self.source = source
        self.base = Path(base_dir).resolve()
        self.allow_outside = allow_outside
        self.rng = rng
        self.A = np.eye(4)
        self.textures: dict[str, Texture] = {}
        self.texture_specs: dict[str, Any] = {}
        self.materials: dict[str, Material] = {}
        self.material_specs: dict[str, Any] = {}
        self.mesh_cache: dict[tuple, tuple] = {}

    def err(self, where: str, msg: str) -> SceneError:
        return SceneError(f"{self.source}: {where}: {msg}" if where else f"{self.source}: {msg}")

    # ---------------------------------------------------------------- typed readers
    def keys(self, d: Any, allowed: tuple[str, ...], where: str, required: tuple[str, ...] = ()) -> dict:
        if not isinstance(d, Mapping):
            raise self.err(where, f"expected a mapping (key: value), got {show(d)}")
        for k in d:
            if k not in allowed:
                close = difflib.get_close_matches(str(k), allowed, n=1)
                hint = f" (did you mean {close[0]!r}?)" if close else ""
                raise self.err(where, f"unknown key {k!r}{hint}; allowed keys: {', '.join(allowed)}")
        for k in required:
            if k not in d:
                raise self.err(where, f"missing required key {k!r}")
        return dict(d)

    def num(
        self,
        v: Any,
        where: str,
        lo: float | None = None,
        hi: float | None = None,
        integer: bool = False,
        positive: bool = False,
    ) -> float:
        if isinstance(v, bool) or not isinstance(v, (int, float)):
            raise self.err(where, f"expected {'an integer' if integer else 'a number'}, got {show(v)}")
        if integer and not float(v).is_integer():
            raise self.err(where, f"expected an integer, got {show(v)}")
        x = float(v)
        if not np.isfinite(x):
            raise self.err(where, f"expected a finite number, got {show(v)}")
        if positive and x <= 0:
            raise self.err(where, f"expected a number > 0, got {show(v)}")
        if lo is not None and x < lo:
            raise self.err(where, f"expected a number >= {lo}, got {show(v)}")
        if hi is not None and x > hi:
            raise self.err(where, f"expected a number <= {hi}, got {show(v)}")
        return int(x) if integer else x

    def vec(self, v: Any, n: int, where: str, positive: bool = False, broadcast: bool = False) -> np.ndarray:
        if broadcast and isinstance(v, (int, float)) and not isinstance(v, bool):
            v = [v] * n
        if not isinstance(v, (list, tuple)) or len(v) != n:
            raise self.err(where, f"expected a list of {n} numbers, got {show(v)}")
        return np.array([self.num(x, f"{where}[{i}]", positive=positive) for i, x in enumerate(v)])

    def rgb(self, v: Any, where: str) -> tuple[float, float, float]:
        """Linear RGB: a scalar, [r, g, b] (linear), or '#rrggbb' (sRGB, converted)."""
        if isinstance(v, str):
            try:
                c = srgb_to_linear(parse_color(v))
            except SceneError:
                raise self.err(where, f"expected '#rrggbb' (sRGB) or [r, g, b] (linear), got {show(v)}") from None
            return tuple(float(x) for x in c)
        a = self.vec(v, 3, where, broadcast=True)
        if np.any(a < 0):
            raise self.err(where, f"expected non-negative values, got {show(v)}")
        return (float(a[0]), float(a[1]), float(a[2]))

    def string(self, v: Any, where: str, choices: tuple[str, ...] | None = None) -> str:
        if not isinstance(v, str):
            raise self.err(where, f"expected a string, got {show(v)}")
        if choices is not None and v not in choices:
            close = difflib.get_close_matches(v, choices, n=1)
            hint = f" (did you mean {close[0]!r}?)" if close else ""
            raise self.err(where, f"expected one of {', '.join(choices)}, got {v!r}{hint}")
        return v

    def boolean(self, v: Any, where: str) -> bool:
        if not isinstance(v, bool):
            raise self.err(where, f"expected true or false, got {show(v)}")
        return v

    def path(self, v: Any, where: str) -> Path:
        s = self.string(v, where)
        p = Path(s)
        full = (self.base / p).resolve()
        if not self.allow_outside:
            if p.is_absolute():
                raise self.err(
                    where,
                    f"absolute path {s!r} is not allowed; use a path relative to the scene "
                    "file's folder (or pass allow_outside=True)",
                )
            if not resolves_inside(self.base, full):
                raise self.err(
                    where,
                    f"path {s!r} escapes the scene file's folder {str(self.base)!r} "
                    "(pass allow_outside=True to permit it)",
                )
        if not full.is_file():
            raise self.err(where, f"file not found: {s!r} (resolved to {str(full)!r})")
        return full

    def transform(self, v: Any, where: str) -> np.ndarray:
        """File-frame 4x4 from {translate, rotate_deg, scale} (T @ R @ S) or {matrix}."""
        if v is None:
            return np.eye(4)
        d = self.keys(v, TRANSFORM_KEYS, where)
        if "matrix" in d:
            if len(d) > 1:
                raise self.err(where, "'matrix' cannot be combined with translate / rotate_deg / scale")
            m = d["matrix"]
            if not isinstance(m, list) or len(m) != 4:
                raise self.err(f"{where}.matrix", f"expected a 4x4 list of numbers, got {show(m)}")
            mm = np.stack([self.vec(r, 4, f"{where}.matrix[{i}]") for i, r in enumerate(m)])
            if not np.allclose(mm[3], [0, 0, 0, 1]) or np.linalg.det(mm[:3, :3]) <= 0:
                raise self.err(f"{where}.matrix", "expected an affine matrix (last row 0 0 0 1) with det > 0")
            return mm
        t = self.vec(d.get("translate", [0, 0, 0]), 3, f"{where}.translate")
        r = self.vec(d.get("rotate_deg", [0, 0, 0]), 3, f"{where}.rotate_deg")
        s = self.vec(d.get("scale", 1.0), 3, f"{where}.scale", positive=True, broadcast=True)
        return g.translation(t) @ g.euler_deg(*r) @ g.scaling(s)

    def to_world(self, m_file: np.ndarray) -> np.ndarray:
        """File-frame transform -> project world transform (object spaces use project axes)."""
        return self.A @ m_file @ self.A.T
