"""One base class for every error a user's input can cause.

The three CLIs (`rigsim`, `omnids`, `omnibench`) turn a `UserError` into a one-line message on stderr
and exit status 2. Every other exception is a bug in this suite: it keeps its traceback and exits 1.
A `UserError` names what was wrong: the file (when one was read), the field inside it (when there is
one) and what was expected.
"""

from __future__ import annotations

import os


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


__all__ = ["UserError", "UnsafePathError", "describe"]
