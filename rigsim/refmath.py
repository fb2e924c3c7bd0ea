"""The reference's float32 arithmetic, independent of the installed numpy.

The reference evaluation and image normalisation ran `np.sum`, `np.nanmean` and `np.nanstd` on float32
arrays under numpy 1.x-2.2. Those versions summed a contiguous float32 array with numpy's
`pairwise_sum` (numpy/_core/src/umath/loops_utils.h.src); numpy 2.3 changed the float32 summation, so
the same float32 data now gives sums that differ in the last bits (e.g. 384455.4 instead of 384455.44
over 90,736 index errors). This module re-implements the old summation exactly, so that the legacy
metrics and the normalised images are the same bits under any numpy.

The old algorithm, for n float32 values a[0..n) (every addition rounded to float32):

* n < 8: a plain loop from 0: ((0 + a0) + a1) + ...;
* 8 <= n <= 128 (PW_BLOCKSIZE): eight accumulators r[j] = a[j], then r[j] += a[8i + j] for every full row
  of eight, combined as ((r0 + r1) + (r2 + r3)) + ((r4 + r5) + (r6 + r7)), then the n % 8 last values
  added one by one;
* n > 128: split at n2 = n // 2 rounded down to a multiple of 8: sum(a[:n2]) + sum(a[n2:]).

`np.sum` reduced a long array in chunks of 8192 values (the iterator's buffer size): starting from 0,
the pairwise sum of each chunk was added to the running float32 total in turn (numpy 2.3 reworked this
buffered reduction too). The blocks are computed
vectorised over all leaves of the recursion (rows padded with -0.0, the exact identity of IEEE addition),
so a 10^5-value frame costs about a millisecond.

Pure numpy; no Mitsuba, no torch.
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np

PW_BLOCKSIZE = 128
"""Largest block summed with eight accumulators (numpy's PW_BLOCKSIZE)."""
REDUCE_CHUNK = 8192
"""numpy < 2.3 handed a reduction's inner loop at most this many values at a time (the iterator's buffer
size, NPY_BUFSIZE): longer arrays were summed chunk by chunk into the running float32 total."""
_UNROLL = 8
_MAX_ROWS = PW_BLOCKSIZE // _UNROLL


def _split(n: int) -> int:
    n2 = n // 2
    return n2 - n2 % _UNROLL


@lru_cache(maxsize=64)
def _plan(n: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, tuple]:
    """For n > 8 values: leaf starts and lengths (in order), the gather indices of their rows and tails,
    and the recursion tree (a nested tuple of leaf numbers)."""
    starts: list[int] = []
    lengths: list[int] = []

    def build(start: int, m: int):
        if m <= PW_BLOCKSIZE:
            starts.append(start)
            lengths.append(m)
            return len(starts) - 1
        m2 = _split(m)
        return (build(start, m2), build(start + m2, m - m2))

    tree = build(0, n)
    s = np.asarray(starts, np.int64)
    m = np.asarray(lengths, np.int64)
    rows = m // _UNROLL  # full rows of eight (>= 1: every leaf has at least 8 values here)
    j = np.arange(_MAX_ROWS)[None, :, None]
    c = np.arange(_UNROLL)[None, None, :]
    row_idx = s[:, None, None] + j * _UNROLL + c
    row_idx = np.where(j < rows[:, None, None], row_idx, -1)  # -1: padding
    t = np.arange(_UNROLL - 1)[None, :]
    tail_idx = s[:, None] + rows[:, None] * _UNROLL + t
    tail_idx = np.where(t < (m % _UNROLL)[:, None], tail_idx, -1)
    return row_idx, tail_idx, m, tree


def _pairwise_rows(values: np.ndarray) -> np.ndarray:
    """The pairwise sum of each row of a (k, n) float32 array: (k,) float32 (the same n for every row, so the
    same recursion: every step is one vectorised float32 operation over the k rows)."""
    k, n = values.shape
    leaves = n // PW_BLOCKSIZE
    if n % PW_BLOCKSIZE == 0 and leaves & (leaves - 1) == 0:
        # n = 128 * 2^p (every full chunk of 8192): the recursion is a perfect binary tree over contiguous
        # leaves of 128 values (16 full rows of 8), so no gather is needed and the levels pair neighbours.
        rows = values.reshape(k, leaves, _MAX_ROWS, _UNROLL)
        r = rows[:, :, 0, :].copy()
        for j in range(1, _MAX_ROWS):
            r += rows[:, :, j, :]
        leaf = ((r[..., 0] + r[..., 1]) + (r[..., 2] + r[..., 3])) + ((r[..., 4] + r[..., 5]) + (r[..., 6] + r[..., 7]))
        while leaf.shape[1] > 1:
            leaf = leaf[:, 0::2] + leaf[:, 1::2]
        return leaf[:, 0]
    if n < _UNROLL:
        res = np.zeros(k, np.float32)
        for j in range(n):
            res = res + values[:, j]
        return res
    row_idx, tail_idx, _, tree = _plan(n)
    padded = np.concatenate([values, np.full((k, 1), -0.0, np.float32)], axis=1)  # index -1: the -0.0 column
    rows = padded[:, row_idx]  # (k, leaves, 16, 8)
    r = rows[:, :, 0, :].copy()
    for j in range(1, _MAX_ROWS):
        r += rows[:, :, j, :]  # float32 in place: one rounding per addition, as the C loop
    leaf = ((r[..., 0] + r[..., 1]) + (r[..., 2] + r[..., 3])) + ((r[..., 4] + r[..., 5]) + (r[..., 6] + r[..., 7]))
    tails = padded[:, tail_idx]  # (k, leaves, 7)
    for j in range(tails.shape[2]):
        leaf = leaf + tails[:, :, j]

    def combine(node) -> np.ndarray:
        if isinstance(node, int):
            return leaf[:, node]
        return combine(node[0]) + combine(node[1])

    return combine(tree)


def ref_sum_f32(values: np.ndarray) -> np.float32:
    """`np.sum(values)` of a float32 array as numpy < 2.3 computed it (C-order flattening, as a contiguous
    array is reduced): from 0, add the pairwise sum of each chunk of REDUCE_CHUNK values in turn.
    values: any shape, cast to float32."""
    flat = np.ascontiguousarray(values, dtype=np.float32).ravel()
    full = flat.size // REDUCE_CHUNK
    parts = []
    if full:
        parts.extend(_pairwise_rows(flat[: full * REDUCE_CHUNK].reshape(full, REDUCE_CHUNK)))
    if flat.size % REDUCE_CHUNK:
        parts.extend(_pairwise_rows(flat[full * REDUCE_CHUNK :][None, :]))
    res = np.float32(0.0)
    for part in parts:  # the running total over the chunks, one float32 addition each
        res = np.float32(res + part)
    return res


def ref_mean_f32(values: np.ndarray) -> np.float32:
    """`np.mean` of a float32 array as numpy < 2.3: the float32 sum divided by the count, rounded to float32."""
    flat = np.ascontiguousarray(values, dtype=np.float32).ravel()
    return np.float32(np.float64(ref_sum_f32(flat)) / flat.size)


def ref_nanmean_f32(values: np.ndarray) -> np.float32:
    """`np.nanmean` of a float32 array as numpy < 2.3 computed it: NaN replaced by 0 in place (the zeros
    stay in the summation order), summed, divided by the count of non-NaN values. NaN when every value is NaN."""
    x = np.array(values, dtype=np.float32, order="C").ravel()
    nan = np.isnan(x)
    count = int(x.size - np.count_nonzero(nan))
    x[nan] = 0.0
    total = ref_sum_f32(x)
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.float32(np.float64(total) / count) if count else np.float32(np.nan)


def ref_nanstd_f32(values: np.ndarray, ddof: int = 0) -> np.float32:
    """`np.nanstd` of a float32 array as numpy < 2.3 computed it: the float32 nanmean, deviations in float32
    (NaN positions 0), their float32 squares summed, divided by count - ddof, float32 square root."""
    x = np.array(values, dtype=np.float32, order="C").ravel()
    nan = np.isnan(x)
    count = int(x.size - np.count_nonzero(nan))
    x[nan] = 0.0
    if count - ddof <= 0:
        return np.float32(np.nan)
    mean = np.float32(np.float64(ref_sum_f32(x)) / count)
    dev = x - mean
    dev[nan] = 0.0
    var = np.float32(np.float64(ref_sum_f32(dev * dev)) / (count - ddof))
    return np.float32(np.sqrt(var))
