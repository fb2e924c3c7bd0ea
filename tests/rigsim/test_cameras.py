"""Camera models: spec numbers (3.7, A.2, A.3), round trips, scaling and OCam fitting."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from rigsim import (
    CameraError,
    DoubleSphereCamera,
    EquidistantCamera,
    KannalaBrandtCamera,
    OcamCamera,
    fit_inv_poly,
    fit_poly,
    load_rig,
    read_config,
)
from rigsim.cameras import CAMERA_MODELS, EnhancedUnifiedCamera, FovCamera, MeiCamera, UnifiedCamera


@pytest.fixture(scope="module")
def sunny(sunny_config_path):
    return read_config(sunny_config_path)


# -- spec 3.7: FOV-circle radii, invalid-pixel counts, round-trip error ---------------------------------
SPEC_3_7 = [  # radius at 110 deg, radius at 90 deg, invalid pixels, max round-trip error (px)
    (362.49, 300.89, 201_591, 0.0058),
    (388.25, 323.63, 141_482, 0.0061),
    (367.98, 304.91, 189_043, 0.0021),
    (364.73, 299.95, 196_475, 0.0018),
]


@pytest.mark.parametrize("k", range(4))
def test_sunny_invalid_counts_and_roundtrip_match_spec(sunny, k):
    cam = sunny.cameras[k].camera
    r110, r90, invalid, rt = SPEC_3_7[k]
    assert int(cam.invalid_mask().sum()) == invalid
    assert cam.roundtrip_error_px() == pytest.approx(rt, abs=5e-5)
    # FOV-circle radius: the rho at which alpha = atan2(rho, -f(rho)) reaches 110 and 90 degrees.
    rho = np.linspace(0, 500, 500_001)
    alpha = np.degrees(np.arctan2(rho, -np.polynomial.polynomial.polyval(rho, cam.poly)))
    assert rho[np.searchsorted(alpha, 110.0)] == pytest.approx(r110, abs=0.01)
    assert rho[np.searchsorted(alpha, 90.0)] == pytest.approx(r90, abs=0.01)


def test_sunny_pixel_to_ray_spec_a2(sunny):
    cam = sunny.cameras[0].camera
    pix = np.array([[399.0, 383.0], [699.0, 383.0], [399.0, 83.0], [0.0, 0.0]])
    rays, valid = cam.pixel_to_ray(pix)
    expected = np.array([[0, 0, 196.656], [300, 0, 1.466214], [0, -300, 1.466214], [-399, -383, -1214.1023]])
    expected /= np.linalg.norm(expected, axis=1, keepdims=True)
    np.testing.assert_allclose(rays, expected, atol=2e-7)
    angles = np.degrees(np.arccos(rays[:, 2]))
    np.testing.assert_allclose(angles, [0, 89.720, 89.720, 155.509], atol=1e-3)
    assert valid.tolist() == [True, True, True, False]


def test_sunny_rig_points_spec_a3(sunny):
    rig = sunny.rig
    points = np.array([[0, 0, 10], [10, 0, 0], [0, -10, 0], [0, -5, 5], [0, 0, 2]], dtype=np.float64)
    expected = {  # (col, row) or None for the (-1, -1) out-of-FOV marker
        0: [(399.000, 383.000), (710.660, 383.000), (399.000, 71.340), (399.000, 221.092), (399.000, 383.000)],
        1: [(63.686, 383.000), (398.993, 383.000), (399.000, 47.686), (158.556, 142.556), (21.016, 383.000)],
        2: [None, (83.193, 383.000), (399.000, 67.193), None, None],
        3: [(710.017, 383.000), None, (399.000, 71.983), (622.144, 159.856), (752.859, 383.000)],
    }
    pix, valid = rig.project_all(points)
    for cam, rows in expected.items():
        for j, exp in enumerate(rows):
            if exp is None:
                assert not valid[cam, j]
            else:
                assert valid[cam, j]
                np.testing.assert_allclose(pix[cam, j], exp, atol=6e-4)


def test_centre_pixel_looks_down_the_optical_axis(sunny):
    cam = sunny.cameras[0].camera
    ray, valid = cam.pixel_to_ray(np.array(cam.center_rc[::-1]))
    np.testing.assert_allclose(ray, [0, 0, 1], atol=1e-15)
    assert valid


def test_edge_of_max_fov(sunny):
    """A ray just inside max_fov/2 is valid, just outside is not, for both directions of the mapping."""
    cam = sunny.cameras[0].camera
    for deg, ok in [(109.99, True), (110.01, False)]:
        t = math.radians(deg)
        ray = np.array([math.sin(t), 0.0, math.cos(t)])
        pix, valid = cam.ray_to_pixel(ray)
        assert bool(valid) is ok
        back, valid_back = cam.pixel_to_ray(pix)
        assert bool(valid_back) is ok


# -- round trips on every model (hypothesis, float64) ------------------------------------------------------
def _models():
    ocam = read_config_default().cameras[1].camera
    return {
        "ocam": ocam,
        "equidistant": EquidistantCamera((768, 800), 220.0, focal_px=199.0, principal_point=(399.5, 383.5)),
        "kannala_brandt": KannalaBrandtCamera(
            (768, 800), 200.0, focal_px=(205.0, 203.0), principal_point=(400.2, 382.9), k=(0.01, -0.002, 0.0003, 0.0)
        ),
        "double_sphere": DoubleSphereCamera(
            (768, 800), 200.0, focal_px=(150.0, 151.0), principal_point=(399.5, 383.5), xi=-0.2, alpha=0.6
        ),
        "ucm": UnifiedCamera((768, 800), 220.0, focal_px=(160.0, 158.5), principal_point=(399.3, 383.6), alpha=0.62),
        "eucm": EnhancedUnifiedCamera(
            (768, 800), 220.0, focal_px=(160.0, 158.5), principal_point=(399.3, 383.6), alpha=0.62, beta=1.1
        ),
        "mei": MeiCamera(
            (768, 800),
            210.0,
            focal_px=(380.0, 378.0),
            principal_point=(399.3, 383.6),
            xi=1.3,
            k=(-0.04, 0.008),
            p=(4e-4, -2e-4),
        ),
        "pinhole_radtan": MeiCamera(
            (768, 800),
            120.0,
            focal_px=(260.0, 258.0),
            principal_point=(401.2, 380.9),
            xi=0.0,
            k=(-0.05, 0.01),
            p=(1e-3, -5e-4),
        ),
        "fov": FovCamera((768, 800), 220.0, focal_px=(200.0, 199.0), principal_point=(399.3, 383.6), w=0.9),
    }


def read_config_default():
    return load_rig("omnimvs-urban")


MODELS = _models()
# Round-trip tolerances (px), float64. OCam's are limited by its inverse polynomial: the spec's table reports
# 0.0061 px on integer pixels, but between pixels near the principal point (where the fitted inverse
# polynomial's constant term dominates) it reaches 0.0076 px (measured on a 0.0075 px grid around it).
TOL_PX = {
    "ocam": 0.008,
    "equidistant": 1e-9,
    "kannala_brandt": 1e-7,
    "double_sphere": 1e-8,
    "ucm": 1e-8,
    "eucm": 1e-8,
    "mei": 1e-7,
    "pinhole_radtan": 1e-7,
    "fov": 1e-8,
}


@pytest.mark.parametrize("name", sorted(MODELS))
@settings(max_examples=300, deadline=None)
@given(u=st.floats(0, 1), v=st.floats(0, 1))
def test_pixel_ray_pixel_roundtrip(name, u, v):
    cam = MODELS[name]
    pix = np.array([u * (cam.width - 1), v * (cam.height - 1)])
    ray, valid = cam.pixel_to_ray(pix)
    if not valid:
        return
    assert np.linalg.norm(ray) == pytest.approx(1.0, abs=1e-12)
    back, valid_back = cam.ray_to_pixel(ray * 3.7)  # any length
    assert valid_back
    assert np.hypot(*(back - pix)) < TOL_PX[name]


@pytest.mark.parametrize("name", sorted(MODELS))
@settings(max_examples=300, deadline=None)
@given(theta=st.floats(0, 1), phi=st.floats(-math.pi, math.pi))
def test_ray_pixel_ray_roundtrip(name, theta, phi):
    cam = MODELS[name]
    t = theta * cam.max_theta_rad
    ray = np.array([math.sin(t) * math.cos(phi), math.sin(t) * math.sin(phi), math.cos(t)])
    pix, valid = cam.ray_to_pixel(ray)
    assert valid
    back, valid_back = cam.pixel_to_ray(pix)
    tol_rad = TOL_PX[name] / 150.0  # about one focal length of pixels per radian
    assert math.acos(min(1.0, float(back @ ray))) < max(tol_rad, 1e-7)


@pytest.mark.parametrize("name", sorted(MODELS))
def test_float32_and_torch_agree_with_float64(name):
    torch = pytest.importorskip("torch")
    cam = MODELS[name]
    grid = cam.pixel_grid()[::37, ::41]
    rays64, valid64 = cam.pixel_to_ray(grid)
    rays32, _ = cam.pixel_to_ray(grid.astype(np.float32))
    assert rays32.dtype == np.float32
    np.testing.assert_allclose(rays32[valid64], rays64[valid64], atol=2e-5)
    rays_t, valid_t = cam.pixel_to_ray(torch.from_numpy(grid))
    np.testing.assert_allclose(rays_t.numpy(), rays64, atol=1e-12)
    assert (valid_t.numpy() == valid64).all()
    pix_t, _ = cam.ray_to_pixel(torch.from_numpy(rays64[valid64]))
    pix64, _ = cam.ray_to_pixel(rays64[valid64])
    np.testing.assert_allclose(pix_t.numpy(), pix64, atol=1e-9)


def test_torch_projection_is_differentiable():
    torch = pytest.importorskip("torch")
    rig = load_rig("omnimvs-urban").rig
    pts = torch.tensor([[1.0, 0.3, 5.0], [-2.0, -1.0, 3.0]], dtype=torch.float64, requires_grad=True)
    pix, _ = rig.project_all(pts)
    pix.sum().backward()
    assert torch.isfinite(pts.grad).all() and pts.grad.abs().sum() > 0


# -- scaling and fitting -----------------------------------------------------------------------------------
@pytest.mark.parametrize("name", sorted(MODELS))
def test_scaling_keeps_the_lens(name):
    """A ray lands on the same continuous position of the image, measured in image fractions."""
    cam = MODELS[name]
    small = cam.scaled(0.25)
    assert small.image_size == (192, 200)
    rays = np.array([[0.3, -0.2, 0.9], [0.8, 0.5, -0.1], [0.0, 0.0, 1.0]])
    p_full, v_full = cam.ray_to_pixel(rays)
    p_small, v_small = small.ray_to_pixel(rays)
    np.testing.assert_allclose((p_small + 0.5) / 0.25 - 0.5, p_full, atol=1e-9)
    assert (v_full == v_small).all()
    assert abs(small.invalid_mask().mean() - cam.invalid_mask().mean()) < 0.01


def test_scaling_rejects_non_integer_sizes():
    with pytest.raises(CameraError, match="non-integer"):
        MODELS["equidistant"].scaled(0.3)


def test_fit_inv_poly_roundtrips_user_ocam(sunny):
    """Refitting inv_poly from the Sunny poly gives a camera that round-trips within 0.01 px (issue 2)."""
    for entry in sunny.cameras:
        cam = entry.camera
        inv = fit_inv_poly(cam.poly, cam.max_fov_deg, tol_px=1e-3)
        refit = OcamCamera(
            cam.image_size, cam.max_fov_deg, poly=cam.poly, inv_poly=inv, center_rc=cam.center_rc, affine=cam.affine
        )
        assert refit.roundtrip_error_px(step=4) < 0.01
        assert refit.roundtrip_error_px(step=4) < cam.roundtrip_error_px(step=4)


def test_fit_poly_from_inv_poly(sunny):
    cam = sunny.cameras[0].camera
    poly = fit_poly(cam.inv_poly, cam.max_fov_deg, tol_px=0.01)
    np.testing.assert_allclose(poly[0], cam.poly[0], rtol=1e-3)  # recovers the calibration's a0
    assert poly[1] == 0.0  # OCamCalib keeps a1 = 0
    refit = OcamCamera(
        cam.image_size, cam.max_fov_deg, poly=poly, inv_poly=cam.inv_poly, center_rc=cam.center_rc, affine=cam.affine
    )
    assert refit.roundtrip_error_px(step=4) < 0.01


def test_rescaled_ocam_roundtrips(sunny):
    small = sunny.cameras[0].camera.scaled(0.25)
    assert small.roundtrip_error_px() < 0.01 * 0.25 + 1e-3


@pytest.mark.parametrize("name", ["equidistant", "kannala_brandt", "double_sphere", "ucm", "eucm", "fov", "mei"])
def test_to_ocam_matches_the_exact_model(name):
    cam = MODELS[name]
    if name == "mei":  # OCam is radially symmetric: it follows the radial part of Mei's distortion
        cam = replace(cam, p=(0.0, 0.0))
    ocam = cam.to_ocam()
    grid = cam.pixel_grid()[::7, ::7]
    rays, valid = ocam.pixel_to_ray(grid)
    back, _ = cam.ray_to_pixel(rays)
    assert np.hypot(*(back - grid)[valid].T).max() < 0.01
    assert ocam.roundtrip_error_px(step=7) < 0.01


def test_bad_models_are_rejected():
    with pytest.raises(CameraError, match="domain"):
        DoubleSphereCamera((100, 100), 260.0, focal_px=(50.0, 50.0), principal_point=(50.0, 50.0), xi=-0.2, alpha=0.6)
    with pytest.raises(CameraError, match="not increasing"):
        KannalaBrandtCamera((100, 100), 220.0, focal_px=(30.0, 30.0), principal_point=(50.0, 50.0), k=(-0.5, 0, 0, 0))
    with pytest.raises(CameraError, match="singular"):
        OcamCamera((10, 10), 180.0, poly=(-5.0, 0.0, 0.01), inv_poly=(5.0, 3.0), affine=(0.0, 0.0, 0.0))


def test_kannala_brandt_matches_opencv_fisheye():
    """Our Kannala-Brandt is OpenCV's `cv2.fisheye` model: same pixels from cv2.fisheye.projectPoints and
    the same normalised rays from cv2.fisheye.undistortPoints. OpenCV works with x/z, y/z, so the check
    stays in front of the camera (theta < 90 deg); beyond, our model continues the same theta_d(theta)."""
    import cv2

    cam = KannalaBrandtCamera(
        image_size=(480, 640),
        max_fov_deg=200.0,
        focal_px=(210.5, 208.25),
        principal_point=(321.3, 238.7),
        k=(0.05, -0.012, 0.003, -0.0004),
    )
    rng = np.random.default_rng(0)
    theta = rng.uniform(0.0, math.radians(85.0), 400)
    phi = rng.uniform(-math.pi, math.pi, 400)
    dist = rng.uniform(0.5, 20.0, 400)[:, None]
    points = np.stack([np.sin(theta) * np.cos(phi), np.sin(theta) * np.sin(phi), np.cos(theta)], -1) * dist
    fx, fy = cam.focal_px
    cx, cy = cam.principal_point
    K = np.array([[fx, 0.0, cx], [0.0, fy, cy], [0.0, 0.0, 1.0]])
    D = np.array(cam.k, np.float64)
    cv_pix, _ = cv2.fisheye.projectPoints(points.reshape(-1, 1, 3), np.zeros(3), np.zeros(3), K, D)
    ours, valid = cam.ray_to_pixel(points)
    assert valid.all()
    np.testing.assert_allclose(ours, cv_pix.reshape(-1, 2), atol=1e-7)
    criteria = (cv2.TERM_CRITERIA_COUNT + cv2.TERM_CRITERIA_EPS, 200, 1e-14)
    cv_norm = cv2.fisheye.undistortPoints(cv_pix, K, D, criteria=criteria).reshape(-1, 2)
    rays, valid = cam.pixel_to_ray(cv_pix.reshape(-1, 2))
    assert valid.all()
    # OpenCV's iterative undistortion stops converging above about 84 deg (measured: 7 of 400 points off by
    # up to 1 normalised unit, ours exact to 1e-13): compare there only up to 80 deg, and everything to the truth
    front = theta < math.radians(80.0)
    np.testing.assert_allclose((rays[:, :2] / rays[:, 2:3])[front], cv_norm[front], rtol=1e-9, atol=1e-10)
    np.testing.assert_allclose(rays, points / np.linalg.norm(points, axis=-1, keepdims=True), atol=1e-9)


def test_degenerate_ocam_polynomials_are_refused():
    """All-zero (zero focal) and sign-flipped OCam polynomials used to render a bogus dataset with exit 0."""
    from rigsim import CameraError, OcamCamera

    good = dict(
        image_size=(100, 100),
        max_fov_deg=200.0,
        poly=(-30.0, 0.0, 0.001),
        inv_poly=(40.0, 25.0, 2.0),
        center_rc=(49.5, 49.5),
    )
    OcamCamera(**good)
    with pytest.raises(CameraError, match="zero focal length"):
        OcamCamera(**{**good, "poly": (0.0, 0.0, 0.0)})
    with pytest.raises(CameraError, match="sign-flipped"):
        OcamCamera(**{**good, "poly": (30.0, 0.0, -0.001)})
    with pytest.raises(CameraError, match="inv_poly"):
        OcamCamera(**{**good, "inv_poly": (0.0, 0.0, 0.0)})
    with pytest.raises(CameraError, match="finite"):
        OcamCamera(**{**good, "center_rc": (float("nan"), 49.5)})


# -- the unified family and FOV, against independent implementations and the closed forms -------------------
def _random_points(n: int, max_theta_deg: float, seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    theta = rng.uniform(0.0, math.radians(max_theta_deg), n)
    phi = rng.uniform(-math.pi, math.pi, n)
    dist = rng.uniform(0.3, 30.0, n)[:, None]
    return np.stack([np.sin(theta) * np.cos(phi), np.sin(theta) * np.sin(phi), np.cos(theta)], -1) * dist


def test_every_model_is_registered_and_rebuilds_from_its_params():
    from rigsim.cameras import camera_from_params

    assert {"ocam", "equidistant", "kannala_brandt", "double_sphere", "ucm", "eucm", "mei", "fov"} <= set(CAMERA_MODELS)
    for name, cam in MODELS.items():
        if name == "ocam":
            continue
        again = camera_from_params(cam.model_name, cam.image_size, cam.max_fov_deg, cam.params_dict())
        assert again == replace(cam, newton_iters=again.newton_iters) if hasattr(cam, "newton_iters") else again == cam


@pytest.mark.parametrize("name", ["mei", "pinhole_radtan"])
def test_mei_matches_opencv_omnidir(name):
    """MeiCamera is `cv2.omnidir` (opencv-contrib) without skew: the same pixels from omnidir.projectPoints and
    the same rays from omnidir.undistortPoints (which returns x/z: compared in front of the camera)."""
    import cv2

    if not hasattr(cv2, "omnidir"):
        pytest.skip("cv2.omnidir needs opencv-contrib-python-headless (pyproject.toml)")
    cam = MODELS[name]
    points = _random_points(500, min(cam.max_fov_deg / 2, 100.0), seed=1)
    (fx, fy), (cx, cy) = cam.focal_px, cam.principal_point
    K = np.array([[fx, 0.0, cx], [0.0, fy, cy], [0.0, 0.0, 1.0]])
    D = np.array([[*cam.k, *cam.p]])
    cv_pix, _ = cv2.omnidir.projectPoints(points.reshape(-1, 1, 3), np.zeros(3), np.zeros(3), K, cam.xi, D)
    ours, valid = cam.ray_to_pixel(points)
    assert valid.all()
    np.testing.assert_allclose(ours, cv_pix.reshape(-1, 2), atol=1e-8)
    cv_norm = cv2.omnidir.undistortPoints(cv_pix, K, D, np.array([cam.xi]), np.eye(3)).reshape(-1, 2)
    rays, valid = cam.pixel_to_ray(cv_pix.reshape(-1, 2))
    assert valid.all()
    front = rays[:, 2] > 0.05
    np.testing.assert_allclose((rays[:, :2] / rays[:, 2:3])[front], cv_norm[front], rtol=1e-7, atol=1e-8)
    np.testing.assert_allclose(rays, points / np.linalg.norm(points, axis=-1, keepdims=True), atol=1e-10)


def test_unified_family_closed_forms():
    """Usenko et al. 2018: UCM u = f x / (alpha d + (1 - alpha) z) equals Mei's xi form (xi = alpha/(1 - alpha),
    gamma = f/(1 - alpha)) without distortion; EUCM with beta = 1 is UCM; EUCM's d = sqrt(beta r^2 + z^2)."""
    points = _random_points(400, 105.0, seed=2)
    ucm = MODELS["ucm"]
    a = ucm.alpha
    mei = MeiCamera(
        ucm.image_size,
        ucm.max_fov_deg,
        focal_px=(ucm.focal_px[0] / (1 - a), ucm.focal_px[1] / (1 - a)),
        principal_point=ucm.principal_point,
        xi=a / (1 - a),
    )
    eucm1 = EnhancedUnifiedCamera(ucm.image_size, ucm.max_fov_deg, ucm.focal_px, ucm.principal_point, alpha=a, beta=1.0)
    np.testing.assert_allclose(mei.ray_to_pixel(points)[0], ucm.ray_to_pixel(points)[0], atol=1e-9)
    np.testing.assert_array_equal(eucm1.ray_to_pixel(points)[0], ucm.ray_to_pixel(points)[0])
    eucm = MODELS["eucm"]
    x, y, z = points.T
    d = np.sqrt(eucm.beta * (x * x + y * y) + z * z)
    den = eucm.alpha * d + (1 - eucm.alpha) * z
    expected = np.stack(
        [eucm.focal_px[0] * x / den + eucm.principal_point[0], eucm.focal_px[1] * y / den + eucm.principal_point[1]], -1
    )
    np.testing.assert_allclose(eucm.ray_to_pixel(points)[0], expected, atol=1e-9)


def test_fov_model_closed_form():
    """Devernay-Faugeras: tan(w r_d) = 2 tan(w/2) tan(theta) in front; COLMAP's FOV on x/z agrees."""
    cam = MODELS["fov"]
    points = _random_points(400, 89.0, seed=3)
    pix, valid = cam.ray_to_pixel(points)
    assert valid.all()
    mx = (pix[:, 0] - cam.principal_point[0]) / cam.focal_px[0]
    my = (pix[:, 1] - cam.principal_point[1]) / cam.focal_px[1]
    rd = np.hypot(mx, my)
    theta = np.arctan2(np.hypot(points[:, 0], points[:, 1]), points[:, 2])
    np.testing.assert_allclose(np.tan(cam.w * rd), 2 * np.tan(cam.w / 2) * np.tan(theta), rtol=1e-9)
    # COLMAP's FOVCameraModel distortion of u = x/z: factor = atan(r 2 tan(w/2)) / (r w)
    u, v = points[:, 0] / points[:, 2], points[:, 1] / points[:, 2]
    r = np.hypot(u, v)
    factor = np.arctan(r * 2 * np.tan(cam.w / 2)) / (r * cam.w)
    np.testing.assert_allclose(mx, u * factor, atol=1e-12)
    np.testing.assert_allclose(my, v * factor, atol=1e-12)


def test_domains_and_fov_limits():
    """Each model says how far its parameters reach, and refuses a max_fov beyond it."""
    # UCM/EUCM: z > -w d, w = (1 - alpha)/alpha for alpha > 0.5; at beta = 1: cos(theta) = -w
    ucm = MODELS["ucm"]
    w = (1 - ucm.alpha) / ucm.alpha
    assert ucm.domain_theta_rad() == pytest.approx(math.acos(-w), abs=1e-12)
    # Mei without distortion: z > -min(xi, 1/xi) |p|; a pinhole (xi = 0) stops short of 90 deg
    mei = MeiCamera((100, 100), 100.0, (50.0, 50.0), (49.5, 49.5), xi=0.8)
    assert mei.domain_theta_rad() == pytest.approx(math.acos(-0.8), abs=1e-3)
    assert MODELS["pinhole_radtan"].fov_limit_deg() <= 180.0
    assert MODELS["fov"].fov_limit_deg() == 359.0
    kb = KannalaBrandtCamera((100, 100), 100.0, (30.0, 30.0), (49.5, 49.5), k=(-0.05, 0.0, 0.0, 0.0))
    theta = kb.domain_theta_rad()  # theta_d' = 1 - 0.15 theta^2 = 0
    assert theta == pytest.approx(math.sqrt(1 / 0.15), abs=1e-3)
    with pytest.raises(CameraError, match="exceeds"):
        UnifiedCamera((100, 100), 2 * math.degrees(math.acos(-w)) + 1.0, (50.0, 50.0), (49.5, 49.5), alpha=ucm.alpha)
    with pytest.raises(CameraError, match="exceeds"):
        MeiCamera((100, 100), 181.0, (50.0, 50.0), (49.5, 49.5), xi=0.0)
    with pytest.raises(CameraError, match="alpha"):
        EnhancedUnifiedCamera((100, 100), 100.0, (50.0, 50.0), (49.5, 49.5), alpha=1.0, beta=1.0)
    with pytest.raises(CameraError, match="w must be"):
        FovCamera((100, 100), 100.0, (50.0, 50.0), (49.5, 49.5), w=0.0)


def test_mei_undistortion_beyond_the_fold_is_invalid():
    """A pixel the radtan distortion cannot have produced (Newton does not converge) has no ray."""
    cam = MeiCamera((200, 200), 90.0, (100.0, 100.0), (99.5, 99.5), xi=0.0, k=(-0.3, 0.0), p=(0.0, 0.0))
    # r_d = r (1 - 0.3 r^2) peaks at r = 1/sqrt(0.9), r_d = 0.7027: a pixel at r_d = 0.72 has no preimage
    rays, valid = cam.pixel_to_ray(np.array([[99.5 + 72.0, 99.5], [99.5 + 20.0, 99.5]]))
    assert valid.tolist() == [False, True]
    assert np.isfinite(rays).all()
