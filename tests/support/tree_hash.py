"""One tree hash for the tests that compare two runs file by file (same seed -> same bytes)."""

from __future__ import annotations

import hashlib
from pathlib import Path


def tree_sha256(root: Path) -> dict[str, str]:
    """Every regular file under `root` (recursively, sorted) as {path relative to root: SHA-256 hex digest of its
    bytes}: two trees with equal dicts hold the same files with the same bytes."""
    root = Path(root)
    return {
        str(p.relative_to(root)): hashlib.sha256(p.read_bytes()).hexdigest()
        for p in sorted(root.rglob("*"))
        if p.is_file()
    }
