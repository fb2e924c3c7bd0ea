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

Two field kinds serve file formats that other programs write and extend (the OmniMVS config.yaml):
`optional_key()`, a key the file may leave out (None when absent; `to_plain` leaves it out again), and
`other_keys()`, the one field that keeps the keys no other field names, in their order, instead of refusing
them (`to_plain` writes them after the named fields). With them `to_plain(from_mapping(C, d)) == d`.
"""

from __future__ import annotations

import dataclasses
import os
import re
import types
import typing
from collections.abc import Iterable, Mapping
from typing import Any, Literal, TypeVar

import yaml

from .errors import UserError, show
from .files import read_text_capped

T = TypeVar("T")


MAX_YAML_NODES = 200_000
"""Most values (scalars, lists and mappings, counted after alias expansion) a YAML text may hold. The largest
file of the suite (a rig config.yaml with its polynomials, a scene file with a few thousand objects) has a few
thousand; an alias bomb ('billion laughs': ten aliases of ten aliases of ...) expands to billions and is refused
while it is parsed, before anything walks it."""
MAX_YAML_DEPTH = 64
"""Most nesting levels (after alias expansion) a YAML text may have: deeper is refused before Python recursion
could fail on it."""
MAX_YAML_CHARS = 32 * 1024 * 1024
"""Longest YAML text (characters) the loader parses."""


class YamlLimitError(yaml.YAMLError, UserError):
    """A YAML text beyond the loader's limits (size, values after alias expansion, nesting). Still a
    `yaml.YAMLError`, so every caller's "not valid YAML" handling names the file."""


def _yaml12(loader: type) -> type:
    """`loader` that also reads YAML 1.2 floats such as `3e-4` (YAML 1.1 needs `3.0e-4`) as numbers."""
    loader.add_implicit_resolver(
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
    return loader


class _Yaml12Loader(yaml.SafeLoader):
    """SafeLoader with YAML 1.2 floats (pure Python)."""


_yaml12(_Yaml12Loader)
if getattr(yaml, "__with_libyaml__", False):

    class _CYaml12Loader(yaml.CSafeLoader):
        """The same safe loader on libyaml's parser (50 times faster; the limits are checked first)."""

    _yaml12(_CYaml12Loader)
    _LOADERS: dict[bool, type] = {True: _CYaml12Loader, False: yaml.CSafeLoader}
else:  # pragma: no cover - libyaml is part of the PyYAML wheels
    _LOADERS = {True: _Yaml12Loader, False: yaml.SafeLoader}


def _where(event: Any) -> str:
    mark = getattr(event, "start_mark", None)
    return f"line {mark.line + 1}: " if mark is not None else ""


def _check_yaml_limits(text: str, max_nodes: int, max_depth: int) -> None:
    """Walk the parser's events once (no values are built) and refuse a text whose values, counted with every
    alias expanded, exceed `max_nodes`, or whose nesting (through aliases too) exceeds `max_depth`.

    Linear in the text's length: each alias adds the recorded size of its anchor, never walks it again.
    """
    # stack of [values so far, height of the deepest child, anchor] per open list / mapping
    stack: list[list[Any]] = []
    anchors: dict[str, tuple[int, int]] = {}  # anchor -> (values, height)
    total = 0

    def add(size: int, height: int, event: Any) -> None:
        nonlocal total
        if len(stack) + height > max_depth:
            raise YamlLimitError(
                f"{_where(event)}nested deeper than {max_depth} levels (aliases included); flatten the file"
            )
        if stack:
            frame = stack[-1]
            frame[0] += size
            frame[1] = max(frame[1], height)
        total += size
        if total > max_nodes:
            raise YamlLimitError(
                f"{_where(event)}more than {max_nodes:,} values once its aliases are expanded "
                "(an alias bomb?); write the values out or split the file"
            )

    loader = _LOADERS[False](text)
    try:
        while loader.check_event():
            event = loader.get_event()
            if isinstance(event, yaml.CollectionStartEvent):
                if len(stack) >= max_depth:
                    raise YamlLimitError(f"{_where(event)}nested deeper than {max_depth} levels; flatten the file")
                stack.append([1, 0, event.anchor])
            elif isinstance(event, yaml.CollectionEndEvent):
                size, child_height, anchor = stack.pop()
                total -= size - 1  # the children were counted as they came; count the collection itself once
                if anchor is not None:
                    anchors[anchor] = (size, child_height + 1)
                add(size, child_height + 1, event)
            elif isinstance(event, yaml.ScalarEvent):
                if event.anchor is not None:
                    anchors[event.anchor] = (1, 1)
                add(1, 1, event)
            elif isinstance(event, yaml.AliasEvent):
                size, height = anchors.get(event.anchor, (1, 1))  # an unknown alias: the loader names it
                add(size, height, event)
    finally:
        loader.dispose()


def safe_load_yaml(
    text: str, *, yaml12: bool = True, max_nodes: int = MAX_YAML_NODES, max_depth: int = MAX_YAML_DEPTH
) -> Any:
    """THE YAML loader of the suite: safe (plain values only, never objects) and bounded: a text longer than
    MAX_YAML_CHARS, with more than `max_nodes` values once aliases are expanded, or nested deeper than
    `max_depth` raises `YamlLimitError` (a `yaml.YAMLError`) before any value is built. Malformed YAML raises
    `yaml.YAMLError` as `yaml.safe_load` does.

    yaml12: YAML 1.2 floats (`1e-5` is a number). False reads numbers exactly as `yaml.safe_load` (YAML 1.1:
    `1e-5` is a string), for files other programs read too (the OmniMVS config.yaml of the reference loaders).
    """
    if not isinstance(text, str):
        text = str(text)
    if len(text) > MAX_YAML_CHARS:
        raise YamlLimitError(f"longer than {MAX_YAML_CHARS // (1024 * 1024)} MiB of text; split the file")
    _check_yaml_limits(text, max_nodes, max_depth)
    loader = _LOADERS[bool(yaml12)](text)  # a SafeLoader: plain values only
    try:
        return loader.get_single_data()
    finally:
        loader.dispose()


def load_yaml_file(path: str | os.PathLike, error: type[UserError], max_bytes: int = MAX_YAML_CHARS) -> Any:
    """Read a YAML file through `safe_load_yaml`: at most `max_bytes` are read, the text must be UTF-8. Every
    failure (unreadable, too large, not UTF-8, not valid YAML, beyond the limits) raises `error` naming the
    file in one line."""
    text = read_text_capped(path, error, max_bytes, "split the file", "save it as UTF-8")
    try:
        return safe_load_yaml(text)
    except yaml.YAMLError as exc:
        raise error(f"{path}: not valid YAML: {yaml_error_line(exc)}") from None


def yaml_error_line(exc: BaseException) -> str:
    """A YAML error as one short line (PyYAML's messages span several lines with a snippet)."""
    text = " ".join(str(exc).split())
    return text if len(text) <= 300 else text[:297] + "..."


_OPTIONAL_KEY = "omnicore.typed.optional_key"
_OTHER_KEYS = "omnicore.typed.other_keys"


def optional_key() -> Any:
    """A field for a key a file may leave out: None when the key is absent (or null), and `to_plain` leaves it
    out again, so a file reads and writes back the same keys. Annotate it `X | None`."""
    return dataclasses.field(default=None, metadata={_OPTIONAL_KEY: True})


def other_keys() -> Any:
    """The field (`dict[str, Any]`, at most one per class) that keeps a mapping's keys no other field names, in
    their order and unchecked, instead of refusing them: for a format that other programs extend. `to_plain`
    writes them after the named fields."""
    return dataclasses.field(default_factory=dict, metadata={_OTHER_KEYS: True})


def _other_keys_field(cls: type) -> str | None:
    names = [f.name for f in dataclasses.fields(cls) if f.metadata.get(_OTHER_KEYS)]
    if len(names) > 1:
        raise TypeError(f"{cls.__name__}: more than one other_keys() field {names}")  # a bug in the dataclass
    return names[0] if names else None


class TypedConfigError(UserError, ValueError):
    """A mapping that does not fit its dataclass: names source, dotted key and what was expected."""


def to_plain(cfg: Any) -> Any:
    """A dataclass (or nested values) as plain YAML/JSON-able values; tuples become lists."""
    if dataclasses.is_dataclass(cfg) and not isinstance(cfg, type):
        out: dict[str, Any] = {}
        others: Mapping[str, Any] = {}
        for f in dataclasses.fields(cfg):
            value = getattr(cfg, f.name)
            if f.metadata.get(_OTHER_KEYS):
                others = value
            elif not (value is None and f.metadata.get(_OPTIONAL_KEY)):
                out[f.name] = to_plain(value)
        names = {f.name for f in dataclasses.fields(cfg) if not f.metadata.get(_OTHER_KEYS)}
        for k, v in others.items():
            if k in names:
                raise ValueError(f"{type(cfg).__name__}: other key {k!r} is also a field")  # a bug in the caller
            out[k] = to_plain(v)
        return out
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
        options = [a for a in typing.get_args(tp) if a is not type(None)]
        if set(options) == {int, float}:
            return "a number" if len(options) == len(typing.get_args(tp)) else "a number or null"
        return " or ".join(type_name(a) for a in typing.get_args(tp))
    if origin is tuple:
        return "a list"
    if dataclasses.is_dataclass(tp):
        return "a mapping"
    if tp is type(None):
        return "null"
    return getattr(tp, "__name__", str(tp))


def _plural(tp: Any) -> str:
    """'numbers' for float, int or `int | float`; else the annotation's name."""
    options = {a for a in typing.get_args(tp) if a is not type(None)} or {tp}
    return "numbers" if options <= {int, float} else type_name(tp)


def coerce(value: Any, tp: Any, key: str, source: str, error: type[UserError] = TypedConfigError) -> Any:
    """Check `value` against the annotation `tp` (converting lists to tuples, ints to floats)."""
    origin = typing.get_origin(tp)
    args = typing.get_args(tp)

    def bad(expected: str) -> UserError:
        return error(f"{source}: config key '{key}': expected {expected}, got {show(value)}")

    def number_hint() -> str:
        if not isinstance(value, str):
            return ""
        return " (a YAML 1.1 reader takes '1e-5' without a decimal point for a string: write 1.0e-05)"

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
        if set(options) == {int, float}:  # a number, kept as written: 13 stays an int, 13.0 a float
            if isinstance(value, bool) or not isinstance(value, int | float):
                raise bad("a number" + number_hint())
            return value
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
        if len(args) == 2 and args[1] is Ellipsis:
            if not isinstance(value, list | tuple):
                elements = "mappings" if dataclasses.is_dataclass(args[0]) else _plural(args[0])
                raise bad(f"a list of {elements}")
            return tuple(coerce(v, args[0], f"{key}[{i}]", source, error) for i, v in enumerate(value))
        if not isinstance(value, list | tuple) or len(value) != len(args):
            numbers = all(a in (int, float) or _plural(a) == "numbers" for a in args)
            raise bad(f"a list of {len(args)} {'numbers' if numbers else 'values'}")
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
            raise bad("a number" + number_hint())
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
        raise error(f"{source}: config key '{prefix or '<root>'}': expected a mapping, got {show(data)}")
    hints = typing.get_type_hints(cls)
    others_field = _other_keys_field(cls)
    names = [f.name for f in dataclasses.fields(cls) if f.init and f.name != others_field]
    unknown = sorted(set(data) - set(names), key=str)
    others = {k: v for k, v in data.items() if k not in names} if others_field else {}
    if unknown and not others_field:
        where = f"'{prefix}'" if prefix else "the top level"
        raise error(f"{source}: unknown config key(s) {show(unknown)} under {where}; known: {sorted(names)}")
    required = [
        f.name
        for f in dataclasses.fields(cls)
        if f.init and f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING
    ]
    missing = [f"{prefix}.{n}" if prefix else n for n in required if n not in data]
    if missing:
        raise error(f"{source}: missing config key(s) {missing}")
    kwargs: dict[str, Any] = {others_field: others} if others_field else {}
    for name, value in data.items():
        if name in others:
            continue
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
        raise error(f"override {show(text)}: expected 'dotted.key=value'")
    try:
        value = safe_load_yaml(raw) if raw.strip() else None
    except yaml.YAMLError as e:
        raise error(f"override {show(text)}: the value is not valid YAML ({yaml_error_line(e)})") from None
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
                raise error(
                    f"override {show(text)}: unknown key {show('.'.join(path[: i + 1]))}; known at that level: {known}"
                )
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
    "optional_key",
    "other_keys",
    "coerce",
    "from_mapping",
    "deep_merge",
    "parse_override",
    "apply_overrides",
    "safe_load_yaml",
    "load_yaml_file",
    "yaml_error_line",
    "YamlLimitError",
    "MAX_YAML_NODES",
    "MAX_YAML_DEPTH",
    "MAX_YAML_CHARS",
]
