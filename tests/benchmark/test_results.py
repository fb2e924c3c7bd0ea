"""benchmark.results: the low-valid-GT record (frames.low_valid_gt, per-frame share, CSV column, the table's
warning) survives writing and reading, and a malformed entry is refused naming the field."""

from __future__ import annotations

import json

import numpy as np
import pytest

from benchmark import score_predictions
from benchmark.regions import RegionConfig
from benchmark.results import Results, ResultsError
from benchmark.synthetic import write_gt_only_dataset
from rigsim.erp import ErpGrid

GRID = ErpGrid.parse("16x64@45")


@pytest.fixture
def sparse_results(tmp_path) -> Results:
    gt = {f: np.full(GRID.shape, 0.25, np.float32) for f in (1, 2)}
    gt[2][:] = 0.0
    gt[2][3:5, 10:13] = 0.25  # 6 of 1024 pixels
    root = write_gt_only_dataset(tmp_path / "ds", GRID, gt)
    preds = {f: np.full(GRID.shape, 0.2, np.float32) for f in (1, 2)}
    return score_predictions(
        root, preds, frames=[1, 2], grid="16x64@45", regions=RegionConfig(sets="none"), progress=False, cache=False
    )


def test_low_valid_gt_is_recorded_and_read_back(sparse_results, tmp_path):
    paths = sparse_results.write(tmp_path / "r.json")
    back = Results.read(paths[0])
    assert back.low_valid_gt_frames == [2] and back.frames == sparse_results.frames
    assert back.per_frame[1]["gt"]["valid_px"] == 6
    assert "warning: 1 frame(s) have valid GT on fewer than 1 % of their ERP pixels: 2 (0.59 %)" in back.format_table()
    lines = (tmp_path / "r.per_frame.csv").read_text().splitlines()
    assert lines[0].endswith(",count,gt_valid_fraction") and lines[2].endswith(f",6,{6 / 1024!r}")


def test_malformed_low_valid_gt_is_refused(sparse_results):
    doc = json.loads(sparse_results.to_json())
    doc["frames"]["low_valid_gt"] = ["two"]
    with pytest.raises(ResultsError, match=r"x.json: field 'frames.low_valid_gt': expected a list of frame numbers"):
        Results.from_dict(doc, "x.json")
    del doc["frames"]["low_valid_gt"]  # a file written before the field existed
    assert Results.from_dict(doc, "old.json").low_valid_gt_frames == []
