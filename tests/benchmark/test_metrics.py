"""benchmark.metrics: hand-computed values, the reference's dtypes, and the GT edge cases of spec 5.4 / 6.3."""

import math

import numpy as np
import pytest

from benchmark.metrics import (
    FULL_METRICS,
    STRICT_ERROR_PCT,
    ErrorStats,
    index_error_pct,
    label_stats,
    legacy_metrics,
    mean_over_frames,
    pixel_terms,
)
from rigsim import EPS
from rigsim.invdepth import InverseDepthIndex, gt_index_and_valid


def reference_transcription(pred, gt, valid, n=192):
    """Spec 6.4 and 6.6 step by step, independently of benchmark.metrics (the dtypes are the point)."""
    pred, gt = pred.flatten(), gt.flatten()
    valid = valid.flatten().astype(bool) & ~np.isnan(pred)
    nvalid = float(np.sum(valid))
    error = np.abs(pred[valid] - gt[valid]) / n * 100
    return (
        np.sum(error > 1) / nvalid * 100,
        np.sum(error > 3) / nvalid * 100,
        np.sum(error > 5) / nvalid * 100,
        np.nanmean(error),
        np.sqrt(np.nanmean(error**2)),
    )


def terms_for(pred, gt, valid, weights=None, n=192):
    weights = np.ones(gt.shape) if weights is None else weights
    one = np.ones(gt.shape)
    return pixel_terms(pred, gt, valid, n, weights, one, one, np.zeros(gt.shape, bool))


def test_hand_computed_values():
    gt = np.array([[10.0, 20.0, 30.0, 40.0, 50.0, 60.0]], np.float32)
    pred = np.array([[10.0, 23.0, 22.0, 52.0, np.nan, 0.0]], np.float32)
    valid = np.array([[True, True, True, True, True, False]])
    m = legacy_metrics(pred, gt, valid)
    # |d index| = 0, 3, 8, 12 on the 4 scored pixels -> e = 0, 1.5625, 4.1667, 6.25 percent of N
    e = np.array([0, 3, 8, 12]) / 192 * 100
    assert m.count == 4
    assert m.gt1_pct == 75.0 and m.gt3_pct == 50.0 and m.gt5_pct == 25.0
    assert m.mae_pct == pytest.approx(e.mean(), rel=1e-6)
    assert m.rms_pct == pytest.approx(math.sqrt((e**2).mean()), rel=1e-6)
    assert m.mae_pct == pytest.approx(2.994791666, rel=1e-6)


def test_bit_exact_with_reference_dtypes():
    rng = np.random.default_rng(3)
    gt = (rng.random((40, 160)) * 190).astype(np.float32)
    pred = (gt + rng.normal(0, 4, gt.shape)).astype(np.float32)
    pred[rng.random(gt.shape) < 0.05] = np.nan
    valid = rng.random(gt.shape) > 0.1
    ours = legacy_metrics(pred, gt, valid).values()
    ref = reference_transcription(pred, gt, valid)
    assert all(a == b for a, b in zip(ours, ref)), (ours, ref)  # bitwise, not approximately
    # The error array is float32 with the reference's operation order (divide by N, then times 100).
    err = index_error_pct(pred, gt, 192)
    assert err.dtype == np.float32
    assert np.array_equal(err, np.abs(pred - gt) / 192 * 100, equal_nan=True)


def test_perfect_prediction_scores_zero_and_full_coverage():
    gt = np.linspace(0, 191, 64 * 8, dtype=np.float32).reshape(8, 64)
    valid = np.ones(gt.shape, bool)
    m = legacy_metrics(gt.copy(), gt, valid)
    assert m.values() == (0.0, 0.0, 0.0, 0.0, 0.0)
    s = label_stats(terms_for(gt.copy(), gt, valid), None)[0].metrics()
    assert s["coverage"] == 100.0 and s["MAE_strict"] == 0.0 and s["MAE_sa"] == 0.0


@pytest.mark.parametrize("shift", [1, 3, 6, 12])
def test_shift_by_known_indices(shift):
    gt = np.arange(0, 160, dtype=np.float32).reshape(4, 40)
    valid = np.ones(gt.shape, bool)
    m = legacy_metrics(gt + shift, gt, valid)
    e = 100 * shift / 192
    # Integer-valued float32 indices: the difference is exact, so is the error.
    assert m.mae_pct == pytest.approx(e, rel=1e-6) and m.rms_pct == pytest.approx(e, rel=1e-6)
    assert (m.gt1_pct, m.gt3_pct, m.gt5_pct) == tuple(100.0 if e > t else 0.0 for t in (1, 3, 5))


def test_nan_excluded_inf_not_covered_and_strict_counts_max_error():
    gt = np.full((1, 4), 50.0, np.float32)
    pred = np.array([[50.0, np.nan, np.inf, 53.0]], np.float32)
    valid = np.ones(gt.shape, bool)
    m = legacy_metrics(pred, gt, valid)
    assert m.count == 3  # NaN excluded exactly as the reference; inf would reach MAE there
    assert math.isinf(m.mae_pct)
    s = label_stats(terms_for(pred, gt, valid), None)[0].metrics()
    assert s["count"] == 2 and s["valid"] == 4 and s["coverage"] == 50.0  # non-finite = not covered
    e = 3 / 192 * 100
    assert s["MAE"] == pytest.approx(e / 2)
    assert s["MAE_strict"] == pytest.approx((e + 2 * STRICT_ERROR_PCT) / 4)
    assert s[">5_strict"] == 50.0 and s[">1"] == 50.0


def test_no_scored_pixel_gives_none_not_nan():
    gt = np.zeros((2, 2), np.float32)
    m = legacy_metrics(gt, gt, np.zeros((2, 2), bool))
    assert m.count == 0 and m.values() == (None,) * 5
    s = ErrorStats.zeros().metrics()
    assert all(s[k] is None for k in FULL_METRICS)


def test_mean_over_frames_is_unweighted_float64_and_skips_empty_frames():
    gt = np.zeros((1, 10), np.float32)
    valid_all = np.ones((1, 10), bool)
    a = legacy_metrics(gt + 9.6 * 2, gt, valid_all)  # e = 10 on 10 pixels
    valid_one = np.zeros((1, 10), bool)
    valid_one[0, 0] = True
    b = legacy_metrics(gt, gt, valid_one)  # e = 0 on 1 pixel
    empty = legacy_metrics(gt, gt, np.zeros((1, 10), bool))
    mean = mean_over_frames([a, b, empty])
    assert mean["MAE"] == pytest.approx(5.0) and mean[">5"] == 50.0  # not pixel-weighted (would be 9.09)
    assert mean_over_frames([empty]) is None


def test_solid_angle_weighting():
    gt = np.zeros((2, 1), np.float32)
    pred = np.array([[9.6 * 2], [0.0]], np.float32)  # e = 10 on the first row, 0 on the second
    w = np.array([[1.0], [3.0]])
    s = label_stats(terms_for(pred, gt, np.ones((2, 1), bool), weights=w), None)[0].metrics()
    assert s["MAE"] == pytest.approx(5.0) and s["MAE_sa"] == pytest.approx(2.5)
    assert s["RMS_sa"] == pytest.approx(math.sqrt(100 / 4)) and s[">3_sa"] == pytest.approx(25.0)


def test_metric_depth_family_by_hand():
    gt_range = np.array([[2.0, 4.0, 10.0]])
    pred_range = np.array([[2.2, 3.0, 10.0]])
    one = np.ones((1, 3), np.float32)
    t = pixel_terms(
        one, one, np.ones((1, 3), bool), 192, np.ones((1, 3)), pred_range, gt_range, np.array([[True, True, True]])
    )
    s = label_stats(t, None)[0].metrics()
    assert s["AbsRel"] == pytest.approx((0.1 + 0.25 + 0.0) / 3)
    assert s["RMSE_m"] == pytest.approx(math.sqrt((0.04 + 1.0) / 3))
    # ratios 1.1, 1.333, 1.0: delta < 1.25 for two of three, < 1.25^2 for all
    assert s["d1"] == pytest.approx(200 / 3) and s["d2"] == 100.0 and s["d3"] == 100.0


def test_label_stats_partition_sums_to_total():
    rng = np.random.default_rng(0)
    gt = (rng.random((20, 30)) * 100).astype(np.float32)
    pred = gt + rng.normal(0, 5, gt.shape).astype(np.float32)
    valid = rng.random(gt.shape) > 0.2
    labels = rng.integers(0, 4, gt.shape)
    t = terms_for(pred, gt, valid)
    per = label_stats(t, labels, 4)
    total = label_stats(t, None)
    assert per.n_valid.sum() == total.n_valid[0] == valid.sum()
    assert per.sum_err.sum() == pytest.approx(total.sum_err[0])
    with pytest.raises(ValueError, match="cover every valid pixel"):
        label_stats(t, np.full(gt.shape, -1), 4)


def test_threshold_counts_equal_legacy_exactly():
    rng = np.random.default_rng(5)
    gt = (rng.random((30, 50)) * 190).astype(np.float32)
    pred = (gt + rng.normal(0, 6, gt.shape)).astype(np.float32)
    valid = np.ones(gt.shape, bool)
    leg = legacy_metrics(pred, gt, valid)
    s = label_stats(terms_for(pred, gt, valid), None)[0].metrics()
    assert (s[">1"], s[">3"], s[">5"]) == (leg.gt1_pct, leg.gt3_pct, leg.gt5_pct)


# ---- spec 5.4 / 6.3 edge cases, through rigsim's GT cleaning into our metrics ----------------------------
def _gt(value=0.1, shape=(20, 30)):
    return np.full(shape, value, np.float32)


def test_gt_zero_sky_excluded_tiny_positive_sky_scored():
    index = InverseDepthIndex(1.65)
    gt = _gt()
    gt[:, :10] = 0.0  # sky written as 0: excluded
    gt[:, 20:] = 1e-10  # sky written as a tiny positive value: scored against index ~0
    g, valid = gt_index_and_valid(gt, index)
    assert not valid[:, :10].any() and valid[:, 20:].all()
    pred = np.where(valid, g, np.nan).astype(np.float32)
    pred[:, 20:] = 19.2  # 10 % of N off on the tiny-sky pixels
    m = legacy_metrics(pred, g, valid)
    assert m.count == valid.sum() == 20 * 20
    assert m.gt5_pct == pytest.approx(50.0)


@pytest.mark.parametrize("size, filled", [(4, True), (5, False)])
def test_gt_holes_of_4_filled_and_5_not(size, filled):
    index = InverseDepthIndex(1.65)
    gt = _gt()
    gt[5 : 5 + size, 10 : 10 + size] = 0.0
    g, valid = gt_index_and_valid(gt, index)
    hole = np.zeros(gt.shape, bool)
    hole[5 : 5 + size, 10 : 10 + size] = True
    assert not valid[hole].any()  # invalid either way (hole -> -1, or sky 0 -> index < 0)
    assert (g[hole] == -1).all() == filled
    gt[hole] = 1e-10  # the same blob as tiny positive sky: a hole of 4 is removed, a blob of 5 is scored
    _, valid = gt_index_and_valid(gt, index)
    assert valid[hole].all() != filled


def test_gt_border_pixels_are_never_holes():
    index = InverseDepthIndex(1.65)
    gt = _gt()
    gt[0:2, 10:12] = 1e-10  # a 2x2 blob touching the top border
    gt[10:12, 0:2] = 1e-10  # and the left border (no wrap-around, spec 6.3)
    _, valid = gt_index_and_valid(gt, index)
    assert valid[0:2, 10:12].all() and valid[10:12, 0:2].all()


def test_gt_nan_and_beyond_range_excluded_192_included():
    index = InverseDepthIndex(1.65)
    gt = _gt()
    gt[0, 0] = np.nan
    gt[0, 1] = np.inf
    gt[0, 2] = np.float32(EPS + 192 * index.step)  # index exactly 192 (float32 rounding aside)
    gt[0, 3] = np.float32(EPS + 193 * index.step)  # beyond N
    g, valid = gt_index_and_valid(gt, index)
    assert not valid[0, 0] and not valid[0, 1] and not valid[0, 3]
    assert valid[0, 2] == (g[0, 2] <= 192)
    assert g[0, 2] == pytest.approx(192, abs=1e-3)


def test_193_value_arange_does_not_change_metrics():
    index = InverseDepthIndex(0.55)
    assert len(index.hypotheses) == 193  # spec 6.1
    gt = (np.arange(200, dtype=np.float32).reshape(10, 20) % 190 + 1) * np.float32(index.step)
    g, valid = gt_index_and_valid(gt, index)
    assert valid.all() and g.max() <= 191
    m = legacy_metrics(g + 3, g, valid, index.num_invdepth)
    assert m.mae_pct == pytest.approx(100 * 3 / 192, rel=1e-4)


@pytest.mark.parametrize("dense_limit", [1 << 22, 1])  # lookup-table grouping, and the np.unique path
def test_label_stats_many_equals_one_partition_at_a_time(monkeypatch, dense_limit):
    import benchmark.metrics as bm

    monkeypatch.setattr(bm, "_DENSE_KEY_LIMIT", dense_limit)
    rng = np.random.default_rng(1)
    gt = (rng.random((24, 40)) * 150).astype(np.float32)
    pred = (gt + rng.normal(0, 6, gt.shape)).astype(np.float32)
    pred[rng.random(gt.shape) < 0.1] = np.nan
    valid = rng.random(gt.shape) > 0.15
    t = terms_for(pred, gt, valid, weights=rng.random(gt.shape))
    maps = [(rng.integers(0, n, gt.shape), n) for n in (5, 2, 25, 3)]
    many = bm.label_stats_many(t, maps)
    for (lab, n), st in zip(maps, many):
        flat = lab.ravel()[t.valid_index]
        for label in range(n):  # plain masked sums, label by label
            m = flat == label
            assert st.n_valid[label] == m.sum() and st.n_scored[label] == t.scored[m].sum()
            assert st.n_gt3[label] == (t.scored & (t.err_pct > 3))[m].sum()
            assert st.sum_err[label] == pytest.approx(t.err_pct[m].sum(), rel=1e-12)
            assert st.w_err2[label] == pytest.approx((t.weight_sr * t.err_pct**2)[m].sum(), rel=1e-12)
        assert st.n_valid.sum() == valid.sum()


# ==================================================================================================
# The reference's float32 summation (rigsim.refmath), independent of the installed numpy
# ==================================================================================================
NUMPY_SUMS_CHANGED = tuple(int(p) for p in np.__version__.split(".")[:2]) >= (2, 3)

# Measured with numpy 2.2.6 and 1.26.4 (identical), the float32 bit patterns of
# [np.sum(err), np.nanmean(err), np.sqrt(np.nanmean(err**2)), np.nanmean(img), np.nanstd(img)]
# for the arrays of `_golden_arrays(seed)`.
GOLDEN_PRE_2_3 = {
    4: (0x4887A943, 0x4043F7E4, 0x410B9DAA, 0x42FF8662, 0x4293BB2F),
    5: (0x4888BE13, 0x404587C2, 0x4118941E, 0x42FE9CBE, 0x42937A86),
}


def _golden_arrays(seed):
    rng = np.random.default_rng(seed)
    err = rng.lognormal(0.0, 1.5, 90736).astype(np.float32)  # as many values as the example frame
    img = rng.integers(0, 256, (240, 320)).astype(np.float32)
    img[rng.random(img.shape) < 0.25] = np.nan
    return err, img


def _bits(values):
    return tuple(int(np.float32(v).view(np.uint32)) for v in values)


def _literal_pairwise(a):
    """numpy's pairwise_sum (loops_utils.h.src, numpy < 2.3) transcribed line by line, one float32 at a time."""
    f = np.float32
    n = len(a)
    if n < 8:
        res = f(0.0)
        for v in a:
            res = f(res + v)
        return res
    if n <= 128:
        r = [f(a[j]) for j in range(8)]
        i = 8
        while i < n - n % 8:
            for j in range(8):
                r[j] = f(r[j] + a[i + j])
            i += 8
        res = f(f(f(r[0] + r[1]) + f(r[2] + r[3])) + f(f(r[4] + r[5]) + f(r[6] + r[7])))
        for k in range(i, n):
            res = f(res + a[k])
        return res
    n2 = n // 2
    n2 -= n2 % 8
    return f(_literal_pairwise(a[:n2]) + _literal_pairwise(a[n2:]))


def _literal_sum(a):
    """np.sum of numpy < 2.3: chunks of 8192 (the reduction buffer) added in turn to the running total from 0."""
    res = np.float32(0.0)
    for s in range(0, len(a), 8192):
        res = np.float32(res + _literal_pairwise(a[s : s + 8192]))
    return res


def test_refmath_hand_computed_sums():
    from rigsim.refmath import ref_sum_f32

    big = np.float32(2.0**24)  # float32 spacing is 2 above 2^24
    # 9 values: accumulators [2^24, 1 x7], then the ninth added last:
    # ((2^24 + 1) + (1 + 1)) + ((1 + 1) + (1 + 1)) = 2^24 + 6 (2^24 + 1 rounds to even, 2^24), + 1 -> tie -> 2^24 + 8
    a = np.array([big] + [1.0] * 8, np.float32)
    assert ref_sum_f32(a) == np.float32(2.0**24 + 8)
    # a plain left-to-right loop would lose every 1: 2^24
    seq = np.float32(0)
    for v in a:
        seq = np.float32(seq + v)
    assert seq == big
    # under 8 values: a plain loop from 0
    assert ref_sum_f32(np.array([big, 1, 1, 1], np.float32)) == big
    # 136 values split at 64 (68 rounded down to a multiple of 8): the 2^24 in the second half
    b = np.ones(136, np.float32)
    b[64] = big
    # first half: 64 ones = 64 exactly; second half (72 values): accumulators r0 = 2^24 + 8 ones (each lost:
    # 2^24 + 1 -> 2^24), r1..r7 = 9 each; ((2^24 + 9) + 18) + 36 -> 2^24 + 8 + 18 + 36 = 2^24 + 62; total + 64
    assert ref_sum_f32(b) == np.float32(2.0**24 + 126)
    assert ref_sum_f32(np.zeros(0, np.float32)) == 0.0


@pytest.mark.parametrize("n", [1, 7, 8, 9, 15, 16, 17, 127, 128, 129, 136, 255, 257, 1000, 8191, 8192, 8193, 20001])
def test_refmath_equals_the_literal_transcription(n):
    from rigsim.refmath import ref_sum_f32

    rng = np.random.default_rng(n)
    a = (rng.random(n) * 10.0 ** rng.uniform(-3, 4, n)).astype(np.float32)
    assert _bits([ref_sum_f32(a)]) == _bits([_literal_sum(list(a))])


@pytest.mark.parametrize("seed", sorted(GOLDEN_PRE_2_3))
def test_refmath_reproduces_numpy_before_2_3(seed):
    from rigsim.refmath import ref_nanmean_f32, ref_nanstd_f32, ref_sum_f32

    err, img = _golden_arrays(seed)
    ours = (
        ref_sum_f32(err),
        ref_nanmean_f32(err),
        np.sqrt(ref_nanmean_f32(err**2)),
        ref_nanmean_f32(img),
        ref_nanstd_f32(img),
    )
    assert _bits(ours) == GOLDEN_PRE_2_3[seed]
    installed = (np.sum(err), np.nanmean(err), np.sqrt(np.nanmean(err**2)), np.nanmean(img), np.nanstd(img))
    if NUMPY_SUMS_CHANGED:
        # the test is not vacuous: the installed numpy gives other bits on these arrays
        assert _bits(installed) != GOLDEN_PRE_2_3[seed]
    else:
        assert _bits(installed) == GOLDEN_PRE_2_3[seed]


def test_legacy_mae_rms_use_the_reference_summation():
    from rigsim.refmath import ref_nanmean_f32

    rng = np.random.default_rng(0)  # a frame on which the installed numpy's RMS differs (numpy >= 2.3)
    gt = rng.uniform(0, 192, (160, 640)).astype(np.float32)
    pred = (gt + rng.lognormal(0, 1.5, gt.shape) * rng.choice([-1, 1], gt.shape)).astype(np.float32)
    valid = rng.random(gt.shape) > 0.1
    m = legacy_metrics(pred, gt, valid)
    err = index_error_pct(pred[valid], gt[valid], 192)
    assert m.mae_pct == float(ref_nanmean_f32(err))
    assert m.rms_pct == float(np.sqrt(ref_nanmean_f32(err**2)))
    if NUMPY_SUMS_CHANGED:
        assert (m.mae_pct, m.rms_pct) != (float(np.nanmean(err)), float(np.sqrt(np.nanmean(err**2))))


def test_normalize_image_uses_the_reference_summation():
    from omnids.data import normalize_image

    _, img = _golden_arrays(4)
    invalid = np.isnan(img)
    mean, std = (np.uint32(b).view(np.float32) for b in GOLDEN_PRE_2_3[4][3:])
    out = normalize_image(np.nan_to_num(img), invalid, use_rgb=False)[0]
    expected = (img - mean) / std
    expected[invalid] = 0
    assert np.array_equal(out, expected)
    if NUMPY_SUMS_CHANGED:
        assert np.nanstd(img) != std
