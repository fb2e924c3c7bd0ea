"""One base class for every error a user's input can cause.

The three CLIs (`rigsim`, `omnids`, `omnibench`) turn a `UserError` into a one-line message on stderr
and exit status 2. Every other exception is a bug in this suite: it keeps its traceback and exits 1.
A `UserError` names what was wrong: the file (when one was read), the field inside it (when there is
one) and what was expected.
"""

from __future__ import annotations

import os
import reprlib
from typing import Any

MAX_SHOWN_CHARS = 80
"""Most characters of a value a message echoes (`show`): a message stays one readable line whatever the input."""

_REPR = reprlib.Repr()
_REPR.maxlevel = 3
_REPR.maxdict = _REPR.maxlist = _REPR.maxtuple = _REPR.maxset = _REPR.maxfrozenset = _REPR.maxdeque = 6
_REPR.maxarray = 6
_REPR.maxstring = _REPR.maxother = _REPR.maxlong = MAX_SHOWN_CHARS


def show(value: Any, limit: int = MAX_SHOWN_CHARS) -> str:
    """`repr(value)` for a message, at most `limit` characters, in time and memory bounded by the limit.

    Containers are shown to three levels and six items each (`reprlib`), so a list of a million values or a
    deeply nested mapping costs no more than a short one; anything longer is cut with '...'. Every value a
    `UserError` echoes goes through here.
    """
    text = _REPR.repr(value)
    return text if len(text) <= limit else text[: max(limit - 3, 1)] + "..."


class UserError(Exception):
    """Bad input (file, option, field) rather than a bug.

    Subclasses keep their historic second base (`ValueError`, `FileNotFoundError`, ...) so existing
    `except` clauses still work, but the CLIs catch only this class.
    """


class UnsafePathError(UserError, ValueError):
    """A path taken from a file or an option would leave the folder it must stay in."""


def describe(path: str | os.PathLike | None, field: str | None, message: str) -> str:
    """`'path: field: message'` with the parts that are known (the one-line form the CLIs print)."""
    parts = [str(p) for p in (path, field) if p not in (None, "")]
    return ": ".join(parts + [message])


__all__ = ["MAX_SHOWN_CHARS", "UserError", "UnsafePathError", "describe", "show"]
