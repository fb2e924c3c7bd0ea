"""Malformed rig configs and `rigsim` options: each refused with exit 2 and one line naming the file / field
or option, no traceback, nothing written outside --out and nothing half-written inside it (the
`user_error` fixture of conftest.py checks all of that)."""

from __future__ import annotations

import errno
import os
import subprocess
from importlib import resources

import pytest
import yaml

from omnirig.cli.rigsim import main

RENDER = [
    "render",
    "--scene",
    "analytic",
    "-p",
    "texture_res=16",
    "--scale",
    "0.0625",
    "--spp",
    "1",
    "--erp",
    "20x40@90",
    "--no-progress",
    "--no-fisheye-gt",
]


def _base() -> dict:
    with resources.as_file(resources.files("rigsim.presets") / "omnimvs-urban.yaml") as p:
        return yaml.safe_load(p.read_text())


def _write_config(tmp_path, edit):
    """tmp_path/rig/config.yaml: the urban preset with `edit` applied to its mapping."""
    data = _base()
    edit(data)
    cfg = tmp_path / "rig" / "config.yaml"
    cfg.parent.mkdir()
    cfg.write_text(yaml.safe_dump(data, sort_keys=False))
    return cfg


def _cam(i=0, **changes):
    def edit(d):
        d["cameras"][i].update(changes)

    return edit


def _dataset(**changes):
    def edit(d):
        d["dataset"].update(changes)

    return edit


def _set(path: str, value):
    def edit(d):
        node = d
        keys = path.split(".")
        for k in keys[:-1]:
            node = node.setdefault(k, {})
        node[keys[-1]] = value

    return edit


def _drop(path: str):
    def edit(d):
        node = d
        keys = path.split(".")
        for k in keys[:-1]:
            node = node[k]
        del node[keys[-1]]

    return edit


def _flip_poly(d):
    d["cameras"][1]["poly"] = [d["cameras"][1]["poly"][0], *(-v for v in d["cameras"][1]["poly"][1:])]


# (id, edit of the config mapping, strings the one-line message must contain)
CONFIG_CASES = [
    ("mask-absolute", _cam(invalid_mask="/tmp/evil_mask.png"), ["cameras[0].invalid_mask", "relative"]),
    ("mask-dotdot", _cam(2, invalid_mask="../../mask3.png"), ["cameras[2].invalid_mask", ".."]),
    ("img-dir-dotdot", _cam(1, img_dir="../cam2"), ["cameras[1].img_dir"]),
    ("img-fmt-dotdot", _dataset(img_fmt="../cam%d/%04d.png"), ["dataset.img_fmt"]),
    ("img-fmt-absolute", _dataset(img_fmt="/tmp/cam%d/%04d.png"), ["dataset.img_fmt"]),
    ("img-fmt-bad-conversion", _dataset(img_fmt="cam%d/%q.png"), ["dataset.img_fmt", "%q"]),
    ("img-fmt-string-conversion", _dataset(img_fmt="cam%s/%04d.png"), ["dataset.img_fmt", "%s"]),
    ("img-fmt-one-field", _dataset(img_fmt="cam%d.png"), ["dataset.img_fmt", "2 %d fields"]),
    ("img-fmt-three-fields", _dataset(img_fmt="cam%d/%04d_%d.png"), ["dataset.img_fmt"]),
    ("img-fmt-not-a-string", _dataset(img_fmt=5), ["dataset.img_fmt"]),
    ("gt-fmt-dotdot", _dataset(gt_depth_fmt="../gt_%d/%05d.tiff"), ["dataset.gt_depth_fmt"]),
    ("trajectory-absolute", _dataset(trajectory_file="/etc/passwd"), ["dataset.trajectory_file"]),
    ("start-not-int", _dataset(start="one"), ["dataset.start", "integer"]),
    ("step-zero", _dataset(step=0), ["dataset.step"]),
    ("image-size-huge", _cam(image_size=[1000000, 1000000]), ["cameras[0].image_size", "16384"]),
    ("image-size-negative", _cam(image_size=[-768, 800]), ["cameras[0].image_size"]),
    ("poly-100-coefficients", _cam(poly=[100] + [0.5] * 100), ["cameras[0].poly", "at most 64"]),
    ("poly-count-mismatch", _cam(poly=[7, -196.6, 0.0, 0.003]), ["cameras[0].poly"]),
    ("poly-all-zero", _cam(poly=[5, 0.0, 0.0, 0.0, 0.0, 0.0]), ["cameras[0]", "zero focal length"]),
    ("poly-sign-flipped", _flip_poly, ["cameras[1]", "sign-flipped"]),
    ("inv-poly-all-zero", _cam(3, inv_poly=[3, 0.0, 0.0, 0.0]), ["cameras[3]", "inv_poly"]),
    ("poly-not-numbers", _cam(poly=[2, "a", "b"]), ["cameras[0].poly[1]", "number"]),
    ("poly-nan", _cam(poly=[2, float("nan"), 1.0]), ["cameras[0].poly[1]", "finite"]),
    ("affine-singular", _cam(affine=[0.0, 0.0, 0.0]), ["cameras[0]", "singular"]),
    ("pose-five-values", _cam(pose=[0, 0, 0, 0, 0]), ["cameras[0].pose", "6 numbers"]),
    ("max-fov-400", _cam(max_fov=400), ["cameras[0].max_fov"]),
    ("cam-id-string", _cam(cam_id="one"), ["cameras[0].cam_id", "integer"]),
    ("unknown-model", _cam(model="pinhole"), ["cameras[0].model", "pinhole"]),
    (
        "kb-params-not-numbers",
        _cam(model="kannala_brandt", params={"focal_px": ["x", 1], "principal_point": [1, 1]}),
        ["cameras[0].params", "focal_px"],
    ),
    (
        "equidistant-zero-focal",
        _cam(model="equidistant", params={"focal_px": 0.0, "principal_point": [50, 50]}),
        ["cameras[0].params", "focal_px"],
    ),
    ("missing-invalid-mask", lambda d: d["cameras"][0].pop("invalid_mask"), ["cameras[0].invalid_mask"]),
    ("one-camera", lambda d: d.update(cameras=d["cameras"][:1]), ["cameras", "at least 2"]),
    ("min-depth-negative", _set("config.omnimvs_sweep_min_depth", -1.0), ["config.omnimvs_sweep_min_depth"]),
    ("min-depth-missing", _drop("config.omnimvs_sweep_min_depth"), ["config.omnimvs_sweep_min_depth"]),
    ("missing-dataset", _drop("dataset"), ["'dataset'"]),
    (
        "rigsim-gt-erp-height-string",
        _set("rigsim.gt_erp", {"height": "tall", "width": 640, "phi_max_deg": 90.0}),
        ["rigsim.gt_erp.height", "integer"],
    ),
    (
        "rigsim-gt-erp-bad-grid",
        _set("rigsim.gt_erp", {"height": 1, "width": 640, "phi_max_deg": 90.0}),
        ["rigsim.gt_erp"],
    ),
    ("rigsim-unknown-key", _set("rigsim.colour", "blue"), ["colour", "rigsim"]),
    ("rigsim-wrong-format", _set("rigsim.format", "other/2"), ["rigsim.format"]),
    ("rigsim-not-a-mapping", lambda d: d.update(rigsim=[1, 2]), ["rigsim"]),
]


@pytest.mark.parametrize("edit, names", [c[1:] for c in CONFIG_CASES], ids=[c[0] for c in CONFIG_CASES])
def test_malformed_config_is_refused_by_info(tmp_path, user_error, edit, names):
    cfg = _write_config(tmp_path, edit)
    user_error(main, ["info", cfg], names=[str(cfg), *names])


@pytest.mark.parametrize("edit, names", [c[1:] for c in CONFIG_CASES[:12]], ids=[c[0] for c in CONFIG_CASES[:12]])
def test_unsafe_or_bad_paths_refused_before_masks_or_render_write_anything(tmp_path, user_error, edit, names):
    cfg = _write_config(tmp_path, edit)
    user_error(main, ["masks", cfg, "--out", tmp_path / "out"], names=[str(cfg), *names], may_write=("out",))
    user_error(
        main, [*RENDER, "--rig", cfg, "--frames", "1", "--out", tmp_path / "out"], names=names, may_write=("out",)
    )
    assert not (tmp_path / "out").exists() or not any((tmp_path / "out").rglob("*.*"))


def test_non_utf8_config_names_the_file(tmp_path, user_error):
    cfg = tmp_path / "config.yaml"
    cfg.write_bytes("config:\n  omnimvs_sweep_min_depth: 1.65 # m\u00e8tres\n".encode("latin-1"))
    user_error(main, ["info", cfg], names=[str(cfg), "UTF-8"])


def test_200000_polynomial_coefficients_refused_before_parsing(tmp_path, user_error):
    """Used to hang `rigsim info` for minutes in the YAML parser."""
    text = (resources.files("rigsim.presets") / "omnimvs-urban.yaml").read_text()
    start = text.index("    poly:")
    end = text.index("    inv_poly:")
    cfg = tmp_path / "config.yaml"
    cfg.write_text(text[:start] + "    poly: [200000" + ", 0.5" * 200000 + "]\n" + text[end:])
    user_error(main, ["info", cfg], names=[str(cfg), "kB"])


def test_not_yaml_and_not_a_mapping(tmp_path, user_error):
    bad = tmp_path / "a" / "config.yaml"
    bad.parent.mkdir()
    bad.write_text("cameras: [unclosed\n")
    user_error(main, ["info", bad], names=[str(bad), "YAML"])
    listed = tmp_path / "b" / "config.yaml"
    listed.parent.mkdir()
    listed.write_text("- 1\n- 2\n")
    user_error(main, ["info", listed], names=[str(listed), "mapping"])


def test_a_symlinked_mask_cannot_write_outside_out(tmp_path, user_error):
    outside = tmp_path / "precious.png"
    outside.write_bytes(b"the user's file")
    out = tmp_path / "out"
    out.mkdir()
    (out / "mask1.png").symlink_to(outside)
    user_error(
        main,
        ["masks", "omnimvs-urban", "--scale", "0.0625", "--out", out],
        names=["cameras[0].invalid_mask", "outside"],
        may_write=("out",),
    )
    assert outside.read_bytes() == b"the user's file"


def test_a_symlinked_camera_folder_cannot_send_images_outside_out(tmp_path, user_error):
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    out = tmp_path / "out"
    out.mkdir()
    (out / "cam1").symlink_to(elsewhere, target_is_directory=True)
    user_error(
        main,
        [*RENDER, "--frames", "1", "--out", out, "--force"],
        names=["dataset.img_fmt", "outside"],
        may_write=("out",),
    )
    assert not any(elsewhere.iterdir())


OPTION_CASES = [
    ("frames-hundred-million", ["--frames", "1-100000000"], ["--frames", "1,000,000"]),
    ("frames-not-numbers", ["--frames", "one-two"], ["--frames", "one-two"]),
    ("frames-backwards", ["--frames", "5-3"], ["--frames", "5-3"]),
    ("frames-zero", ["--frames", "0-2"], ["--frames", "1-based"]),
    ("test-frames-outside-frames", ["--frames", "1-2", "--test-frames", "2,9"], ["--test-frames", "9"]),
    ("scale-zero", ["--frames", "1", "--scale", "0"], ["--scale"]),
    ("scale-non-integer-size", ["--frames", "1", "--scale", "0.3"], ["scale 0.3", "non-integer"]),
    ("erp-garbage", ["--frames", "1", "--erp", "10xfoo"], ["--erp", "10xfoo"]),
    ("erp-too-small", ["--frames", "1", "--erp", "1x640"], ["--erp"]),
    ("spp-zero", ["--frames", "1", "--spp", "0"], ["--spp"]),
    ("max-depth-zero", ["--frames", "1", "--max-depth", "0"], ["--max-depth"]),
    ("pixel-filter-unknown", ["--frames", "1", "--pixel-filter", "lanczos"], ["--pixel-filter"]),
    ("seed-negative", ["--frames", "1", "--seed", "-1"], ["--seed"]),
    ("min-depth-negative", ["--frames", "1", "--min-depth", "-2"], ["--min-depth"]),
    ("visibility-tol-zero", ["--frames", "1", "--visibility-tol", "0"], ["--visibility-tol"]),
    ("jobs-zero", ["--frames", "1", "--jobs", "0"], ["--jobs"]),
    ("rig-unknown", ["--frames", "1", "--rig", "no-such-rig"], ["--rig", "no-such-rig"]),
]


@pytest.mark.parametrize("extra, names", [c[1:] for c in OPTION_CASES], ids=[c[0] for c in OPTION_CASES])
def test_bad_render_options(tmp_path, user_error, extra, names):
    user_error(main, [*RENDER, *extra, "--out", tmp_path / "out"], names=names, may_write=("out",))
    assert not (tmp_path / "out").exists()


def test_out_that_is_a_file(tmp_path, user_error):
    f = tmp_path / "notes.txt"
    f.write_text("mine")
    user_error(main, [*RENDER, "--frames", "1", "--out", f], names=[str(f), "is a file"])
    user_error(main, ["masks", "omnimvs-urban", "--out", f], names=[str(f), "is a file"])
    assert f.read_text() == "mine"


def test_foreign_folder_refused_without_force(tmp_path, user_error):
    out = tmp_path / "out"
    out.mkdir()
    (out / "thesis.tex").write_text("mine")
    user_error(main, [*RENDER, "--frames", "1", "--out", out], names=[str(out), "--force"])
    user_error(main, ["masks", "omnimvs-urban", "--out", out], names=[str(out), "thesis.tex", "--force"])
    assert sorted(p.name for p in out.iterdir()) == ["thesis.tex"]


def test_masks_options(tmp_path, user_error):
    user_error(main, ["masks", "omnimvs-urban", "--out", tmp_path / "o", "--distance", "0"], names=["--distance"])
    user_error(main, ["masks", "omnimvs-urban", "--out", tmp_path / "o", "--erp", "bad"], names=["--erp"])
    user_error(main, ["masks", "omnimvs-urban", "--out", tmp_path / "o", "--min-depth", "0"], names=["--min-depth"])
    assert not (tmp_path / "o").exists()


def test_full_disk_while_writing_masks(tmp_path, user_error, monkeypatch):
    def full_disk_fsync(fd):
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(os, "fsync", full_disk_fsync)
    msg = user_error(
        main,
        ["masks", "omnimvs-urban", "--scale", "0.0625", "--out", tmp_path / "out"],
        names=["config.yaml", "No space left on device"],
        may_write=("out",),
    )
    assert "cannot write" in msg


@pytest.fixture
def read_only_dir(tmp_path):
    d = tmp_path / "ro"
    d.mkdir()
    if os.geteuid() != 0:
        os.chmod(d, 0o555)
        yield d
        os.chmod(d, 0o755)
        return
    # root ignores permission bits: a read-only tmpfs is the honest test
    if subprocess.run(["mount", "-t", "tmpfs", "-o", "ro,size=64k", "tmpfs", str(d)], capture_output=True).returncode:
        pytest.skip("running as root without permission to mount a read-only tmpfs")
    try:
        yield d
    finally:
        subprocess.run(["umount", str(d)], check=False)


def test_read_only_out(read_only_dir, user_error):
    user_error(
        main,
        ["masks", "omnimvs-urban", "--scale", "0.0625", "--out", read_only_dir / "masks"],
        names=[str(read_only_dir / "masks"), "cannot write"],
        may_write=("ro",),
    )
    user_error(
        main,
        [*RENDER, "--frames", "1", "--out", read_only_dir / "ds"],
        names=[str(read_only_dir / "ds"), "cannot create"],
        may_write=("ro",),
    )


def test_corpus_size():
    """Issue 12 asks for at least 30 rig-config and rigsim-option cases in this file."""
    assert len(CONFIG_CASES) + len(OPTION_CASES) >= 30
    assert len({c[0] for c in CONFIG_CASES}) == len(CONFIG_CASES)


def test_bad_preview_and_info_options(tmp_path, user_error):
    base = ["preview", "--scene", "analytic", "--scale", "0.0625", "--out", tmp_path / "sheet.png"]
    user_error(main, [*base, "--frame", "-1"], names=["--frame"])
    user_error(main, [*base, "--erp", "12by3"], names=["--erp"])
    user_error(main, [*base, "--seed", "-5"], names=["--seed"])
    user_error(main, ["info", "omnimvs-urban", "--scale", "-1"], names=["--scale"])
    user_error(main, ["info", tmp_path / "missing" / "config.yaml"], names=["missing", "--rig"])
    assert not (tmp_path / "sheet.png").exists()


# -- rigsim rig import / export: calibration files of other tools (rigsim.calib) ------------------------------
KALIBR_OK = """cam0:
  camera_model: ds
  intrinsics: [-0.2, 0.6, 25.0, 25.0, 49.3, 47.6]
  distortion_model: none
  distortion_coeffs: []
  resolution: [100, 96]
cam1:
  camera_model: pinhole
  intrinsics: [30.0, 30.0, 49.3, 47.6]
  distortion_model: equidistant
  distortion_coeffs: [0.01, -0.002, 0.0003, 0.0]
  resolution: [100, 96]
  T_cn_cnm1:
  - [-1.0, 0.0, 0.0, 0.0]
  - [0.0, 1.0, 0.0, 0.0]
  - [0.0, 0.0, -1.0, -0.2]
  - [0.0, 0.0, 0.0, 1.0]
"""
_BASALT_CAM = '{"camera_type": "kb4", "intrinsics": {"fx": 30.0, "fy": 30.0, "cx": 49.3, "cy": 47.6, "k1": 0.01, "k2": 0.0, "k3": 0.0, "k4": 0.0}}'
_BASALT_POSE = '{"px": 0.0, "py": 0.0, "pz": 0.1, "qx": 0.0, "qy": 0.0, "qz": 0.0, "qw": 1.0}'
BASALT_OK = (
    '{"value0": {"T_imu_cam": [POSE, POSE2], "intrinsics": [CAM, CAM], "resolution": [[100, 96], [100, 96]]}}'.replace(
        "POSE2", _BASALT_POSE.replace('"qy": 0.0', '"qy": 1.0').replace('"qw": 1.0', '"qw": 0.0')
    )
    .replace("POSE", _BASALT_POSE)
    .replace("CAM", _BASALT_CAM)
)
OPENCV_CAM = """   -
      image_width: 100
      image_height: 96
      camera_matrix: !!opencv-matrix
         rows: 3
         cols: 3
         dt: d
         data: [ 30., 0., 49.3, 0., 30., 47.6, 0., 0., 1. ]
      distortion_coefficients: !!opencv-matrix
         rows: 1
         cols: 4
         dt: d
         data: [ 0.01, -0.002, 0.0003, 0. ]
"""
OPENCV_POSE = """      R: !!opencv-matrix
         rows: 3
         cols: 3
         dt: d
         data: [ -1., 0., 0., 0., 1., 0., 0., 0., -1. ]
      T: !!opencv-matrix
         rows: 3
         cols: 1
         dt: d
         data: [ 0., 0., -0.2 ]
"""
OPENCV_OK = "%YAML:1.0\n---\ncameras:\n" + OPENCV_CAM + OPENCV_CAM + OPENCV_POSE
COLMAP_CAMERAS = "1 OPENCV_FISHEYE 100 96 30 30 49.8 48.1 0.01 0 0 0\n2 FOV 100 96 20 20 49.8 48.1 0.9\n"
COLMAP_IMAGES = "1 1 0 0 0 0 0 -0.1 1 cam1/1.png\n\n2 0 0 1 0 0 0 -0.1 2 cam2/1.png\n\n"


def _ocam_text(edit=lambda lines: lines) -> str:
    from rigsim import load_rig

    cam = load_rig("omnimvs-urban").cameras[0].camera
    lines = [
        f"{len(cam.poly)} " + " ".join(map(repr, cam.poly)),
        f"{len(cam.inv_poly)} " + " ".join(map(repr, cam.inv_poly)),
        " ".join(map(repr, cam.center_rc)),
        " ".join(map(repr, cam.affine)),
        f"{cam.height} {cam.width}",
    ]
    return "#OCamCalib calib_results.txt\n\n" + "\n\n".join(edit(lines)) + "\n"


_BIG = "# padding\n" * 120_000  # 1.2 MB of comments: over the 1 MB calibration limit

CALIB_CASES = [  # id, format, {file: text}, extra argv, names the message must contain
    ("kalibr-too-big", "kalibr", {"c.yaml": KALIBR_OK + _BIG}, [], ["c.yaml", "larger than"]),
    ("kalibr-not-utf8", "kalibr", {"c.yaml": b"cam0: \xff\xfe"}, [], ["c.yaml", "UTF-8"]),
    ("kalibr-not-yaml", "kalibr", {"c.yaml": "cam0: [unclosed\n"}, [], ["c.yaml", "not valid YAML"]),
    (
        "kalibr-python-tag",
        "kalibr",
        {"c.yaml": "cam0: !!python/object/apply:os.system ['true']\n"},
        [],
        ["c.yaml", "YAML"],
    ),
    ("kalibr-no-cameras", "kalibr", {"c.yaml": "foo: 1\n"}, [], ["c.yaml", "cam0"]),
    ("kalibr-no-chain", "kalibr", {"c.yaml": KALIBR_OK.split("  T_cn_cnm1")[0]}, [], ["c.yaml", "cam1.T_cn_cnm1"]),
    (
        "kalibr-short-intrinsics",
        "kalibr",
        {"c.yaml": KALIBR_OK.replace("[-0.2, 0.6, 25.0, 25.0, 49.3, 47.6]", "[-0.2, 0.6, 25.0]")},
        [],
        ["c.yaml", "cam0.intrinsics", "6 numbers"],
    ),
    (
        "kalibr-unknown-model",
        "kalibr",
        {"c.yaml": KALIBR_OK.replace("model: ds", "model: scaramuzza")},
        [],
        ["cam0.camera_model"],
    ),
    (
        "kalibr-omni-equi",
        "kalibr",
        {
            "c.yaml": KALIBR_OK.replace(
                "camera_model: pinhole\n  intrinsics: [", "camera_model: omni\n  intrinsics: [1.0, "
            )
        },
        [],
        ["cam1.distortion_model", "omni-equidistant"],
    ),
    (
        "kalibr-resolution-fraction",
        "kalibr",
        {"c.yaml": KALIBR_OK.replace("resolution: [100, 96]\ncam1", "resolution: [100.5, 96]\ncam1")},
        [],
        ["cam0.resolution", "integers"],
    ),
    (
        "kalibr-not-rigid",
        "kalibr",
        {"c.yaml": KALIBR_OK.replace("- [-1.0, 0.0, 0.0, 0.0]", "- [-2.0, 0.0, 0.0, 0.0]")},
        [],
        ["cam1.T_cn_cnm1", "rotation"],
    ),
    (
        "kalibr-bad-ds-alpha",
        "kalibr",
        {"c.yaml": KALIBR_OK.replace("[-0.2, 0.6,", "[-0.2, 1.6,")},
        [],
        ["c.yaml", "cam0 (kalibr ds-none)", "alpha"],
    ),
    ("basalt-not-json", "basalt", {"c.json": "{value0: 1"}, [], ["c.json", "not valid JSON"]),
    (
        "basalt-no-intrinsics",
        "basalt",
        {"c.json": '{"value0": {"T_imu_cam": [], "resolution": []}}'},
        [],
        ["intrinsics"],
    ),
    (
        "basalt-unknown-type",
        "basalt",
        {"c.json": BASALT_OK.replace('"kb4"', '"pinhole-radtan8"')},
        [],
        ["intrinsics[0].camera_type"],
    ),
    (
        "basalt-quaternion",
        "basalt",
        {"c.json": BASALT_OK.replace('"qw": 1.0', '"qw": 2.0', 1)},
        [],
        ["T_imu_cam[0]", "unit quaternion"],
    ),
    (
        "basalt-count",
        "basalt",
        {"c.json": BASALT_OK.replace('"resolution": [[100, 96], [100, 96]]', '"resolution": [[100, 96]]')},
        [],
        ["resolution", "2 entries"],
    ),
    (
        "basalt-missing-k4",
        "basalt",
        {"c.json": BASALT_OK.replace(', "k4": 0.0', "")},
        [],
        ["intrinsics[0].intrinsics", "k4"],
    ),
    ("opencv-no-header", "opencv", {"r.yaml": OPENCV_OK.replace("%YAML:1.0\n", "")}, [], ["r.yaml", "%YAML:1.0"]),
    (
        "opencv-matrix-data",
        "opencv",
        {"r.yaml": OPENCV_OK.replace("0.0003, 0. ]", "0.0003 ]", 1)},
        [],
        ["cameras[0].distortion_coefficients.data", "4 numbers"],
    ),
    (
        "opencv-skew",
        "opencv",
        {"r.yaml": OPENCV_OK.replace("[ 30., 0., 49.3", "[ 30., 0.5, 49.3", 1)},
        [],
        ["cameras[0].camera_matrix", "skew"],
    ),
    ("opencv-no-pose", "opencv", {"r.yaml": OPENCV_OK.replace(OPENCV_POSE, "")}, [], ["cameras[1].R"]),
    (
        "opencv-nd-matrix",
        "opencv",
        {"r.yaml": OPENCV_OK.replace("!!opencv-matrix", "!!opencv-nd-matrix", 1)},
        [],
        ["r.yaml", "nd-matrix"],
    ),
    (
        "opencv-unknown-key",
        "opencv",
        {"r.yaml": OPENCV_OK.replace("      image_width: 100\n", "      image_widht: 100\n", 1)},
        [],
        ["cameras[0]", "image_widht"],
    ),
    ("colmap-no-images", "colmap", {"cameras.txt": COLMAP_CAMERAS}, [], ["images.txt", "no such file"]),
    (
        "colmap-param-count",
        "colmap",
        {"cameras.txt": COLMAP_CAMERAS.replace(" 0.9\n", "\n"), "images.txt": COLMAP_IMAGES},
        [],
        ["cameras.txt", "line 2", "PARAMS", "5 numbers"],
    ),
    (
        "colmap-unseen-camera",
        "colmap",
        {"cameras.txt": COLMAP_CAMERAS, "images.txt": COLMAP_IMAGES.split("\n\n")[0] + "\n\n"},
        [],
        ["images.txt", "camera(s) [2]"],
    ),
    (
        "colmap-not-a-number",
        "colmap",
        {"cameras.txt": COLMAP_CAMERAS, "images.txt": COLMAP_IMAGES.replace("0 0 -0.1 1", "0 zero -0.1 1")},
        [],
        ["images.txt", "line 1", "TY"],
    ),
    ("ocam-no-poses", "ocamcalib", {"a.txt": _ocam_text(), "b.txt": _ocam_text()}, [], ["--poses"]),
    (
        "ocam-pose-count",
        "ocamcalib",
        {"a.txt": _ocam_text(), "b.txt": _ocam_text()},
        ["--poses", "omnimvs-urban"],
        ["--poses", "4 cameras but 2"],
    ),
    (
        "ocam-poly-count",
        "ocamcalib",
        {"a.txt": _ocam_text(lambda ls: ["9" + ls[0][1:], *ls[1:]])},
        ["--poses", "omnimvs-urban"],
        ["a.txt", "line 3", "ss", "coefficients"],
    ),
    (
        "ocam-flipped-poly",
        "ocamcalib",
        {"a.txt": _ocam_text(lambda ls: [ls[0].replace(" -", " "), *ls[1:]])},
        ["--poses", "omnimvs-urban"],
        ["a.txt", "a0"],
    ),
    ("ocam-short", "ocamcalib", {"a.txt": "5 -1 0 1 2 3\n"}, ["--poses", "omnimvs-urban"], ["a.txt", "5 data lines"]),
    ("max-fov", "kalibr", {"c.yaml": KALIBR_OK}, ["--max-fov", "400"], ["--max-fov"]),
    ("min-depth", "kalibr", {"c.yaml": KALIBR_OK}, ["--min-depth", "0"], ["--min-depth"]),
    ("poses-not-ocam", "kalibr", {"c.yaml": KALIBR_OK}, ["--poses", "omnimvs-urban"], ["--poses", "ocamcalib"]),
]


@pytest.mark.parametrize("fmt, files, extra, names", [c[1:] for c in CALIB_CASES], ids=[c[0] for c in CALIB_CASES])
def test_malformed_calibration_is_refused(tmp_path, user_error, fmt, files, extra, names):
    src = tmp_path / "in"
    src.mkdir()
    for name, text in files.items():
        (src / name).write_bytes(text if isinstance(text, bytes) else text.encode())
    paths = [src] if fmt == "colmap" else [src / n for n in files]
    if fmt == "ocamcalib" and len(files) == 1:
        paths = paths * 4  # the same lens four times, so that the pose count fits
    out = tmp_path / "out" / "config.yaml"
    user_error(main, ["rig", "import", *paths, "--format", fmt, "--out", out, *extra], names=names)
    assert not out.parent.exists()


def test_the_good_calibrations_of_the_malformed_cases_import(tmp_path, capsys):
    """The bases of CALIB_CASES are valid: each case fails for its own edit only."""
    for fmt, files in [
        ("kalibr", {"c.yaml": KALIBR_OK}),
        ("basalt", {"c.json": BASALT_OK}),
        ("opencv", {"r.yaml": OPENCV_OK}),
        ("colmap", {"cameras.txt": COLMAP_CAMERAS, "images.txt": COLMAP_IMAGES}),
    ]:
        src = tmp_path / fmt
        src.mkdir()
        for name, text in files.items():
            (src / name).write_text(text)
        paths = [src] if fmt == "colmap" else [src / n for n in files]
        assert main(["rig", "import", *map(str, paths), "--format", fmt, "--out", str(tmp_path / f"{fmt}.yaml")]) == 0
    src = tmp_path / "ocam"
    src.mkdir()
    (src / "a.txt").write_text(_ocam_text())
    argv = ["rig", "import", *[str(src / "a.txt")] * 4, "--format", "ocamcalib", "--poses", "omnimvs-urban"]
    assert main([*argv, "--out", str(tmp_path / "ocam.yaml")]) == 0


def test_rig_export_refusals(tmp_path, user_error):
    out = tmp_path / "out"
    user_error(
        main,
        ["rig", "export", "omnimvs-urban", "--format", "kalibr", "--out", out / "c.yaml"],
        names=["camera 1", "ocam", "kalibr"],
    )
    user_error(
        main, ["rig", "export", "omnimvs-urban", "--format", "colmap", "--out", out], names=["colmap", "OPENCV_FISHEYE"]
    )
    existing = tmp_path / "mine.yaml"
    existing.write_text("mine")
    user_error(
        main,
        ["rig", "export", "equidistant-220", "--format", "kalibr", "--out", existing],
        names=[str(existing), "--force"],
    )
    src = tmp_path / "in.yaml"
    src.write_text(KALIBR_OK)
    user_error(main, ["rig", "import", src, "--format", "kalibr", "--out", existing], names=[str(existing), "--force"])
    assert existing.read_text() == "mine" and not out.exists()


# -- issue 28: every configured name is a file of its own kind; sizes bounded up front -----------------------
NAME_CASES = [
    ("mask-is-config", _cam(1, invalid_mask="config.yaml"), ["cameras[1].invalid_mask", "dataset's config"]),
    ("mask-is-an-image", _cam(invalid_mask="cam1/0001.png"), ["cameras[0].invalid_mask", "dataset.img_fmt"]),
    ("mask-is-an-image-spelt-oddly", _cam(invalid_mask="./cam3//0042.png"), ["cameras[0].invalid_mask", "img_fmt"]),
    ("mask-is-a-gt-file", _cam(2, invalid_mask="omnidepth_gt_640/00001.tiff"), ["cameras[2]", "gt_depth_fmt"]),
    ("mask-is-a-frame-record", _cam(invalid_mask="rigsim_gt/frames/00001.json"), ["cameras[0]", "rigsim_gt"]),
    ("mask-is-the-split-file", _cam(3, invalid_mask="splits.yaml"), ["cameras[3].invalid_mask", "split file"]),
    ("mask-of-another-camera", _cam(2, invalid_mask="mask1.png"), ["cameras[2].invalid_mask", "cameras[0]"]),
    ("mask-is-an-image-folder", _cam(invalid_mask="cam2"), ["cameras[0].invalid_mask", "folder"]),
    ("mask-is-a-lookup-table", _cam(invalid_mask="lt_(1,2,3).hwd"), ["cameras[0].invalid_mask", "lut_fmt"]),
    ("img-fmt-writes-gt-files", _dataset(img_fmt="omnidepth_gt_%d/%05d.tiff"), ["dataset.gt_depth_fmt", "img_fmt"]),
    (
        "img-fmt-writes-a-mask",
        lambda d: (_dataset(img_fmt="m%d_%d.png")(d), _cam(2, invalid_mask="m3_7.png")(d)),
        ["cameras[2].invalid_mask", "'m3_7.png'", "dataset.img_fmt"],
    ),
    ("img-fmt-into-rigsim-gt", _dataset(img_fmt="rigsim_gt/cam%d/%d.png"), ["dataset.img_fmt", "rigsim_gt"]),
    ("img-fmt-inside-a-mask", _dataset(img_fmt="mask1.png/%d_%d.png"), ["cameras[0].invalid_mask", "folder"]),
    ("gt-fmt-writes-images", _dataset(gt_depth_fmt="cam%d/%04d.png"), ["dataset.gt_depth_fmt", "img_fmt"]),
]


@pytest.mark.parametrize("edit, names", [c[1:] for c in NAME_CASES], ids=[c[0] for c in NAME_CASES])
def test_configured_names_must_not_overwrite_the_datasets_own_files(tmp_path, user_error, edit, names):
    """Used to overwrite config.yaml, an image, a GT file, a frame record or another mask, rc 0. The user's files
    already in --out stay byte for byte (even with --force)."""
    cfg = _write_config(tmp_path, edit)
    out = tmp_path / "out"
    mine = {"config.yaml": b"a config", "cam1/0001.png": b"an image", "splits.yaml": b"splits", "mask1.png": b"m"}
    for rel, data in mine.items():
        (out / rel).parent.mkdir(parents=True, exist_ok=True)
        (out / rel).write_bytes(data)
    user_error(main, ["info", cfg], names=[str(cfg), *names])
    user_error(main, ["masks", cfg, "--out", out, "--force"], names=[str(cfg), *names])
    assert {rel: (out / rel).read_bytes() for rel in mine} == mine


def test_configured_names_render_refusal(tmp_path, user_error):
    cfg = _write_config(tmp_path, _cam(1, invalid_mask="cam2/0001.png"))
    user_error(
        main,
        [*RENDER, "--rig", cfg, "--frames", "1", "--out", tmp_path / "out"],
        names=[str(cfg), "cameras[1].invalid_mask", "dataset.img_fmt"],
    )


def test_distinct_names_control_cases_read():
    """The checks refuse collisions only: a valid config with unusual but distinct names reads."""
    from rigsim.config import parse_config

    for edit in [
        _dataset(img_fmt="config.yam%dl%d"),
        _dataset(img_fmt="mask%d.png%d"),  # 'mask1.png1': never a mask
        _cam(invalid_mask="masks/front.png"),
    ]:
        data = _base()
        edit(data)
        parse_config(data, "config.yaml")


SIZE_CASES = [
    ("img-fmt-space-padded", _dataset(img_fmt="cam%d/%4d.png"), ["dataset.img_fmt", "'%4d' is not"]),
    ("img-fmt-huge-width", _dataset(img_fmt="cam%d/%0300000000d.png"), ["dataset.img_fmt", "20 digits"]),
    ("img-fmt-long-name", _dataset(img_fmt="cam%d/" + "x" * 250 + "%04d.png"), ["dataset.img_fmt", "255 bytes"]),
    ("img-fmt-long-path", _dataset(img_fmt="cam%d/" + "d/" * 2100 + "%04d.png"), ["dataset.img_fmt", "4096"]),
    ("mask-long-name", _cam(invalid_mask="m" * 300 + ".png"), ["cameras[0].invalid_mask", "255 bytes"]),
    ("num-invdepth-zero", _dataset(num_invdepth=0), ["dataset.num_invdepth", "1024"]),
    ("num-invdepth-one", _set("config.num_invdepth", 1), ["config.num_invdepth", "[2, 1024]"]),
    ("num-invdepth-1e9-string", _dataset(num_invdepth="1e9"), ["dataset.num_invdepth", "integer"]),
    ("num-invdepth-fraction", _dataset(num_invdepth=192.5), ["dataset.num_invdepth", "integer"]),
    ("max-depth-below-min-depth", _dataset(max_depth=0.5), ["dataset.max_depth", "1.65"]),
    ("cameras-too-many", lambda d: d.update(cameras=d["cameras"] * 17), ["cameras", "at most 64"]),
]


@pytest.mark.parametrize("edit, names", [c[1:] for c in SIZE_CASES], ids=[c[0] for c in SIZE_CASES])
def test_sizes_refused_when_the_config_is_read(tmp_path, user_error, edit, names):
    cfg = _write_config(tmp_path, edit)
    user_error(main, ["info", cfg], names=[str(cfg), *names])
    user_error(main, ["masks", cfg, "--out", tmp_path / "out"], names=[str(cfg), *names])


@pytest.mark.parametrize(
    "edit, field",
    [
        (_dataset(img_fmt="cam%d/%0300000000d.png"), "dataset.img_fmt"),
        (_dataset(num_invdepth=1_000_000_000), "dataset.num_invdepth"),
    ],
    ids=["width-300-million", "num-invdepth-1e9"],
)
def test_huge_sizes_refused_in_bounded_memory(tmp_path, edit, field):
    """A 300-million-digit field width or 1e9 hypotheses used to hang or exhaust memory: refused under a 6 GiB
    address-space limit (tests/support/_hostile.py), exit 2, one line."""
    from _hostile import run_cli_bounded

    cfg = _write_config(tmp_path, edit)
    rc, _, err = run_cli_bounded("omnirig.cli.rigsim", ["info", cfg])
    assert rc == 2 and field in err and "Traceback" not in err, err
    assert len([ln for ln in err.splitlines() if ln.strip()]) == 1, err


# -- rigsim study: rig specifications and options refused before anything is written --------------------------
STUDY = ["study", "--scene", "analytic", "--frames", "1", "--no-progress"]
STUDY_CASES = [
    ("ring-n-1e9", ["--rig", "ring:n=1e9"], ["ring:n=1e9", "integer"]),
    ("ring-n-billion", ["--rig", "ring:n=1000000000"], ["ring:n=1000000000", "2 to 64"]),
    ("ring-n-1000", ["--rig", "ring:n=1000"], ["ring:n=1000", "2 to 64"]),
    ("ring-fov-zero", ["--rig", "ring:n=3,fov=0"], ["fov", "(0, 360)"]),
    ("ring-fov-nan", ["--rig", "ring:n=3,fov=nan"], ["fov", "finite"]),
    ("ring-radius-zero", ["--rig", "ring:n=3,radius=0"], ["radius", "0.01 m"]),
    ("ring-radius-outside-min-depth", ["--rig", "ring:n=3,radius=2"], ["ring:n=3,radius=2", "min depth 1.65"]),
    ("b2b-separation-1e9", ["--rig", "back-to-back:separation=1e9"], ["separation", "1.65"]),
    ("b2b-separation-zero", ["--rig", "back-to-back:separation=0"], ["separation", "0.01 m"]),
    ("b2b-fov-zero", ["--rig", "back-to-back:fov=0"], ["back-to-back:fov=0", "fov"]),
    ("preset-fov-zero", ["--rig", "omnimvs-urban:fov=0"], ["omnimvs-urban:fov=0", "fov"]),
    ("seed-negative", ["--rig", "ring:n=3", "--seed", "-1"], ["--seed"]),
    ("spp-zero", ["--rig", "ring:n=3", "--spp", "0"], ["--spp", "spp"]),
    ("jobs-zero", ["--rig", "ring:n=3", "--jobs", "0"], ["--jobs"]),
]


@pytest.mark.parametrize("extra, names", [c[1:] for c in STUDY_CASES], ids=[c[0] for c in STUDY_CASES])
def test_bad_study_rigs_and_options(tmp_path, user_error, extra, names):
    user_error(main, [*STUDY, *extra, "--out", tmp_path / "study"], names=names)
    assert not (tmp_path / "study").exists()


def test_study_out_that_is_a_file(tmp_path, user_error):
    f = tmp_path / "notes.txt"
    f.write_text("mine")
    user_error(main, [*STUDY, "--rig", "ring:n=3", "--out", f], names=[str(f), "is a file"])
    assert f.read_text() == "mine"
