"""Targets of the dataset-lock tests' spawned processes (tests/rigsim/render/test_faults.py).

They live here, on the tests' import path (tests/support), because a spawned child imports its target's module
by name: a test module's name depends on how pytest was started, this one's does not.
"""

from __future__ import annotations

import time
from pathlib import Path

from rigsim.dataset import DatasetError, DatasetLock


def lock_contender(root: str, trials: int, start, done, results) -> None:
    for t in range(trials):
        start.wait()
        try:
            lock = DatasetLock(Path(root) / f"t{t}")
            lock.__enter__()
            got = True
        except DatasetError:
            lock, got = None, False
        results.put((t, got))
        done.wait()  # every contender has tried before the holder lets go
        if lock is not None:
            lock.__exit__(None, None, None)


def hold_lock_then_wait(root: str, ready) -> None:
    DatasetLock(Path(root)).__enter__()
    ready.set()
    time.sleep(600)
