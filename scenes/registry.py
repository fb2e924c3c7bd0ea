"""Generator registry: typed parameter dataclasses, ``list_generators`` and ``build_scene``.

A generator is a function ``(params, rng) -> Scene`` registered with
:func:`register_generator` together with its parameter dataclass.  Every parameter
field is declared with :func:`param`, which records its help text (and optional
choices / range) in the field metadata, so a CLI can list them::

    for name, info in scenes.list_generators().items():
        print(name, "-", info.description)
        for p in info.params():
            print(f"   {p.name} ({p.type}, default {p.default!r}): {p.help}")

``build_scene(name, {"key": value, ...}, rng)`` type-checks the overrides (unknown keys
and wrong types raise :class:`SceneError` naming the key and the generator), builds the
scene and validates it against the default rig with the params' ``rig_radius_m`` and
``clearance_m``.
"""

from __future__ import annotations

import dataclasses
import difflib
import typing
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from omnicore.typed import coerce

from .model import Scene, SceneError

__all__ = [
    "param",
    "ParamInfo",
    "GeneratorInfo",
    "register_generator",
    "list_generators",
    "get_generator",
    "make_params",
    "build_scene",
    "as_rng",
]


def param(
    default: Any,
    help: str,
    *,
    choices: tuple[Any, ...] | None = None,
    min: float | None = None,
    max: float | None = None,
) -> Any:
    """Declare a generator parameter field with help text and optional constraints."""
    return field(default=default, metadata={"help": help, "choices": choices, "min": min, "max": max})


@dataclass(frozen=True)
class ParamInfo:
    """Description of one generator parameter (for CLIs and docs)."""

    name: str
    type: str
    default: Any
    help: str
    choices: tuple[Any, ...] | None = None
    min: float | None = None
    max: float | None = None


@dataclass(frozen=True)
class GeneratorInfo:
    """A registered generator.

    Attributes:
        name: registry name (``things``, ``house``, ...).
        description: one-line description.
        params_type: the parameter dataclass (instantiable with no arguments).
        func: ``(params, rng) -> Scene``.
    """

    name: str
    description: str
    params_type: type
    func: Callable[[Any, np.random.Generator], Scene]

    def params(self) -> list[ParamInfo]:
        """The parameters with type names, defaults, help text and constraints."""
        hints = typing.get_type_hints(self.params_type)
        out = []
        for f in dataclasses.fields(self.params_type):
            md = f.metadata
            out.append(
                ParamInfo(
                    f.name,
                    _type_name(hints[f.name]),
                    f.default,
                    md.get("help", ""),
                    md.get("choices"),
                    md.get("min"),
                    md.get("max"),
                )
            )
        return out

    def defaults(self) -> dict[str, Any]:
        """Default parameter values as a dict."""
        return dataclasses.asdict(self.params_type())


_REGISTRY: dict[str, GeneratorInfo] = {}


def _type_name(t: Any) -> str:
    if typing.get_origin(t) is not None:  # e.g. tuple[float, float]
        return str(t).replace("typing.", "")
    return getattr(t, "__name__", None) or str(t).replace("typing.", "")


def register_generator(name: str, params_type: type, description: str) -> Callable:
    """Decorator registering ``func(params, rng) -> Scene`` under ``name``."""
    if not dataclasses.is_dataclass(params_type):
        raise TypeError(f"generator {name!r}: params_type must be a dataclass")

    def deco(func: Callable[[Any, np.random.Generator], Scene]) -> Callable:
        _REGISTRY[name] = GeneratorInfo(name, description, params_type, func)
        return func

    return deco


def _ensure_loaded() -> None:
    from . import generators  # noqa: F401  (registers the built-in generators)


def list_generators() -> dict[str, GeneratorInfo]:
    """Registered generators by name (sorted), each with description and params type."""
    _ensure_loaded()
    return {k: _REGISTRY[k] for k in sorted(_REGISTRY)}


def get_generator(name: str) -> GeneratorInfo:
    _ensure_loaded()
    if name not in _REGISTRY:
        close = difflib.get_close_matches(name, list(_REGISTRY), n=1)
        hint = f" (did you mean {close[0]!r}?)" if close else ""
        raise SceneError(f"unknown scene generator {name!r}{hint}; available: {sorted(_REGISTRY)}")
    return _REGISTRY[name]


def _coerce(gen: str, fname: str, hint: Any, value: Any, md: Mapping[str, Any]) -> Any:
    """Type-check one parameter with the suite's one mechanism (``omnicore.typed.coerce``),
    then the declared choices and range; messages name the generator and the parameter."""
    where = f"generator {gen!r}: parameter {fname!r}"
    if isinstance(value, np.generic):
        value = value.item()
    elif isinstance(value, np.ndarray):
        value = value.tolist()
    try:
        value = coerce(value, hint, fname, f"generator {gen!r}", SceneError)
    except SceneError as e:
        raise SceneError(str(e).replace(f"config key {fname!r}", f"parameter {fname!r}")) from None
    if isinstance(value, float) and not np.isfinite(value):
        raise SceneError(f"{where}: expected a finite number, got {value!r}")
    choices = md.get("choices")
    if choices is not None and value not in choices:
        raise SceneError(f"{where}: expected one of {list(choices)}, got {value!r}")
    lo, hi = md.get("min"), md.get("max")
    vals = value if isinstance(value, tuple) else (value,)
    for v in vals:
        if isinstance(v, (int, float)) and not isinstance(v, bool):
            if not np.isfinite(v):
                raise SceneError(f"{where}: expected finite numbers, got {value!r}")
            if lo is not None and v < lo:
                raise SceneError(f"{where}: must be >= {lo}, got {value!r}")
            if hi is not None and v > hi:
                raise SceneError(f"{where}: must be <= {hi}, got {value!r}")
    return value


def make_params(name: str, overrides: Mapping[str, Any] | Any | None = None) -> Any:
    """The params dataclass of generator ``name`` with ``overrides`` applied and checked.

    ``overrides`` may be a dict (unknown keys raise :class:`SceneError` naming the key and
    the generator) or an instance of the params dataclass (returned re-checked).
    """
    info = get_generator(name)
    if overrides is None:
        overrides = {}
    elif dataclasses.is_dataclass(overrides) and not isinstance(overrides, type):
        if not isinstance(overrides, info.params_type):
            raise SceneError(f"generator {name!r}: params must be a {info.params_type.__name__} or a dict")
        overrides = dataclasses.asdict(overrides)
    elif not isinstance(overrides, Mapping):
        raise SceneError(f"generator {name!r}: params must be a dict, got {type(overrides).__name__}")
    hints = typing.get_type_hints(info.params_type)
    fields = {f.name: f for f in dataclasses.fields(info.params_type)}
    kw = {}
    for k, v in overrides.items():
        if k not in fields:
            close = difflib.get_close_matches(str(k), list(fields), n=1)
            hint = f" (did you mean {close[0]!r}?)" if close else ""
            raise SceneError(f"generator {name!r}: unknown parameter {k!r}{hint}; expected one of {sorted(fields)}")
        kw[k] = _coerce(name, k, hints[k], v, fields[k].metadata)
    try:
        return info.params_type(**kw)
    except SceneError:
        raise
    except (TypeError, ValueError) as e:
        raise SceneError(f"generator {name!r}: bad parameters: {e}") from e


def as_rng(rng: np.random.Generator | int | None) -> np.random.Generator:
    """A ``numpy.random.Generator`` from a Generator, an int seed, or None (seed 0)."""
    if isinstance(rng, np.random.Generator):
        return rng
    if rng is None:
        return np.random.default_rng(0)
    if isinstance(rng, (int, np.integer)) and not isinstance(rng, bool):
        return np.random.default_rng(int(rng))
    raise SceneError(f"rng must be a numpy.random.Generator or an int seed, got {type(rng).__name__}")


def build_scene(
    name: str,
    params: Mapping[str, Any] | Any | None = None,
    rng: np.random.Generator | int | None = None,
    *,
    validate: bool = True,
) -> Scene:
    """Build a scene with generator ``name``.

    Args:
        name: a key of :func:`list_generators`.
        params: dict of parameter overrides (or a params dataclass instance).
        rng: ``numpy.random.Generator`` (or an int seed; None means seed 0).  The scene is a
            pure function of the params and the generator's state.
        validate: run :func:`scenes.validate_scene` with the default rig centres for
            ``params.rig_radius_m`` and ``params.clearance_m``.

    Returns:
        The :class:`Scene`; ``scene.metadata`` records generator name and params.
    """
    info = get_generator(name)
    p = make_params(name, params)
    seed = int(rng) if isinstance(rng, (int, np.integer)) and not isinstance(rng, bool) else None
    scene = info.func(p, as_rng(rng))
    scene.metadata.setdefault("generator", name)
    scene.metadata["params"] = dataclasses.asdict(p)
    if seed is not None:
        scene.metadata["seed"] = seed
    radius = float(getattr(p, "rig_radius_m", 0.6))
    clearance = float(getattr(p, "clearance_m", 0.3))
    scene.metadata.setdefault("rig_radius_m", radius)
    scene.metadata.setdefault("clearance_m", clearance)
    if validate:
        from .validate import default_rig_centres, validate_scene

        validate_scene(scene, default_rig_centres(radius), clearance)
    return scene
