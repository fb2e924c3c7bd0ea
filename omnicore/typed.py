"""The one typed-config mechanism of the suite: frozen dataclasses built from YAML mappings.

Every config of every package (the OmniDS model and training configs, scene-generator parameters,
score and demo settings) is a frozen dataclass whose fields carry type annotations. This module turns a
plain mapping (from YAML, JSON or dotted `key=value` overrides) into such a dataclass, checking every
value against its annotation and naming the source, the dotted key and what was expected when it does
not fit. `1.5` is not an integer, `1` is not a boolean, an unknown key is an error; ints become floats
where a float is expected and lists become tuples. Overrides are applied to the plain mapping before
anything is constructed, so a built config is never mutated.

Supported annotations: bool, int, float, str, None, Literal[...], X | Y, tuple[X, ...], tuple[X, Y],
dict[str, X] and nested dataclasses.
"""

from __future__ import annotations

import dataclasses
import re
import types
import typing
from collections.abc import Iterable, Mapping
from typing import Any, Literal, TypeVar

import yaml

from .errors import UserError

T = TypeVar("T")


class _Yaml12Loader(yaml.SafeLoader):
    """SafeLoader that also reads YAML 1.2 floats such as `3e-4` (YAML 1.1 needs `3.0e-4`) as numbers."""


_Yaml12Loader.add_implicit_resolver(
    "tag:yaml.org,2002:float",
    re.compile(
        r"""^(?:[-+]?(?:[0-9][0-9_]*)(?:\.[0-9_]*)?(?:[eE][-+]?[0-9]+)
    |[-+]?(?:[0-9][0-9_]*)\.[0-9_]*
    |\.[0-9_]+(?:[eE][-+]?[0-9]+)?
    |[-+]?\.(?:inf|Inf|INF)
    |\.(?:nan|NaN|NAN))$""",
        re.X,
    ),
    list("-+0123456789."),
)


def safe_load_yaml(text: str) -> Any:
    """`yaml.safe_load` with YAML 1.2 floats (`1e-5` is a number, not a string). Never constructs objects."""
    loader = _Yaml12Loader(text)  # a SafeLoader: plain values only
    try:
        return loader.get_single_data()
    finally:
        loader.dispose()


class TypedConfigError(UserError, ValueError):
    """A mapping that does not fit its dataclass: names source, dotted key and what was expected."""


def to_plain(cfg: Any) -> Any:
    """A dataclass (or nested values) as plain YAML/JSON-able values; tuples become lists."""
    if dataclasses.is_dataclass(cfg) and not isinstance(cfg, type):
        return {f.name: to_plain(getattr(cfg, f.name)) for f in dataclasses.fields(cfg)}
    if isinstance(cfg, tuple | list):
        return [to_plain(x) for x in cfg]
    if isinstance(cfg, dict):
        return {k: to_plain(v) for k, v in cfg.items()}
    return cfg


def type_name(tp: Any) -> str:
    """A readable name of an annotation, for messages."""
    origin = typing.get_origin(tp)
    if origin is Literal:
        return f"one of {list(typing.get_args(tp))}"
    if origin in (typing.Union, types.UnionType):
        return " or ".join(type_name(a) for a in typing.get_args(tp))
    if origin is tuple:
        return "a list"
    if tp is type(None):
        return "null"
    return getattr(tp, "__name__", str(tp))


def coerce(value: Any, tp: Any, key: str, source: str, error: type[UserError] = TypedConfigError) -> Any:
    """Check `value` against the annotation `tp` (converting lists to tuples, ints to floats)."""
    origin = typing.get_origin(tp)
    args = typing.get_args(tp)

    def bad(expected: str) -> UserError:
        return error(f"{source}: config key '{key}': expected {expected}, got {value!r}")

    if tp is Any:
        return value
    if tp is type(None):
        if value is not None:
            raise bad("null")
        return None
    if origin in (typing.Union, types.UnionType):
        if value is None and type(None) in args:
            return None
        options = [a for a in args if a is not type(None)]
        if len(options) == 1:  # `X | None` with a value: X's own message says more than "X or null"
            return coerce(value, options[0], key, source, error)
        for a in options:
            try:
                return coerce(value, a, key, source, error)
            except UserError:
                pass
        raise bad(type_name(tp))
    if origin is Literal:
        if value not in args or isinstance(value, bool) != any(isinstance(a, bool) for a in args if a == value):
            raise bad(f"one of {list(args)}")
        return value
    if origin is tuple:
        if not isinstance(value, list | tuple):
            raise bad(f"a list of {type_name(args[0]) if args else 'values'}")
        if len(args) == 2 and args[1] is Ellipsis:
            return tuple(coerce(v, args[0], f"{key}[{i}]", source, error) for i, v in enumerate(value))
        if len(value) != len(args):
            raise bad(f"a list of {len(args)} values")
        return tuple(coerce(v, a, f"{key}[{i}]", source, error) for i, (v, a) in enumerate(zip(value, args)))
    if origin is dict:
        if not isinstance(value, Mapping):
            raise bad("a mapping")
        kt, vt = args if args else (str, Any)
        return {
            coerce(k, kt, f"{key}.<key>", source, error): coerce(v, vt, f"{key}.{k}", source, error)
            for k, v in value.items()
        }
    if tp is bool:
        if not isinstance(value, bool):
            raise bad("true or false")
        return value
    if tp is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise bad("an integer")
        return value
    if tp is float:
        if isinstance(value, bool) or not isinstance(value, int | float):
            hint = " (YAML reads '1e-5' as a string: write 1.0e-05)" if isinstance(value, str) else ""
            raise bad("a number" + hint)
        return float(value)
    if tp is str:
        if not isinstance(value, str):
            raise bad("a string")
        return value
    if dataclasses.is_dataclass(tp):
        return from_mapping(tp, value, source=source, prefix=key, error=error)
    raise TypeError(f"unsupported config annotation {tp!r} for '{key}'")  # a bug in the dataclass


def from_mapping(
    cls: type[T], data: Any, *, source: str = "<dict>", prefix: str = "", error: type[UserError] = TypedConfigError
) -> T:
    """Build dataclass `cls` from a (possibly partial) mapping; missing keys take the defaults.

    Errors raised by the dataclass's own `__post_init__` checks (a `UserError`) get the source
    prepended; unknown keys, wrong types and non-mappings are refused with the dotted key named.
    """
    if not isinstance(data, Mapping):
        raise error(f"{source}: config key '{prefix or '<root>'}': expected a mapping, got {data!r}")
    hints = typing.get_type_hints(cls)
    names = [f.name for f in dataclasses.fields(cls) if f.init]
    unknown = sorted(set(data) - set(names), key=str)
    if unknown:
        where = f"'{prefix}'" if prefix else "the top level"
        raise error(f"{source}: unknown config key(s) {unknown} under {where}; known: {sorted(names)}")
    required = [
        f.name
        for f in dataclasses.fields(cls)
        if f.init and f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING
    ]
    missing = [n for n in required if n not in data]
    if missing:
        where = f" under '{prefix}'" if prefix else ""
        raise error(f"{source}: missing config key(s) {missing}{where}")
    kwargs = {}
    for name, value in data.items():
        key = f"{prefix}.{name}" if prefix else str(name)
        kwargs[name] = coerce(value, hints[name], key, source, error)
    try:
        return cls(**kwargs)
    except (UserError, ValueError) as e:  # the dataclass's own __post_init__ checks: a value the user gave
        if str(e).startswith(source):
            raise
        where = f"config key '{prefix}': " if prefix else ""
        raise error(f"{source}: {where}{e}") from None


def deep_merge(base: Mapping[str, Any], over: Mapping[str, Any]) -> dict[str, Any]:
    """`base` updated by `over`, merging nested mappings (new mappings; the inputs are not touched)."""
    out = dict(base)
    for k, v in over.items():
        if isinstance(v, Mapping) and isinstance(out.get(k), Mapping):
            out[k] = deep_merge(out[k], v)
        else:
            out[k] = v
    return out


def parse_override(text: str, error: type[UserError] = TypedConfigError) -> tuple[list[str], Any]:
    """'model.context.deformable=false' -> (['model', 'context', 'deformable'], False). The value is YAML."""
    key, sep, raw = text.partition("=")
    if not sep or not key.strip():
        raise error(f"override {text!r}: expected 'dotted.key=value'")
    try:
        value = safe_load_yaml(raw) if raw.strip() else None
    except yaml.YAMLError as e:
        raise error(f"override {text!r}: the value is not valid YAML ({e})") from None
    return key.strip().split("."), value


def apply_overrides(
    defaults: Mapping[str, Any],
    data: Mapping[str, Any],
    overrides: Iterable[str],
    error: type[UserError] = TypedConfigError,
) -> dict[str, Any]:
    """`defaults` merged with `data`, then dotted overrides; every overridden key must exist in `defaults`.

    `defaults` is the plain form of the dataclass's defaults (`to_plain(Cls())`), which is the schema.
    """
    out = deep_merge(defaults, data)
    for text in overrides:
        path, value = parse_override(text, error)
        node = out
        for i, part in enumerate(path):
            if not isinstance(node, dict) or part not in node:
                known = sorted(node) if isinstance(node, dict) else []
                raise error(f"override {text!r}: unknown key '{'.'.join(path[: i + 1])}'; known at that level: {known}")
            if i == len(path) - 1:
                node[part] = value
            else:
                node[part] = dict(node[part]) if isinstance(node[part], Mapping) else node[part]
                node = node[part]
    return out


__all__ = [
    "TypedConfigError",
    "to_plain",
    "type_name",
    "coerce",
    "from_mapping",
    "deep_merge",
    "parse_override",
    "apply_overrides",
    "safe_load_yaml",
]
