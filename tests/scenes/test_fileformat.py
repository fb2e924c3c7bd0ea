"""Tests of the YAML scene format (scenes.fileformat) and the example scene."""

from __future__ import annotations

import textwrap
from pathlib import Path

import numpy as np
import pytest
import trimesh
import yaml

import scenes
from scenes.examples import EXAMPLE_SCENE, write_example

ROOT = Path(__file__).resolve().parents[2]


@pytest.fixture(scope="module")
def example(tmp_path_factory) -> Path:
    """A loadable copy of scenes/examples/example_scene.yaml with procedurally written assets."""
    return write_example(tmp_path_factory.mktemp("example"))


def _write(folder: Path, text: str, name: str = "scene.yaml") -> Path:
    p = folder / name
    p.write_text(textwrap.dedent(text))
    return p


BASE = """\
format: omnirig-scene/1
objects:
  - name: cube
    shape: box
    size: [1, 1, 1]
    transform: {translate: [0, 0, 4]}
"""


def _load(tmp_path: Path, text: str, **kw) -> scenes.Scene:
    return scenes.load_scene_file(_write(tmp_path, text), np.random.default_rng(0), **kw)


def _err(tmp_path: Path, text: str, match: str, **kw) -> str:
    with pytest.raises(scenes.SceneError, match=match) as e:
        _load(tmp_path, text, **kw)
    assert "scene.yaml" in str(e.value)  # every message names the file
    return str(e.value)


# ----------------------------------------------------------------------------- the example
def test_example_loads_completely(example):
    s = scenes.load_scene_file(example, np.random.default_rng(0))
    names = {o.name for o in s.objects}
    assert {
        "ground",
        "back_wall",
        "poster",
        "pillar",
        "ball",
        "donut",
        "pill",
        "traffic_cone",
        "rod",
        "mirror_panel",
        "window_pane",
        "statue",
        "bollard",
        "chair",
        "lamp_panel",
    } <= names
    assert {li.kind for li in s.lights} == {"sun", "environment", "point"}
    assert s.film_gain == 1.2
    kinds = {o.material.kind for o in s.objects}
    assert kinds == {"diffuse", "plastic", "conductor", "dielectric", "emissive"}
    assert s.object("chair").instance_id == 100
    ids = [o.instance_id for o in s.objects]
    assert len(set(ids)) == len(ids)
    # textures: procedural, from an image file, and from the GLB's own material
    assert s.object("poster").material.texture.spec["file"].endswith("label.png")
    assert s.object("chair").material.texture is not None and s.object("chair").uv is not None
    assert "textureless" in s.object("pill").tags and "thin" in s.object("rod").tags
    # unit and up-axis conversions put each mesh upright on the ground (y = +1.5)
    for name, lo, hi in (("bollard", 0.97, 0.99), ("statue", 0.8, 1.4)):  # the statue has a random scale
        b = s.object(name).world_bounds()
        assert b[1][1] == pytest.approx(1.5, abs=1e-6)
        assert lo <= b[1][1] - b[0][1] <= hi
    crates = [o for o in s.objects if o.name.startswith("crate_")]
    assert crates and all(np.ptp(o.mesh.vertices, axis=0).max() == pytest.approx(0.5) for o in crates)
    # area light: an emissive rectangle facing down
    lamp = s.object("lamp_panel")
    assert np.allclose(lamp.world_mesh().face_normals, [0, 1, 0]) and lamp.semantic_class == "light"
    # the poster faces the rig (-Z) and spans exactly one copy of the image
    poster = s.object("poster")
    assert np.allclose(poster.world_mesh().face_normals, [0, 0, -1])
    assert poster.uv.min() == pytest.approx(0) and poster.uv.max() == pytest.approx(1)


def test_example_randomisation(example):
    a = scenes.load_scene_file(example, np.random.default_rng(1))
    b = scenes.load_scene_file(example, np.random.default_rng(1))
    c = scenes.load_scene_file(example, np.random.default_rng(2))
    assert a.content_hash() == b.content_hash()
    assert a.content_hash() != c.content_hash()
    assert not np.allclose(a.rig_to_world, c.rig_to_world)  # random yaw
    # seeded textures stay, unseeded ones change between frames
    assert a.object("back_wall").material.texture.digest() == c.object("back_wall").material.texture.digest()
    assert a.object("ground").material.texture.digest() != c.object("ground").material.texture.digest()


def test_example_is_documented():
    doc = (ROOT / "docs" / "scene-format.md").read_text()
    example_text = EXAMPLE_SCENE.read_text()
    # the full example appears verbatim in the documentation
    body = "\n".join(line for line in example_text.splitlines() if not line.startswith("#"))
    assert body.strip() in doc
    assert yaml.safe_load(example_text)["format"] == scenes.SCENE_FORMAT_VERSION


# ----------------------------------------------------------------------------- features
def test_minimal_and_defaults(tmp_path):
    s = _load(tmp_path, BASE)
    o = s.object("cube")
    assert o.instance_id == 1 and o.semantic_class == "object" and o.watertight
    assert np.allclose(o.to_world[:3, 3], [0, 0, 4])
    assert s.metadata["rig_radius_m"] == 0.6 and s.metadata["clearance_m"] == 0.3


def test_randomisation_specs(tmp_path):
    text = """\
    format: omnirig-scene/1
    objects:
      - name: thing
        shape: {choice: [box, sphere]}
        repeat: {randint: [2, 4]}
        transform:
          translate: {uniform: [[-1, -1, 5], [1, 1, 6]]}
          scale: {loguniform: [0.5, 1.0]}
          rotate_deg: [0, {normal: [0, 10]}, 0]
    """
    seen = set()
    for seed in range(6):
        s = scenes.load_scene_file(_write(tmp_path, text), np.random.default_rng(seed))
        assert 2 <= len(s.objects) <= 4
        for o in s.objects:
            t = o.to_world[:3, 3]
            assert -1 <= t[0] <= 1 and -1 <= t[1] <= 1 and 5 <= t[2] <= 6
            seen.add(len(o.mesh.faces))
        assert [o.name for o in s.objects] == [f"thing_{k}" for k in range(len(s.objects))]
    assert len(seen) == 2  # both shape choices occurred


def test_probability_zero_drops(tmp_path):
    s = _load(
        tmp_path,
        BASE + "    probability: 0.0\n  - {name: other, shape: sphere, transform: {translate: [0, 0, 5]}}\n",
    )
    assert [o.name for o in s.objects] == ["other"]


def test_up_axis_and_units(tmp_path):
    # a Z-up file: translate +Z is "up" => project -Y; the sun direction [0, 0, 1] points up
    text = """\
    format: omnirig-scene/1
    up_axis: "+z"
    objects:
      - {name: above, shape: sphere, radius: 0.5, transform: {translate: [0, 5, 3]}}
    lights:
      - {type: sun, direction: [0, 0, 1]}
    """
    s = _load(tmp_path, text)
    assert np.allclose(s.object("above").to_world[:3, 3], [0, -3, 5])
    assert np.allclose(s.lights[0].direction, [0, -1, 0])
    # a mesh in millimetres with Z up
    m = trimesh.creation.box(extents=[100.0, 200.0, 1000.0])  # 1 m tall along its Z
    m.export(tmp_path / "post.stl")
    s = _load(
        tmp_path,
        """\
    format: omnirig-scene/1
    objects:
      - {name: post, shape: mesh, file: post.stl, units: mm, up_axis: "+z", origin: bottom,
         transform: {translate: [0, 1.5, 4]}}
    """,
    )
    b = s.object("post").world_bounds()
    assert np.allclose(b, [[-0.05, 0.5, 3.9], [0.05, 1.5, 4.1]])


@pytest.mark.parametrize("ext", ["obj", "ply", "stl", "glb"])
def test_mesh_formats(tmp_path, ext):
    m = trimesh.creation.icosphere(subdivisions=2, radius=0.5)
    m.export(tmp_path / f"ball.{ext}")
    s = _load(
        tmp_path,
        f"""\
    format: omnirig-scene/1
    objects:
      - name: ball
        shape: mesh
        file: ball.{ext}
        transform: {{translate: [0, 0, 5]}}
        material: {{texture: {{procedural: checker}}}}
    """,
    )
    o = s.object("ball")
    assert o.watertight and o.uv is not None
    assert np.linalg.norm(o.world_vertices() - [0, 0, 5], axis=1) == pytest.approx(0.5)


def test_gltf_sidecar_escape(tmp_path):
    sub = tmp_path / "scene"
    sub.mkdir()
    m = trimesh.creation.box()
    files = trimesh.exchange.gltf.export_gltf(trimesh.Scene(m))
    (sub / "box.gltf").write_bytes(files["model.gltf"].replace(b'"gltf_buffer_0.bin"', b'"../outside.bin"'))
    (tmp_path / "outside.bin").write_bytes(files["gltf_buffer_0.bin"])
    (sub / "gltf_buffer_1.bin").write_bytes(files["gltf_buffer_1.bin"])
    text = "format: omnirig-scene/1\nobjects:\n  - {name: b, shape: mesh, file: box.gltf, transform: {translate: [0, 0, 5]}}\n"
    with pytest.raises(scenes.SceneError, match="references '../outside.bin', outside the scene"):
        scenes.load_scene_file(_write(sub, text), 0)
    s = scenes.load_scene_file(_write(sub, text), 0, allow_outside=True)
    assert len(s.object("b").mesh.faces) == 12


def test_yaml_safe_load_only(tmp_path):
    _err(tmp_path, BASE + "description: !!python/object/apply:os.system ['true']\n", "not valid YAML")


# ----------------------------------------------------------------------------- errors
def test_error_unknown_keys(tmp_path):
    msg = _err(tmp_path, BASE + "fim_gain: 2\n", r"unknown key 'fim_gain' \(did you mean 'film_gain'\?\)")
    assert "allowed keys" in msg
    _err(tmp_path, BASE + "    colour: red\n", r"objects\[0\] \(cube\): unknown key 'colour'")
    _err(tmp_path, BASE + "    radius: 2\n", r"key 'radius' is not valid for shape 'box'")
    _err(
        tmp_path,
        BASE
        + "    transform: {translate: [0, 0, 4], spin: 3}\n".replace("    transform: {translate: [0, 0, 4]}\n", ""),
        r"unknown key 'spin'",
    )
    _err(tmp_path, BASE + "    material: {type: diffuse, shininess: 3}\n", r"material: unknown key 'shininess'")
    _err(tmp_path, BASE + "    material: {texture: {procedural: checker, rings: 3}}\n", r"unknown key 'rings'")
    _err(tmp_path, BASE + "lights:\n  - {type: sun, colour: 3}\n", r"lights\[0\]: unknown key 'colour'")


def test_error_bad_types(tmp_path):
    _err(
        tmp_path,
        BASE.replace("size: [1, 1, 1]", "size: [1, one, 1]"),
        r"objects\[0\] \(cube\)\.size\[1\]: expected a number, got 'one'",
    )
    _err(tmp_path, BASE.replace("size: [1, 1, 1]", "size: [1, 1]"), r"expected a list of 3 numbers")
    _err(
        tmp_path,
        BASE.replace("translate: [0, 0, 4]", "translate: 4"),
        r"transform\.translate: expected a list of 3",
    )
    _err(tmp_path, BASE + "film_gain: bright\n", r"film_gain: expected a number, got 'bright'")
    _err(tmp_path, BASE + "    tags: thin\n", r"tags: expected a list of strings")
    _err(tmp_path, BASE + "    semantic_class: blob\n", r"semantic_class: expected one of")
    _err(tmp_path, BASE + "    material: {type: velvet}\n", r"material\.type: expected one of diffuse")
    _err(tmp_path, BASE + "    material: {albedo: [2, 0, 0]}\n", r"albedo must be in \[0, 1\]")
    _err(tmp_path, BASE + "    smooth: yes please\n", r"smooth: expected true or false")
    _err(tmp_path, BASE.replace("shape: box", "shape: blob"), r"shape: expected one of box")
    _err(
        tmp_path,
        BASE + "    transform: {uniform: [1]}\n".replace("    transform: {translate: [0, 0, 4]}\n", ""),
        r"uniform: expected \[low, high\]",
    )
    _err(tmp_path, "format: omnirig-scene/9\n", r"format: expected 'omnirig-scene/1'")
    _err(tmp_path, "objects: []\n", r"missing required key 'format'")
    _err(tmp_path, BASE + "    material: wood\n", r"unknown material 'wood'")
    _err(tmp_path, BASE + "    instance_id: 0\n", r"instance_id: expected a number >= 1")
    _err(
        tmp_path,
        BASE + "  - {name: cube, shape: sphere, transform: {translate: [0, 0, 6]}}\n",
        r"duplicate object name 'cube'",
    )


def test_error_files_and_paths(tmp_path):
    _err(tmp_path, BASE + "  - {name: m, shape: mesh, file: missing.obj}\n", r"file not found: 'missing.obj'")
    (tmp_path.parent / "outside.obj").write_text("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n")
    _err(
        tmp_path,
        BASE + "  - {name: m, shape: mesh, file: ../outside.obj}\n",
        r"escapes the scene file's folder",
    )
    _err(
        tmp_path,
        BASE + f"  - {{name: m, shape: mesh, file: {tmp_path.parent / 'outside.obj'}}}\n",
        r"absolute path .* is not allowed",
    )
    s = _load(
        tmp_path,
        BASE + "  - {name: m, shape: mesh, file: ../outside.obj, transform: {translate: [0, 0, 5]}}\n",
        allow_outside=True,
    )
    assert len(s.object("m").mesh.faces) == 1
    _err(
        tmp_path,
        BASE + "    material: {texture: {file: nope.png}}\n",
        r"material\.texture\.file: file not found",
    )
    (tmp_path / "garbage.png").write_bytes(b"not an image")
    _err(tmp_path, BASE + "    material: {texture: {file: garbage.png}}\n", r"cannot read image")
    (tmp_path / "garbage.ply").write_bytes(b"not a mesh")
    _err(
        tmp_path,
        BASE + "  - {name: g, shape: mesh, file: garbage.ply}\n",
        r"cannot load mesh|contains no triangles",
    )
    with pytest.raises(scenes.SceneError, match="scene file not found"):
        scenes.load_scene_file(tmp_path / "nowhere.yaml", 0)


def test_error_validation_names_object(tmp_path):
    msg = _err(tmp_path, BASE.replace("translate: [0, 0, 4]", "translate: [0, 0, 0.8]"), r"'cube'.*camera 0")
    assert "clearance" in msg
    # the file can relax the rig settings
    _load(tmp_path, BASE.replace("translate: [0, 0, 4]", "translate: [0, 0, 1.4]") + "rig: {clearance_m: 0.1}\n")
    _err(tmp_path, BASE + "bounds: [[-1, -1, -1], [1, 1, 1]]\n", r"leave the scene bounds")


def test_library_materials_and_sunsky(tmp_path):
    text = BASE.replace("  - name: cube\n", "  - name: cube\n    material: {library: brick, resolution: 128}\n", 1) + (
        "lights:\n  - {type: sunsky, elevation_deg: 30, azimuth_deg: 90, turbidity: 4}\n"
    )
    s = _load(tmp_path, text)
    mat = s.object("cube").material
    assert mat.kind == "principled" and mat.texture.resolution == (128, 128) and mat.bump is not None
    sky = s.lights[0]
    assert sky.kind == "sunsky" and sky.turbidity == 4.0
    np.testing.assert_allclose(sky.sun_direction, [np.cos(np.radians(30)), -0.5, 0.0], atol=1e-12)
    # the same file and seed give the same material (drawn from the file's random stream)
    assert _load(tmp_path, text).object("cube").material.digest() == mat.digest()
    _err(tmp_path, text.replace("library: brick", "library: marble"), r"material.library: expected one of")
    _err(
        tmp_path,
        text.replace("resolution: 128", "resolution: 128, roughness: 0.2"),
        r"a 'library' material takes only 'resolution'",
    )
    _err(tmp_path, text.replace("elevation_deg: 30", "elevation_deg: -10"), r"lights\[0\].*above the horizon")
    _err(tmp_path, text.replace("turbidity: 4", "turbidity: 40"), r"lights\[0\].turbidity: expected a number <= 10")


def test_object_counts_are_checked_before_building(tmp_path):
    """A scene holds at most MAX_SCENE_OBJECTS objects: a `repeat` that cannot fit is refused before a single
    object is built, whatever the order of the objects; a scene just under the limit still loads."""
    from scenes.fileformat import MAX_SCENE_OBJECTS

    box = {"shape": "box", "size": [0.1, 0.1, 0.1], "transform": {"translate": [0, 0, 5]}}
    doc = {"format": scenes.SCENE_FORMAT_VERSION, "objects": [{"name": "a", **box, "repeat": MAX_SCENE_OBJECTS + 1}]}
    with pytest.raises(scenes.SceneError, match=r"objects\[0\]\.repeat"):
        scenes.load_scene_dict(doc, tmp_path, validate=False)
    doc["objects"] = [{"name": "a", **box, "repeat": 3}, {"name": "b", **box, "repeat": {"choice": [1, 70000]}}]
    with pytest.raises(scenes.SceneError, match=r"objects\[1\]\.repeat"):
        scenes.load_scene_dict(doc, tmp_path, validate=False)
    doc["objects"] = [{"name": "a", **box, "repeat": 3}, {"name": "b", **box, "repeat": {"randint": [1, 2]}}]
    assert 4 <= len(scenes.load_scene_dict(doc, tmp_path, validate=False).objects) <= 5
