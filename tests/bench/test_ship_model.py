"""bench/ship_model.py: a run's checkpoint becomes omnids-cpu.pt with a record that matches it, the model shipped
before is kept under its new name with its record, and a bad request changes nothing."""

from __future__ import annotations

import hashlib
import json

import pytest
import torch


def _setup(tmp_path):
    run, weights = tmp_path / "run", tmp_path / "weights"
    (run / "snapshots/ema").mkdir(parents=True)
    weights.mkdir()
    ckpt = run / "snapshots/ema/step_000003.pt"
    torch.save({"state_dict": {"w": torch.ones(2)}, "step": 3}, ckpt)
    (run / "run.json").write_text(
        json.dumps(
            {
                "data": [{"root": "d", "split": "train"}],
                "weights": [1.0],
                "init": None,
                "train_config": {"seed": 0},
                "model_config": {"version": 2},
                "provenance": {},
                "environment": {},
                "training_input": {"image_size_px": [192, 200]},
            }
        )
    )
    # two processes (seconds restart at the resume after step 2); step 4 is after the checkpoint
    (run / "train_log.csv").write_text("step,loss,seconds\n1,1,10\n2,1,20\n3,1,7\n4,1,14\n")
    protocol = tmp_path / "protocol.json"
    legacy = {"MAE": 1.5}
    protocol.write_text(
        json.dumps(
            {
                "families": {"things": "t"},
                "frames": "test",
                "methods": {"ema": {"spec": str(ckpt)}, "sweep": {"spec": "sweep"}},
                "table": {"ema": {"things": {"legacy": legacy}}, "sweep": {"things": {"legacy": legacy}}},
            }
        )
    )
    (weights / "omnids-cpu.pt").write_bytes(b"old model")
    (weights / "omnids-cpu.record.json").write_text(json.dumps({"file": "omnids-cpu.pt", "sha256": "x"}))
    args = ["--run", str(run), "--checkpoint", str(ckpt), "--protocol", str(protocol), "--method", "ema"]
    args += ["--train-command", "bash train.sh", "--what", "a test model", "--weights", str(weights)]
    return run, weights, ckpt, args


def test_ship_a_snapshot_and_keep_the_older_model(tmp_path, bench_script):
    ship = bench_script("ship_model")
    run, weights, ckpt, args = _setup(tmp_path)
    assert ship.main([*args, "--keep-as", "v1"]) == 0
    assert (weights / "omnids-cpu.pt").read_bytes() == ckpt.read_bytes()
    record = json.loads((weights / "omnids-cpu.record.json").read_text())
    assert record["sha256"] == hashlib.sha256(ckpt.read_bytes()).hexdigest()
    assert record["source"] == {"run": str(run.resolve()), "checkpoint": "snapshots/ema/step_000003.pt", "step": 3}
    assert record["training_wall_time_s"] == 27  # 20 s of the first process + 7 s of the second, not step 4's
    assert record["train_command"] == "bash train.sh" and record["shipped_row"] == "ema"
    assert record["training_input"] == {"image_size_px": [192, 200]}
    assert (weights / "omnids-cpu-v1.pt").read_bytes() == b"old model"
    assert json.loads((weights / "omnids-cpu-v1.record.json").read_text()) == {
        "file": "omnids-cpu-v1.pt",
        "sha256": "x",
    }


@pytest.mark.parametrize(
    "change, message",
    [
        ("keep-exists", "exists already"),
        ("outside", "expected a file inside"),
        ("other-method", "scored"),
        ("bad-name", "--keep-as: expected a name"),
    ],
)
def test_a_bad_request_changes_nothing(tmp_path, bench_script, change, message):
    ship = bench_script("ship_model")
    run, weights, ckpt, args = _setup(tmp_path)
    keep = "v1"
    if change == "keep-exists":
        (weights / "omnids-cpu-v1.record.json").write_text("{}")
    elif change == "outside":
        outside = tmp_path / "elsewhere.pt"
        outside.write_bytes(ckpt.read_bytes())
        args[args.index("--checkpoint") + 1] = str(outside)
    elif change == "other-method":
        args[args.index("--method") + 1] = "sweep"
    else:
        keep = "../v1"
    before = {p.name: p.read_bytes() for p in weights.iterdir()}
    with pytest.raises(SystemExit, match=message):
        ship.main([*args, "--keep-as", keep])
    assert {p.name: p.read_bytes() for p in weights.iterdir()} == before
