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
