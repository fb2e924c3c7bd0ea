"""The error of render settings that do not fit (`RenderSettings`, `GroundTruthSettings`, `PixelFilter`)."""

from __future__ import annotations

from omnicore.errors import UserError


class RenderSettingsError(UserError, ValueError):
    """A render setting out of range or of the wrong type: names the field and what was expected.

    A `UserError` (the CLIs print it and exit 2) and a `ValueError` (callers that catch the settings'
    range checks as ValueError keep working)."""


def out_of_range(what: str, field: str, expected: str, got: object) -> RenderSettingsError:
    """'<what>: field '<field>': expected <expected>, got <got>' (the one message form of these settings)."""
    return RenderSettingsError(f"{what}: field '{field}': expected {expected}, got {got!r}")


__all__ = ["RenderSettingsError", "out_of_range"]
