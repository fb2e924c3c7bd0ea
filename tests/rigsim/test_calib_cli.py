"""`rigsim rig import` / `rigsim rig export`: the console commands around rigsim.calib."""

from __future__ import annotations

import pytest
from calib_support import projection_difference_px

from omnirig.cli.rigsim import main
from rigsim import equidistant_ring, load_rig, read_config, write_config


@pytest.mark.parametrize(
    "fmt, out", [("kalibr", "camchain.yaml"), ("basalt", "calib.json"), ("opencv", "rig.json"), ("colmap", "sparse")]
)
def test_ring_exports_and_imports_back(tmp_path, capsys, fmt, out):
    """An equidistant ring (camera 1 looking front, origin at the ring centre) comes back unchanged in the default
    centroid frame, and `rigsim info` reads the result."""
    ring = equidistant_ring(image_size=(96, 100))
    write_config(ring, tmp_path / "ring" / "config.yaml")
    assert main(["rig", "export", str(tmp_path / "ring"), "--format", fmt, "--out", str(tmp_path / out)]) == 0
    cfg_path = tmp_path / "imported" / "config.yaml"
    assert main(["rig", "import", str(tmp_path / out), "--format", fmt, "--out", str(cfg_path)]) == 0
    text = capsys.readouterr().out
    assert f"wrote {cfg_path}" in text and "max_fov 220 deg" in text
    assert projection_difference_px(ring, read_config(cfg_path)) < 1e-6
    if fmt == "kalibr":
        assert main(["info", str(cfg_path)]) == 0


def test_ocamcalib_through_the_cli(tmp_path, capsys):
    assert main(["rig", "export", "omnimvs-urban", "--format", "ocamcalib", "--out", str(tmp_path / "ocam")]) == 0
    assert "--poses" in capsys.readouterr().err  # OCamCalib keeps no poses: said at export
    files = sorted(str(p) for p in (tmp_path / "ocam").iterdir())
    assert len(files) == 4
    argv = ["rig", "import", *files, "--format", "ocamcalib", "--poses", "omnimvs-urban", "--rig-frame", "file"]
    assert main([*argv, "--out", str(tmp_path / "config.yaml")]) == 0
    back, urban = read_config(tmp_path / "config.yaml"), load_rig("omnimvs-urban")
    assert [e.camera for e in back.cameras] == [e.camera for e in urban.cameras]
    assert projection_difference_px(urban, back) == 0.0


def test_a_clamped_field_of_view_is_a_warning(tmp_path, capsys):
    (tmp_path / "c.yaml").write_text(
        "cam0:\n  camera_model: pinhole\n  intrinsics: [30.0, 30.0, 49.3, 47.6]\n  distortion_model: radtan\n"
        "  distortion_coeffs: [-0.02, 0.004, 0.0, 0.0]\n  resolution: [100, 96]\n"
        "cam1:\n  camera_model: ds\n  intrinsics: [-0.2, 0.6, 25.0, 25.0, 49.3, 47.6]\n  distortion_model: none\n"
        "  distortion_coeffs: []\n  resolution: [100, 96]\n"
        "  T_cn_cnm1: [[-1.0, 0.0, 0.0, 0.0], [0.0, 1.0, 0.0, 0.0], [0.0, 0.0, -1.0, -0.2], [0.0, 0.0, 0.0, 1.0]]\n"
    )
    assert (
        main(["rig", "import", str(tmp_path / "c.yaml"), "--format", "kalibr", "--out", str(tmp_path / "o.yaml")]) == 0
    )
    err = capsys.readouterr().err
    warned = [ln for ln in err.splitlines() if "cam0 (kalibr pinhole-radtan)" in ln and "requested" in ln]
    assert len(warned) == 1 and warned[0].startswith("rigsim: warning: ") and "requested 220 deg" in warned[0]
    fov = read_config(tmp_path / "o.yaml").cameras[0].camera.max_fov_deg
    assert fov < 180.0 and f"set to {fov:.1f} deg" in warned[0]


def test_help_lists_every_format(capsys):
    with pytest.raises(SystemExit):
        main(["rig", "--help"])
    text = capsys.readouterr().out
    for fmt in ("kalibr", "basalt", "opencv", "colmap", "ocamcalib"):
        assert fmt in text
    assert "docs/rig-contract.md" in text
