"""What a fresh interpreter loads: `modules_after(code)` runs `code` in a new Python process and returns the names
in its `sys.modules` (each distinct code string runs once per test session: the import tests of several files ask
the same question, and each child costs seconds)."""

from __future__ import annotations

import subprocess
import sys
from functools import cache
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]


@cache
def modules_after(code: str) -> frozenset[str]:
    """Every module name in `sys.modules` after `code` ran in a fresh interpreter (this one's executable, in the
    repository root)."""
    probe = code + "\nimport sys\nprint(*sorted(sys.modules))"
    out = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True, cwd=REPO, check=True).stdout
    return frozenset(out.split())


def import_everything(package: str) -> str:
    """Code that imports `package` and every module in it (subpackages included)."""
    return (
        f"import importlib, pkgutil, {package}\n"
        f"for m in pkgutil.walk_packages({package}.__path__, '{package}.'):\n"
        "    importlib.import_module(m.name)"
    )
