"""The benchmark never imports Mitsuba or Dr.Jit: its shadow rays go through rigsim.render (the only
package allowed to import them), and only when derived visibility is computed."""

import ast
import subprocess
import sys
from pathlib import Path

BENCHMARK = Path(__file__).resolve().parents[1] / "benchmark"
FORBIDDEN = ("mitsuba", "drjit")


def test_importing_the_benchmark_leaves_mitsuba_and_drjit_out():
    code = (
        "import pkgutil, sys, benchmark, benchmark.evaluate, benchmark.regions, benchmark.raycast\n"
        "for m in pkgutil.iter_modules(benchmark.__path__):\n"
        "    __import__('benchmark.' + m.name)\n"
        "print(*sorted(k for k in sys.modules if k.split('.')[0] in ('mitsuba', 'drjit')) or ['none'])"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout.split()
    assert out == ["none"]


def test_no_benchmark_source_imports_mitsuba_or_drjit():
    """Not even lazily, inside a function: the rendering module owns Mitsuba and its variant."""
    offenders = []
    for path in sorted(BENCHMARK.rglob("*.py")):
        for node in ast.walk(ast.parse(path.read_text(), str(path))):
            names = (
                [a.name for a in node.names]
                if isinstance(node, ast.Import)
                else [node.module or ""]
                if isinstance(node, ast.ImportFrom) and node.level == 0
                else []
            )
            offenders += [f"{path.name}:{node.lineno} {n}" for n in names if n.split(".")[0] in FORBIDDEN]
    assert not offenders
