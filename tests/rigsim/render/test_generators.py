"""Every registered scene generator translates, renders and yields consistent ground truth (tiny frames)."""

from __future__ import annotations

import numpy as np
import pytest
from scene_cache import built
from scipy import ndimage

import scenes
from rigsim import ErpGrid, load_rig
from rigsim.render.frame import RenderSettings, RigRenderer
from rigsim.render.groundtruth import GroundTruthSettings

pytestmark = pytest.mark.render


@pytest.fixture(scope="module")
def renderer():
    rig = load_rig("omnimvs-urban").scaled(0.0625).rig
    return RigRenderer(rig, RenderSettings(spp=1, max_depth=3, gt=GroundTruthSettings(ErpGrid(40, 80, 90.0))))


@pytest.mark.parametrize("name", sorted(scenes.list_generators()))
def test_generator_renders_with_consistent_ground_truth(renderer, name):
    scene = built(name, 0)  # the default scene of seed 0, built once per session (tests/support/scene_cache.py)
    res = renderer.render(scene, 1)
    assert len(res.images) == 4 and all(img.shape == (48, 50, 3) and img.dtype == np.uint8 for img in res.images)
    assert max(float(img.std()) for img in res.images) > 0, "black or constant images"
    table = scene.instance_table()
    erp = res.erp
    assert erp.hit.mean() > 0.5
    assert set(np.unique(erp.instance[erp.hit])) <= set(table)
    assert np.all(erp.instance[~erp.hit] == 0) and np.all(erp.invdepth[~erp.hit] == 0)
    codes = {code for _, _, code in table.values()}
    assert set(np.unique(erp.semantic[erp.hit])) <= codes
    # instance and semantic maps agree with the scene's table pixel by pixel
    lut = {iid: code for iid, (_, _, code) in table.items()}
    assert all(lut[int(i)] == int(s) for i, s in zip(erp.instance[erp.hit][::37], erp.semantic[erp.hit][::37]))
    n = np.linalg.norm(erp.normal[erp.hit], axis=-1)
    np.testing.assert_allclose(n, 1.0, atol=1e-4)
    dirs = ErpGrid(40, 80, 90.0).directions()
    assert np.all(np.einsum("...i,...i->...", erp.normal, dirs)[erp.hit] <= 1e-6)  # facing the origin
    for k in range(4):
        assert set(np.unique(res.fisheye.instance[k])) <= set(table) | {0}
        assert np.all((res.fisheye.range_m[k] > 0) == (res.fisheye.instance[k] > 0))


@pytest.mark.parametrize("use_analytic", [True, False])
@pytest.mark.parametrize("two_sided", [True, False])
def test_an_area_light_seen_from_behind_emits_only_when_two_sided(use_analytic, two_sided):
    """A 2 m x 2 m light 2 m in front of the rig emitting away from it (+Z): camera 1 sees its back."""
    from scenes import geometry as g

    light = scenes.make_area_light(
        "panel", 2.0, 2.0, g.translation((0.0, 0.0, 2.0)), (0.5, 0.5, 0.5), 1, two_sided=two_sided
    )
    scene = scenes.Scene("panel", objects=[light], lights=[])
    rig = load_rig("omnimvs-urban").scaled(0.0625).rig
    r = RigRenderer(
        rig,
        RenderSettings(spp=1, max_depth=1, use_analytic=use_analytic, gt=GroundTruthSettings(ErpGrid(40, 80, 90.0))),
    )
    res = r.render(scene, 1)
    on_light = res.fisheye.instance[0] == 1
    assert on_light.sum() > 50  # the ground truth sees the panel from either side
    inner = ndimage.binary_erosion(on_light)  # edge pixels are partly covered by the jittered samples
    level = res.images[0][inner].mean()
    srgb_half = 188  # sRGB encoding of radiance 0.5
    assert abs(level - srgb_half) < 2 if two_sided else level == 0
    assert np.all(res.erp.instance[res.erp.hit] == 1)


@pytest.mark.parametrize("use_analytic", [True, False])
def test_a_two_sided_emitter_is_two_shapes_of_one_object(use_analytic):
    from rigsim.render.translate import BACK_OFFSET_M, scene_to_mitsuba
    from scenes import geometry as g

    light = scenes.make_area_light(
        "panel", 2.0, 1.0, g.translation((0.0, 0.0, 2.0)), (1.0, 1.0, 1.0), 7, two_sided=True
    )
    ms = scene_to_mitsuba(scenes.Scene("panel", objects=[light], lights=[]), use_analytic=use_analytic)
    shapes = {s.id(): s for s in ms.scene.shapes()}
    assert sorted(shapes) == ["obj00000", "obj00000_back"]
    assert all(s.is_emitter() for s in shapes.values())
    front, back = (np.asarray(shapes[k].bbox().min) for k in ("obj00000", "obj00000_back"))
    np.testing.assert_allclose(front - back, [0.0, 0.0, BACK_OFFSET_M], atol=2e-6)  # the back copy sits behind


def _legacy_gt(name: str, seed: int, params: dict):
    """(GT index, validity, object mask) of one frame on the legacy 160 x 640 grid, omnimvs-urban min depth:
    ground truth by the exact ray caster, no image rendered."""
    from rigsim import ERP_PRESETS
    from rigsim.invdepth import gt_index_and_valid, range_to_invdepth
    from rigsim.render.generate import frame_seeds
    from rigsim.render.raycast import RayCaster
    from rigsim.render.translate import scene_to_mitsuba

    cfg = load_rig("omnimvs-urban")
    rng, _ = frame_seeds(0, seed)
    scene = scenes.build_scene(name, params, rng)
    hits = RayCaster(scene_to_mitsuba(scene)).cast(np.zeros(3), ERP_PRESETS["legacy"].directions())
    g, valid = gt_index_and_valid(range_to_invdepth(hits.range_m)[0].astype(np.float32), cfg.index)
    enclosure = np.array(["enclosure" in o.tags for o in scene.objects] + [False])
    return g, valid, hits.hit & ~enclosure[hits.object_index]


# The appearance draws of urban and house share the layout's stream, so texture_res (lowered here for speed)
# gives other, equally distributed layouts; things and stress draw their geometry apart from the textures.
GT_CHECK_PARAMS = {"things": {"texture_res": 16}, "stress": {"texture_res": 16}, "house": {"texture_res": 64}}


@pytest.mark.parametrize("name", ["things", "stress"])
def test_default_frames_have_scoreable_ground_truth(name):
    """>= 90 % of the legacy-grid pixels valid (nothing nearer than the rig's min depth, no sky); the things
    objects cover most of the valid pixels (OmniThings is crowded)."""
    g, valid, objects = _legacy_gt(name, 1, GT_CHECK_PARAMS[name])
    assert valid.mean() >= 0.9, f"{name}: {valid.mean():.3f} valid"
    if name == "things":
        assert (objects & valid).sum() / valid.sum() >= 0.5


@pytest.mark.slow
@pytest.mark.parametrize("name", ["things", "stress", "house"])
def test_default_frames_have_scoreable_ground_truth_on_more_frames(name):
    maps = [_legacy_gt(name, k, GT_CHECK_PARAMS[name]) for k in range(2, 6)]
    assert np.mean([v.mean() for _, v, _ in maps]) >= 0.9
    if name == "things":
        assert np.mean([(o & v).sum() / v.sum() for _, v, o in maps]) >= 0.6
