"""The one way a command of the suite ends: `run_main`.

Bad input (a `UserError`: an option, a config, a file) is one line on stderr naming it and exit status 2;
Ctrl-C or SIGTERM (a scheduler or `kill` stopping the run) is exit 130 after the files written so far are
complete; a reader that left a pipe (`rigsim scenes | head`) ends quietly; any other exception is a bug in
the suite and keeps its traceback (exit 1).
"""

from __future__ import annotations

import argparse
import os
import signal
import sys
import threading
from collections.abc import Callable

from . import interrupt
from .errors import UserError

EXIT_OK, EXIT_FAILED, EXIT_USAGE, EXIT_INTERRUPTED = 0, 1, 2, 130


def _stop_signal(signum, frame):
    """SIGINT and SIGTERM take one path: the request is recorded (for loops to honour where a library
    swallowed the KeyboardInterrupt) and raised."""
    interrupt.request_stop()
    raise KeyboardInterrupt


def one_line(exc: BaseException) -> str:
    """An exception's message on one line (the form every CLI prints)."""
    return " ".join(str(exc).split())


def run_main(
    prog: str,
    call: Callable[[], int],
    interrupted: str = "interrupted; what was written is complete, rerun the same command to resume",
) -> int:
    """Run `call()` as the body of a command named `prog` and return its exit status (see the module doc)."""
    previous = {}
    interrupt.clear()
    if threading.current_thread() is threading.main_thread():
        previous = {sig: signal.signal(sig, _stop_signal) for sig in (signal.SIGTERM, signal.SIGINT)}
    try:
        return int(call())
    except UserError as exc:
        print(f"{prog}: error: {one_line(exc)}", file=sys.stderr)
        return EXIT_USAGE
    except KeyboardInterrupt:
        print(f"{prog}: {interrupted}", file=sys.stderr)
        return EXIT_INTERRUPTED
    except BrokenPipeError:  # the reader left; say nothing more
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return EXIT_OK
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)


_WARNED_ALIASES: set[tuple[str, str]] = set()


def add_deprecated_alias(parser: argparse.ArgumentParser, old: str, new: str) -> None:
    """Let `parser` accept the option string `old` as a hidden, deprecated spelling of its option `new`.

    `old` is bound to the very action of `new` (same dest, type, choices; a required `new` is satisfied by
    `old`), is not shown in --help, and the first use in a process prints one warning line on stderr naming
    the spelling to use. docs/cli.md lists the aliases and the release they go away in.
    """
    action = parser._option_string_actions.get(new)
    if action is None:
        raise ValueError(f"{parser.prog}: no option {new} to alias {old} to")
    if old in parser._option_string_actions:
        raise ValueError(f"{parser.prog}: {old} is already an option")
    if not isinstance(action, _DeprecatedAliasMixin):
        action.__class__ = type(f"Deprecated{type(action).__name__}", (_DeprecatedAliasMixin, type(action)), {})
        action.deprecated_aliases = {}
    action.deprecated_aliases[old] = new
    parser._option_string_actions[old] = action


class _DeprecatedAliasMixin:
    """Mixed into an action that has deprecated spellings: warns once per spelling, then acts as before."""

    deprecated_aliases: dict[str, str]

    def __call__(self, parser, namespace, values, option_string=None):
        new = self.deprecated_aliases.get(option_string)
        if new is not None and (parser.prog, option_string) not in _WARNED_ALIASES:
            _WARNED_ALIASES.add((parser.prog, option_string))
            print(f"{parser.prog}: warning: {option_string} is deprecated, use {new}", file=sys.stderr)
        super().__call__(parser, namespace, values, option_string)


def deprecated_aliases(parser: argparse.ArgumentParser) -> dict[str, str]:
    """{old spelling: new spelling} of the hidden aliases registered on `parser` (for tests and docs)."""
    return {
        old: new
        for old, action in parser._option_string_actions.items()
        for old_, new in getattr(action, "deprecated_aliases", {}).items()
        if old_ == old
    }


__all__ = [
    "EXIT_FAILED",
    "EXIT_INTERRUPTED",
    "EXIT_OK",
    "EXIT_USAGE",
    "add_deprecated_alias",
    "deprecated_aliases",
    "one_line",
    "run_main",
]
