"""bench/bench_model.py: the forward's share of the matmul rate, each forward against the probe of its own moment."""

from __future__ import annotations

import pytest


def test_paired_fractions_divide_each_forward_by_its_own_probe(bench_script):
    bm = bench_script("bench_model")
    # 2 GFLOP forwards: 1 s wall / 2 s CPU against probes of 4 / 2 GFLOP/s, then 0.5 s / 0.5 s against 8 / 8
    got = bm.paired_fractions(2e9, [(1000.0, 2000.0), (500.0, 500.0)], [(4.0, 2.0), (8.0, 8.0)])
    assert got["wall"] == {"median": pytest.approx(0.5), "min": pytest.approx(0.5), "max": pytest.approx(0.5), "n": 2}
    assert got["cpu"]["min"] == pytest.approx(0.5) and got["cpu"]["max"] == pytest.approx(0.5)
    # one forward at half the speed of its moment's matmul, one at a quarter: the median is their mean
    got = bm.paired_fractions(1e9, [(1000.0, 1000.0), (1000.0, 1000.0)], [(2.0, 2.0), (4.0, 4.0)])
    assert got["wall"]["median"] == pytest.approx(0.375) and got["probes_gflops"] == [[2.0, 2.0], [4.0, 4.0]]
