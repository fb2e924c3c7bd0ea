"""Files written whole, paths that stay inside their folder, content hashes.

The ground floor of the suite (standard library and numpy only): every package writes its outputs through
`atomic_write_bytes` (never a half-written file), resolves every path read from a config or a scene with
`confined_path`, and hashes files and JSON-able records with the functions here.
"""

from __future__ import annotations

import contextlib
import contextvars
import dataclasses
import hashlib
import json
import os
import re
import tempfile
from pathlib import Path
from typing import Any

import numpy as np

from .errors import UnsafePathError, UserError


def _read_umask() -> int:
    old = os.umask(0)
    os.umask(old)
    return old


_UMASK = _read_umask()


class WriteError(UserError, OSError):
    """An output file that cannot be written (read-only folder, full disk, a file where a folder must be):
    the message names the file and the system's reason. Still an OSError for existing `except` clauses."""


TEMP_TAG: contextvars.ContextVar[str] = contextvars.ContextVar("rigsim_temp_tag", default="")
"""A tag put into the name of every temporary file `atomic_write_bytes` creates while it is set
(`.NAME.<8 random characters>.TAG.tmp`): a process that records its tag before writing can later remove exactly the
temporaries it left, and never a user's file that merely looks like one (rigsim.render.generate)."""


@contextlib.contextmanager
def temp_tag(tag: str):
    """Within this block, temporary files carry `tag` (letters and digits only)."""
    if not re.fullmatch(r"[A-Za-z0-9]*", tag):
        raise ValueError(f"temporary-file tag must be letters and digits, got {tag!r}")  # a caller's bug
    token = TEMP_TAG.set(tag)
    try:
        yield
    finally:
        TEMP_TAG.reset(token)


def atomic_write_bytes(path: str | os.PathLike, data: bytes) -> None:
    """Write to a temporary file in the same folder, fsync, then rename: never a half-written file.

    An OSError (no space, read-only, not a folder) becomes a `WriteError` naming the file.
    """
    path = Path(path)
    tag = TEMP_TAG.get()
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=f".{tag}.tmp" if tag else ".tmp", dir=path.parent)
    except OSError as exc:
        raise WriteError(f"{path}: cannot write: {exc.strerror or exc}") from None
    try:
        os.fchmod(fd, 0o666 & ~_UMASK)  # mkstemp creates 0600; give the file the usual permissions
        with os.fdopen(fd, "wb") as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException as exc:
        try:
            os.unlink(tmp)
        except FileNotFoundError:
            pass
        if isinstance(exc, OSError) and not isinstance(exc, WriteError):
            raise WriteError(f"{path}: cannot write: {exc.strerror or exc}") from None
        raise


def resolves_inside(root: str | os.PathLike, path: str | os.PathLike) -> bool:
    """Whether `path`, with every symlink followed, is `root` or lies below it: THE confinement rule of the
    suite (`confined_path`, the scene file's references, --out)."""
    base, resolved = Path(root).resolve(), Path(path).resolve()
    return resolved == base or base in resolved.parents


def confined_path(
    root: str | os.PathLike, rel: str, source: str | os.PathLike | None = None, field_name: str | None = None
) -> Path:
    """`root / rel`, refused (UnsafePathError naming `source` and `field_name`) unless it resolves inside
    `root` after following symlinks (of the folders that exist so far and of the file itself)."""
    target = Path(root) / rel
    if not resolves_inside(root, target):
        where = ": ".join(str(x) for x in (source, field_name) if x)
        raise UnsafePathError(
            f"{where + ': ' if where else ''}{rel!r} resolves to {target.resolve()}, outside the dataset "
            f"folder {Path(root).resolve()} (through '..', an absolute path or a symlink)"
        )
    return target


def _size_words(n_bytes: int) -> str:
    return f"{n_bytes // (1024 * 1024)} MiB" if n_bytes >= 1024 * 1024 else f"{n_bytes // 1024} kB"


def read_text_capped(
    path: str | os.PathLike, error: type[UserError], max_bytes: int, too_large_hint: str, not_utf8_hint: str
) -> str:
    """The UTF-8 text of a file of at most `max_bytes` bytes (no more is read). Unreadable, larger or not UTF-8:
    `error` naming the file in one line, `too_large_hint` / `not_utf8_hint` saying what to do about it."""
    path = Path(path)
    try:
        with open(path, "rb") as f:
            raw = f.read(max_bytes + 1)
    except OSError as exc:
        raise error(f"{path}: cannot read: {exc.strerror or exc}") from None
    if len(raw) > max_bytes:
        raise error(f"{path}: larger than {_size_words(max_bytes)}; {too_large_hint}")
    try:
        return raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        byte = raw[exc.start : exc.start + 1]
        raise error(f"{path}: not UTF-8 text (byte {exc.start}: {byte!r}); {not_utf8_hint}") from None


def sha256_bytes(data: bytes) -> str:
    """Hex SHA-256 of bytes."""
    return hashlib.sha256(data).hexdigest()


def sha256_file(path: str | os.PathLike) -> str | None:
    """Hex SHA-256 of a file, None if it does not exist."""
    h = hashlib.sha256()
    try:
        with open(path, "rb") as f:
            for chunk in iter(lambda: f.read(1 << 20), b""):
                h.update(chunk)
    except FileNotFoundError:
        return None
    return h.hexdigest()


def json_default(o: Any) -> Any:
    """`json.dumps(default=...)` for numpy scalars and arrays, tuples, sets (sorted, so that the text does not
    depend on the interpreter's hash seed), dataclasses and paths."""
    if isinstance(o, np.generic):
        return o.item()
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, set | frozenset):
        return sorted(o)
    if isinstance(o, tuple):
        return list(o)
    if dataclasses.is_dataclass(o):
        return dataclasses.asdict(o)
    if isinstance(o, os.PathLike):
        return os.fspath(o)
    raise TypeError(f"not JSON serialisable: {type(o).__name__}")


def canonical_json(obj: Any, *, compact: bool = False) -> str:
    """JSON with sorted keys: the same value always gives the same text (what `sha256_json` hashes). compact:
    no spaces after ',' and ':' (the form the scene hashes of `scenes.model` are computed on)."""
    return json.dumps(obj, sort_keys=True, default=json_default, separators=(",", ":") if compact else None)


def sha256_json(obj: Any) -> str:
    """Hex SHA-256 of `canonical_json(obj)`."""
    return hashlib.sha256(canonical_json(obj).encode()).hexdigest()


__all__ = [
    "TEMP_TAG",
    "WriteError",
    "atomic_write_bytes",
    "canonical_json",
    "confined_path",
    "resolves_inside",
    "json_default",
    "sha256_bytes",
    "sha256_file",
    "sha256_json",
    "temp_tag",
]
