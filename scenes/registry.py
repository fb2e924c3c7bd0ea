"""Generator registry: typed parameter dataclasses, ``list_generators`` and ``build_scene``.

A generator is a function ``(params, rng) -> Scene`` registered with
:func:`register_generator` together with its parameter dataclass.  Every parameter
field is declared with :func:`param`, which records its help text (and optional
choices / range) in the field metadata, so a CLI can list them::

    for name, info in scenes.list_generators().items():
        print(name, "-", info.description)
        for p in info.params():
            print(f"   {p.name} ({p.type}, default {p.default!r}): {p.help}")

Every parameter class is a frozen dataclass derived from :class:`GeneratorParams`, which holds the
three fields every generator has (``texture_res``, ``rig_radius_m``, ``clearance_m``) and checks every
field's declared range and choices when an instance is made (so a params object is valid however it
was built). :func:`make_params` builds one from a plain mapping with the suite's one typed-config
mechanism (``omnicore.typed.from_mapping``; ``omnicore.typed.to_plain`` is the inverse).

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
from typing import Any, ClassVar

import numpy as np

from omnicore.typed import from_mapping, to_plain

from .model import Scene, SceneError

__all__ = [
    "GeneratorParams",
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


def _check_field(gen: str, name: str, value: Any, md: Mapping[str, Any]) -> None:
    """The declared choices and range of one parameter value (every number of a tuple, too)."""
    where = f"generator {gen!r}: parameter {name!r}"
    choices = md.get("choices")
    if choices is not None and value not in choices:
        raise SceneError(f"{where}: expected one of {list(choices)}, got {value!r}")
    lo, hi = md.get("min"), md.get("max")
    for v in value if isinstance(value, tuple) else (value,):
        if isinstance(v, (int, float)) and not isinstance(v, bool):
            if not np.isfinite(v):
                raise SceneError(f"{where}: expected finite numbers, got {value!r}")
            if lo is not None and v < lo:
                raise SceneError(f"{where}: must be >= {lo}, got {value!r}")
            if hi is not None and v > hi:
                raise SceneError(f"{where}: must be <= {hi}, got {value!r}")


@dataclass(frozen=True)
class GeneratorParams:
    """Base of every generator's parameter dataclass: the fields all generators share, and the checks.

    Subclasses are frozen dataclasses too, declare every field with :func:`param`, and may redeclare a
    shared field to change its default or range (``texture_res`` of urban and house). Their own
    ``__post_init__`` (cross-field checks) must call ``super().__post_init__()`` first.
    ``GENERATOR`` (set by :func:`register_generator`) names the generator in messages.
    """

    GENERATOR: ClassVar[str] = "generator"

    texture_res: int = param(256, "procedural texture resolution, texels per side", min=8, max=2048)
    rig_radius_m: float = param(0.6, "radius of the camera square around the rig centre, m", min=0.0)
    clearance_m: float = param(0.3, "minimum distance from any camera centre to geometry, m", min=0.0)

    def __post_init__(self) -> None:
        for f in dataclasses.fields(self):
            _check_field(self.GENERATOR, f.name, getattr(self, f.name), f.metadata)

    def fail(self, message: str) -> SceneError:
        """A SceneError naming this generator (for the subclasses' cross-field checks)."""
        return SceneError(f"generator {self.GENERATOR!r}: {message}")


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
        """Default parameter values as plain values (``omnicore.typed.to_plain``: tuples are lists)."""
        return to_plain(self.params_type())


_REGISTRY: dict[str, GeneratorInfo] = {}


def _type_name(t: Any) -> str:
    if typing.get_origin(t) is not None:  # e.g. tuple[float, float]
        return str(t).replace("typing.", "")
    return getattr(t, "__name__", None) or str(t).replace("typing.", "")


def register_generator(name: str, params_type: type, description: str) -> Callable:
    """Decorator registering ``func(params, rng) -> Scene`` under ``name``; ``params_type`` is a
    frozen :class:`GeneratorParams` subclass (its ``GENERATOR`` becomes ``name``)."""
    if not (isinstance(params_type, type) and issubclass(params_type, GeneratorParams)):
        raise TypeError(f"generator {name!r}: params_type must be a GeneratorParams dataclass")
    if not params_type.__dataclass_params__.frozen:
        raise TypeError(f"generator {name!r}: {params_type.__name__} must be a frozen dataclass")
    params_type.GENERATOR = name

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


def _plain(value: Any) -> Any:
    """numpy scalars and arrays as Python values (an override may come from numpy code)."""
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, np.ndarray):
        return value.tolist()
    return value


def make_params(name: str, overrides: Mapping[str, Any] | Any | None = None) -> Any:
    """The params dataclass of generator ``name`` with ``overrides`` applied and checked.

    ``overrides`` may be a dict (unknown keys raise :class:`SceneError` naming the key and
    the generator) or an instance of the params dataclass (returned re-checked). Built with
    ``omnicore.typed.from_mapping``: types, then the declared ranges and choices, then the
    generator's own cross-field checks; nothing is built from a bad value.
    """
    info = get_generator(name)
    if overrides is None:
        overrides = {}
    elif dataclasses.is_dataclass(overrides) and not isinstance(overrides, type):
        if not isinstance(overrides, info.params_type):
            raise SceneError(f"generator {name!r}: params must be a {info.params_type.__name__} or a dict")
        overrides = to_plain(overrides)
    elif not isinstance(overrides, Mapping):
        raise SceneError(f"generator {name!r}: params must be a dict, got {type(overrides).__name__}")
    fields = [f.name for f in dataclasses.fields(info.params_type)]
    for k in overrides:
        if k not in fields:
            close = difflib.get_close_matches(str(k), fields, n=1)
            hint = f" (did you mean {close[0]!r}?)" if close else ""
            raise SceneError(f"generator {name!r}: unknown parameter {k!r}{hint}; expected one of {sorted(fields)}")
    data = {k: _plain(v) for k, v in overrides.items()}
    try:
        return from_mapping(info.params_type, data, source=f"generator {name!r}", error=SceneError)
    except SceneError as e:  # omnicore.typed says "config key"; a generator has parameters
        raise SceneError(str(e).replace("config key '", "parameter '")) from None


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
    scene.metadata["params"] = to_plain(p)
    if seed is not None:
        scene.metadata["seed"] = seed
    radius, clearance = float(p.rig_radius_m), float(p.clearance_m)
    scene.metadata.setdefault("rig_radius_m", radius)
    scene.metadata.setdefault("clearance_m", clearance)
    if validate:
        from .validate import default_rig_centres, validate_scene

        validate_scene(scene, default_rig_centres(radius), clearance)
    return scene
