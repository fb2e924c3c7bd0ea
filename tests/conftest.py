"""Shared fixtures: the reference samples in ../shared/reference (read-only in CI)."""

from __future__ import annotations

import os
import sys
from pathlib import Path

import pytest
from hypothesis import settings

# Property tests: the default suite (and CI) draws the same examples on every run, so a red run reproduces and
# a green one is not luck; `HYPOTHESIS_PROFILE=explore make test` draws new random examples, 10x as many,
# to look for counterexamples (do it after changing geometry).
settings.register_profile("default", derandomize=True, database=None)
settings.register_profile("explore", derandomize=False, max_examples=1000)
settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "default"))

REPO = Path(__file__).resolve().parents[1]
SHARED = Path(os.environ.get("OMNIRIG_SHARED", REPO.parent / "shared"))
REFERENCE = SHARED / "reference"


@pytest.fixture(scope="session")
def bench_script():
    """load(name) -> the module of bench/NAME.py (the scripts are not a package)."""
    import importlib.util

    def load(name: str):
        spec = importlib.util.spec_from_file_location(name, REPO / "bench" / f"{name}.py")
        mod = importlib.util.module_from_spec(spec)
        sys.modules[name] = mod  # dataclasses look their module up there
        spec.loader.exec_module(mod)
        return mod

    return load


@pytest.fixture(scope="session")
def reference_dir() -> Path:
    if not REFERENCE.is_dir():
        pytest.skip(f"reference samples not found at {REFERENCE} (set OMNIRIG_SHARED)")
    return REFERENCE


@pytest.fixture(scope="session")
def sunny_config_path(reference_dir: Path) -> Path:
    return reference_dir / "sunny_single" / "config.yaml"


@pytest.fixture(scope="session")
def itbt_config_path(reference_dir: Path) -> Path:
    return reference_dir / "itbt_sample" / "config.yaml"


@pytest.fixture(scope="session", autouse=True)
def _no_user_cache(tmp_path_factory):
    """No test writes to the user's ~/.cache/omnibench: the benchmark's default region cache points at a
    temporary folder for the whole session."""
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("OMNIBENCH_CACHE", str(tmp_path_factory.mktemp("omnibench_cache")))
        yield


@pytest.fixture(autouse=True)
def _fresh_shipped_notice():
    """Every test is a run of its own: `omnids predict` says "using the shipped CPU-trained model" once per run
    (omnids.run._SHIPPED_ANNOUNCED), so a test that checks the notice sees it whatever ran before."""
    run = sys.modules.get("omnids.run")  # never imported here: most tests load no torch
    if run is not None:
        run._SHIPPED_ANNOUNCED.clear()


@pytest.fixture(autouse=True)
def _private_history_db(tmp_path, monkeypatch):
    """No test records into the user's data folder: every test's default results database (`omnibench record`,
    `score --record`) is a fresh temporary file, so run numbers start at 1 in each test."""
    monkeypatch.setenv("OMNIBENCH_DB", f"sqlite:///{tmp_path / 'omnibench-history.sqlite'}")


def _tree_state(root: Path) -> dict[str, tuple[int, int]]:
    """Every file under `root` with its size and mtime (ns): a snapshot to diff against."""
    state = {}
    for p in root.rglob("*"):
        if p.is_file() or p.is_symlink():
            st = p.lstat()
            state[str(p.relative_to(root))] = (st.st_size, st.st_mtime_ns)
    return state


@pytest.fixture
def user_error(capsys, tmp_path):
    """Run a CLI `main(argv)` that must fail on bad input, and check how it fails.

    `user_error(main, argv, names=("config.yaml", "img_fmt"), may_write=("out",))` asserts: exit status 2,
    exactly one non-empty line on stderr, no traceback, every string of `names` in that line, and that
    nothing under `tmp_path` was created or changed except below the relative folders in `may_write`
    (and even there nothing half-written: no temp files left behind). Returns the message.
    """

    def run(main, argv, names=(), may_write=(), code=2) -> str:
        before = _tree_state(tmp_path)
        capsys.readouterr()
        rc = main([str(a) for a in argv])
        err = capsys.readouterr().err
        lines = [ln for ln in err.splitlines() if ln.strip()]
        assert rc == code, f"exit {rc}, expected {code}; stderr: {err}"
        assert "Traceback" not in err, err
        assert len(lines) == 1, f"expected a one-line message, got: {err}"
        for name in names:
            assert str(name) in lines[0], f"{name!r} not named in: {lines[0]}"
        after = _tree_state(tmp_path)
        changed = {k for k in after if before.get(k) != after[k]}
        allowed = tuple(str(Path(d)) + os.sep for d in may_write)
        outside = sorted(k for k in changed if not k.startswith(allowed))
        assert not outside, f"written outside {list(may_write)}: {outside}"
        leftovers = sorted(k for k in changed if k.endswith(".tmp") or "/.tmp" in k or Path(k).name.startswith(".tmp"))
        assert not leftovers, f"temp files left behind: {leftovers}"
        return lines[0]

    return run


@pytest.fixture
def mi_variant(monkeypatch):
    """force(variant) forces the Mitsuba variant of this process for one test (None: nothing forced, rigsim
    probes); restored afterwards. For child processes use `mi_variant.child_env` (tests/support)."""
    from rigsim.render.variant import VARIANT_ENV

    def force(variant: str | None) -> None:
        if variant is None:
            monkeypatch.delenv(VARIANT_ENV, raising=False)
        else:
            monkeypatch.setenv(VARIANT_ENV, variant)

    return force


TINY_THINGS_FRAMES = (1,)


@pytest.fixture(scope="session")
def tiny_things_dataset(tmp_path_factory) -> Path:
    """A tiny dataset rendered once per test run: frame 1 of the `things` scene with the omnimvs-urban rig at
    1/16 scale (48 x 50 px per camera), 2 spp, no denoiser, seed 3, in the test split. Read it, never write into it
    (copy it first): every test of the run sees the same folder. (One frame: its render, about a minute on a loaded
    2-core machine, is mostly scene building and the Mitsuba kernels, which a second frame repeats.)"""
    pytest.importorskip("mitsuba")
    from rigsim.render.frame import RenderSettings
    from rigsim.render.generate import DatasetJob, SceneSource, render_dataset

    out = tmp_path_factory.mktemp("tiny_things") / "things"
    job = DatasetJob(
        out=out,
        rig_source="omnimvs-urban",
        scene=SceneSource(generator="things"),
        frames=TINY_THINGS_FRAMES,
        seed=3,
        scale=0.0625,
        settings=RenderSettings(spp=2, denoise="none"),
        test_frames=TINY_THINGS_FRAMES,
        progress=False,
    )
    assert render_dataset(job, log=lambda *_: None).ok
    return out
