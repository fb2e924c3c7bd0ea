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
    return run_main(prog, lambda: refuse_out_in_dataset(args) or run(args))


def refuse_out_in_dataset(args: argparse.Namespace, own_dataset: bool = False) -> None:
    """The one check of every command that writes, before it reads anything: an `--out` that is, or lies below,
    a folder holding a dataset is refused (`rigsim.dataset.refuse_inside_dataset`, naming the dataset).
    own_dataset: the command writes its own dataset into --out (`rigsim render`, `rigsim masks`), so only a
    parent of --out holding another dataset is refused."""
    out = getattr(args, "out", None)
    if out:
        from rigsim.dataset import refuse_inside_dataset

        refuse_inside_dataset(out, allow=out if own_dataset else None)


__all__ = ["refuse_out_in_dataset", "workflow_main"]
