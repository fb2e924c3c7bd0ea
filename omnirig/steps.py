"""The one content-addressed step cache of the workflows (`rigsim study`, `omnibench robustness`).

A step (render a cell, predict, score) is done when its marker file records the fingerprint of the step's inputs
(the SHA-256 of their canonical JSON, `omnicore.files.sha256_json`: file hashes, settings, frames) and every output
it names exists. A rerun with the same inputs skips it; any change of input re-runs it. Markers are written
atomically after the outputs, so an interrupted step is never taken for a done one.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from omnicore.files import atomic_write_bytes, json_default, sha256_file, sha256_json


def fingerprint(inputs: Any) -> str:
    """The fingerprint of a step's inputs (any JSON-able value; paths become strings)."""
    return sha256_json(inputs)


def file_fingerprint(path: str | Path) -> str:
    """SHA-256 of a file's bytes ('' when it does not exist): an input of a step."""
    return sha256_file(path) or ""


def read_json(path: Path) -> dict[str, Any] | None:
    """A JSON object file, or None when it is missing, unreadable or not an object (a marker to redo)."""
    try:
        doc = json.loads(Path(path).read_text())
    except (OSError, ValueError):
        return None
    return doc if isinstance(doc, dict) else None


def write_json(path: Path, doc: Any) -> None:
    """A JSON file written whole (indent 1, no NaN)."""
    atomic_write_bytes(path, (json.dumps(doc, indent=1, default=json_default, allow_nan=False) + "\n").encode())


def done_marker(marker: Path, fp: str, *outputs: Path) -> dict[str, Any] | None:
    """The marker of a step done with inputs `fp` whose `outputs` all exist, else None."""
    doc = read_json(marker)
    if doc is None or doc.get("fingerprint") != fp or not all(Path(p).exists() for p in outputs):
        return None
    return doc


def mark_done(marker: Path, fp: str, record: dict[str, Any]) -> None:
    """Record that the step with inputs `fp` is done (call after its outputs are written)."""
    write_json(marker, {"fingerprint": fp, **record})


__all__ = ["done_marker", "file_fingerprint", "fingerprint", "mark_done", "read_json", "write_json"]
