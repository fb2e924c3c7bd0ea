"""The procedural materials library (scenes/materials.py)."""

from __future__ import annotations

import colorsys

import numpy as np
import pytest

import scenes
from scenes.materials import MATERIALS, TILE_M, make_material

TEXTURED = [m for m in MATERIALS if m not in ("glass", "chrome")]


@pytest.mark.parametrize("name", TEXTURED)
def test_material_is_principled_deterministic_and_tileable(name):
    a = make_material(name, np.random.default_rng(5), 128)
    b = make_material(name, np.random.default_rng(5), 128)
    c = make_material(name, np.random.default_rng(6), 128)
    assert a.kind == "principled" and 0.0 < a.roughness <= 1.0
    assert a.texture.resolution == (128, 128) and a.bump is not None and a.bump_scale > 0
    assert a.digest() == b.digest() and a.digest() != c.digest()
    assert name in TILE_M
    # realistic palettes: no saturated random hues (HSV saturation of the mean colour below 0.65)
    mean = a.texture.image.reshape(-1, 3).mean(axis=0) / 255.0
    assert colorsys.rgb_to_hsv(*mean)[1] < 0.65, (name, mean)
    # the height map carries structure (joints, grain), not a constant
    assert a.bump.image[..., 0].std() > 2.0


def test_glass_chrome_and_errors():
    glass = make_material("glass", np.random.default_rng(0))
    assert glass.kind == "thindielectric" and glass.ior == pytest.approx(1.5)
    chrome = make_material("chrome", np.random.default_rng(0))
    assert chrome.kind == "conductor" and chrome.metal == "Cr"
    with pytest.raises(scenes.SceneError, match=r"unknown material 'marble'.*brick"):
        make_material("marble", np.random.default_rng(0))
    with pytest.raises(scenes.SceneError, match=r"resolution must be in 64..4096"):
        make_material("brick", np.random.default_rng(0), 16)


def test_new_material_fields_are_checked_and_leave_old_digests_alone():
    plain = scenes.Material("m", albedo=(0.5, 0.5, 0.5))
    assert set(plain.to_dict()) == {
        "name",
        "kind",
        "albedo",
        "texture",
        "roughness",
        "ior",
        "metal",
        "specular_tint",
        "emission",
        "two_sided",
    }
    with pytest.raises(scenes.SceneError, match=r"material 'm': metallic must be in \[0, 1\]"):
        scenes.Material("m", kind="principled", metallic=2.0)
    with pytest.raises(scenes.SceneError, match=r"bump_scale must be >= 0"):
        scenes.Material("m", kind="principled", bump_scale=-1.0)
    with pytest.raises(scenes.SceneError, match=r"sun must be above the horizon"):
        scenes.SunSkyLight((0.0, 1.0, 0.0))
    with pytest.raises(scenes.SceneError, match=r"turbidity must be in \[1, 10\]"):
        scenes.SunSkyLight((0.0, -1.0, 0.0), turbidity=20.0)
