"""A stop request that survives libraries which swallow KeyboardInterrupt.

The CLIs turn SIGINT and SIGTERM into a KeyboardInterrupt so that a render stops at once, between
complete files. Some libraries catch it on the way (trimesh's vertex normals catch every exception and
fall back, for example), so the signal handler also records the request here, and long loops check it
between units of work (`raise_if_requested`) so that the stop happens at the next frame at the latest.
"""

from __future__ import annotations

import threading

_STOP = threading.Event()


def request_stop() -> None:
    """Record that the user asked to stop (called from a signal handler)."""
    _STOP.set()


def clear() -> None:
    """Forget an earlier request (at the start of a run)."""
    _STOP.clear()


def stop_requested() -> bool:
    return _STOP.is_set()


def raise_if_requested() -> None:
    """Raise KeyboardInterrupt when a stop was requested (and perhaps swallowed by a library)."""
    if _STOP.is_set():
        raise KeyboardInterrupt


__all__ = ["request_stop", "clear", "stop_requested", "raise_if_requested"]
