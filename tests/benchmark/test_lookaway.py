"""The look-away test (benchmark.lookaway, run by omnids eval --look-away): the blind prior scores exactly 1.0,
a method that reads its images (here: one that recognises them and copies that frame's GT) a large ratio."""

from __future__ import annotations

import json

import numpy as np
import pytest
from _training_support import make_toy_dataset

from benchmark.evaluate import score_predictions
from benchmark.lookaway import GUESSING_RATIO_MAX, LookAwayError, look_away_report
from omnids.data import OmniFrames
from omnids.predict import look_away_pairs, look_away_predictor, predict_frames


def _oracle(data: OmniFrames):
    """A method that reads its images: it recognises a frame's images and answers that frame's GT index plus
    0.5 (so that it is not exact on its own images)."""
    table = {}
    for i in range(len(data)):
        s = data.get(i, 0)
        table[s.images.numpy().tobytes()] = (s.gt_index.numpy() + 0.5, s.gt_valid.numpy())

    def run(sample):
        gt, valid = table[sample.images.numpy().tobytes()]
        return np.where(valid, gt, 0.0).astype(np.float32), np.ones(gt.shape, bool)

    return run


def test_look_away_pairs_give_every_frame_another_frame():
    assert look_away_pairs([3, 5, 9]) == {3: 5, 5: 9, 9: 3}
    with pytest.raises(ValueError):
        look_away_pairs([4])


def test_a_method_that_reads_its_images_gets_a_large_ratio(tmp_path):
    make_toy_dataset(tmp_path / "d", frames=(1, 2, 3, 4), seed=3)
    data = OmniFrames(tmp_path / "d", [1, 2, 3, 4], require_gt=True)
    oracle = _oracle(data)
    pairs = look_away_pairs(data.frames)
    predict_frames(oracle, data, tmp_path / "true", {"method": "oracle"}, progress=False)
    predict_frames(
        look_away_predictor(oracle, data, pairs), data, tmp_path / "away", {"method": "oracle"}, progress=False
    )
    kw = dict(frames=[1, 2, 3, 4], protocol="legacy", progress=False)
    true_res = score_predictions(tmp_path / "d", tmp_path / "true", **kw)
    away_res = score_predictions(tmp_path / "d", tmp_path / "away", **kw)
    report = look_away_report(true_res, away_res, pairs, "oracle")
    assert true_res.legacy["MAE"] == pytest.approx(0.5 / 192 * 100, rel=0.05)  # the +0.5 index offset
    assert report.ratio > 20 and "reads its images" in report.verdict
    assert report.ratio == pytest.approx(away_res.legacy["MAE"] / true_res.legacy["MAE"])
    assert [r["images_of"] for r in report.per_frame] == [2, 3, 4, 1]
    doc = json.loads(report.write(tmp_path / "lookaway.json").read_text())
    assert doc["format"] == "omnibench-lookaway/1" and doc["images_of"] == {"1": 2, "2": 3, "3": 4, "4": 1}


def test_the_blind_prior_scores_exactly_one(tmp_path, capsys):
    from omnirig.cli.omnids import main

    make_toy_dataset(tmp_path / "train", frames=(1, 2, 3), seed=0)
    make_toy_dataset(tmp_path / "test", frames=(5, 6, 7), seed=1)
    out = tmp_path / "eval"
    argv = ["eval", "--method", "prior", "--train", str(tmp_path / "train"), "--data", str(tmp_path / "test")]
    rc = main([*argv, "--frames", "5-7", "--out", str(out), "--look-away", "--protocol", "legacy"])
    assert rc == 0
    doc = json.loads((out / "lookaway.json").read_text())
    assert doc["ratio"] == 1.0 and doc["true_images"] == doc["other_images"] > 0
    assert doc["ratio"] <= GUESSING_RATIO_MAX and doc["verdict"].startswith("guessing")
    pred = json.loads((out / "look_away" / "predictions" / "prediction.json").read_text())
    assert pred["look_away"]["images_of"] == {"5": 6, "6": 7, "7": 5} and pred["method"] == "prior"
    assert "ratio 1.000" in capsys.readouterr().out


def test_look_away_refuses_what_it_cannot_compare(tmp_path, user_error):
    from omnirig.cli.omnids import main

    make_toy_dataset(tmp_path / "a", frames=(1, 2, 3), seed=0)
    make_toy_dataset(tmp_path / "b", frames=(1, 2, 3), seed=1)
    (tmp_path / "b" / "config.yaml").write_text((tmp_path / "b" / "config.yaml").read_text() + "\n# another\n")
    preds = {f: np.full((160, 640), 50.0, np.float32) for f in (1, 2, 3)}
    kw = dict(frames=[1, 2, 3], protocol="legacy", pred_kind="index", progress=False)
    ra = score_predictions(tmp_path / "a", preds, **kw)
    rb = score_predictions(tmp_path / "b", preds, **kw)
    with pytest.raises(LookAwayError, match="different datasets"):
        look_away_report(ra, rb, {1: 2, 2: 3, 3: 1})
    r12 = score_predictions(tmp_path / "a", {1: preds[1], 2: preds[2]}, **{**kw, "frames": [1, 2]})
    with pytest.raises(LookAwayError, match="differ"):
        look_away_report(ra, r12, {1: 2, 2: 3, 3: 1})
    with pytest.raises(LookAwayError, match="not given another frame"):
        look_away_report(ra, ra, {1: 1, 2: 3, 3: 1})
    user_error(
        main,
        [
            "eval",
            "--method",
            "sweep",
            "--data",
            tmp_path / "a",
            "--frames",
            "3",
            "--out",
            tmp_path / "e",
            "--look-away",
        ],
        names=("--look-away", "2 frames"),
    )
