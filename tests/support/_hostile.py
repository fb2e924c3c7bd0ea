"""Hostile inputs for the malformed-input corpus, and a runner that bounds what a command may take.

`run_bounded` runs Python code in a fresh interpreter under an address-space limit (`RLIMIT_AS`) and a
wall-clock timeout far above what the code should need: a command that tries to build a billion-value
structure or allocate a 37 GiB array fails the test by MemoryError / the timeout instead of hanging the
suite, and the limit is asserted by the harness, never by timing the code under test.
"""

from __future__ import annotations

import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[2]

MEMORY_LIMIT_BYTES = 6 * 1024**3
"""Address space a bounded command may map (numpy, torch and their thread pools reserve a few GiB of virtual
memory at import; a 37 GiB allocation or a billion-value expansion does not fit)."""
TIMEOUT_S = 120
"""Wall-clock limit of a bounded command: far above the few seconds the refusal takes on a busy machine."""


def yaml_bomb(levels: int = 9, width: int = 9, key: str = "lol") -> str:
    """'Billion laughs': `width ** levels` strings from a text of a few hundred bytes (9 levels: 387 million)."""
    lines = [f"a0: &a0 [{', '.join([repr(key)] * width)}]"]
    for i in range(1, levels):
        lines.append(f"a{i}: &a{i} [" + ", ".join([f"*a{i - 1}"] * width) + "]")
    return "\n".join(lines) + "\n"


def yaml_bomb_value(levels: int = 9, width: int = 9) -> str:
    """One YAML flow value (for `KEY=VALUE` options) that expands to `width ** levels` strings."""
    inner = "&a0 [" + ", ".join(["lol"] * width) + "]"
    for i in range(1, levels):
        inner = f"&a{i} [{inner}, " + ", ".join([f"*a{i - 1}"] * (width - 1)) + "]"
    return inner


def deep_yaml(depth: int = 100) -> str:
    """A list nested `depth` levels deep in block style, indented under a key (flow style `[[[...` deeper than
    1000 levels is refused by libyaml itself)."""
    return "".join("  " * (i + 1) + "-\n" for i in range(depth))


def huge_header_tiff(path: Path, rows: int = 100_000, cols: int = 100_000) -> Path:
    """A two-page inverse-depth TIFF of a few hundred bytes whose float32 page declares rows x cols pixels."""
    import tifffile

    with tifffile.TiffWriter(path) as tif:
        tif.write(np.zeros((4, 4, 3), np.uint8), photometric="rgb")
        tif.write(np.zeros((2, 2), np.float32), photometric="minisblack")
    with tifffile.TiffFile(path, mode="r+b") as tif:
        tif.pages[1].tags["ImageWidth"].overwrite(cols)
        tif.pages[1].tags["ImageLength"].overwrite(rows)
    return path


def huge_header_npy(path: Path, shape: tuple[int, ...] = (100_000, 100_000), dtype: str = "<f8") -> Path:
    """A .npy file whose header declares `shape` (74.5 GiB of float64 by default) followed by a few bytes."""
    header = {"descr": dtype, "fortran_order": False, "shape": shape}
    with open(path, "wb") as f:
        np.lib.format.write_array_header_1_0(f, header)
        f.write(b"\0" * 64)
    return path


def run_bounded(code: str, memory_bytes: int = MEMORY_LIMIT_BYTES, timeout_s: float = TIMEOUT_S, cwd=None):
    """Run `code` (Python) in a fresh interpreter with RLIMIT_AS = memory_bytes; returns the CompletedProcess.
    A run past `timeout_s` raises subprocess.TimeoutExpired (the test fails)."""
    prelude = textwrap.dedent(
        f"""
        import resource
        resource.setrlimit(resource.RLIMIT_AS, ({int(memory_bytes)}, {int(memory_bytes)}))
        """
    )
    return subprocess.run(
        [sys.executable, "-c", prelude + textwrap.dedent(code)],
        capture_output=True,
        text=True,
        timeout=timeout_s,
        cwd=cwd or REPO,
        env={"PYTHONPATH": str(REPO), "OMP_NUM_THREADS": "1", "PATH": "/usr/bin:/bin", "HOME": str(REPO.parent)},
    )


def run_cli_bounded(module_main: str, argv: list, **kw):
    """`run_bounded` of a CLI: `module_main` is 'omnirig.cli.rigsim' etc.; returns (rc, stdout, stderr)."""
    code = f"import sys\nfrom {module_main} import main\nsys.exit(main({[str(a) for a in argv]!r}))\n"
    proc = run_bounded(code, **kw)
    return proc.returncode, proc.stdout, proc.stderr
