"""COLMAP cameras.txt + images.txt: fisheye models and FOV, world-to-camera quaternions, the half-pixel shift."""

from __future__ import annotations

import numpy as np
import pytest
from calib_support import projection_difference_px, render_and_score, write_text
from scipy.spatial.transform import Rotation

from rigsim.calib import CalibError, export_rig, import_rig
from rigsim.cameras import FovCamera, KannalaBrandtCamera


def _write_model(folder, scale: float = 1.0, frames: int = 2):
    """Four cameras on a ring (each looking outwards), `frames` rig positions along world x, as COLMAP writes."""
    s = scale
    write_text(
        folder / "cameras.txt",
        "# Camera list with one line of data per camera:\n"
        "#   CAMERA_ID, MODEL, WIDTH, HEIGHT, PARAMS[]\n"
        "# Number of cameras: 4\n"
        f"1 OPENCV_FISHEYE {int(100 * s)} {int(96 * s)} {30 * s} {30.2 * s} {49.8 * s} {48.1 * s} 0.01 -0.002 0.0003 0.0\n"
        f"2 FOV {int(100 * s)} {int(96 * s)} {20 * s} {20 * s} {49.8 * s} {48.1 * s} 0.9\n"
        f"3 RADIAL_FISHEYE {int(100 * s)} {int(96 * s)} {30 * s} {49.8 * s} {48.1 * s} 0.01 -0.002\n"
        f"4 SIMPLE_RADIAL_FISHEYE {int(100 * s)} {int(96 * s)} {30 * s} {49.8 * s} {48.1 * s} 0.01\n",
    )
    lines = [
        "# Image list with two lines of data per image:",
        "#   IMAGE_ID, QW, QX, QY, QZ, TX, TY, TZ, CAMERA_ID, NAME",
    ]
    image_id = 0
    for frame in range(frames):
        rig_origin = np.array([2.0 * frame, 0.0, 0.0])
        for k in range(4):
            world_from_cam = Rotation.from_euler("y", 90 * k, degrees=True).as_matrix()
            centre = rig_origin + 0.1 * world_from_cam[:, 2]
            cam_from_world = world_from_cam.T
            qx, qy, qz, qw = Rotation.from_matrix(cam_from_world).as_quat()
            t = -cam_from_world @ centre
            image_id += 1
            vals = " ".join(repr(float(v)) for v in (qw, qx, qy, qz, *t))
            lines.append(f"{image_id} {vals} {k + 1} cam{k + 1}/{frame:05d}.png")
            lines.append("10.5 20.25 -1 30.0 40.0 7" if k == 0 else "")
    write_text(folder / "images.txt", "\n".join(lines) + "\n")
    return folder


def test_models_the_pixel_shift_and_the_world_to_camera_poses(tmp_path):
    folder = _write_model(tmp_path / "sparse")
    cfg, warnings = import_rig([folder], "colmap", rig_frame="file")
    cams = [e.camera for e in cfg.cameras]
    assert [type(c) for c in cams] == [KannalaBrandtCamera, FovCamera, KannalaBrandtCamera, KannalaBrandtCamera]
    # COLMAP's top-left pixel centre is (0.5, 0.5), rigsim's (0, 0)
    assert all(c.principal_point == (49.3, 47.6) for c in cams)
    assert cams[0].focal_px == (30.0, 30.2) and cams[1].w == 0.9
    assert (
        cams[2].k == (0.01, -0.002, 0.0, 0.0)
        and cams[3].k == (0.01, 0.0, 0.0, 0.0)
        and cams[3].focal_px == (30.0, 30.0)
    )
    assert warnings == []
    # the first image name every camera has (00000.png): the rig at the world origin; x_cam = R(q) x_world + t
    centres = np.array([e.pose.centre_m for e in cfg.cameras])
    np.testing.assert_allclose(centres, [[0, 0, 0.1], [0.1, 0, 0], [0, 0, -0.1], [-0.1, 0, 0]], atol=1e-12)
    x_world = np.array([0.5, -0.3, 2.0])
    r = Rotation.from_euler("y", 90, degrees=True).as_matrix().T
    np.testing.assert_allclose(cfg.cameras[1].pose.rig_to_cam(x_world), r @ x_world - r @ [0.1, 0, 0], atol=1e-12)


def test_import_export_import_keeps_the_projection(tmp_path):
    folder = _write_model(tmp_path / "sparse", frames=1)
    for frame in ("centroid", "file"):
        cfg, _ = import_rig([folder / "cameras.txt"], "colmap", rig_frame=frame)
        written, _ = export_rig(cfg, "colmap", tmp_path / frame)
        assert sorted(p.name for p in written) == ["cameras.txt", "images.txt"]
        again, _ = import_rig([tmp_path / frame], "colmap", rig_frame=frame)
        assert projection_difference_px(cfg, again) < 1e-6


def test_images_that_cannot_be_grouped_are_refused(tmp_path):
    folder = _write_model(tmp_path / "sparse")
    text = (
        (folder / "images.txt")
        .read_text()
        .replace("cam2/00000.png", "cam2/other.png")
        .replace("cam2/00001.png", "cam2/x.png")
    )
    (folder / "images.txt").write_text(text)
    with pytest.raises(CalibError, match="images.txt.*every camera has exactly once"):
        import_rig([folder], "colmap")


def test_a_pinhole_model_is_refused_with_the_accepted_ones(tmp_path):
    folder = _write_model(tmp_path / "sparse")
    text = (folder / "cameras.txt").read_text().replace("2 FOV", "2 PINHOLE")
    (folder / "cameras.txt").write_text(text)
    with pytest.raises(CalibError, match=r"cameras.txt: line 5: field 'MODEL': expected one of .*OPENCV_FISHEYE"):
        import_rig([folder], "colmap")


@pytest.mark.render
@pytest.mark.slow  # Mitsuba start-up and kernel compilation: 4-35 s; the fast variant is the projection round trip
def test_imported_rig_renders_and_scores(tmp_path):
    cfg, _ = import_rig([_write_model(tmp_path / "sparse", scale=0.5)], "colmap")
    score = render_and_score(cfg)
    assert score["coverage"] > 0.9
    assert score["mae_fused"] < 0.05 and score["mae_fused"] < score["mae_blind_prior"] / 20
