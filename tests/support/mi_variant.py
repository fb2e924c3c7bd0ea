"""The Mitsuba variant a test runs under: one place that knows the environment variables rigsim reads
(`rigsim.render.variant.VARIANT_ENV` forces a variant, `INHERITED_ENV` passes a parent's probed choice on)."""

from __future__ import annotations

import os

from rigsim.render.variant import INHERITED_ENV, VARIANT_ENV


def child_env(variant: str | None = None, **overrides: str | None) -> dict[str, str]:
    """The environment for a child Python process: this process's environment without any variant forced or
    inherited, then `variant` forced (None: the child probes for itself), then `overrides` (None removes a key)."""
    env = {k: val for k, val in os.environ.items() if k not in (VARIANT_ENV, INHERITED_ENV)}
    if variant is not None:
        env[VARIANT_ENV] = variant
    for k, val in overrides.items():
        if val is None:
            env.pop(k, None)
        else:
            env[k] = val
    return env
