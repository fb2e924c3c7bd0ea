"""Inverse depth and index: spec 6.1-6.3 constants and GT cleaning edge cases."""

from __future__ import annotations

import numpy as np
import pytest

from rigsim import (
    EPS,
    InverseDepthIndex,
    crop_gt_rows,
    gt_index_and_valid,
    invdepth_to_range,
    range_to_invdepth,
)


@pytest.mark.parametrize(
    "min_depth, step, n",
    [(1.65, 0.0031730921783277794, 192), (0.5, 0.010471204188481674, 192), (0.55, 0.009519276534983339, 193)],
)
def test_constants_spec_6_1(min_depth, step, n):
    idx = InverseDepthIndex(min_depth)
    assert idx.step == step  # bit-exact
    assert len(idx.hypotheses) == n
    assert idx.min_invdepth == EPS == 2.220446049250313e-16
    assert len(idx.sweep_invdepths()) == 96
    np.testing.assert_array_equal(idx.sweep_invdepths(), idx.hypotheses[0:192:2])


def test_index_endpoints():
    idx = InverseDepthIndex(1.65)
    assert idx.invdepth_to_index(EPS) == 0.0
    assert idx.index_to_invdepth(191) == pytest.approx(1 / 1.65, rel=1e-14)
    # spec A.4: sphere 10 = index 20 has radius 15.7575 m
    assert 1 / idx.hypotheses[20] == pytest.approx(15.7575, abs=1e-4)
    x = np.linspace(0, 191, 50)
    np.testing.assert_allclose(idx.invdepth_to_index(idx.index_to_invdepth(x)), x, atol=1e-11)


def test_range_invdepth_pair():
    r = np.array([2.0, 0.0, np.inf, np.nan, -1.0])
    inv, valid = range_to_invdepth(r)
    assert valid.tolist() == [True, False, False, False, False]
    assert inv[0] == 0.5 and (inv[~valid] == 0).all()
    back, vb = invdepth_to_range(inv)
    assert back[0] == 2.0 and vb.tolist() == valid.tolist()


def test_gt_index_is_float32_like_the_reference():
    idx = InverseDepthIndex(1.65)
    gt = np.full((20, 30), 0.1, np.float32)
    g, valid = gt_index_and_valid(gt, idx)
    assert g.dtype == np.float32 and valid.all()
    assert g[0, 0] == np.float32((np.float32(0.1) - EPS) / idx.step)


def _gt_with(values: list[tuple[slice, slice, float]], shape=(40, 40), base=0.2) -> np.ndarray:
    gt = np.full(shape, base, np.float32)
    for rows, cols, v in values:
        gt[rows, cols] = v
    return gt


def test_holes_of_4_are_filled_holes_of_5_are_not():
    idx = InverseDepthIndex(1.65)
    gt = _gt_with([(slice(5, 9), slice(5, 9), 0.0), (slice(20, 25), slice(20, 25), 0.0)])
    g, valid = gt_index_and_valid(gt, idx)
    assert (g[5:9, 5:9] == -1).all() and not valid[5:9, 5:9].any()  # 4x4 hole -> filled, invalid
    assert (g[20:25, 20:25] < 0).all() and not valid[20:25, 20:25].any()  # 5x5 zero sky: index < 0, invalid
    assert (g[20:25, 20:25] != -1).all()  # ... and not marked as a hole


def test_tiny_positive_sky_counts_as_index_zero_unless_a_hole():
    idx = InverseDepthIndex(1.65)
    gt = _gt_with([(slice(5, 9), slice(5, 9), 1e-10), (slice(20, 26), slice(20, 26), 1e-10)])
    g, valid = gt_index_and_valid(gt, idx)
    assert not valid[5:9, 5:9].any()  # a 4x4 far region is a hole
    assert valid[20:26, 20:26].all() and np.all(g[20:26, 20:26] < 1e-6)  # 6x6 sky: scored at index ~0


def test_border_pixels_are_never_holes():
    idx = InverseDepthIndex(1.65)
    gt = _gt_with([(slice(0, 2), slice(10, 12), 1e-10), (slice(10, 12), slice(38, 40), 1e-10)])
    g, valid = gt_index_and_valid(gt, idx)
    assert valid[0:2, 10:12].all() and valid[10:12, 38:40].all()


def test_nan_inf_and_too_close_are_invalid():
    idx = InverseDepthIndex(1.65)
    n = idx.num_invdepth
    too_close = np.float32(EPS + (n + 0.5) * idx.step)
    just_ok = np.float32(EPS + (n - 0.01) * idx.step)
    gt = _gt_with(
        [
            (slice(30, 31), slice(30, 31), np.nan),
            (slice(30, 31), slice(33, 34), np.inf),
            (slice(33, 34), slice(30, 31), too_close),
            (slice(33, 34), slice(33, 34), just_ok),
        ]
    )
    g, valid = gt_index_and_valid(gt, idx)
    assert not valid[30, 30] and not valid[30, 33] and not valid[33, 30]
    assert valid[33, 33]  # upper bound is N = 192, not 191


def test_crop_rows_spec_a5():
    for h_gt, start in [(160, 0), (320, 80), (321, 80), (360, 100)]:
        gt = np.arange(h_gt, dtype=np.float32)[:, None].repeat(4, 1)
        assert crop_gt_rows(gt, 160)[0, 0] == start
    with pytest.raises(ValueError, match="fewer"):
        crop_gt_rows(np.zeros((100, 4)), 160)
