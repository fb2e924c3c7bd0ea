"""bench/honest_summary.py: the headline table marks the best value, computes prior / sweep; look-away cells."""

from __future__ import annotations

import json


def _doc():
    def row(mae, gt3):
        return {"legacy": {"MAE": mae, ">3": gt3}}

    return {
        "families": ["a", "b"],
        "table": {
            "sweep": {"a": row(4.0, 20.0), "b": row(9.0, 40.0)},
            "blind prior": {"a": row(8.0, 80.0), "b": row(9.9, 90.0)},
            "model": {"a": row(5.0, 50.0), "b": row(7.0, 60.0)},
        },
    }


def test_headline_bold_best_and_prior_ratio(bench_script):
    summary = bench_script("honest_summary")
    lines = summary.headline(_doc(), "MAE")
    assert lines[0] == "| family | sweep | blind prior | model | prior / sweep |"
    assert lines[2] == "| a | **4.00** | 8.00 | 5.00 | 2.00x |"
    assert lines[3] == "| b | 9.00 | 9.90 | **7.00** | 1.10x |"


def test_look_away_cells_and_missing_runs(bench_script, tmp_path):
    summary = bench_script("honest_summary")
    (tmp_path / "sweep" / "a").mkdir(parents=True)
    (tmp_path / "sweep" / "a" / "lookaway.json").write_text(
        json.dumps({"true_images": 4.0, "other_images": 12.0, "ratio": 3.0})
    )
    lines = summary.look_away([("sweep", tmp_path / "sweep")], ["a", "b"])
    assert lines[2] == "| a | 4.00 / 12.00, **3.00** |" and lines[3] == "| b | – |"
