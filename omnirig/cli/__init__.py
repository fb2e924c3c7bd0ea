"""The one `main(argv)` of the workflow modules (`python -m omnirig.demo|study|robustness`).

Each workflow exposes `configure_parser(p)` and `run(args) -> int`; the CLIs of the lower packages build
their subcommand from those, and this gives each module the same standalone entry point: bad input (a
`UserError`) is one line on stderr and exit 2, Ctrl-C exits 130, anything else is a bug with its traceback.
"""

from __future__ import annotations

import argparse
import logging
from collections.abc import Callable, Sequence

from omnicore.cli import run_main


def workflow_main(
    prog: str,
    configure: Callable[[argparse.ArgumentParser], None],
    run: Callable[[argparse.Namespace], int],
    argv: Sequence[str] | None = None,
) -> int:
    parser = argparse.ArgumentParser(prog=prog)
    configure(parser)
    args = parser.parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="%(message)s")
    return run_main(prog, lambda: run(args))


__all__ = ["workflow_main"]
