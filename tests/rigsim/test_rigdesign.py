"""Rig-design geometry (rigsim.rigdesign) against closed forms."""

from __future__ import annotations

import numpy as np

from rigsim import load_rig, rigdesign


def test_pair_geometry_closed_form():
    """Two cameras at +-b/2 on X, point straight ahead (+Z) at range 1/rho: angle 2 atan(b rho / 2) and
    sensitivity d(angle)/d(rho) = b / (1 + (b rho / 2)^2)."""
    b = 0.8
    centres = np.array([[-b / 2, 0, 0], [b / 2, 0, 0]])
    rho = np.array([0.05, 0.2, 0.5])
    dirs = np.broadcast_to([0.0, 0.0, 1.0], (3, 3))
    angle, sens = rigdesign.pair_geometry(centres, dirs, rho, [(0, 1)])
    np.testing.assert_allclose(angle[0], 2 * np.arctan(b * rho / 2), rtol=1e-12)
    np.testing.assert_allclose(sens[0], b / (1 + (b * rho / 2) ** 2), rtol=1e-12)
    # along the baseline nothing triangulates (rho small enough for the point to be beyond both cameras)
    a2, s2 = rigdesign.pair_geometry(centres, np.array([[1.0, 0, 0]]), np.array([0.1]), [(0, 1)])
    assert a2[0, 0] < 1e-9 and s2[0, 0] < 1e-9


def test_back_to_back_preset_faces_front_and_back():
    cfg = rigdesign.back_to_back(fov_deg=200.0, separation_m=0.4)
    rig = cfg.rig
    np.testing.assert_allclose(rig.centres_m(), [[0, -0.2, 0], [0, 0.2, 0]], atol=1e-12)
    axes = [p.rotation @ [0, 0, 1] for p in rig.poses]
    np.testing.assert_allclose(axes, [[0, 0, 1], [0, 0, -1]], atol=1e-12)


def test_rig_cost_counts_pixels_and_lenses():
    cost = rigdesign.rig_cost(load_rig("omnimvs-urban"))
    assert cost["cameras"] == 4 and cost["pixels"] == 4 * 768 * 800
    assert 0 < cost["valid_pixels"] < cost["pixels"]
    assert cost["max_fov_deg"] == [220.0]


def test_weighted_quantile_by_hand():
    values = np.array([1.0, 2.0, 3.0, np.nan])
    weights = np.array([1.0, 1.0, 2.0, 5.0])
    # cumulative weights 1, 2, 4 (the NaN left out): the first value whose cumulative weight reaches q * 4
    assert rigdesign.weighted_quantile(values, weights, 0.5) == 2.0
    assert rigdesign.weighted_quantile(values, weights, 0.75) == 3.0
    assert rigdesign.weighted_quantile(values, weights, 0.25) == 1.0
    assert rigdesign.weighted_quantile(np.array([np.nan]), np.array([1.0]), 0.5) is None
