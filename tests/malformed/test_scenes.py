"""Malformed scene files given to `rigsim preview`: exit 2, one line naming the file and the field,
no traceback, nothing written (the `user_error` fixture of conftest.py checks all of that).

The scene file is refused while it is loaded, before any rendering, so every case takes well under
a second. The empty scene (no objects) is not malformed: it renders an all-sky frame (see
tests/rigsim/render/test_groundtruth.py).
"""

from __future__ import annotations

import pytest

from omnirig.cli.rigsim import main

HEAD = "format: omnirig-scene/1\n"
OBJ = "objects:\n  - {name: ball, shape: sphere, radius: 0.5, transform: {translate: [0, 0, 5]}}\n"

# (case id, file text, strings the one-line message must contain besides the file name)
CASES = [
    ("not_yaml", "format: omnirig-scene/1\nobjects: [\n", ("YAML",)),
    ("not_a_mapping", "- just\n- a list\n", ("mapping",)),
    ("missing_format", OBJ, ("format",)),
    ("wrong_format", "format: omnirig-scene/9\n" + OBJ, ("format",)),
    ("unknown_top_key", HEAD + OBJ + "lightz: []\n", ("lightz",)),
    ("objects_not_list", HEAD + "objects: {a: 1}\n", ("objects",)),
    (
        "object_unknown_key",
        HEAD + "objects:\n  - {name: b, shape: sphere, colour: red, transform: {translate: [0, 0, 5]}}\n",
        ("objects[0]", "colour"),
    ),
    (
        "unknown_shape",
        HEAD + "objects:\n  - {name: b, shape: dodecahedron, transform: {translate: [0, 0, 5]}}\n",
        ("objects[0]", "shape"),
    ),
    (
        "negative_radius",
        HEAD + "objects:\n  - {name: b, shape: sphere, radius: -1, transform: {translate: [0, 0, 5]}}\n",
        ("objects[0]", "radius"),
    ),
    (
        "rotate_not_list",
        HEAD + "objects:\n  - {name: b, shape: box, transform: {translate: [0, 0, 5], rotate_deg: 30}}\n",
        ("objects[0]", "rotate_deg"),
    ),
    (
        "translate_nan",
        HEAD + "objects:\n  - {name: b, shape: box, transform: {translate: [0, .nan, 5]}}\n",
        ("objects[0]", "translate"),
    ),
    (
        "mesh_missing",
        HEAD + "objects:\n  - {name: statue, shape: mesh, file: nothere.ply, transform: {translate: [0, 0, 5]}}\n",
        ("objects[0]", "file"),
    ),
    (
        "mesh_escapes",
        HEAD + "objects:\n  - {name: statue, shape: mesh, file: ../../etc/x.ply, transform: {translate: [0, 0, 5]}}\n",
        ("objects[0]", "file"),
    ),
    (
        "material_unknown_kind",
        HEAD + "objects:\n  - {name: b, shape: sphere, transform: {translate: [0, 0, 5]}, material: {kind: velvet}}\n",
        ("objects[0]", "kind"),
    ),
    (
        "albedo_out_of_range",
        HEAD
        + "objects:\n  - {name: b, shape: sphere, transform: {translate: [0, 0, 5]}, material: {albedo: [2, 0, 0]}}\n",
        ("objects[0]", "albedo"),
    ),
    ("light_unknown_key", HEAD + OBJ + "lights:\n  - {type: sun, colour: 3}\n", ("lights[0]", "colour")),
    ("light_unknown_type", HEAD + OBJ + "lights:\n  - {type: laser}\n", ("lights[0]", "type")),
    (
        "too_close_to_rig",
        HEAD + "objects:\n  - {name: lamp, shape: sphere, radius: 0.2, transform: {translate: [0.6, 0, 0.1]}}\n",
        ("lamp", "clearance"),
    ),
    (
        "duplicate_names",
        HEAD + "objects:\n  - {name: b, shape: sphere, transform: {translate: [0, 0, 5]}}\n"
        "  - {name: b, shape: sphere, transform: {translate: [0, 0, -5]}}\n",
        ("'b'",),
    ),
]


BOX = "{name: b, shape: box, transform: {translate: [0, 0, 5]}"
# issue 28: counts are checked before any object is built (repeat: 100000 used to build 65k objects for 2 minutes)
CASES += [
    ("repeat_too_many", HEAD + f"objects:\n  - {BOX}, repeat: 100000}}\n", ("objects[0]", "repeat", "65535")),
    (
        "repeats_add_up",
        HEAD + f"objects:\n  - {BOX}, repeat: 40000}}\n  - {BOX.replace('b,', 'c,')}, repeat: 40000}}\n",
        ("objects[1].repeat", "65535"),
    ),
    ("random_repeat", HEAD + f"objects:\n  - {BOX}, repeat: {{randint: [1, 70000]}}}}\n", ("objects[0].repeat",)),
    (
        "million_objects",
        HEAD + "objects:\n" + "".join(f"  - {{name: o{i}, shape: box}}\n" for i in range(60000)),
        ("values",),
    ),
]


@pytest.mark.parametrize("case,text,names", CASES, ids=[c[0] for c in CASES])
def test_malformed_scene_file_is_refused(user_error, tmp_path, case, text, names):
    scene = tmp_path / "scenes" / f"{case}.yaml"
    scene.parent.mkdir()
    scene.write_text(text)
    out = tmp_path / "out" / "preview.png"
    user_error(
        main,
        ["preview", "--scene-file", scene, "--scale", "0.125", "--spp", "1", "--out", out],
        names=(f"{case}.yaml", *names),
        may_write=("out",),
    )
    assert not out.exists()


def test_missing_scene_file_is_refused(user_error, tmp_path):
    user_error(
        main, ["preview", "--scene-file", tmp_path / "absent.yaml", "--out", tmp_path / "p.png"], names=("absent.yaml",)
    )


def test_bad_generator_parameter_is_refused(user_error, tmp_path):
    user_error(
        main,
        ["preview", "--scene", "urban", "-p", "weather=rainy", "--out", tmp_path / "p.png"],
        names=("urban", "weather"),
    )


@pytest.mark.parametrize(
    "param,names",
    [
        ("n_object_max=3", ("things", "n_object_max", "n_objects_max")),  # a typo: the near name is suggested
        ("n_objects_max=many", ("things", "n_objects_max", "integer")),
        ("thin_fraction=2", ("things", "thin_fraction", "<= 1")),
        ("n_objects_min=9", ("things", "n_objects_min", "n_objects_max")),  # cross-field: min above max
    ],
)
def test_render_refuses_a_bad_generator_parameter_before_the_first_frame(user_error, tmp_path, param, names):
    """`rigsim render -p` is checked up front: exit 2, one line, nothing written (no half dataset folder
    that a corrected rerun would refuse)."""
    out = tmp_path / "ds"
    argv = [
        "render",
        "--scene",
        "things",
        "-p",
        "n_objects_min=2",
        "-p",
        "n_objects_max=4",
        "-p",
        param,
        "--frames",
        "1-2",
    ]
    user_error(main, [*argv, "--scale", "0.0625", "--spp", "1", "--no-progress", "--out", out], names=names)
    assert not out.exists()
