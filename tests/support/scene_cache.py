"""The default scenes of the built-in generators, each built once per test session: `built(name, seed)` is
`scenes.build_scene(name, None, np.random.default_rng(seed))` (validated), shared by the scene tests and the
render tests. Read the scenes, never change them (every caller gets the same object)."""

from __future__ import annotations

from functools import cache

import numpy as np

import scenes


@cache
def built(name: str, seed: int, weather: str | None = None) -> scenes.Scene:
    """Generator `name`'s default scene for `seed` (validated by build_scene); `weather` overrides that parameter.

    The cloudy / sunset variants skip validation: tests/scenes/test_generators.py asserts their geometry equals
    the (validated) sunny one's. Sunny is the default weather (asserted there too): the default build, not a
    second one."""
    if weather == "sunny":
        return built(name, seed)
    params = {"weather": weather} if weather else None
    return scenes.build_scene(name, params, np.random.default_rng(seed), validate=weather is None)
