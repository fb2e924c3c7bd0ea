"""The floors hold at run time: importing a package (and every module in it) loads only the packages below it,
and the benchmark never imports Mitsuba or Dr.Jit (its shadow rays go through rigsim.render, the only package
allowed to import them, and only when derived visibility is computed). `make lint` checks the same floors statically
with import-linter (pyproject.toml); these tests check what a fresh interpreter really loads."""

import ast
import subprocess
import sys
from pathlib import Path

import pytest

BENCHMARK = Path(__file__).resolve().parents[1] / "benchmark"
FORBIDDEN = ("mitsuba", "drjit")

# Bottom to top (docs/architecture.md): each package may load only the ones before it.
FLOORS = ("omnicore", "scenes", "rigsim", "benchmark", "omnids", "omnirig")


def _suite_packages_loaded(code: str) -> set[str]:
    probe = code + f"\nprint(*sorted({{k.split('.')[0] for k in sys.modules}} & set({FLOORS!r})))"
    out = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True, check=True).stdout
    return set(out.split())


@pytest.mark.parametrize("package", FLOORS)
def test_importing_a_package_loads_only_the_floors_below_it(package):
    loaded = _suite_packages_loaded(f"import sys, {package}")
    below = set(FLOORS[: FLOORS.index(package) + 1])
    assert loaded <= below, f"import {package} loaded {sorted(loaded - below)}"


@pytest.mark.parametrize("package", ["omnicore", "scenes", "rigsim", "benchmark"])
def test_every_module_of_a_lower_package_stays_on_its_floor(package):
    """Not only the package's __init__: every module in it (rigsim.render included), imported in one process."""
    code = (
        f"import importlib, pkgutil, sys, {package}\n"
        f"for m in pkgutil.walk_packages({package}.__path__, '{package}.'):\n"
        "    importlib.import_module(m.name)"
    )
    loaded = _suite_packages_loaded(code)
    below = set(FLOORS[: FLOORS.index(package) + 1])
    assert loaded <= below, f"the modules of {package} loaded {sorted(loaded - below)}"


def test_the_ground_floor_needs_only_numpy_and_yaml():
    code = (
        "import importlib, pkgutil, sys, omnicore\n"
        "for m in pkgutil.walk_packages(omnicore.__path__, 'omnicore.'):\n"
        "    importlib.import_module(m.name)\n"
        "std = set(sys.stdlib_module_names)\n"
        "print(*sorted({k.split('.')[0] for k in sys.modules} - std - {'omnicore', 'numpy', 'yaml', 'cython_runtime'}"
        " - {k for k in sys.modules if k.startswith('_')}))"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout.split()
    assert out == []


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
