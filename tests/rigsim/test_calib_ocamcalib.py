"""OCamCalib calib_results.txt: the exact OCam camera, poses from another rig, round trip, render and score."""

from __future__ import annotations

import numpy as np
import pytest
from calib_support import projection_difference_px, render_and_score, write_text

from rigsim import load_rig
from rigsim.calib import CalibError, export_rig, import_rig
from rigsim.cameras import OcamCamera


def _calib_results(cam: OcamCamera) -> str:
    """calib_results.txt as OCamCalib's export writes it, for the Sunny sample's first camera (a consistent pair of
    polynomials: pixel -> ray -> pixel within 0.006 px, spec 3.7)."""
    nums = lambda v: " ".join(f"{x:.15e}" for x in v)  # noqa: E731
    return (
        "#polynomial coefficients for the DIRECT mapping function (ocam_model.ss in MATLAB). These are used by cam2world\n\n"
        f"{len(cam.poly)} {nums(cam.poly)}\n\n"
        "#polynomial coefficients for the inverse mapping function (ocam_model.invpol in MATLAB). These are used by world2cam\n\n"
        f"{len(cam.inv_poly)} {nums(cam.inv_poly)}\n\n"
        '#center: "row" and "column", starting from 0 (C convention)\n\n'
        f"{nums(cam.center_rc)}\n\n"
        '#affine parameters "c", "d", "e"\n\n'
        f"{nums(cam.affine)}\n\n"
        '#image size: "height" and "width"\n\n'
        f"{cam.height} {cam.width}\n"
    )


SUNNY_CAM1 = load_rig("omnimvs-urban").cameras[0].camera
CALIB_RESULTS = _calib_results(SUNNY_CAM1)


def _files(tmp_path, n=4, text=CALIB_RESULTS):
    return [write_text(tmp_path / f"calib_results_{k}.txt", text) for k in range(n)]


def test_reads_the_exact_ocam_camera(tmp_path):
    cfg, _ = import_rig(_files(tmp_path), "ocamcalib", poses=load_rig("omnimvs-urban").rig, rig_frame="file")
    cam = cfg.cameras[0].camera
    assert isinstance(cam, OcamCamera) and cam.image_size == (768, 800)
    assert (
        cam.poly == SUNNY_CAM1.poly and cam.inv_poly == SUNNY_CAM1.inv_poly
    )  # the Sunny values have few digits: %.15e keeps them exactly
    assert cam.center_rc == (383.0, 399.0) and cam.affine == SUNNY_CAM1.affine
    # spec A.2: the centre pixel (col 399, row 383) looks down the optical axis
    ray, valid = cam.pixel_to_ray(np.array([399.0, 383.0]))
    assert valid and np.allclose(ray, [0.0, 0.0, 1.0])
    urban = load_rig("omnimvs-urban")
    for e, u in zip(cfg.cameras, urban.cameras):
        np.testing.assert_allclose(e.pose.cam_to_rig_matrix(), u.pose.cam_to_rig_matrix(), atol=1e-12)


def test_poses_are_required_and_must_match(tmp_path):
    with pytest.raises(CalibError, match="--poses"):
        import_rig(_files(tmp_path), "ocamcalib")
    with pytest.raises(CalibError, match="4 cameras but 3"):
        import_rig(_files(tmp_path, 3), "ocamcalib", poses=load_rig("omnimvs-urban").rig)


def test_import_export_import_keeps_the_projection(tmp_path):
    poses = load_rig("omnimvs-urban").rig
    cfg, _ = import_rig(_files(tmp_path), "ocamcalib", poses=poses)
    written, warnings = export_rig(cfg, "ocamcalib", tmp_path / "out")
    assert any("--poses" in w for w in warnings)
    again, _ = import_rig(sorted(written), "ocamcalib", poses=cfg.rig)
    assert projection_difference_px(cfg, again) < 1e-6


def test_the_urban_preset_exports_exactly(tmp_path):
    urban = load_rig("omnimvs-urban")
    written, _ = export_rig(urban, "ocamcalib", tmp_path / "urban")
    again, _ = import_rig(sorted(written), "ocamcalib", poses=urban.rig, rig_frame="file")
    assert [e.camera for e in again.cameras] == [e.camera for e in urban.cameras]


@pytest.mark.render
@pytest.mark.slow  # Mitsuba start-up and kernel compilation: 4-35 s; the fast variant is the projection round trip
def test_imported_rig_renders_and_scores(tmp_path):
    cfg, _ = import_rig(_files(tmp_path), "ocamcalib", poses=load_rig("omnimvs-urban").rig)
    score = render_and_score(cfg.scaled(0.0625))
    assert score["coverage"] > 0.9
    assert score["mae_fused"] < 0.05 and score["mae_fused"] < score["mae_blind_prior"] / 20
