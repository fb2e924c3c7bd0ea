"""Basalt calibration JSON: kb4, ds, eucm (and ucm, fov), T_imu_cam poses, round trip, render and score."""

from __future__ import annotations

import json

import numpy as np
import pytest
from calib_support import projection_difference_px, render_and_score, write_text
from scipy.spatial.transform import Rotation

from rigsim.calib import export_rig, import_rig
from rigsim.cameras import DoubleSphereCamera, EnhancedUnifiedCamera, KannalaBrandtCamera, UnifiedCamera


def _calib(scale: float = 1.0) -> dict:
    """Four cameras around an IMU 0.05 m below the rig centre, as basalt_calibrate writes them."""
    s = scale

    def pose(yaw_deg, centre):
        qx, qy, qz, qw = Rotation.from_euler("y", yaw_deg, degrees=True).as_quat()
        return {"px": centre[0], "py": centre[1], "pz": centre[2], "qx": qx, "qy": qy, "qz": qz, "qw": qw}

    def pp(fx, fy):
        return {"fx": fx * s, "fy": fy * s, "cx": 49.3 * s, "cy": 47.6 * s}

    return {
        "value0": {
            "T_imu_cam": [
                pose(0, [0.0, -0.05, 0.1]),
                pose(90, [0.1, -0.05, 0.0]),
                pose(180, [0.0, -0.05, -0.1]),
                pose(270, [-0.1, -0.05, 0.0]),
            ],
            "intrinsics": [
                {
                    "camera_type": "kb4",
                    "intrinsics": {**pp(30.0, 30.2), "k1": 0.01, "k2": -0.002, "k3": 0.0003, "k4": 0.0},
                },
                {"camera_type": "ds", "intrinsics": {**pp(25.0, 25.0), "xi": -0.2, "alpha": 0.6}},
                {"camera_type": "eucm", "intrinsics": {**pp(20.0, 20.0), "alpha": 0.62, "beta": 1.1}},
                {"camera_type": "ucm", "intrinsics": {**pp(20.0, 20.0), "alpha": 0.62}},
            ],
            "resolution": [[int(100 * s), int(96 * s)]] * 4,
            "vignette": [],
            "calib_accel_bias": [0.0] * 9,
        }
    }


@pytest.fixture
def calib(tmp_path):
    return write_text(tmp_path / "calibration.json", json.dumps(_calib(), indent=4))


def test_models_and_the_imu_frame(calib):
    cfg, warnings = import_rig([calib], "basalt", rig_frame="file")
    cams = [e.camera for e in cfg.cameras]
    assert [type(c) for c in cams] == [KannalaBrandtCamera, DoubleSphereCamera, EnhancedUnifiedCamera, UnifiedCamera]
    assert cams[0].k == (0.01, -0.002, 0.0003, 0.0) and cams[0].focal_px == (30.0, 30.2)
    assert cams[1].xi == -0.2 and cams[2].beta == 1.1 and cams[3].alpha == 0.62
    assert all(c.image_size == (96, 100) and c.principal_point == (49.3, 47.6) for c in cams)
    assert warnings == []
    # T_imu_cam maps camera points into the IMU frame: p_imu = R p_cam + t, as rigsim's camera-to-rig pose
    t = _calib()["value0"]["T_imu_cam"][1]
    rot = Rotation.from_quat([t["qx"], t["qy"], t["qz"], t["qw"]]).as_matrix()
    p_cam = np.array([0.2, 0.1, 1.5])
    np.testing.assert_allclose(
        cfg.cameras[1].pose.cam_to_rig(p_cam), rot @ p_cam + [t["px"], t["py"], t["pz"]], atol=1e-12
    )
    centred, _ = import_rig([calib], "basalt")  # default: origin at the mean centre, cam0's axes
    np.testing.assert_allclose(centred.cameras[0].pose.centre_m, [0.0, 0.0, 0.1], atol=1e-12)


def test_import_export_import_keeps_the_projection(calib, tmp_path):
    for frame in ("centroid", "file"):
        cfg, _ = import_rig([calib], "basalt", rig_frame=frame)
        export_rig(cfg, "basalt", tmp_path / frame / "calibration.json")
        again, _ = import_rig([tmp_path / frame / "calibration.json"], "basalt", rig_frame=frame)
        assert projection_difference_px(cfg, again) < 1e-6


@pytest.mark.render
@pytest.mark.slow  # Mitsuba start-up and kernel compilation: 4-35 s; the fast variant is the projection round trip
def test_imported_rig_renders_and_scores(tmp_path):
    cfg, _ = import_rig([write_text(tmp_path / "calibration.json", json.dumps(_calib(0.5)))], "basalt")
    score = render_and_score(cfg)
    assert score["coverage"] > 0.9
    assert score["mae_fused"] < 0.05 and score["mae_fused"] < score["mae_blind_prior"] / 20
