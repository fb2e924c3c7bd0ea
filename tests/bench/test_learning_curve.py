"""bench/learning_curve.py: the figure marks where a resumed run went on with other training data."""

from __future__ import annotations


def test_learning_curve_marks_the_steps_where_the_training_data_changed(bench_script):
    lc = bench_script("learning_curve")
    assert lc.data_change_steps({"data_changes": [{"step": 3165, "before": {}, "after": {}}]}) == [3165]
    assert lc.data_change_steps({}) == [] and lc.data_change_steps({"data_changes": []}) == []
