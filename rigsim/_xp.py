"""Array-namespace helpers so that one implementation of each mapping serves numpy and torch.

Every geometric function in `rigsim` is written once against this tiny namespace. A numpy input
gives numpy outputs (float64 stays float64); a torch input gives torch outputs on the same device and
dtype, differentiable where the math is. Torch is imported lazily: `import rigsim` stays light.
"""

from __future__ import annotations

import math
import sys
from typing import Any

import numpy as np

EPS = sys.float_info.epsilon
"""Python's float epsilon, 2.220446049250313e-16: the spec's EPS (section 0.3, 6.1)."""


def is_torch(x: Any) -> bool:
    torch = sys.modules.get("torch")
    return torch is not None and isinstance(x, torch.Tensor)


class _Numpy:
    name = "numpy"
    pi = math.pi

    @staticmethod
    def asarray(x, like=None):
        if like is not None:
            return np.asarray(
                x,
                dtype=np.result_type(like, np.float32)
                if np.issubdtype(np.asarray(like).dtype, np.floating)
                else np.float64,
            )
        return np.asarray(x)

    sqrt = staticmethod(np.sqrt)
    atan2 = staticmethod(np.arctan2)
    sin = staticmethod(np.sin)
    cos = staticmethod(np.cos)
    tan = staticmethod(np.tan)
    arcsin = staticmethod(np.arcsin)
    arccos = staticmethod(np.arccos)
    abs = staticmethod(np.abs)
    where = staticmethod(np.where)
    isfinite = staticmethod(np.isfinite)
    minimum = staticmethod(np.minimum)
    maximum = staticmethod(np.maximum)
    zeros_like = staticmethod(np.zeros_like)
    ones_like = staticmethod(np.ones_like)

    @staticmethod
    def stack(xs, axis=-1):
        return np.stack(xs, axis=axis)

    @staticmethod
    def clip(x, lo, hi):
        return np.clip(x, lo, hi)

    @staticmethod
    def const(value, like):
        """A float constant (array or scalar) with the dtype of `like`."""
        return np.asarray(value, dtype=like.dtype)

    @staticmethod
    def remainder(x, m):
        return np.remainder(x, m)

    @staticmethod
    def matvec(mat, v):
        """(3,3) matrix times vectors (...,3)."""
        return v @ np.asarray(mat, dtype=v.dtype).T

    @staticmethod
    def logical_and(a, b):
        return np.logical_and(a, b)

    @staticmethod
    def norm2(x, y):
        """sqrt(x^2 + y^2), exact (numpy path: bit-identical to the reference formulas)."""
        return np.sqrt(x * x + y * y)


class _Torch:
    name = "torch"
    pi = math.pi

    def __init__(self) -> None:
        import torch

        self.t = torch

    def asarray(self, x, like=None):
        if like is not None:
            return self.t.as_tensor(x, dtype=like.dtype, device=like.device)
        return self.t.as_tensor(x)

    def sqrt(self, x):
        return self.t.sqrt(x)

    def atan2(self, y, x):
        return self.t.atan2(y, x)

    def sin(self, x):
        return self.t.sin(x)

    def cos(self, x):
        return self.t.cos(x)

    def tan(self, x):
        return self.t.tan(x)

    def arcsin(self, x):
        return self.t.asin(x)

    def arccos(self, x):
        return self.t.acos(x)

    def abs(self, x):
        return self.t.abs(x)

    def where(self, c, a, b):
        return self.t.where(c, a, b)

    def isfinite(self, x):
        return self.t.isfinite(x)

    def minimum(self, a, b):
        return self.t.minimum(a, b)

    def maximum(self, a, b):
        return self.t.maximum(a, b)

    def zeros_like(self, x):
        return self.t.zeros_like(x)

    def ones_like(self, x):
        return self.t.ones_like(x)

    def stack(self, xs, axis=-1):
        return self.t.stack(xs, dim=axis)

    def clip(self, x, lo, hi):
        return self.t.clamp(x, lo, hi)

    def const(self, value, like):
        return self.t.as_tensor(value, dtype=like.dtype, device=like.device)

    def remainder(self, x, m):
        return self.t.remainder(x, m)

    def matvec(self, mat, v):
        m = self.t.as_tensor(np.asarray(mat), dtype=v.dtype, device=v.device)
        return v @ m.T

    def logical_and(self, a, b):
        return self.t.logical_and(a, b)

    def norm2(self, x, y):
        """sqrt(x^2 + y^2) with a finite gradient at 0 (the optical axis): the square is clamped at 1e-30
        (float64) / 1e-20 (float32) before the root, a change far below the dtype's resolution elsewhere."""
        tiny = 1e-30 if x.dtype == self.t.float64 else 1e-20
        return self.t.sqrt(self.t.clamp(x * x + y * y, min=tiny))


_NUMPY = _Numpy()
_TORCH: _Torch | None = None


def namespace(x: Any):
    """The namespace matching `x` (numpy for arrays and scalars, torch for tensors)."""
    global _TORCH
    if is_torch(x):
        if _TORCH is None:
            _TORCH = _Torch()
        return _TORCH
    return _NUMPY


def as_float(x: Any):
    """Numpy inputs become float arrays (float64 unless already float32); tensors pass through."""
    if is_torch(x):
        return x if x.is_floating_point() else x.double()
    a = np.asarray(x)
    if a.dtype == np.float32 or a.dtype == np.float64:
        return a
    return a.astype(np.float64)


def polyval_ascending(coeffs, x, xp):
    """Evaluate sum_k coeffs[k] * x**k (ascending powers) by Horner's rule."""
    out = xp.zeros_like(x) + float(coeffs[-1])
    for c in reversed(coeffs[:-1]):
        out = out * x + float(c)
    return out
