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

    def domain_theta_rad(self) -> float:
        """Largest angle from the optical axis (radians) that the model's parameters can serve: the projection
        is defined and one-to-one up to there. pi for a model defined everywhere but straight backwards."""
        return math.pi

    def fov_limit_deg(self) -> float:
        """Largest full field of view, degrees, that these parameters reach (2 domain_theta, at most 359): the
        calibration importers clamp `max_fov_deg` to it and say so (rigsim.calib)."""
        return min(359.0, 2.0 * math.degrees(self.domain_theta_rad()))

    def radial_profile(self, theta_rad: np.ndarray) -> np.ndarray:
        """Distance in pixels from the distortion centre for rays at `theta_rad` from the axis (x-axis)."""
        rays = np.stack([np.sin(theta_rad), np.zeros_like(theta_rad), np.cos(theta_rad)], axis=-1)
        pix, _ = self.ray_to_pixel(rays)
        c0, _ = self.ray_to_pixel(np.array([0.0, 0.0, 1.0]))
        return np.hypot(pix[..., 0] - c0[0], pix[..., 1] - c0[1])


def _normalize(x, y, z, xp):
    n = xp.sqrt(x * x + y * y + z * z)
    return xp.stack([x / n, y / n, z / n], -1)


def _ray_xyz(rays):
    """Camera-frame rays or points (..., 3) as floats: their array namespace and the x, y, z components."""
    rays = as_float(rays)
    return namespace(rays), rays[..., 0], rays[..., 1], rays[..., 2]


class _FocalPairModel:
    """Models with `focal_px` (fx, fy) and `principal_point` (cx, cy) in pixels; the pinhole part they share."""

    def _intrinsics(self):
        return self.focal_px[0], self.focal_px[1], self.principal_point[0], self.principal_point[1]

    def _normalized(self, pix):
        """Pixels (..., 2) as (col, row) -> their namespace and the normalized image coordinates (mx, my)."""
        pix = as_float(pix)
        fx, fy, cx, cy = self._intrinsics()
        return namespace(pix), (pix[..., 0] - cx) / fx, (pix[..., 1] - cy) / fy

    def scaled(self, factor: float):
        return _scaled_pinhole_like(self, factor)

    def _pinhole_params(self) -> dict[str, Any]:
        """The pinhole part of `params_dict`, in its order."""
        return {"focal_px": list(self.focal_px), "principal_point": list(self.principal_point)}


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
        xp, x, y, z = _ray_xyz(rays)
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

    def domain_theta_rad(self) -> float:
        """The angle alpha(rho) = atan2(rho, -f(rho)) reaches where it stops increasing, searched out to twice the
        image diagonal (OCamCalib's polynomial is fitted inside the image; beyond it is extrapolation)."""
        c, d, e = self.affine
        rho_max = 2.0 * math.hypot(self.height, self.width) * max(1.0, abs(c), 1.0 / abs(c - d * e))
        rho = np.linspace(0.0, rho_max, 20001)
        alpha = np.arctan2(rho, -np.polynomial.polynomial.polyval(rho, self.poly))
        bad = np.nonzero(np.diff(alpha) <= 0)[0]
        return float(alpha[bad[0]] if bad.size else alpha[-1])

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


_OCAM_FIT_MAX_DEGREE = 22
"""Highest degree of the forward polynomial fitted by `to_ocam` (UCM/EUCM/Mei near 220 deg need about 18)."""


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
    for deg in range(2, _OCAM_FIT_MAX_DEGREE + 1):
        if (deg + 1) * math.log10(float(scale)) > 300:  # a lens reaching huge radii (a pinhole near 180 deg)
            break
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
            f"{cam.model_name}: no OCam polynomial up to degree {_OCAM_FIT_MAX_DEGREE} fits within {tol_px} px (best {best_err:.3g} px)"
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
        xp, x, y, z = _ray_xyz(rays)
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
class KannalaBrandtCamera(_FocalPairModel, CameraModel):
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

    def _theta_d(self, theta, xp):
        t2 = theta * theta
        k1, k2, k3, k4 = self.k
        return theta * (1 + t2 * (k1 + t2 * (k2 + t2 * (k3 + t2 * k4))))

    def _theta_d_prime(self, theta):
        t2 = theta * theta
        k1, k2, k3, k4 = self.k
        return 1 + t2 * (3 * k1 + t2 * (5 * k2 + t2 * (7 * k3 + t2 * 9 * k4)))

    def domain_theta_rad(self) -> float:
        """Where theta_d(theta) stops increasing (searched up to pi): beyond, two rays share a pixel."""
        t = np.linspace(0.0, math.pi, 20001)
        bad = np.nonzero(self._theta_d_prime(t) <= 0)[0]
        return float(t[bad[0]] if bad.size else math.pi)

    def ray_to_pixel(self, rays):
        xp, x, y, z = _ray_xyz(rays)
        n = xp.norm2(x, y)
        theta = xp.atan2(n, z)
        td = self._theta_d(theta, xp)
        n_safe = xp.where(n > 0, n, xp.ones_like(n))
        k = xp.where(n > 0, td / n_safe, xp.zeros_like(n))
        fx, fy, cx, cy = self._intrinsics()
        pix = xp.stack([fx * x * k + cx, fy * y * k + cy], -1)
        return pix, theta <= self.max_theta_rad

    def pixel_to_ray(self, pix):
        xp, mx, my = self._normalized(pix)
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

    def params_dict(self) -> dict[str, Any]:
        return {**self._pinhole_params(), "k": list(self.k)}


# ==================================================================================================
# Double sphere (Usenko, Demmel, Cremers 2018)
# ==================================================================================================
@dataclass(frozen=True)
class DoubleSphereCamera(_FocalPairModel, CameraModel):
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

    def _w2(self) -> float:
        a, xi = self.alpha, self.xi
        w1 = a / (1 - a) if a <= 0.5 else (1 - a) / a
        return (w1 + xi) / math.sqrt(2 * w1 * xi + xi * xi + 1)

    def domain_theta_rad(self) -> float:
        """Largest angle from the axis inside the projection's domain z > -w2 |p|."""
        w2 = max(min(self._w2(), 1.0), -1.0)
        return math.acos(-w2)

    def ray_to_pixel(self, rays):
        xp, x, y, z = _ray_xyz(rays)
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
        xp, mx, my = self._normalized(pix)
        a, xi = self.alpha, self.xi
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

    def params_dict(self) -> dict[str, Any]:
        return {
            **self._pinhole_params(),
            "xi": self.xi,
            "alpha": self.alpha,
        }


# ==================================================================================================
# Unified (UCM) and enhanced unified (EUCM) models (Usenko, Demmel, Cremers 2018, sections 3.2-3.3)
# ==================================================================================================
def _check_focal(name: str, focal_px) -> None:
    if not (len(focal_px) == 2 and focal_px[0] > 0 and focal_px[1] > 0):
        raise CameraError(f"{name}: focal_px must be two focal lengths > 0 in pixels, got {focal_px}")


def _check_fov(cam: CameraModel) -> None:
    """Refuse a max_fov beyond the angle the parameters reach (`domain_theta_rad`)."""
    if cam.max_theta_rad > cam.domain_theta_rad() + 1e-12:
        raise CameraError(
            f"{cam.model_name}: max_fov_deg {cam.max_fov_deg} exceeds what the parameters reach "
            f"({2 * math.degrees(cam.domain_theta_rad()):.2f} deg, {cam.params_dict()})"
        )


def _unified_w(alpha: float) -> float:
    """The domain bound w of UCM/EUCM (Usenko et al. 2018): a point is projected iff z > -w d."""
    return alpha / (1 - alpha) if alpha <= 0.5 else (1 - alpha) / alpha


def _eucm_project(cam, rays, alpha: float, beta: float):
    xp, x, y, z = _ray_xyz(rays)
    d = xp.sqrt(beta * (x * x + y * y) + z * z)
    den = alpha * d + (1 - alpha) * z
    in_domain = (z > -_unified_w(alpha) * d) & (den > 0)
    den_safe = xp.where(in_domain, den, xp.ones_like(den))
    fx, fy, cx, cy = cam._intrinsics()
    pix = xp.stack([fx * x / den_safe + cx, fy * y / den_safe + cy], -1)
    theta = xp.atan2(xp.norm2(x, y), z)
    return pix, in_domain & (theta <= cam.max_theta_rad)


def _eucm_unproject(cam, pix, alpha: float, beta: float):
    xp, mx, my = cam._normalized(pix)
    r2 = mx * mx + my * my
    if alpha > 0.5:  # pixels beyond the image of the domain boundary have no ray
        ok = r2 <= 1.0 / (beta * (2 * alpha - 1))
    else:
        ok = xp.ones_like(r2) > 0
    r2c = xp.where(ok, r2, xp.zeros_like(r2))
    mz = (1 - beta * alpha * alpha * r2c) / (alpha * xp.sqrt(1 - (2 * alpha - 1) * beta * r2c) + 1 - alpha)
    rays = _normalize(
        xp.where(ok, mx, xp.zeros_like(mx)), xp.where(ok, my, xp.zeros_like(my)), xp.where(ok, mz, xp.ones_like(mz)), xp
    )
    theta = xp.atan2(xp.norm2(rays[..., 0], rays[..., 1]), rays[..., 2])
    return rays, ok & (theta <= cam.max_theta_rad)


def _eucm_domain_theta(alpha: float, beta: float) -> float:
    """Angle from the axis where z = -w d (d = sqrt(beta (x^2 + y^2) + z^2)): tan^2 = (1 - w^2) / (w^2 beta)."""
    w = _unified_w(alpha)
    return math.pi - math.atan2(math.sqrt(max(0.0, 1 - w * w)), w * math.sqrt(beta))


@dataclass(frozen=True)
class UnifiedCamera(_FocalPairModel, CameraModel):
    """Unified camera model (UCM, Geyer-Daniilidis / Mei without distortion) in Usenko's alpha form:
    u = fx x / (alpha d + (1 - alpha) z) + cx with d = |p|; alpha in [0, 1) (0 is a pinhole).
    Mei's xi form is xi = alpha / (1 - alpha), gamma = f / (1 - alpha) (see MeiCamera)."""

    focal_px: tuple[float, float] = (150.0, 150.0)
    principal_point: tuple[float, float] = (0.0, 0.0)
    alpha: float = 0.6

    model_name: ClassVar[str] = "ucm"

    def __post_init__(self) -> None:
        _check_focal(self.model_name, self.focal_px)
        if not 0.0 <= self.alpha < 1.0:
            raise CameraError(f"ucm: alpha must be in [0, 1), got {self.alpha}")
        _check_fov(self)

    def domain_theta_rad(self) -> float:
        return _eucm_domain_theta(self.alpha, 1.0)

    def ray_to_pixel(self, rays):
        return _eucm_project(self, rays, self.alpha, 1.0)

    def pixel_to_ray(self, pix):
        return _eucm_unproject(self, pix, self.alpha, 1.0)

    def params_dict(self) -> dict[str, Any]:
        return {**self._pinhole_params(), "alpha": self.alpha}


@dataclass(frozen=True)
class EnhancedUnifiedCamera(_FocalPairModel, CameraModel):
    """Enhanced unified camera model (EUCM, Khomutenko et al. 2016): UCM with d = sqrt(beta (x^2 + y^2) + z^2);
    alpha in [0, 1), beta > 0 (beta = 1 is UCM)."""

    focal_px: tuple[float, float] = (150.0, 150.0)
    principal_point: tuple[float, float] = (0.0, 0.0)
    alpha: float = 0.6
    beta: float = 1.0

    model_name: ClassVar[str] = "eucm"

    def __post_init__(self) -> None:
        _check_focal(self.model_name, self.focal_px)
        if not 0.0 <= self.alpha < 1.0:
            raise CameraError(f"eucm: alpha must be in [0, 1), got {self.alpha}")
        if not self.beta > 0:
            raise CameraError(f"eucm: beta must be > 0, got {self.beta}")
        _check_fov(self)

    def domain_theta_rad(self) -> float:
        return _eucm_domain_theta(self.alpha, self.beta)

    def ray_to_pixel(self, rays):
        return _eucm_project(self, rays, self.alpha, self.beta)

    def pixel_to_ray(self, pix):
        return _eucm_unproject(self, pix, self.alpha, self.beta)

    def params_dict(self) -> dict[str, Any]:
        return {
            **self._pinhole_params(),
            "alpha": self.alpha,
            "beta": self.beta,
        }


# ==================================================================================================
# Mei (unified projection + radial-tangential distortion): Kalibr omni-radtan, cv2.omnidir; xi = 0 is
# Kalibr's pinhole-radtan (OpenCV's k1, k2, p1, p2 model)
# ==================================================================================================
@dataclass(frozen=True)
class MeiCamera(_FocalPairModel, CameraModel):
    """Mei & Rives 2007, as `cv2.omnidir` (without skew) and Kalibr `omni-radtan`: a ray p goes to the unit
    sphere, is seen from (0, 0, -xi): m = (x, y) / (z + xi |p|), then radial-tangential distortion
    m_d = m (1 + k1 r^2 + k2 r^4) + (2 p1 m_x m_y + p2 (r^2 + 2 m_x^2), p1 (r^2 + 2 m_y^2) + 2 p2 m_x m_y), and
    pixel = (fx m_d,x + cx, fy m_d,y + cy). xi >= 0 (xi = 0: a pinhole with radtan distortion, < 180 deg).
    The inverse undoes the distortion by Newton's method (`newton_iters` steps)."""

    focal_px: tuple[float, float] = (300.0, 300.0)
    principal_point: tuple[float, float] = (0.0, 0.0)
    xi: float = 1.0
    k: tuple[float, float] = (0.0, 0.0)
    p: tuple[float, float] = (0.0, 0.0)
    newton_iters: int = 20

    model_name: ClassVar[str] = "mei"

    def __post_init__(self) -> None:
        _check_focal(self.model_name, self.focal_px)
        if not self.xi >= 0:
            raise CameraError(f"mei: xi must be >= 0, got {self.xi}")
        if len(self.k) != 2 or len(self.p) != 2:
            raise CameraError(f"mei: k must be (k1, k2) and p (p1, p2), got k={self.k}, p={self.p}")
        _check_fov(self)

    def _w(self) -> float:
        return min(self.xi, 1.0 / self.xi) if self.xi > 0 else 0.0

    def _sphere_domain_theta(self) -> float:
        return math.acos(-self._w())

    def domain_theta_rad(self) -> float:
        """The sphere model's domain (z > -w |p|, w = min(xi, 1/xi)), shortened to where the distorted radius
        stops increasing along any of 32 azimuths (radtan distortion folding back)."""
        dom = self._sphere_domain_theta()
        theta = np.linspace(0.0, dom, 4001)[:-1]
        phi = np.linspace(-math.pi, math.pi, 32, endpoint=False)[:, None]
        x, y, z = np.sin(theta) * np.cos(phi), np.sin(theta) * np.sin(phi), np.broadcast_to(np.cos(theta), (32, 4000))
        zs = z + self.xi
        dx, dy = self._distort(x / zs, y / zs)
        radius = np.hypot(dx, dy)
        bad = np.nonzero((np.diff(radius, axis=1) <= 0).any(axis=0))[0]
        return float(theta[bad[0]] if bad.size else dom)

    def _distort(self, mx, my):
        k1, k2 = self.k
        p1, p2 = self.p
        r2 = mx * mx + my * my
        radial = 1 + r2 * (k1 + r2 * k2)
        dx = mx * radial + 2 * p1 * mx * my + p2 * (r2 + 2 * mx * mx)
        dy = my * radial + p1 * (r2 + 2 * my * my) + 2 * p2 * mx * my
        return dx, dy

    def ray_to_pixel(self, rays):
        xp, x, y, z = _ray_xyz(rays)
        d = xp.sqrt(x * x + y * y + z * z)
        zs = z + self.xi * d
        in_domain = (z > -self._w() * d) & (zs > 0)
        zs_safe = xp.where(in_domain, zs, xp.ones_like(zs))
        dx, dy = self._distort(x / zs_safe, y / zs_safe)
        fx, fy, cx, cy = self._intrinsics()
        pix = xp.stack([fx * dx + cx, fy * dy + cy], -1)
        theta = xp.atan2(xp.norm2(x, y), z)
        return pix, in_domain & (theta <= self.max_theta_rad)

    def _undistort(self, dx, dy, xp):
        """Newton's method on the 2x2 radtan system, started at the distorted point; also says where it converged."""
        k1, k2 = self.k
        p1, p2 = self.p
        mx, my = dx, dy
        for _ in range(self.newton_iters):
            r2 = mx * mx + my * my
            radial = 1 + r2 * (k1 + r2 * k2)
            g = 2 * k1 + 4 * k2 * r2  # d(radial)/d(m) = g * m
            ex = mx * radial + 2 * p1 * mx * my + p2 * (r2 + 2 * mx * mx) - dx
            ey = my * radial + p1 * (r2 + 2 * my * my) + 2 * p2 * mx * my - dy
            j11 = radial + g * mx * mx + 2 * p1 * my + 6 * p2 * mx
            j12 = g * mx * my + 2 * p1 * mx + 2 * p2 * my
            j22 = radial + g * my * my + 6 * p1 * my + 2 * p2 * mx
            det = j11 * j22 - j12 * j12
            det = xp.where(xp.abs(det) > 1e-12, det, xp.ones_like(det))
            mx, my = mx - (j22 * ex - j12 * ey) / det, my - (j11 * ey - j12 * ex) / det
        ex, ey = self._distort(mx, my)
        tol = 1e-9 if str(dx.dtype).endswith("float64") else 2e-5  # float32 resolves about 1e-7 of |m|
        converged = xp.norm2(ex - dx, ey - dy) < tol * (1 + xp.norm2(dx, dy))
        return mx, my, converged

    def pixel_to_ray(self, pix):
        xp, dx, dy = self._normalized(pix)
        mx, my, converged = self._undistort(dx, dy, xp)
        r2 = mx * mx + my * my
        disc = 1 + (1 - self.xi * self.xi) * r2
        ok = converged & (disc >= 0) & xp.isfinite(r2)
        r2c = xp.where(ok, r2, xp.zeros_like(r2))
        factor = (self.xi + xp.sqrt(xp.where(ok, disc, xp.ones_like(disc)))) / (1 + r2c)
        rays = _normalize(
            xp.where(ok, factor * mx, xp.zeros_like(mx)),
            xp.where(ok, factor * my, xp.zeros_like(my)),
            xp.where(ok, factor - self.xi, xp.ones_like(mx)),
            xp,
        )
        theta = xp.atan2(xp.norm2(rays[..., 0], rays[..., 1]), rays[..., 2])
        # a pixel whose undistorted point lies beyond the sphere's one-to-one domain belongs to no ray
        return rays, ok & (theta <= self.max_theta_rad) & (theta < self._sphere_domain_theta())

    def to_ocam(self, tol_px: float = 1e-3) -> OcamCamera:
        """OCam is radially symmetric: the fit follows the radial part (p1 = p2 = 0). The exact model is what
        rigsim reads; the reference loaders, which read only OCam, miss the tangential terms."""
        return _fit_ocam_from_radial(replace(self, p=(0.0, 0.0)), float(tol_px))

    def params_dict(self) -> dict[str, Any]:
        return {
            **self._pinhole_params(),
            "xi": self.xi,
            "k": list(self.k),
            "p": list(self.p),
        }


# ==================================================================================================
# Field of view (Devernay & Faugeras 2001), as Usenko et al. 2018 section 3.5 and COLMAP's FOV
# ==================================================================================================
@dataclass(frozen=True)
class FovCamera(_FocalPairModel, CameraModel):
    """FOV model: the angle phi = atan2(2 r_u tan(w/2), z) (r_u = sqrt(x^2 + y^2)) gives the image radius
    r_d = phi / w in focal units; pixel = (fx r_d x / r_u + cx, fy r_d y / r_u + cy). w in (0, pi), radians.
    Defined for every direction but straight backwards."""

    focal_px: tuple[float, float] = (300.0, 300.0)
    principal_point: tuple[float, float] = (0.0, 0.0)
    w: float = 1.0

    model_name: ClassVar[str] = "fov"

    def __post_init__(self) -> None:
        _check_focal(self.model_name, self.focal_px)
        if not 0.0 < self.w < math.pi:
            raise CameraError(f"fov: w must be an angle in (0, pi) radians, got {self.w}")
        if self.max_fov_deg >= 360:
            raise CameraError(f"fov: max_fov_deg must be < 360, got {self.max_fov_deg}")

    def ray_to_pixel(self, rays):
        xp, x, y, z = _ray_xyz(rays)
        ru = xp.norm2(x, y)
        t2 = 2 * math.tan(self.w / 2)
        phi = xp.atan2(t2 * ru, z)
        ru_safe = xp.where(ru > 0, ru, xp.ones_like(ru))
        z_safe = xp.where(z > 0, z, xp.ones_like(z))
        k = xp.where(ru > 0, phi / (self.w * ru_safe), t2 / (self.w * z_safe))  # the on-axis limit
        fx, fy, cx, cy = self._intrinsics()
        pix = xp.stack([fx * k * x + cx, fy * k * y + cy], -1)
        theta = xp.atan2(ru, z)
        return pix, theta <= self.max_theta_rad

    def pixel_to_ray(self, pix):
        xp, mx, my = self._normalized(pix)
        rd = xp.norm2(mx, my)
        phi = rd * self.w
        ok = phi < math.pi
        t2 = 2 * math.tan(self.w / 2)
        rd_safe = xp.where(rd > 0, rd, xp.ones_like(rd))
        s = xp.where(rd > 0, xp.sin(phi) / (t2 * rd_safe), xp.ones_like(rd) * (self.w / t2))
        rays = _normalize(mx * s, my * s, xp.cos(phi), xp)
        theta = xp.atan2(xp.norm2(rays[..., 0], rays[..., 1]), rays[..., 2])
        return rays, ok & (theta <= self.max_theta_rad)

    def params_dict(self) -> dict[str, Any]:
        return {**self._pinhole_params(), "w": self.w}


CAMERA_MODELS: dict[str, type[CameraModel]] = {
    cls.model_name: cls
    for cls in (
        OcamCamera,
        EquidistantCamera,
        KannalaBrandtCamera,
        DoubleSphereCamera,
        UnifiedCamera,
        EnhancedUnifiedCamera,
        MeiCamera,
        FovCamera,
    )
}


def camera_from_params(
    model: str,
    image_size,
    max_fov_deg: float,
    params: Any,
    source: str = "<camera>",
    prefix: str = "params",
) -> CameraModel:
    """Build a camera from `params_dict()` output (the config reader's `params:` mapping) through the suite's one
    typed-config mechanism (`omnicore.typed.from_mapping` against the model's own frozen dataclass): every key
    must be a field of the model, with a value of its annotated type (a list of 4 numbers for `k`, ...); errors
    name `source` and the dotted key under `prefix`. `to_plain(camera)` (image_size and max_fov_deg aside) is
    the inverse."""
    from omnicore.typed import from_mapping

    cls = CAMERA_MODELS.get(model)
    if cls is None:
        raise CameraError(f"unknown camera model {model!r}; expected one of {sorted(CAMERA_MODELS)}")
    if not isinstance(params, dict):
        raise CameraError(f"{source}: config key '{prefix}': expected a mapping of {model} parameters, got {params!r}")
    data = dict(params)
    if cls is OcamCamera and "center" in data:
        data["center_rc"] = data.pop("center")
    for key in ("image_size", "max_fov_deg"):
        if key in data:
            raise CameraError(f"{source}: config key '{prefix}.{key}': given by the camera entry, not by {prefix}")
    for key, value in data.items():
        vals = value if isinstance(value, list | tuple) else [value]
        if any(isinstance(v, float) and not math.isfinite(v) for v in vals):
            raise CameraError(f"{source}: config key '{prefix}.{key}': expected finite numbers, got {value!r}")
    data.update(image_size=[int(image_size[0]), int(image_size[1])], max_fov_deg=float(max_fov_deg))
    return from_mapping(cls, data, source=source, prefix=prefix, error=CameraError)


__all__ = [
    "CameraError",
    "CameraModel",
    "OcamCamera",
    "EquidistantCamera",
    "KannalaBrandtCamera",
    "DoubleSphereCamera",
    "UnifiedCamera",
    "EnhancedUnifiedCamera",
    "MeiCamera",
    "FovCamera",
    "CAMERA_MODELS",
    "camera_from_params",
    "fit_inv_poly",
    "fit_poly",
]
