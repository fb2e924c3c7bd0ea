"""OpenCV cv2.fisheye / cv2.omnidir calibrations written with cv2.FileStorage (YAML and JSON)."""

from __future__ import annotations

import numpy as np
import pytest
from calib_support import projection_difference_px, render_and_score

from rigsim.calib import CalibError, export_rig, import_rig
from rigsim.cameras import KannalaBrandtCamera, MeiCamera

cv2 = pytest.importorskip("cv2")


def _ry(deg: float) -> np.ndarray:
    t = np.radians(deg)
    return np.array([[np.cos(t), 0, np.sin(t)], [0, 1, 0], [-np.sin(t), 0, np.cos(t)]])


def _write_with_filestorage(path, scale: float = 1.0) -> None:
    """Two fisheye and two omnidir cameras as cv2.FileStorage writes what cv2.fisheye/omnidir.calibrate and
    stereoCalibrate return: K, D, xi, and R, T with x_cam = R x_ref + T (reference: camera 0)."""
    s = scale
    fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_WRITE)
    fs.startWriteStruct("cameras", cv2.FileNode_SEQ)
    for k in range(4):
        omni = k % 2 == 1
        f = (40.0 if omni else 30.0) * s
        K = np.array([[f, 0.0, 49.3 * s], [0.0, f * 0.99, 47.6 * s], [0.0, 0.0, 1.0]])
        D = np.array([[-0.02, 0.004, 1e-4, -2e-4]]) if omni else np.array([[0.01, -0.002, 0.0003, 0.0]])
        R = _ry(-90.0 * k)  # camera k looks 90k deg right of camera 0
        centre = np.array([0.1 * np.sin(np.radians(90 * k)), 0.0, 0.1 * np.cos(np.radians(90 * k)) - 0.1])
        fs.startWriteStruct("", cv2.FileNode_MAP)
        fs.write("model", "omnidir" if omni else "fisheye")
        fs.write("image_width", int(100 * s))
        fs.write("image_height", int(96 * s))
        fs.write("camera_matrix", K)
        fs.write("distortion_coefficients", D)
        if omni:
            fs.write("xi", 1.1)
        fs.write("R", R)
        fs.write("T", (-R @ centre).reshape(3, 1))
        fs.endWriteStruct()
    fs.endWriteStruct()
    fs.release()


@pytest.mark.parametrize("suffix", [".yaml", ".json"])
def test_filestorage_yaml_and_json(tmp_path, suffix):
    path = tmp_path / f"rig{suffix}"
    _write_with_filestorage(path)
    text = path.read_text()
    assert text.startswith("%YAML") and "!!opencv-matrix" in text if suffix == ".yaml" else text.startswith("{")
    cfg, warnings = import_rig([path], "opencv")
    cams = [e.camera for e in cfg.cameras]
    assert [type(c) for c in cams] == [KannalaBrandtCamera, MeiCamera] * 2
    assert cams[0].k == (0.01, -0.002, 0.0003, 0.0) and cams[1].xi == 1.1 and cams[1].p == (1e-4, -2e-4)
    assert cams[1].focal_px == (40.0, 39.6) and cams[0].principal_point == (49.3, 47.6)
    assert all(c.image_size == (96, 100) for c in cams)
    # x_cam = R x_ref + T: the reference (camera 0) origin lies at -R^T T in each camera... and camera k's
    # centre is 0.1 m from the ring centre, looking outwards
    centres = np.array([e.pose.centre_m for e in cfg.cameras])
    np.testing.assert_allclose(np.linalg.norm(centres, axis=1), 0.1, atol=1e-12)
    np.testing.assert_allclose(cfg.cameras[1].pose.rotation[:, 2], [1.0, 0.0, 0.0], atol=1e-12)


def test_cv2_reads_what_we_export(tmp_path):
    """The export is a FileStorage file OpenCV itself reads, with the same matrices."""
    _write_with_filestorage(tmp_path / "rig.yaml")
    cfg, _ = import_rig([tmp_path / "rig.yaml"], "opencv")
    export_rig(cfg, "opencv", tmp_path / "out.yaml")
    fs = cv2.FileStorage(str(tmp_path / "out.yaml"), cv2.FILE_STORAGE_READ)
    node = fs.getNode("cameras").at(1)
    K = node.getNode("camera_matrix").mat()
    assert node.getNode("model").string() == "omnidir" and node.getNode("xi").real() == 1.1
    np.testing.assert_array_equal(K, [[40.0, 0.0, 49.3], [0.0, 39.6, 47.6], [0.0, 0.0, 1.0]])
    fs.release()


@pytest.mark.parametrize("suffix", [".yaml", ".json"])
def test_import_export_import_keeps_the_projection(tmp_path, suffix):
    _write_with_filestorage(tmp_path / "rig.yaml")
    for frame in ("centroid", "file"):
        cfg, _ = import_rig([tmp_path / "rig.yaml"], "opencv", rig_frame=frame)
        export_rig(cfg, "opencv", tmp_path / f"out_{frame}{suffix}")
        again, _ = import_rig([tmp_path / f"out_{frame}{suffix}"], "opencv", rig_frame=frame)
        assert projection_difference_px(cfg, again) < 1e-6


def test_nothing_but_plain_values_is_constructed(tmp_path):
    """A Python tag in an OpenCV YAML is refused by the safe loader, never run."""
    path = tmp_path / "evil.yaml"
    path.write_text("%YAML:1.0\n---\ncameras: !!python/object/apply:os.system ['echo pwned']\n")
    with pytest.raises(CalibError, match="not valid YAML"):
        import_rig([path], "opencv")


@pytest.mark.render
@pytest.mark.slow  # Mitsuba start-up and kernel compilation: 4-35 s; the fast variant is the projection round trip
def test_imported_rig_renders_and_scores(tmp_path):
    _write_with_filestorage(tmp_path / "rig.yaml", scale=0.5)
    cfg, _ = import_rig([tmp_path / "rig.yaml"], "opencv")
    score = render_and_score(cfg)
    assert score["coverage"] > 0.9
    assert score["mae_fused"] < 0.05 and score["mae_fused"] < score["mae_blind_prior"] / 20
