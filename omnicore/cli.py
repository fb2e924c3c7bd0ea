"""The one way a command of the suite ends: `run_main`.

Bad input (a `UserError`: an option, a config, a file) is one line on stderr naming it and exit status 2;
Ctrl-C or SIGTERM (a scheduler or `kill` stopping the run) is exit 130 after the files written so far are
complete; a reader that left a pipe (`rigsim scenes | head`) ends quietly; any other exception is a bug in
the suite and keeps its traceback (exit 1).
"""

from __future__ import annotations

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


__all__ = ["EXIT_FAILED", "EXIT_INTERRUPTED", "EXIT_OK", "EXIT_USAGE", "one_line", "run_main"]
