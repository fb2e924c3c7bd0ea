"""bench/paper_protocol.py: the tables of docs/results.md are built from the scores they claim to show
(the best value per family in bold, shared rows in every block, region cells with their shares)."""

from __future__ import annotations

REGION_TITLES = ("visibility conflict", "thin", "depth edge (near side)", "depth edge (far side)")


def _cell(mae: float, gt3: float, conflict: float | None = None) -> dict:
    cell = {
        "legacy": {">1": gt3 + 10, ">3": gt3, ">5": gt3 - 1, "MAE": mae, "RMS": 2 * mae},
        "frames": 2,
        "AbsRel": 0.5,
        "d1": 50.0,
    }
    for title in REGION_TITLES:
        cell[title] = {"MAE": None, "share": None}
    cell["visibility conflict"] = {"MAE": conflict, "share": 0.25 if conflict is not None else None}
    return cell


def test_tables_bold_the_best_per_block_and_family(bench_script):
    pp = bench_script("paper_protocol")
    assert tuple(t for _, _, t in pp.REGIONS) == REGION_TITLES
    record = {
        "families": {"things": "a", "house": "b"},
        "frames": "test",
        "methods": {
            "sweep": {"spec": "sweep", "block": None},
            "A": {"spec": "a.pt", "block": "one"},
            "B": {"spec": "b.pt", "block": "two"},
        },
        "table": {
            "sweep": {"things": _cell(30.0, 60.0, 31.5), "house": _cell(10.0, 40.0)},
            "A": {"things": _cell(6.0, 20.0), "house": _cell(12.0, 45.0)},
            "B": {"things": _cell(8.0, 25.0), "house": _cell(9.0, 41.0)},
        },
    }
    md = pp.markdown(record)
    one, two = md.split("**two**")
    assert "| sweep | 30.00 | 60.00 | **10.00** | **40.00** |" in one  # the sweep wins house in block one
    assert "| A | **6.00** | **20.00** | 12.00 | 45.00 |" in one and "| B |" not in one.split("Legacy")[0]
    assert (
        "| sweep | 30.00 | 60.00 | 10.00 | **40.00** |" in two
        and "| B | **8.00** | **25.00** | **9.00** | 41.00 |" in two
    )
    assert "| things | sweep | 31.50 (25.0 %) | - | - | - |" in md


def test_region_metric_reads_the_pooled_label(bench_script):
    pp = bench_script("paper_protocol")
    res = {
        "regions": {
            "thin": {
                "labels": [
                    {"label": "not_thin", "share": 0.9, "metrics": {"MAE": 3.0}},
                    {"label": "thin", "share": 0.1, "metrics": {"MAE": 7.5}},
                ]
            }
        }
    }
    assert pp._region_metric(res, "thin", "thin") == (7.5, 0.1)
    assert pp._region_metric(res, "visibility", "conflict") == (None, None)


def test_a_kept_prediction_of_another_checkpoint_stops_the_run(bench_script, tmp_path):
    """Resuming keeps a method's predictions only if they carry its checkpoint's current SHA-256: the path
    omnids/weights/omnids-cpu.pt held another model before a new one was shipped."""
    import hashlib
    import json

    import pytest

    pp = bench_script("paper_protocol")
    ckpt, folder = tmp_path / "model.pt", tmp_path / "pred" / "m" / "things"
    folder.mkdir(parents=True)
    ckpt.write_bytes(b"model one")
    sha = hashlib.sha256(b"model one").hexdigest()
    (folder / "prediction.json").write_text(json.dumps({"checkpoint": str(ckpt), "checkpoint_sha256": sha}))
    pp._check_resumed(str(ckpt), folder)  # same bytes: kept
    pp._check_resumed("sweep", folder)  # not a checkpoint: nothing to check
    ckpt.write_bytes(b"model two")
    with pytest.raises(SystemExit, match=f"predicted with checkpoint sha256 {sha}"):
        pp._check_resumed(str(ckpt), folder)
    (folder / "prediction.json").write_text(json.dumps({"checkpoint": str(ckpt)}))
    with pytest.raises(SystemExit, match="not recorded"):
        pp._check_resumed(str(ckpt), folder)


def test_a_kept_prior_of_other_training_frames_stops_the_run(bench_script, tmp_path):
    """A prior folder is kept only while its training folders' train splits are the frames it was the median of:
    rendering more training frames into them makes it stale."""
    import pytest
    from _training_support import make_toy_dataset

    pp = bench_script("paper_protocol")
    make_toy_dataset(tmp_path / "train", frames=(1, 2, 3))
    make_toy_dataset(tmp_path / "test", frames=(7, 8))
    spec, folder = f"prior:{tmp_path / 'train'}", tmp_path / "pred" / "prior" / "toy"
    pp._predict(spec, str(tmp_path / "test"), folder, "test")
    pp._check_resumed(spec, folder)  # the same train split: kept
    make_toy_dataset(tmp_path / "train", frames=(1, 2, 3, 4))  # one more training frame
    with pytest.raises(
        SystemExit, match=r"median of other training data \(key \w+, training frames \[\('train', 2\)\]\)"
    ):
        pp._check_resumed(spec, folder)
