"""Fisheye camera models: pixel <-> ray mappings with explicit validity masks.

Conventions (spec `shared/spec/omnimvs-format.md` sections 3.1-3.2):

* camera frame: X right (increasing column), Y down (increasing row), Z forward along the optical axis;
* pixel positions are (col, row) in the last axis, integer values at pixel centres, (0, 0) is the centre
  of the top-left pixel;
* rays are unit vectors in the last axis (..., 3);
* `max_fov_deg` is the full field of view: a ray more than max_fov/2 from the optical axis is invalid.

Every model implements `pixel_to_ray(pix) -> (rays, valid)` and its inverse
`ray_to_pixel(rays) -> (pix, valid)`. The same code runs on numpy arrays (float64 exact, float32 fast)
and on torch tensors (differentiable, any device): the array type of the input decides.
Outputs are always finite where `valid` is True; where it is False they are finite too when the model
allows (OCam evaluates its polynomials everywhere), so the renderer can still trace them.
"""

from __future__ import annotations

import functools
import math
from abc import ABC, abstractmethod
from dataclasses import dataclass, replace
from typing import Any, ClassVar

import numpy as np

from omnicore.errors import UserError

from ._xp import EPS, as_float, namespace, polyval_ascending


class CameraError(UserError, ValueError):
    """A camera description that cannot be used (bad parameters, failed fit)."""


@dataclass(frozen=True)
class CameraModel(ABC):
    """Base of all camera models. `image_size` is (height, width) in pixels."""

    image_size: tuple[int, int]
    max_fov_deg: float

    model_name: ClassVar[str] = ""

    @property
    def height(self) -> int:
        return int(self.image_size[0])

    @property
    def width(self) -> int:
        return int(self.image_size[1])

    @property
    def max_theta_rad(self) -> float:
        """Largest valid angle from the optical axis, radians (max_fov/2)."""
        return math.radians(self.max_fov_deg) / 2.0

    @abstractmethod
    def pixel_to_ray(self, pix):
        """Pixels (..., 2) as (col, row) -> unit camera-frame rays (..., 3) and validity (...)."""

    @abstractmethod
    def ray_to_pixel(self, rays):
        """Camera-frame rays or points (..., 3), any length -> pixels (..., 2) as (col, row), validity.

        Valid means within max_fov/2 of the optical axis (and inside the model's domain). The pixel is
        not checked against the image bounds; use `in_image` for that.
        """

    @abstractmethod
    def scaled(self, factor: float) -> CameraModel:
        """The same lens on a sensor resampled by `factor` (0.25 -> a quarter of the rows and columns)."""

    @abstractmethod
    def params_dict(self) -> dict[str, Any]:
        """Model parameters as plain YAML-able values (without image_size and max_fov_deg)."""

    # ----------------------------------------------------------------------------------------------
    def pixel_grid(self, dtype=np.float64) -> np.ndarray:
        """(H, W, 2) array of (col, row) integer pixel-centre coordinates."""
        rows, cols = np.meshgrid(np.arange(self.height, dtype=dtype), np.arange(self.width, dtype=dtype), indexing="ij")
        return np.stack([cols, rows], axis=-1)

    def pixel_rays(self, dtype=np.float64) -> tuple[np.ndarray, np.ndarray]:
        """Unit rays (H, W, 3) and validity (H, W) of every pixel centre."""
        return self.pixel_to_ray(self.pixel_grid(dtype))

    def invalid_mask(self) -> np.ndarray:
        """(H, W) bool, True where the pixel's ray is beyond max_fov/2 (spec 3.6: the mask%d.png content)."""
        _, valid = self.pixel_rays(np.float64)
        return ~valid

    def in_image(self, pix) -> Any:
        """True where (col, row) lies within the image rectangle [-0.5, W-0.5] x [-0.5, H-0.5]."""
        col, row = pix[..., 0], pix[..., 1]
        return (col >= -0.5) & (col <= self.width - 0.5) & (row >= -0.5) & (row <= self.height - 0.5)

    def to_ocam(self, tol_px: float = 1e-3) -> OcamCamera:
        """An OCamCalib camera equivalent to this one (fitted), for loaders that only know OCam. The fit
        (about 0.1 s) is cached per camera: cameras are frozen, so equal cameras give equal fits."""
        return _fit_ocam_from_radial(self, float(tol_px))

    def radial_profile(self, theta_rad: np.ndarray) -> np.ndarray:
        """Distance in pixels from the distortion centre for rays at `theta_rad` from the axis (x-axis)."""
        rays = np.stack([np.sin(theta_rad), np.zeros_like(theta_rad), np.cos(theta_rad)], axis=-1)
        pix, _ = self.ray_to_pixel(rays)
        c0, _ = self.ray_to_pixel(np.array([0.0, 0.0, 1.0]))
        return np.hypot(pix[..., 0] - c0[0], pix[..., 1] - c0[1])


def _normalize(x, y, z, xp):
    n = xp.sqrt(x * x + y * y + z * z)
    return xp.stack([x / n, y / n, z / n], -1)


# ==================================================================================================
# OCamCalib (Scaramuzza), exactly as spec section 3
# ==================================================================================================
@dataclass(frozen=True)
class OcamCamera(CameraModel):
    """OCamCalib omnidirectional camera, as the OmniMVS reference code implements it (spec 3.3-3.5).

    poly: ascending coefficients a0..a_{n-1} of f(rho) (OCamCalib `ss`, a0 < 0), used by pixel_to_ray.
    inv_poly: ascending coefficients b0..b_{m-1} of rho(beta) (OCamCalib `invpol`), used by ray_to_pixel.
    center_rc: distortion centre (row, col) = the config's (xc, yc), 0-based pixel-centre coordinates.
    affine: (c, d, e) of the stretch matrix A = [[c, d], [e, 1]] on (row, col)-ordered coordinates.
    """

    poly: tuple[float, ...] = ()
    inv_poly: tuple[float, ...] = ()
    center_rc: tuple[float, float] = (0.0, 0.0)
    affine: tuple[float, float, float] = (1.0, 0.0, 0.0)

    model_name: ClassVar[str] = "ocam"

    def __post_init__(self) -> None:
        if len(self.poly) < 2:
            raise CameraError(f"ocam: poly needs at least 2 coefficients, got {len(self.poly)}")
        if len(self.inv_poly) < 2:
            raise CameraError(f"ocam: inv_poly needs at least 2 coefficients, got {len(self.inv_poly)}")
        c, d, e = self.affine
        if abs(c - d * e) < 1e-12:
            raise CameraError(f"ocam: affine {self.affine} is singular (c - d*e = 0)")
        if not all(math.isfinite(v) for v in (*self.poly, *self.inv_poly, *self.center_rc, *self.affine)):
            raise CameraError("ocam: poly, inv_poly, center and affine must be finite numbers")
        # OCamCalib's f(rho) starts at a0 < 0 (-focal length in pixels): a0 = 0 is a zero focal length (all
        # rays through one point), a0 > 0 a sign-flipped polynomial (every ray points backwards).
        if not self.poly[0] < 0:
            what = "zero (a zero focal length)" if self.poly[0] == 0 else "positive (a sign-flipped polynomial)"
            raise CameraError(
                f"ocam: poly a0 is {what}; OCamCalib's a0 is minus the focal length in pixels, "
                f"a negative number, got {self.poly[0]}"
            )
        edge = math.radians(min(self.max_fov_deg, 359.0)) / 2 - math.pi / 2
        rho_edge = sum(b * edge**k for k, b in enumerate(self.inv_poly))
        if not rho_edge > 0:
            raise CameraError(
                f"ocam: inv_poly gives a radius of {rho_edge:.4g} px at the edge of max_fov "
                f"({self.max_fov_deg:g} deg); expected a positive radius (all-zero or sign-flipped "
                "inv_poly?)"
            )

    def pixel_to_ray(self, pix):
        """Spec 3.3: (col, row) -> unit ray; invalid where alpha = atan2(rho, -f) > max_fov/2."""
        pix = as_float(pix)
        xp = namespace(pix)
        c, d, e = self.affine
        xc, yc = self.center_rc
        d_row = pix[..., 1] - xc
        d_col = pix[..., 0] - yc
        inv_det = 1.0 / (c - d * e)
        u = (d_row - d * d_col) * inv_det
        v = (-e * d_row + c * d_col) * inv_det
        rho = xp.norm2(u, v)
        f = polyval_ascending(self.poly, rho, xp)
        alpha = xp.atan2(rho, -f)
        valid = alpha <= self.max_theta_rad
        return _normalize(v, u, -f, xp), valid

    def ray_to_pixel(self, rays):
        """Spec 3.4: camera-frame point -> (col, row) through inv_poly; invalid beyond max_fov/2."""
        rays = as_float(rays)
        xp = namespace(rays)
        x, y, z = rays[..., 0], rays[..., 1], rays[..., 2]
        n = xp.norm2(x, y) + EPS
        beta = xp.atan2(-z, n)
        rho = polyval_ascending(self.inv_poly, beta, xp)
        u = y * rho / n
        v = x * rho / n
        c, d, e = self.affine
        xc, yc = self.center_rc
        row = c * u + d * v + xc
        col = e * u + v + yc
        valid = (beta + math.pi / 2) <= self.max_theta_rad
        return xp.stack([col, row], -1), valid

    def scaled(self, factor: float) -> OcamCamera:
        """Resample the sensor by `factor`. A continuous position x (pixel centres at integers) maps to
        factor*(x + 0.5) - 0.5; rho scales by `factor`, so a_k -> a_k * factor**(1-k), b_k -> factor*b_k.
        """
        s = float(factor)
        if s <= 0:
            raise CameraError(f"scale factor must be > 0, got {factor}")
        h, w = _scaled_size(self.image_size, s)
        xc, yc = self.center_rc
        return replace(
            self,
            image_size=(h, w),
            poly=tuple(a * s ** (1 - k) for k, a in enumerate(self.poly)),
            inv_poly=tuple(b * s for b in self.inv_poly),
            center_rc=(s * (xc + 0.5) - 0.5, s * (yc + 0.5) - 0.5),
        )

    def params_dict(self) -> dict[str, Any]:
        return {
            "poly": list(self.poly),
            "inv_poly": list(self.inv_poly),
            "center": list(self.center_rc),
            "affine": list(self.affine),
        }

    def to_ocam(self, tol_px: float = 1e-3) -> OcamCamera:
        return self

    def roundtrip_error_px(self, step: int = 1) -> float:
        """Max |pixel -> ray (poly) -> pixel (inv_poly)| over the valid pixels, in pixels (spec 3.7)."""
        grid = self.pixel_grid()[::step, ::step]
        rays, valid = self.pixel_to_ray(grid)
        back, _ = self.ray_to_pixel(rays)
        err = np.hypot(*(back - grid).transpose(2, 0, 1))
        return float(err[valid].max()) if valid.any() else 0.0


def _scaled_pinhole_like(cam, factor: float):
    """Resample a model with focal length(s) in pixels and a (col, row) principal point: focal * s, and a
    continuous position x -> s (x + 0.5) - 0.5 (pixel centres at integers)."""
    s = float(factor)
    if s <= 0:
        raise CameraError(f"scale factor must be > 0, got {factor}")
    cx, cy = cam.principal_point
    focal = tuple(f * s for f in cam.focal_px) if isinstance(cam.focal_px, tuple) else cam.focal_px * s
    return replace(
        cam,
        image_size=_scaled_size(cam.image_size, s),
        focal_px=focal,
        principal_point=(s * (cx + 0.5) - 0.5, s * (cy + 0.5) - 0.5),
    )


def _scaled_size(size: tuple[int, int], s: float) -> tuple[int, int]:
    h, w = size
    hs, ws = h * s, w * s
    if abs(hs - round(hs)) > 1e-6 or abs(ws - round(ws)) > 1e-6:
        raise CameraError(f"scale {s} of image size {h}x{w} gives a non-integer size {hs}x{ws}")
    return int(round(hs)), int(round(ws))


# ----------------------------------------------------------------------------------------------------
# OCam polynomial fitting
# ----------------------------------------------------------------------------------------------------
def _beta_of_rho(poly, rho):
    """OCam elevation beta (spec 3.4) of the ray through radius rho under `poly`: atan2(f(rho), rho)."""
    f = np.polynomial.polynomial.polyval(rho, poly)
    return np.arctan2(f, rho)


def fit_inv_poly(
    poly: tuple[float, ...] | list[float],
    max_fov_deg: float,
    tol_px: float = 1e-3,
    max_degree: int = 24,
    margin_deg: float = 1.0,
) -> tuple[float, ...]:
    """Fit OCam's inverse polynomial rho(beta) to a forward polynomial f(rho).

    The fit covers beta in [-pi/2, max_fov/2 - pi/2 + margin], i.e. every ray of the field of view
    (spec 8.2). The degree grows until the worst radial error on a dense sample is below `tol_px`.
    Returns ascending coefficients b0..b_m.
    """
    poly = np.asarray(poly, dtype=np.float64)
    theta_max = math.radians(max_fov_deg) / 2 + math.radians(margin_deg)
    # Find the radius reached at theta_max by bisection on alpha(rho) = atan2(rho, -f) (monotonic).
    rho_hi = 1.0
    while np.arctan2(rho_hi, -np.polynomial.polynomial.polyval(rho_hi, poly)) < theta_max:
        rho_hi *= 1.5
        if rho_hi > 1e7:
            raise CameraError("fit_inv_poly: the forward polynomial never reaches max_fov")
    rho = np.linspace(0.0, rho_hi, 4000)
    alpha = np.arctan2(rho, -np.polynomial.polynomial.polyval(rho, poly))
    if np.any(np.diff(alpha) <= 0):
        raise CameraError("fit_inv_poly: the forward polynomial is not monotonic over the field of view")
    keep = alpha <= theta_max
    rho, beta = rho[keep], alpha[keep] - math.pi / 2
    for deg in range(3, max_degree + 1):
        fit = np.polynomial.Polynomial.fit(beta, rho, deg)
        coef = fit.convert().coef
        err = np.max(np.abs(np.polynomial.polynomial.polyval(beta, coef) - rho))
        if err < tol_px:
            return tuple(float(c) for c in coef)
    raise CameraError(f"fit_inv_poly: no polynomial up to degree {max_degree} reaches {tol_px} px (best {err:.4g})")


def fit_poly(
    inv_poly: tuple[float, ...] | list[float],
    max_fov_deg: float,
    tol_px: float = 1e-2,
    max_degree: int = 14,
    margin_deg: float = 1.0,
) -> tuple[float, ...]:
    """Fit OCam's forward polynomial f(rho) (with a1 = 0, as OCamCalib) to an inverse polynomial.

    For a ray at elevation beta, rho = inv_poly(beta) and the forward model must give
    atan2(f(rho), rho) = beta, i.e. f = rho * tan(beta). The error is measured in pixels, as the
    radius that ray_to_pixel would give back for the fitted ray; it cannot go below the inverse
    polynomial's own imperfection (about 0.006 px for the Sunny sample, spec 3.7), hence tol 0.01 px.
    """
    inv_poly = np.asarray(inv_poly, dtype=np.float64)
    beta = np.linspace(-math.pi / 2, math.radians(max_fov_deg) / 2 + math.radians(margin_deg) - math.pi / 2, 4001)
    rho = np.polynomial.polynomial.polyval(beta, inv_poly)
    if np.any(np.diff(rho) <= 0):
        raise CameraError("fit_poly: the inverse polynomial is not monotonic over the field of view")
    # A fitted inv_poly rarely gives rho = 0 on the axis (the Sunny sample gives 0.0077 px, spec A.3). Near
    # that offset f = rho tan(beta) diverges, so no polynomial fits there: fit and measure from rho_min on.
    rho_axis = abs(float(rho[0]))
    rho_min = max(0.5, 5 * rho_axis)
    keep = rho >= rho_min
    beta, rho = beta[keep], rho[keep]
    f = rho * np.tan(beta)
    scale = rho.max()
    x = rho / scale
    for deg in range(2, max_degree + 1):
        powers = [0] + list(range(2, deg + 1))
        design = np.stack([x**p for p in powers], axis=1)
        sol, *_ = np.linalg.lstsq(design, f, rcond=None)
        coef = np.zeros(deg + 1)
        for p, s in zip(powers, sol):
            coef[p] = s / scale**p
        back = np.polynomial.polynomial.polyval(_beta_of_rho(coef, rho), inv_poly)
        err = np.max(np.abs(back - rho))
        if err < tol_px:
            return tuple(float(c) for c in coef)
    raise CameraError(f"fit_poly: no polynomial up to degree {max_degree} reaches {tol_px} px (best {err:.4g})")


@functools.lru_cache(maxsize=64)
def _fit_ocam_from_radial(cam: CameraModel, tol_px: float) -> OcamCamera:
    """Fit an OCam camera to a radially symmetric model (equidistant, KB, double sphere)."""
    fx, fy, cx, cy = cam._intrinsics()  # type: ignore[attr-defined]
    theta_max = cam.max_theta_rad + math.radians(1.0)
    if hasattr(cam, "domain_theta_rad"):  # stay inside the model's projection domain (double sphere)
        theta_max = min(theta_max, cam.domain_theta_rad() - 1e-3)
    theta = np.linspace(1e-5, theta_max, 3000)
    # rho in units of fx-pixels along the x axis (the affine term c = fy/fx carries the aspect).
    rays = np.stack([np.sin(theta), np.zeros_like(theta), np.cos(theta)], -1)
    pix, _ = cam.ray_to_pixel(rays)
    in_domain = np.isfinite(pix).all(-1) & (theta <= theta_max)
    if hasattr(cam, "domain_theta_rad"):
        in_domain &= theta < cam.domain_theta_rad()
    if not in_domain.all():
        raise CameraError(f"{cam.model_name}: projection undefined inside the field of view; cannot fit OCam")
    rho = pix[:, 0] - cx
    # forward polynomial: ray (v, u, -f) at angle theta from the axis, so -f = rho / tan(theta)
    f = -rho / np.tan(theta)
    rho_all = np.concatenate([[0.0], rho])
    f_all = np.concatenate([[-fx * _axis_focal_factor(cam)], f])
    scale = rho_all.max()
    xs = rho_all / scale
    best, best_err = None, np.inf
    for deg in range(2, 16):
        powers = [0] + list(range(2, deg + 1))
        design = np.stack([xs**p for p in powers], 1)
        sol, *_ = np.linalg.lstsq(design, f_all, rcond=None)
        poly = np.zeros(deg + 1)
        for p, s in zip(powers, sol):
            poly[p] = s / scale**p
        err = np.max(np.abs(np.arctan2(rho, -np.polynomial.polynomial.polyval(rho, poly)) - theta) * fx)
        if err < best_err:
            best, best_err = poly, err
        if err < tol_px * 0.1:
            break
    if best_err > tol_px:
        raise CameraError(
            f"{cam.model_name}: no OCam polynomial up to degree 15 fits within {tol_px} px (best {best_err:.3g} px)"
        )
    ocam_fov = math.degrees(2 * theta_max) - 2.0
    inv = fit_inv_poly(tuple(best), ocam_fov, tol_px=tol_px * 0.5, margin_deg=1.0)
    return OcamCamera(
        image_size=cam.image_size,
        max_fov_deg=cam.max_fov_deg,
        poly=tuple(float(p) for p in best),
        inv_poly=inv,
        center_rc=(float(cy), float(cx)),
        affine=(float(fy / fx), 0.0, 0.0),
    )


def _axis_focal_factor(cam: CameraModel) -> float:
    """d(rho)/d(theta) at the axis divided by fx: 1 for equidistant and KB, model-specific for DS."""
    t = 1e-6
    rays = np.array([[math.sin(t), 0.0, math.cos(t)]])
    pix, _ = cam.ray_to_pixel(rays)
    fx, _, cx, _ = cam._intrinsics()  # type: ignore[attr-defined]
    return float((pix[0, 0] - cx) / t / fx)


# ==================================================================================================
# Equidistant (r = f * theta)
# ==================================================================================================
@dataclass(frozen=True)
class EquidistantCamera(CameraModel):
    """Ideal equidistant fisheye: radius in pixels r = focal_px * theta. principal_point is (col, row)."""

    focal_px: float = 200.0
    principal_point: tuple[float, float] = (0.0, 0.0)

    model_name: ClassVar[str] = "equidistant"

    def __post_init__(self) -> None:
        if not self.focal_px > 0:
            raise CameraError(f"equidistant: focal_px must be > 0, got {self.focal_px}")
        if self.max_fov_deg >= 360:
            raise CameraError(f"equidistant: max_fov_deg must be < 360, got {self.max_fov_deg}")

    def _intrinsics(self):
        return self.focal_px, self.focal_px, self.principal_point[0], self.principal_point[1]

    def pixel_to_ray(self, pix):
        pix = as_float(pix)
        xp = namespace(pix)
        dx = pix[..., 0] - self.principal_point[0]
        dy = pix[..., 1] - self.principal_point[1]
        r = xp.norm2(dx, dy)
        theta = r / self.focal_px
        # sin(theta)/r, with its limit 1/f at the centre
        r_safe = xp.where(r > 0, r, xp.ones_like(r))
        k = xp.where(r > 0, xp.sin(theta) / r_safe, xp.ones_like(r) / self.focal_px)
        rays = xp.stack([dx * k, dy * k, xp.cos(theta)], -1)
        return rays, theta <= self.max_theta_rad

    def ray_to_pixel(self, rays):
        rays = as_float(rays)
        xp = namespace(rays)
        x, y, z = rays[..., 0], rays[..., 1], rays[..., 2]
        n = xp.norm2(x, y)
        theta = xp.atan2(n, z)
        n_safe = xp.where(n > 0, n, xp.ones_like(n))
        k = xp.where(n > 0, self.focal_px * theta / n_safe, xp.zeros_like(n))
        pix = xp.stack([x * k + self.principal_point[0], y * k + self.principal_point[1]], -1)
        return pix, theta <= self.max_theta_rad

    def scaled(self, factor: float) -> EquidistantCamera:
        return _scaled_pinhole_like(self, factor)

    def params_dict(self) -> dict[str, Any]:
        return {"focal_px": self.focal_px, "principal_point": list(self.principal_point)}


# ==================================================================================================
# Kannala-Brandt (OpenCV fisheye): theta_d = theta (1 + k1 theta^2 + k2 theta^4 + k3 theta^6 + k4 theta^8)
# ==================================================================================================
@dataclass(frozen=True)
class KannalaBrandtCamera(CameraModel):
    """Kannala-Brandt / OpenCV `cv2.fisheye` model without skew. focal (fx, fy), principal point (cx, cy)
    as (col, row), distortion k = (k1, k2, k3, k4). Valid up to max_fov/2, where theta_d must increase."""

    focal_px: tuple[float, float] = (200.0, 200.0)
    principal_point: tuple[float, float] = (0.0, 0.0)
    k: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 0.0)
    newton_iters: int = 20

    model_name: ClassVar[str] = "kannala_brandt"

    def __post_init__(self) -> None:
        if not (self.focal_px[0] > 0 and self.focal_px[1] > 0):
            raise CameraError(f"kannala_brandt: focal_px must be > 0, got {self.focal_px}")
        t = np.linspace(0, self.max_theta_rad, 2000)
        if np.any(np.diff(self._theta_d(t, np)) <= 0):
            raise CameraError(
                "kannala_brandt: theta_d(theta) is not increasing up to max_fov/2; lower max_fov_deg or change k"
            )

    def _intrinsics(self):
        return self.focal_px[0], self.focal_px[1], self.principal_point[0], self.principal_point[1]

    def _theta_d(self, theta, xp):
        t2 = theta * theta
        k1, k2, k3, k4 = self.k
        return theta * (1 + t2 * (k1 + t2 * (k2 + t2 * (k3 + t2 * k4))))

    def _theta_d_prime(self, theta):
        t2 = theta * theta
        k1, k2, k3, k4 = self.k
        return 1 + t2 * (3 * k1 + t2 * (5 * k2 + t2 * (7 * k3 + t2 * 9 * k4)))

    def ray_to_pixel(self, rays):
        rays = as_float(rays)
        xp = namespace(rays)
        x, y, z = rays[..., 0], rays[..., 1], rays[..., 2]
        n = xp.norm2(x, y)
        theta = xp.atan2(n, z)
        td = self._theta_d(theta, xp)
        n_safe = xp.where(n > 0, n, xp.ones_like(n))
        k = xp.where(n > 0, td / n_safe, xp.zeros_like(n))
        fx, fy, cx, cy = self._intrinsics()
        pix = xp.stack([fx * x * k + cx, fy * y * k + cy], -1)
        return pix, theta <= self.max_theta_rad

    def pixel_to_ray(self, pix):
        pix = as_float(pix)
        xp = namespace(pix)
        fx, fy, cx, cy = self._intrinsics()
        mx = (pix[..., 0] - cx) / fx
        my = (pix[..., 1] - cy) / fy
        td = xp.norm2(mx, my)
        # Newton on theta_d(theta) = td, started at theta = td (exact for k = 0); clamped to the domain.
        theta_lim = self.max_theta_rad * 1.2 if self.max_theta_rad * 1.2 < math.pi else math.pi
        theta = xp.clip(td, 0.0, theta_lim)
        for _ in range(self.newton_iters):
            theta = theta - (self._theta_d(theta, xp) - td) / self._theta_d_prime(theta)
            theta = xp.clip(theta, 0.0, theta_lim)
        converged = xp.abs(self._theta_d(theta, xp) - td) < 1e-6 * (1 + td)
        td_safe = xp.where(td > 0, td, xp.ones_like(td))
        s = xp.where(td > 0, xp.sin(theta) / td_safe, xp.ones_like(td))
        rays = xp.stack([mx * s, my * s, xp.cos(theta)], -1)
        valid = (theta <= self.max_theta_rad) & converged
        return rays, valid

    def scaled(self, factor: float) -> KannalaBrandtCamera:
        return _scaled_pinhole_like(self, factor)

    def params_dict(self) -> dict[str, Any]:
        return {"focal_px": list(self.focal_px), "principal_point": list(self.principal_point), "k": list(self.k)}


# ==================================================================================================
# Double sphere (Usenko, Demmel, Cremers 2018)
# ==================================================================================================
@dataclass(frozen=True)
class DoubleSphereCamera(CameraModel):
    """Double-sphere model: focal (fx, fy), principal point (cx, cy) as (col, row), xi, alpha in [0, 1].

    Its projection is defined for z > -w2 * |p|; a max_fov beyond that domain is rejected.
    """

    focal_px: tuple[float, float] = (150.0, 150.0)
    principal_point: tuple[float, float] = (0.0, 0.0)
    xi: float = -0.2
    alpha: float = 0.6

    model_name: ClassVar[str] = "double_sphere"

    def __post_init__(self) -> None:
        if not (self.focal_px[0] > 0 and self.focal_px[1] > 0):
            raise CameraError(f"double_sphere: focal_px must be > 0, got {self.focal_px}")
        if not 0.0 <= self.alpha <= 1.0:
            raise CameraError(f"double_sphere: alpha must be in [0, 1], got {self.alpha}")
        if self.max_theta_rad > self.domain_theta_rad() + 1e-12:
            raise CameraError(
                f"double_sphere: max_fov_deg {self.max_fov_deg} exceeds the model's domain "
                f"({2 * math.degrees(self.domain_theta_rad()):.2f} deg for xi={self.xi}, alpha={self.alpha})"
            )

    def _intrinsics(self):
        return self.focal_px[0], self.focal_px[1], self.principal_point[0], self.principal_point[1]

    def _w2(self) -> float:
        a, xi = self.alpha, self.xi
        w1 = a / (1 - a) if a <= 0.5 else (1 - a) / a
        return (w1 + xi) / math.sqrt(2 * w1 * xi + xi * xi + 1)

    def domain_theta_rad(self) -> float:
        """Largest angle from the axis inside the projection's domain z > -w2 |p|."""
        w2 = max(min(self._w2(), 1.0), -1.0)
        return math.acos(-w2)

    def ray_to_pixel(self, rays):
        rays = as_float(rays)
        xp = namespace(rays)
        x, y, z = rays[..., 0], rays[..., 1], rays[..., 2]
        d1 = xp.sqrt(x * x + y * y + z * z)
        zx = self.xi * d1 + z
        d2 = xp.sqrt(x * x + y * y + zx * zx)
        den = self.alpha * d2 + (1 - self.alpha) * zx
        in_domain = z > -self._w2() * d1
        den_safe = xp.where(in_domain & (den > 0), den, xp.ones_like(den))
        fx, fy, cx, cy = self._intrinsics()
        pix = xp.stack([fx * x / den_safe + cx, fy * y / den_safe + cy], -1)
        theta = xp.atan2(xp.norm2(x, y), z)
        return pix, in_domain & (den > 0) & (theta <= self.max_theta_rad)

    def pixel_to_ray(self, pix):
        pix = as_float(pix)
        xp = namespace(pix)
        fx, fy, cx, cy = self._intrinsics()
        a, xi = self.alpha, self.xi
        mx = (pix[..., 0] - cx) / fx
        my = (pix[..., 1] - cy) / fy
        r2 = mx * mx + my * my
        ok = r2 <= 1.0 / (2 * a - 1) if a > 0.5 else xp.ones_like(r2) > 0
        r2c = xp.where(ok, r2, xp.zeros_like(r2))
        mz = (1 - a * a * r2c) / (a * xp.sqrt(1 - (2 * a - 1) * r2c) + 1 - a)
        k = (mz * xi + xp.sqrt(mz * mz + (1 - xi * xi) * r2c)) / (mz * mz + r2c)
        rx, ry, rz = k * mx, k * my, k * mz - xi
        rays = _normalize(
            xp.where(ok, rx, xp.zeros_like(rx)),
            xp.where(ok, ry, xp.zeros_like(ry)),
            xp.where(ok, rz, xp.ones_like(rz)),
            xp,
        )
        theta = xp.arccos(xp.clip(rays[..., 2], -1.0, 1.0))
        return rays, ok & (theta <= self.max_theta_rad)

    def scaled(self, factor: float) -> DoubleSphereCamera:
        return _scaled_pinhole_like(self, factor)

    def params_dict(self) -> dict[str, Any]:
        return {
            "focal_px": list(self.focal_px),
            "principal_point": list(self.principal_point),
            "xi": self.xi,
            "alpha": self.alpha,
        }


CAMERA_MODELS: dict[str, type[CameraModel]] = {
    cls.model_name: cls for cls in (OcamCamera, EquidistantCamera, KannalaBrandtCamera, DoubleSphereCamera)
}


def camera_from_params(model: str, image_size, max_fov_deg: float, params: dict[str, Any]) -> CameraModel:
    """Build a non-OCam camera from `params_dict()` output (used by the config reader)."""
    cls = CAMERA_MODELS.get(model)
    if cls is None:
        raise CameraError(f"unknown camera model {model!r}; expected one of {sorted(CAMERA_MODELS)}")
    kwargs: dict[str, Any] = {}
    for key, value in params.items():
        try:
            kwargs[key] = tuple(float(v) for v in value) if isinstance(value, list | tuple) else float(value)
        except (TypeError, ValueError):
            raise CameraError(
                f"{model}: parameter {key!r}: expected a number or a list of numbers, got {value!r}"
            ) from None
        vals = kwargs[key] if isinstance(kwargs[key], tuple) else (kwargs[key],)
        if not all(math.isfinite(v) for v in vals):
            raise CameraError(f"{model}: parameter {key!r}: expected finite numbers, got {value!r}")
        if key == "newton_iters":
            kwargs[key] = int(kwargs[key])
    if cls is OcamCamera and "center" in kwargs:
        kwargs["center_rc"] = kwargs.pop("center")
    try:
        return cls(image_size=(int(image_size[0]), int(image_size[1])), max_fov_deg=float(max_fov_deg), **kwargs)
    except TypeError as exc:
        raise CameraError(f"{model}: bad parameters {sorted(params)}: {exc}") from None


__all__ = [
    "CameraError",
    "CameraModel",
    "OcamCamera",
    "EquidistantCamera",
    "KannalaBrandtCamera",
    "DoubleSphereCamera",
    "CAMERA_MODELS",
    "camera_from_params",
    "fit_inv_poly",
    "fit_poly",
]
