"""Shared fixtures: the reference samples in ../shared/reference (read-only in CI)."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
SHARED = Path(os.environ.get("OMNIRIG_SHARED", REPO.parent / "shared"))
REFERENCE = SHARED / "reference"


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
