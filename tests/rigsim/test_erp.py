"""ERP grid: spec 4.3 and appendix A.1, inverse mapping, solid angles."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from rigsim import ERP_PRESETS, ErpGrid

A1 = [  # (row, col) -> unit ray, spec appendix A.1 (160 x 640, 45 deg)
    ((0, 0), (0, -0.707107, -0.707107)),
    ((0, 320), (0, -0.707107, 0.707107)),
    ((79, 320), (0, -0.004940, 0.999988)),
    ((80, 320), (0, 0.004940, 0.999988)),
    ((79, 160), (-0.999988, -0.004940, 0)),
    ((159, 480), (0.707107, 0.707107, 0)),
    ((40, 100), (-0.768961, -0.380400, -0.513804)),
]


def test_legacy_rays_match_spec_a1():
    dirs = ERP_PRESETS["legacy"].directions()
    for (r, c), exp in A1:
        np.testing.assert_allclose(dirs[r, c], exp, atol=1e-6)


def test_spec_formula_theta_form_agrees():
    """Spec 4.3 gives two forms; the theta form must agree with ours on the whole grid."""
    g = ErpGrid(160, 640, 45.0)
    c = np.arange(640)[None, :]
    r = np.arange(160)[:, None]
    theta = math.pi * (c - 320) / 320 + math.pi / 2
    phi = math.radians(45) * (r - 79.5) / 79.5
    ref = np.stack(np.broadcast_arrays(-np.cos(phi) * np.cos(theta), np.sin(phi), np.cos(phi) * np.sin(theta)), -1)
    np.testing.assert_allclose(g.directions(), ref, atol=1e-15)


def test_full_sphere_preset_reaches_the_poles():
    g = ERP_PRESETS["full"]
    assert g.shape == (320, 640)
    d = g.directions()
    np.testing.assert_allclose(d[0, :, 1], -1.0, atol=1e-12)  # row 0 looks up (-Y)
    np.testing.assert_allclose(d[-1, :, 1], 1.0, atol=1e-12)


@pytest.mark.parametrize("grid", [ErpGrid(160, 640, 45.0), ErpGrid(320, 640, 90.0), ErpGrid(37, 91, 60.0)])
def test_solid_angles(grid):
    sa = grid.solid_angle_sr()
    lo = -grid.phi_max_rad - grid.row_spacing_rad / 2
    hi = grid.phi_max_rad + grid.row_spacing_rad / 2
    expected = 2 * math.pi * (math.sin(min(hi, math.pi / 2)) - math.sin(max(lo, -math.pi / 2)))
    assert sa.sum() == pytest.approx(expected, rel=1e-12)
    assert (sa > 0).all()


def test_full_sphere_solid_angle_is_4pi():
    assert ERP_PRESETS["full"].solid_angle_sr().sum() == pytest.approx(4 * math.pi, rel=1e-12)


@settings(max_examples=300, deadline=None)
@given(col=st.floats(0, 639.999), row=st.floats(0, 159))
def test_dir_pixel_roundtrip(col, row):
    g = ERP_PRESETS["legacy"]
    d = g.pixel_to_dir(np.array([col, row]))
    pix, valid = g.dir_to_pixel(d * 5.0)
    assert valid
    dc = (pix[0] - col + 320) % 640 - 320  # periodic columns
    assert abs(dc) < 1e-9 and abs(pix[1] - row) < 1e-9


def test_outside_latitudes_are_invalid():
    g = ERP_PRESETS["legacy"]
    _, valid = g.dir_to_pixel(np.array([[0.0, -1.0, 0.0], [0.0, 0.0, 1.0]]))
    assert valid.tolist() == [False, True]


def test_parse():
    assert ErpGrid.parse("legacy") == ErpGrid(160, 640, 45.0)
    assert ErpGrid.parse("320x640") == ErpGrid(320, 640, 90.0)
    assert ErpGrid.parse("160x640") == ErpGrid(160, 640, 45.0)
    assert ErpGrid.parse("100x400@30") == ErpGrid(100, 400, 30.0)
    with pytest.raises(ValueError, match="HxW"):
        ErpGrid.parse("big")


# -- rigsim.erp.resample: values on known fields --------------------------------------------------------
RESAMPLE_GRIDS = [
    (ErpGrid(64, 128, 90.0), ErpGrid(32, 64, 45.0)),
    (ErpGrid(40, 80, 45.0), ErpGrid(160, 640, 45.0)),
    (ERP_PRESETS["full"], ERP_PRESETS["legacy"]),
    (ErpGrid(33, 90, 60.0), ErpGrid(20, 77, 59.0)),
]


@pytest.mark.parametrize("method", ["nearest", "bilinear"])
@pytest.mark.parametrize("src, dst", RESAMPLE_GRIDS)
def test_resample_keeps_a_constant_field(src, dst, method):
    from rigsim.erp import resample

    out = resample(np.full(src.shape, 0.25, np.float32), src, dst, method)
    assert out.dtype == np.float32 and out.shape == dst.shape
    np.testing.assert_array_equal(out, np.float32(0.25))  # dst lies inside src's latitudes here


def test_resample_linear_in_longitude_across_the_seam():
    """A field linear in longitude, f = cos(lambda) + 2 sin(lambda), is smooth across the 0/360 seam; bilinear
    resampling reproduces it to the interpolation error, including at the columns next to the seam."""
    from rigsim.erp import resample

    src, dst = ErpGrid(32, 256, 90.0), ErpGrid(16, 100, 45.0)
    lam = src.longitudes_rad()
    field = np.broadcast_to(np.cos(lam) + 2 * np.sin(lam), src.shape).astype(np.float32)
    out = resample(field, src, dst, "bilinear")
    want = np.broadcast_to(np.cos(dst.longitudes_rad()) + 2 * np.sin(dst.longitudes_rad()), dst.shape)
    step = 2 * math.pi / src.width
    np.testing.assert_allclose(out, want, atol=3 * step**2)  # 0.5 * |f''| (<= sqrt 5) * step^2 / 4, with margin
    # a field that is exactly the column index modulo the seam: nearest gives the nearest source column
    cols = np.broadcast_to(np.arange(src.width, dtype=np.float32), src.shape)
    nearest = resample(cols, src, ErpGrid(16, 256, 45.0), "nearest")
    np.testing.assert_array_equal(nearest, cols[:16])  # same longitudes: every column maps onto itself


def test_resample_propagates_nan_and_marks_uncovered_latitudes():
    """Rows of src and dst are both 4.5 deg apart (dst row 10 + j is src row j); dst has twice the columns
    (dst column 2c is src column c, 2c + 1 lies half-way, and column 79 half-way across the seam)."""
    from rigsim.erp import resample

    src, dst = ErpGrid(21, 40, 45.0), ErpGrid(41, 80, 90.0)
    values = np.ones(src.shape, np.float32)
    values[10, 5] = np.nan
    values[4, 0] = np.inf  # any non-finite source value makes the pixels it feeds NaN (column 0: the seam)
    lat = np.degrees(dst.latitudes_rad())
    covered = (np.abs(lat) <= 45.0 + 0.5 * 90.0 / 20)[:, None]  # src's rows and their half-pixel margin
    assert covered.sum() == 21
    for method in ("nearest", "bilinear"):
        out = resample(values, src, dst, method)
        assert np.isnan(out[~covered[:, 0]]).all(), method
        bad = np.zeros(dst.shape, bool)
        if method == "nearest":  # the nearest source column of a half-way column is either neighbour
            bad[20, 10] = bad[14, 0] = True
            got = np.isnan(out) & covered
            assert got[20, 10] and got[14, 0] and got.sum() <= 6, np.argwhere(got)
        else:  # half-way columns mix both neighbours, across the seam too
            bad[20, 9:12] = bad[14, [79, 0, 1]] = True
            np.testing.assert_array_equal(np.isnan(out) & covered, bad)
        np.testing.assert_array_equal(out[covered & ~np.isnan(out)], np.float32(1.0))
