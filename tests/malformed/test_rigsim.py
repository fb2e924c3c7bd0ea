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
