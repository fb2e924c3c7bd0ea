"""Randomisation specs (`{uniform: [a, b]}`, `{normal: ...}`, `{loguniform: ...}`, `{randint: ...}`,
`{choice: [...]}`) replaced by samples from the scene's generator."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np

from omnicore.errors import show

from .context import SceneContext
from .schema import (
    RANDOM_KEYS,
)


def resolve_random(node: Any, ctx: SceneContext, where: str) -> Any:
    """Replace randomisation specs by samples (depth-first, in document order)."""
    if isinstance(node, Mapping):
        if len(node) == 1:
            ((k, arg),) = node.items()
            if k in RANDOM_KEYS:
                return _sample(k, arg, ctx, f"{where}.{k}" if where else k)
        return {k: resolve_random(v, ctx, f"{where}.{k}" if where else str(k)) for k, v in node.items()}
    if isinstance(node, list):
        return [resolve_random(v, ctx, f"{where}[{i}]") for i, v in enumerate(node)]
    return node


def _sample(kind: str, arg: Any, ctx: SceneContext, where: str) -> Any:
    rng = ctx.rng
    if kind == "choice":
        if not isinstance(arg, list) or not arg:
            raise ctx.err(where, f"expected a non-empty list of options, got {show(arg)}")
        i = int(rng.integers(len(arg)))
        return resolve_random(arg[i], ctx, f"{where}[{i}]")
    if not isinstance(arg, list) or len(arg) != 2:
        raise ctx.err(where, f"expected [low, high] (or [mean, std] for normal), got {show(arg)}")
    a, b = arg
    if isinstance(a, list) or isinstance(b, list):
        if not (isinstance(a, list) and isinstance(b, list) and len(a) == len(b)):
            raise ctx.err(where, "vector bounds must be two lists of equal length")
        return [_sample(kind, [x, y], ctx, f"{where}[{i}]") for i, (x, y) in enumerate(zip(a, b))]
    a = ctx.num(a, f"{where}[0]", integer=kind == "randint")
    b = ctx.num(b, f"{where}[1]", integer=kind == "randint")
    if kind == "normal":
        if b < 0:
            raise ctx.err(where, "the standard deviation must be >= 0")
        return float(rng.normal(a, b))
    if b < a:
        raise ctx.err(where, f"expected low <= high, got [{a}, {b}]")
    if kind == "uniform":
        return float(rng.uniform(a, b))
    if kind == "loguniform":
        if a <= 0:
            raise ctx.err(where, "loguniform bounds must be > 0")
        return float(np.exp(rng.uniform(np.log(a), np.log(b))))
    return int(rng.integers(int(a), int(b) + 1))  # randint, inclusive
