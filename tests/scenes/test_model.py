"""Unit tests of the scene model, geometry helpers, textures and validation (scenes/)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import trimesh
from fresh_import import import_everything, modules_after

import scenes
from scenes import geometry as g
from scenes.model import Material, Scene, SceneError, SceneObject, SunLight, Texture
from scenes.textures import (
    TEXTURE_KINDS,
    erp_directions,
    linear_to_srgb,
    make_texture,
    random_texture,
    sky_image,
    srgb_to_linear,
)
from scenes.validate import (
    default_rig_centres,
    find_problems,
    min_distance_to_points,
    validate_scene,
    winding_number,
)

ROOT = Path(__file__).resolve().parents[2]


# ----------------------------------------------------------------------------- helpers
def _obj(name, mesh, iid, to_world=None, **kw):
    return SceneObject(
        name=name,
        mesh=mesh,
        material=kw.pop("material", Material()),
        instance_id=iid,
        to_world=np.eye(4) if to_world is None else to_world,
        **kw,
    )


def _scene(*objs, **kw):
    return Scene("t", list(objs), bounds=kw.pop("bounds", [[-50] * 3, [50] * 3]), **kw)


def _far_box(iid=1, name="box", z=5.0):
    return _obj(name, g.box([1, 1, 1]), iid, g.translation([0, 0, z]), watertight=True)


# ----------------------------------------------------------------------------- package hygiene
def test_no_mitsuba_import_in_scenes():
    for p in (ROOT / "scenes").rglob("*.py"):
        text = p.read_text()
        assert "import mitsuba" not in text and "from mitsuba" not in text, p
    # every module of scenes (generators and fileformat among them) in a fresh interpreter: the same child as
    # tests/test_imports.py's floor test of scenes
    assert "mitsuba" not in modules_after(import_everything("scenes"))


def test_semantic_classes_table():
    codes = list(scenes.SEMANTIC_CLASSES.values())
    assert scenes.SEMANTIC_CLASSES["none"] == 0
    assert len(set(codes)) == len(codes)
    assert all(0 <= c < 2**16 for c in codes)
    for k in (
        "wall",
        "floor",
        "ceiling",
        "furniture",
        "building",
        "road",
        "sidewalk",
        "pole",
        "sign",
        "vegetation",
        "vehicle",
        "object",
        "thin",
        "glass",
        "mirror",
        "light",
        "enclosure",
    ):
        assert k in scenes.SEMANTIC_CLASSES


# ----------------------------------------------------------------------------- primitives (trimesh-style invariants)
@pytest.mark.parametrize(
    "mesh, volume, euler",
    [
        (g.box([1.0, 2.0, 3.0]), 6.0, 2),
        (g.sphere(2.0, 4), 4 / 3 * np.pi * 8, 2),
        (g.cylinder(0.5, 2.0, 64), np.pi * 0.25 * 2, 2),
        (g.capsule(0.5, 1.0, (32, 32)), np.pi * 0.25 * 1 + 4 / 3 * np.pi * 0.125, 2),
        (g.cone(1.0, 3.0, 64), np.pi * 3 / 3, 2),
        (g.torus(2.0, 0.5, 64, 32), 2 * np.pi**2 * 2 * 0.25, 0),
        (g.extrude_star([1.0, 0.5] * 5, 2.0), None, 2),
        (g.convex_hull(np.random.default_rng(0).normal(size=(30, 3))), None, 2),
    ],
    ids=["box", "sphere", "cylinder", "capsule", "cone", "torus", "star", "hull"],
)
def test_primitives_watertight_outward(mesh, volume, euler):
    assert mesh.is_watertight and mesh.is_winding_consistent
    assert mesh.volume > 0
    assert mesh.euler_number == euler
    if volume is not None:
        assert mesh.volume == pytest.approx(volume, rel=0.02)
    # unwelding for UVs keeps the surface and, once welded again, the topology
    u = g.unweld(mesh)
    assert len(u.vertices) == 3 * len(mesh.faces)
    assert u.area == pytest.approx(mesh.area)
    w = g.weld(u)
    assert w.is_watertight and w.is_winding_consistent and w.volume == pytest.approx(mesh.volume)


def test_primitive_axes_and_centering():
    c = g.cylinder(0.2, 2.0, axis="y")
    assert np.allclose(c.bounds, [[-0.2, -1, -0.2], [0.2, 1, 0.2]], atol=1e-9)
    cone = g.cone(0.5, 1.0, centered=False)  # base at origin, apex up (-Y)
    assert cone.bounds[0][1] == pytest.approx(-1.0) and cone.bounds[1][1] == pytest.approx(0.0)
    t = g.torus(1.0, 0.2)
    assert np.ptp(t.vertices[:, 1]) == pytest.approx(0.4, abs=1e-6)  # symmetry axis Y
    r = g.rectangle(2.0, 1.0)
    assert np.allclose(r.face_normals, [0, 0, 1])


def test_transforms():
    assert np.allclose(g.rotation_y(np.pi / 2)[:3, :3] @ [0, 0, 1], [1, 0, 0])  # +Z turns to +X
    assert np.allclose(g.rotation_x(np.pi / 2)[:3, :3] @ [0, 0, 1], [0, -1, 0])  # +Z turns up
    r = g.random_rotation(np.random.default_rng(1))[:3, :3]
    assert np.allclose(r.T @ r, np.eye(3)) and np.linalg.det(r) == pytest.approx(1)
    assert np.allclose(g.rotation_from_z([0, 1, 0])[:3, :3] @ [0, 0, 1], [0, 1, 0])
    assert np.allclose(g.euler_deg(90, 0, 0), g.rotation_x(np.pi / 2))
    # a mirroring transform flips faces so normals stay outward
    m = g.transformed(g.box([1, 1, 1]), g.scaling([-1, 1, 1]))
    assert m.volume > 0


# ----------------------------------------------------------------------------- UVs
@pytest.mark.parametrize("mapping", ["box", "planar", "fit", "cylindrical", "spherical", "atlas"])
def test_uv_mappings_shapes(mapping):
    mesh = g.sphere(1.0, 2) if mapping == "spherical" else g.cylinder(0.5, 1.0, 24)
    um, uv, normals = g.textured(mesh, mapping, 0.5, smooth=True)
    assert uv.dtype == np.float32 and uv.shape == (len(um.vertices), 2)
    assert normals.shape == (len(um.vertices), 3)
    assert np.all(np.isfinite(uv))
    if mapping in ("atlas", "fit"):
        assert uv.min() >= 0 and uv.max() <= 1


def test_uv_seams_unwrapped():
    um, uv, _ = g.textured(g.sphere(1.0, 3), "spherical", 1.0)
    k = round(2 * np.pi)
    span = np.ptp(uv[:, 0].reshape(-1, 3), axis=1)
    assert span.max() < k / 2  # no face stretches across the seam
    um, uv, _ = g.textured(g.cylinder(1.0, 1.0, 32), "cylindrical", 1.0)
    side = np.abs(um.face_normals[:, 1]) < 0.5
    assert np.ptp(uv[:, 0].reshape(-1, 3), axis=1)[side].max() < 0.5


def test_uv_box_tiling_in_metres():
    um, uv, _ = g.textured(g.box([4.0, 2.0, 1.0]), "box", 0.5)
    # the 4 m wide faces span 8 texture repeats
    assert np.ptp(uv[:, 0]) == pytest.approx(8.0)


def test_uv_atlas_distinct_tiles():
    um, uv, _ = g.textured(g.box([1, 1, 1]), "atlas")
    tiles = {tuple(np.floor(uv[3 * f : 3 * f + 3].mean(axis=0) * [3, 2]).astype(int)) for f in range(12)}
    assert len(tiles) == 6


def test_area_light_object():
    o = g.make_area_light("panel", 2.0, 1.0, g.translation([0, -2, 0]) @ g.rotation_x(-np.pi / 2), (5, 5, 5), 7)
    wm = o.world_mesh()
    assert np.allclose(wm.face_normals, [0, 1, 0])  # emits downwards
    assert np.ptp(wm.vertices, axis=0) == pytest.approx([2.0, 0.0, 1.0])
    assert o.material.kind == "emissive" and o.semantic_class == "light"
    assert _scene(o).area_lights() == [o]


# ----------------------------------------------------------------------------- textures
@pytest.mark.parametrize("kind", TEXTURE_KINDS)
def test_texture_kinds_deterministic(kind):
    a = make_texture(kind, 64, np.random.default_rng(5))
    b = make_texture(kind, 64, np.random.default_rng(5))
    assert a.image.dtype == np.uint8 and a.image.shape == (64, 64, 3)
    assert np.array_equal(a.image, b.image) and a.digest() == b.digest()
    assert a.image.std() > 1.0  # not flat
    assert not a.image.flags.writeable


def test_random_texture_varies_and_errors():
    rng = np.random.default_rng(0)
    digests = {random_texture(rng, 32).digest() for _ in range(10)}
    assert len(digests) == 10
    with pytest.raises(SceneError, match="unknown parameter 'bogus'"):
        make_texture("checker", 32, rng, bogus=1)
    with pytest.raises(SceneError, match="unknown procedural texture"):
        make_texture("plaid", 32, rng)
    with pytest.raises(SceneError, match="resolution"):
        make_texture("checker", 2, rng)


def test_tileable_noise():
    img = make_texture("noise", 128, np.random.default_rng(2), cells=4, octaves=3).image.astype(float)
    # the wrap-around seam is no rougher than the interior
    seam = np.abs(img[:, 0] - img[:, -1]).mean()
    interior = np.abs(np.diff(img, axis=1)).mean()
    assert seam < 3 * interior + 1


def test_colour_space_roundtrip():
    x = np.arange(256, dtype=np.uint8)
    assert np.array_equal(linear_to_srgb(srgb_to_linear(x)), x)
    assert srgb_to_linear(np.uint8(255)) == pytest.approx(1.0)


def test_erp_convention_and_sky():
    d = erp_directions(16, 32)
    assert np.allclose(np.linalg.norm(d, axis=-1), 1)
    assert d[0, :, 1].max() < -0.9  # row 0 looks up (-Y)
    assert d[8, 16, 2] > 0.95  # centre column, equator: forward (+Z)
    assert d[8, 24, 0] > 0.95  # three quarters across: right (+X)
    assert d[8, 0, 2] < -0.95  # first column: backward (-Z)
    sky = sky_image(16, zenith=(0, 0, 1), horizon=(1, 1, 1), ground=(0.1, 0.1, 0.1))
    assert sky.shape == (16, 32, 3) and sky.dtype == np.float32
    assert sky[0, 0, 2] > sky[0, 0, 0]  # zenith is blue
    assert np.allclose(sky[-1, 0], 0.1, atol=1e-3)  # ground


# ----------------------------------------------------------------------------- dataclasses
def test_material_and_light_checks():
    with pytest.raises(SceneError, match="kind must be one of"):
        Material(kind="velvet")
    with pytest.raises(SceneError, match="albedo"):
        Material(albedo=(2, 0, 0))
    with pytest.raises(SceneError, match="emission"):
        Material(kind="emissive")
    with pytest.raises(SceneError, match="uint8"):
        Texture(np.zeros((4, 4, 3), dtype=np.float32))
    s = SunLight((0, -2, 0))
    assert s.direction == (0.0, -1.0, 0.0)
    with pytest.raises(SceneError, match="direction"):
        SunLight((0, 0, 0))
    with pytest.raises(SceneError, match="image"):
        scenes.EnvironmentLight(image=np.ones((4, 4, 3), np.float32))


def test_hash_parts_and_stability():
    a = _scene(_far_box())
    b = _scene(_far_box())
    assert a.content_hash() == b.content_hash()
    c = _scene(_far_box(z=5.0 + 1e-6))
    assert c.content_hash() != a.content_hash()
    d = _scene(_far_box(), film_gain=2.0)
    pa, pd = a.hash_parts(), d.hash_parts()
    assert pa["geometry"] == pd["geometry"] and pa["film"] != pd["film"]
    # -0.0 and 0.0 hash the same
    m = g.box([1, 1, 1])
    v = np.asarray(m.vertices).copy()
    v[v == 0] = -0.0
    e = _scene(_obj("box", trimesh.Trimesh(v, m.faces, process=False), 1, g.translation([0, 0, 5]), watertight=True))
    assert e.geometry_hash() == a.geometry_hash()


# ----------------------------------------------------------------------------- validation
def test_valid_scene_passes():
    validate_scene(_scene(_far_box()), default_rig_centres(), 0.3)


def test_clearance_violation_names_object():
    s = _scene(_obj("too_close", g.box([0.2, 0.2, 0.2]), 1, g.translation([0, 0, 0.85]), watertight=True))
    with pytest.raises(SceneError, match=r"'too_close'.*camera 0") as e:
        validate_scene(s)
    assert "clearance is 0.300 m" in str(e.value)
    # a looser clearance accepts it
    validate_scene(s, clearance_m=0.1)


def test_clearance_uses_rig_to_world():
    s = _scene(_far_box(z=5.0))
    s.rig_to_world = g.translation([0, 0, 4.0])  # the rig moved next to the box
    assert any("camera 0" in p for p in find_problems(s))


def test_camera_inside_closed_object():
    big = _obj("big", g.box([10, 10, 10]), 1, watertight=True)
    probs = find_problems(_scene(big))
    assert any("inside this closed object" in p for p in probs)
    enc = _obj("room", g.flip(g.box([10, 10, 10])), 1, watertight=True, tags={"enclosure"})
    assert find_problems(_scene(enc)) == []
    wrong = _obj("room", g.box([10, 10, 10]), 1, watertight=True, tags={"enclosure"})
    assert any("normals point outwards" in p for p in find_problems(_scene(wrong)))


def test_topology_problems():
    m = g.box([1, 1, 1])
    f = np.asarray(m.faces).copy()
    f[0] = f[0][::-1]
    bad_winding = _obj("bad", trimesh.Trimesh(m.vertices, f, process=False), 1, g.translation([0, 0, 5]))
    assert any("inconsistent face winding" in p for p in find_problems(_scene(bad_winding)))
    holey = _obj(
        "holey",
        trimesh.Trimesh(m.vertices, m.faces[1:], process=False),
        1,
        g.translation([0, 0, 5]),
        watertight=True,
    )
    assert any("promised watertight" in p for p in find_problems(_scene(holey)))
    inward = _obj("inward", g.flip(m), 1, g.translation([0, 0, 5]), watertight=True)
    assert any("normals point inwards" in p for p in find_problems(_scene(inward)))


def test_geometry_and_id_problems():
    v = np.asarray(g.box([1, 1, 1]).vertices).copy()
    v[0, 0] = np.nan
    nan = _obj("nan", trimesh.Trimesh(v, g.box([1, 1, 1]).faces, process=False), 1, g.translation([0, 0, 5]))
    assert any("'nan'" in p and "non-finite" in p for p in find_problems(_scene(nan)))
    dup = find_problems(_scene(_far_box(1, "a"), _far_box(1, "b", z=8)))
    assert any("instance_id 1 already used by 'a'" in p for p in dup)
    zero = find_problems(_scene(_far_box(0)))
    assert any("outside 1..65535" in p for p in zero)
    out = find_problems(_scene(_far_box(z=20), bounds=[[-10] * 3, [10] * 3]))
    assert any("leave the scene bounds" in p for p in out)
    tex = Material(texture=make_texture("checker", 8, np.random.default_rng(0)))
    no_uv = find_problems(_scene(_obj("no_uv", g.box([1, 1, 1]), 1, g.translation([0, 0, 5]), material=tex)))
    assert any("no UVs" in p for p in no_uv)
    mirror = find_problems(_scene(_obj("m", g.box([1, 1, 1]), 1, g.translation([0, 0, 5]) @ g.scaling([-1, 1, 1]))))
    assert any("determinant" in p for p in mirror)
    bad_cls = find_problems(_scene(_obj("c", g.box([1, 1, 1]), 1, g.translation([0, 0, 5]), semantic_class="blob")))
    assert any("unknown semantic class 'blob'" in p for p in bad_cls)


def test_distance_and_winding_helpers():
    m = g.box([2, 2, 2])
    d = min_distance_to_points(m.vertices, m.faces, np.array([[0, 0, 3.0], [0.5, 0, 0]]))
    assert d == pytest.approx([2.0, 0.5])
    d = min_distance_to_points(m.vertices, m.faces, np.array([[0, 0, 30.0]]), cutoff=1.0)
    assert d[0] >= 1.0
    assert winding_number(m.vertices, m.faces, [0, 0, 0]) == pytest.approx(1.0)
    assert winding_number(m.vertices, m.faces, [5, 0, 0]) == pytest.approx(0.0, abs=1e-9)
