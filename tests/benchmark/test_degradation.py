"""benchmark.degradation: relative degradation and corruption errors against hand-computed values."""

from __future__ import annotations

import pytest

from benchmark import degradation


def test_mean_corruption_error_by_hand():
    def m(mae):
        return {"legacy": {"MAE": mae, ">1": mae, ">3": mae, ">5": mae, "RMS": mae}, "full": {}}

    cells = {"a": {1: m(4.0), 2: m(6.0)}, "b": {1: m(3.0), 2: m(3.0)}}
    base = {"a": {1: m(8.0), 2: m(12.0)}, "b": {1: m(2.0), 2: m(4.0)}}
    ce = degradation.corruption_errors(cells, base, m(2.0), m(4.0), "MAE")
    assert ce["ce"] == {"a": pytest.approx(10 / 20), "b": pytest.approx(6 / 6)}
    assert ce["mce"] == pytest.approx(0.75)
    # relative: sum (E - E_clean) / sum (E_base - E_base_clean): a: (2 + 4) / (4 + 8); b: (1 + 1) / (-2 + 0) -> None
    assert ce["relative_ce"]["a"] == pytest.approx(0.5) and ce["relative_ce"]["b"] is None
    assert ce["relative_mce"] == pytest.approx(0.5)
    # a baseline that hardly degrades (sum of increases 0.05 <= 1 % x 2 severities x 4.0) gives no relative CE
    flat = degradation.corruption_errors(
        {"a": {1: m(3.0), 2: m(3.0)}}, {"a": {1: m(4.0), 2: m(4.05)}}, m(2.0), m(4.0), "MAE"
    )
    assert flat["relative_ce"]["a"] is None and flat["ce"]["a"] == pytest.approx(6 / 8.05)


def test_relative_degradation_by_hand():
    clean = {"legacy": {"MAE": 2.0, ">1": 10.0, ">3": 0.0, ">5": 1.0, "RMS": 3.0}, "full": {"AbsRel": 0.1}}
    cell = {"legacy": {"MAE": 3.0, ">1": 5.0, ">3": 1.0, ">5": float("nan"), "RMS": 3.0}, "full": {"AbsRel": 0.15}}
    rel = degradation.relative_degradation(cell, clean)
    assert rel["MAE"] == pytest.approx(0.5) and rel[">1"] == pytest.approx(-0.5) and rel["RMS"] == 0.0
    assert rel[">3"] is None  # clean error 0: no ratio
    assert rel[">5"] is None  # a NaN is no number
    assert rel["AbsRel"] == pytest.approx(0.5)
    assert rel["MAE_sa"] is None  # not scored


def test_regions_mean_averages_the_corrupted_cells():
    clean = {"regions": {"thin": {"yes": {"share": 0.1, "MAE": 2.0}}}}
    cells = {"a": {1: {"regions": {"thin": {"yes": {"MAE": 4.0}}}}, 2: {"regions": {"thin": {"yes": {"MAE": 6.0}}}}}}
    out = degradation.regions_mean(clean, cells)
    assert out == {"thin": {"yes": {"share": 0.1, "clean": 2.0, "corrupted": 5.0}}}


def test_the_robustness_csv_files_by_hand():
    """robustness.csv: the clean row, then one row per corruption and severity with its relative degradation;
    robustness_regions.csv: one row per region label. Hand-made numbers, empty cells where a value is missing."""
    from benchmark.degradation import regions_csv, summary_csv

    clean = {"legacy": {"MAE": 2.0, ">3": 10.0}, "full": {"AbsRel": 0.1}, "regions": {"thin": {"thin": {"MAE": 4.0}}}}
    cell = {"legacy": {"MAE": 3.0, ">3": 15.0}, "full": {}, "regions": {}}
    cell["relative_degradation"] = {"MAE": 0.5, ">3": 0.5}
    doc = {"methods": {"sweep": {"clean": clean, "cells": {"jpeg": {"2": cell}}}}}
    head, row_clean, row_jpeg = summary_csv(doc).splitlines()
    cols = head.split(",")
    clean_values, jpeg_values = dict(zip(cols, row_clean.split(","))), dict(zip(cols, row_jpeg.split(",")))
    assert cols[:3] == ["method", "corruption", "severity"] and len(cols) == len(set(cols))
    assert (clean_values["corruption"], clean_values["severity"], clean_values["MAE"]) == ("clean", "0", "2")
    assert (clean_values["AbsRel"], clean_values["rel_MAE"], clean_values[">1"]) == ("0.1", "", "")
    assert (jpeg_values["corruption"], jpeg_values["severity"], jpeg_values[">3"]) == ("jpeg", "2", "15")
    assert (jpeg_values["rel_MAE"], jpeg_values["rel_>3"], jpeg_values["AbsRel"]) == ("0.5", "0.5", "")
    assert (
        regions_csv(doc) == 'method,corruption,severity,region_set,label,share,MAE,>3\nsweep,clean,0,thin,"thin",,4,\n'
    )
