"""The floors hold at run time: importing a package (and every module in it) loads only the packages below it,
and the benchmark never imports Mitsuba or Dr.Jit (its shadow rays go through rigsim.render, the only package
allowed to import them, and only when derived visibility is computed). `make lint` checks the same floors statically
with import-linter (pyproject.toml); these tests check what a fresh interpreter really loads."""

import ast
import sys
from pathlib import Path

import pytest
from fresh_import import import_everything, modules_after

BENCHMARK = Path(__file__).resolve().parents[1] / "benchmark"
FORBIDDEN = ("mitsuba", "drjit")

# Bottom to top (docs/architecture.md): each package may load only the ones before it.
FLOORS = ("omnicore", "scenes", "rigsim", "benchmark", "omnids", "omnirig")


def _top_level(modules) -> set[str]:
    return {k.split(".")[0] for k in modules}


def _suite_packages_loaded(code: str) -> set[str]:
    return _top_level(modules_after(code)) & set(FLOORS)


# Importing every module of a lower package (the next test) imports the package first, so it checks that package's
# floor too: the default suite starts a fresh interpreter for the package alone only for the upper two.
_ALSO_EVERY_MODULE = ("omnicore", "scenes", "rigsim", "benchmark")


@pytest.mark.parametrize(
    "package", [pytest.param(p, marks=pytest.mark.slow) if p in _ALSO_EVERY_MODULE else p for p in FLOORS]
)
def test_importing_a_package_loads_only_the_floors_below_it(package):
    loaded = _suite_packages_loaded(f"import {package}")
    below = set(FLOORS[: FLOORS.index(package) + 1])
    assert loaded <= below, f"import {package} loaded {sorted(loaded - below)}"


@pytest.mark.parametrize("package", _ALSO_EVERY_MODULE)
def test_every_module_of_a_lower_package_stays_on_its_floor(package):
    """Not only the package's __init__: every module in it (rigsim.render included), imported in one process."""
    loaded = _suite_packages_loaded(import_everything(package))
    below = set(FLOORS[: FLOORS.index(package) + 1])
    assert loaded <= below, f"the modules of {package} loaded {sorted(loaded - below)}"


def test_the_ground_floor_needs_only_numpy_and_yaml():
    modules = modules_after(import_everything("omnicore"))  # the same child as the floor test of omnicore
    private = {k for k in modules if k.startswith("_")}
    extra = _top_level(modules) - set(sys.stdlib_module_names) - {"omnicore", "numpy", "yaml", "cython_runtime"}
    assert sorted(extra - private) == []


def test_the_lint_contract_of_the_ground_floor_names_every_other_dependency():
    """The import-linter contract of omnicore forbids every dependency of pyproject.toml but numpy and PyYAML (by
    the import name of each installed distribution), so a new dependency cannot slip into the ground floor."""
    import importlib.metadata as md
    import re
    import tomllib

    doc = tomllib.loads((Path(__file__).resolve().parents[1] / "pyproject.toml").read_text())
    deps = list(doc["project"]["dependencies"])
    deps += [d for extra in doc["project"]["optional-dependencies"].values() for d in extra]
    contract = next(c for c in doc["tool"]["importlinter"]["contracts"] if c.get("source_modules") == ["omnicore"])
    forbidden = set(contract["forbidden_modules"])
    norm = lambda name: re.sub(r"[-_.]+", "-", name).lower()  # noqa: E731
    modules_of: dict[str, set[str]] = {}
    for module, dists in md.packages_distributions().items():
        for dist in dists:
            modules_of.setdefault(norm(dist), set()).add(module)
    allowed = {"numpy", "pyyaml"}
    unlisted = []
    for dep in deps:
        name = norm(re.match(r"[A-Za-z0-9_.-]+", dep).group())
        if name in allowed or name not in modules_of:  # not installed here (an extra): nothing to map
            continue
        tops = {m for m in modules_of[name] if not m.startswith("_")}
        if tops and not tops & forbidden:
            unlisted.append((name, sorted(tops)))
    assert unlisted == [], f"add their import names to the omnicore contract in pyproject.toml: {unlisted}"


def test_importing_the_benchmark_leaves_mitsuba_and_drjit_out():
    modules = modules_after(import_everything("benchmark"))  # evaluate, regions, raycast among them
    assert not _top_level(modules) & set(FORBIDDEN), sorted(k for k in modules if k.split(".")[0] in FORBIDDEN)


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
