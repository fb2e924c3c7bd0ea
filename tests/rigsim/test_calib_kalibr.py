"""Kalibr camchain.yaml: the five camera models, the T_cn_cnm1 chain, resolution, round trip, render and score."""

from __future__ import annotations

import math

import numpy as np
import pytest
from calib_support import projection_difference_px, render_and_score, write_text

from rigsim.calib import CalibError, export_rig, import_rig
from rigsim.cameras import DoubleSphereCamera, EnhancedUnifiedCamera, KannalaBrandtCamera, MeiCamera


def _ry(deg: float) -> np.ndarray:
    """4x4 rotation about +y (rigsim's down axis) by `deg`."""
    t = math.radians(deg)
    m = np.eye(4)
    m[:3, :3] = [[math.cos(t), 0, math.sin(t)], [0, 1, 0], [-math.sin(t), 0, math.cos(t)]]
    return m


def _camchain_text() -> str:
    """A four-camera ring as Kalibr writes it: each T_cn_cnm1 maps camera n-1 points into camera n."""

    # camera k looks 90k deg to the right of camera 0, 0.1 m out from the centre: cam_k_from_rig = T(-0.1 z) Ry(-90k)
    def cam_from_rig(k):
        t = np.eye(4)
        t[2, 3] = -0.1
        return t @ _ry(-90.0 * k)

    chain = [cam_from_rig(k) @ np.linalg.inv(cam_from_rig(k - 1)) for k in range(1, 4)]
    rows = lambda m: "\n".join(f"  - [{', '.join(repr(float(v)) for v in r)}]" for r in m)  # noqa: E731
    return f"""cam0:
  camera_model: omni
  intrinsics: [1.1, 40.0, 39.5, 49.3, 47.6]
  distortion_model: radtan
  distortion_coeffs: [-0.02, 0.004, 0.0001, -0.0002]
  resolution: [100, 96]
  rostopic: /cam0/image_raw
cam1:
  camera_model: ds
  intrinsics: [-0.2, 0.6, 25.0, 25.0, 49.3, 47.6]
  distortion_model: none
  distortion_coeffs: []
  resolution: [100, 96]
  T_cn_cnm1:
{rows(chain[0])}
  cam_overlaps: [0, 2]
  rostopic: /cam1/image_raw
cam2:
  camera_model: eucm
  intrinsics: [0.62, 1.1, 20.0, 20.0, 49.3, 47.6]
  distortion_model: none
  distortion_coeffs: []
  resolution: [100, 96]
  T_cn_cnm1:
{rows(chain[1])}
  rostopic: /cam2/image_raw
cam3:
  camera_model: pinhole
  intrinsics: [30.0, 30.0, 49.3, 47.6]
  distortion_model: equidistant
  distortion_coeffs: [0.01, -0.002, 0.0003, 0.0]
  resolution: [100, 96]
  T_cn_cnm1:
{rows(chain[2])}
  rostopic: /cam3/image_raw
"""


@pytest.fixture
def camchain(tmp_path):
    return write_text(tmp_path / "camchain.yaml", _camchain_text())


def test_models_and_parameters(camchain):
    cfg, warnings = import_rig([camchain], "kalibr")
    cams = [e.camera for e in cfg.cameras]
    assert [type(c) for c in cams] == [MeiCamera, DoubleSphereCamera, EnhancedUnifiedCamera, KannalaBrandtCamera]
    assert cams[0].xi == 1.1 and cams[0].k == (-0.02, 0.004) and cams[0].p == (0.0001, -0.0002)
    assert cams[1].xi == -0.2 and cams[1].alpha == 0.6 and cams[1].focal_px == (25.0, 25.0)
    assert cams[2].alpha == 0.62 and cams[2].beta == 1.1
    assert cams[3].k == (0.01, -0.002, 0.0003, 0.0)
    assert all(c.image_size == (96, 100) and c.principal_point == (49.3, 47.6) for c in cams)  # [width, height]
    assert all(c.max_fov_deg == 220.0 for c in cams)  # every model here reaches the suite's 220 deg
    assert warnings == []


def test_the_chain_and_the_centroid_frame(camchain):
    """T_cn_cnm1 maps camera n-1 points into camera n; the rig frame is cam0's axes at the mean centre."""
    cfg, _ = import_rig([camchain], "kalibr")
    poses = [e.pose for e in cfg.cameras]
    centres = np.array([p.centre_m for p in poses])
    np.testing.assert_allclose(centres.mean(axis=0), 0.0, atol=1e-12)
    np.testing.assert_allclose(np.linalg.norm(centres, axis=1), 0.1, atol=1e-12)  # the ring of radius 0.1 m
    np.testing.assert_allclose(poses[0].rotation, np.eye(3), atol=1e-12)
    # camera 1's optical axis (its +z) is camera 0's +x: 90 deg to the right
    np.testing.assert_allclose(poses[1].rotation[:, 2], [1.0, 0.0, 0.0], atol=1e-12)
    chain1 = np.array(
        [
            [float(v) for v in r.strip(" -[]").split(",")]
            for r in _camchain_text().split("T_cn_cnm1:\n")[1].splitlines()[:4]
        ]
    )
    p_cam0 = np.array([0.3, -0.2, 1.7])
    p_cam1 = chain1[:3, :3] @ p_cam0 + chain1[:3, 3]
    np.testing.assert_allclose(poses[1].rig_to_cam(poses[0].cam_to_rig(p_cam0)), p_cam1, atol=1e-12)
    cam0, _ = import_rig([camchain], "kalibr", rig_frame="cam0")
    np.testing.assert_allclose(cam0.cameras[0].pose.centre_m, 0.0, atol=1e-15)


def test_import_export_import_keeps_the_projection(camchain, tmp_path):
    cfg, _ = import_rig([camchain], "kalibr")
    export_rig(cfg, "kalibr", tmp_path / "out" / "camchain.yaml")
    again, _ = import_rig([tmp_path / "out" / "camchain.yaml"], "kalibr")
    assert projection_difference_px(cfg, again) < 1e-6
    # the export's T_cam_imu carries the rig frame itself: --rig-frame file reads it back unchanged
    same, _ = import_rig([tmp_path / "out" / "camchain.yaml"], "kalibr", rig_frame="file")
    assert projection_difference_px(cfg, same) < 1e-6


def test_pinhole_radtan_is_clamped_below_180_with_a_warning(tmp_path):
    text = _camchain_text().replace(
        "camera_model: omni\n  intrinsics: [1.1, 40.0,", "camera_model: pinhole\n  intrinsics: [40.0,"
    )
    cfg, warnings = import_rig([write_text(tmp_path / "c.yaml", text)], "kalibr")
    cam = cfg.cameras[0].camera
    assert isinstance(cam, MeiCamera) and cam.xi == 0.0 and cam.max_fov_deg < 180.0
    assert any(
        "cam0 (kalibr pinhole-radtan)" in w and "220" in w and f"{cam.max_fov_deg:.1f} deg" in w for w in warnings
    )


def test_file_frame_needs_t_cam_imu(camchain):
    with pytest.raises(CalibError, match="T_cam_imu"):
        import_rig([camchain], "kalibr", rig_frame="file")


@pytest.mark.render
@pytest.mark.slow  # Mitsuba start-up and kernel compilation: 4-35 s; the fast variant is the projection round trip
def test_imported_rig_renders_and_scores(tmp_path):
    small = _camchain_text().replace("resolution: [100, 96]", "resolution: [50, 48]")
    small = small.replace("49.3, 47.6", "24.3, 23.6").replace("40.0, 39.5", "20.0, 19.75")
    small = (
        small.replace("25.0, 25.0", "12.5, 12.5")
        .replace("20.0, 20.0", "10.0, 10.0")
        .replace("30.0, 30.0", "15.0, 15.0")
    )
    cfg, _ = import_rig([write_text(tmp_path / "camchain.yaml", small)], "kalibr")
    score = render_and_score(cfg)
    assert score["coverage"] > 0.9
    assert score["mae_fused"] < 0.05 and score["mae_fused"] < score["mae_blind_prior"] / 20


@pytest.mark.parametrize(
    "model, intrinsics, dist, coeffs, cls",
    [
        ("pinhole", [30.0, 30.0, 49.3, 47.6], "fov", [0.9], "FovCamera"),
        ("pinhole", [30.0, 30.0, 49.3, 47.6], "none", [], "MeiCamera"),
        ("omni", [0.9, 40.0, 40.0, 49.3, 47.6], "none", [], "MeiCamera"),
        ("pinhole", [30.0, 30.0, 49.3, 47.6], "equi", [0.01, 0.0, 0.0, 0.0], "KannalaBrandtCamera"),
    ],
)
def test_other_supported_combinations(tmp_path, model, intrinsics, dist, coeffs, cls):
    entry = (
        f"  camera_model: {model}\n  intrinsics: {intrinsics}\n  distortion_model: {dist}\n"
        f"  distortion_coeffs: {coeffs}\n  resolution: [100, 96]\n"
    )
    text = (
        "cam0:\n"
        + entry
        + "cam1:\n"
        + entry
        + "  T_cn_cnm1: [[1, 0, 0, 0.1], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]]\n"
    )
    cfg, _ = import_rig([write_text(tmp_path / "c.yaml", text)], "kalibr", max_fov_deg=150.0)
    assert all(type(e.camera).__name__ == cls for e in cfg.cameras)
    np.testing.assert_allclose(cfg.cameras[1].pose.centre_m - cfg.cameras[0].pose.centre_m, [-0.1, 0.0, 0.0])
    export_rig(cfg, "kalibr", tmp_path / "out.yaml")
    again, _ = import_rig([tmp_path / "out.yaml"], "kalibr", max_fov_deg=150.0)
    assert projection_difference_px(cfg, again) < 1e-6
