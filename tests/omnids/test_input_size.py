"""The network's input size in pixels per camera (omnids.input_size), the up-front frame check and the
once-per-run shipped-model notice of `omnids predict` (omnids.run)."""

from __future__ import annotations

import json

import pytest
import torch
from _training_support import make_toy_dataset

from omnids import run
from omnids.input_size import (
    InputSize,
    InputSizeError,
    checkpoint_input,
    requested_input_size,
    resolve_model_input,
    scale_for,
    training_input,
    training_input_record,
)
from omnirig.cli.omnids import main
from rigsim import load_rig

SMALL = load_rig("omnimvs-urban").scaled(0.125)  # 96x100 images, the toy datasets' size


@pytest.fixture(scope="module")
def toy(tmp_path_factory):
    root = tmp_path_factory.mktemp("input_size") / "toy"
    make_toy_dataset(root, frames=(1, 2))
    return root


def test_parse_and_scale():
    assert InputSize.parse("96x100") == InputSize(96, 100) and str(InputSize(48, 50)) == "48x50"
    for bad in ("96", "96x", "0x100", "axb", "96x100x3"):
        with pytest.raises(InputSizeError, match="--input-size"):
            InputSize.parse(bad)
    assert scale_for(SMALL, InputSize(48, 50)) == 0.5 and scale_for(SMALL, InputSize(192, 200)) == 2.0
    with pytest.raises(InputSizeError, match="aspect ratio.*96x100"):
        scale_for(SMALL, InputSize(96, 96))


def _ckpt(size=None, cameras=4, models=("ocam",) * 4, data=(192, 200)):
    """A checkpoint mapping with a training input record of `size` (None: a checkpoint without one)."""
    if size is None:
        return {"config": {}, "record": {}}
    rec = {"image_size_px": list(size), "data_image_size_px": list(data), "cameras": cameras, "camera_models": models}
    return {"config": {}, "record": {"training_input": rec}}


def test_training_record_decides_the_size_and_warnings_name_what_differs(tmp_path, caplog):
    path = tmp_path / "m.pt"  # never opened: the record is passed in
    with caplog.at_level("INFO", logger="omnids"):
        r = resolve_model_input(path, _ckpt((96, 100), data=(96, 100)), 0.5, SMALL, None)
    assert (r.size, r.image_scale) == (InputSize(96, 100), 1.0)  # not 0.5 x 96x100: the absolute trained size
    assert "network input: 96x100 px per camera" in caplog.text and "WARNING" not in caplog.text
    caplog.clear()
    with caplog.at_level("WARNING", logger="omnids"):
        resolve_model_input(path, _ckpt((96, 100), cameras=2, models=["equidistant"] * 2), 0.5, SMALL, None)
    assert "2-camera rig; this data has 4" in caplog.text and "['equidistant'] cameras" in caplog.text
    assert "0.5x the 192x200 images" in caplog.text  # 1/8-scale data for a model trained on 1/4-scale images
    caplog.clear()
    with caplog.at_level("WARNING", logger="omnids"):
        r = resolve_model_input(path, _ckpt((96, 100), data=(96, 100)), 0.5, SMALL, InputSize(24, 25))
    assert r.image_scale == 0.25 and "0.25x its training input size 96x100" in caplog.text


def test_without_a_record_the_relative_scale_applies_or_the_error_names_checkpoint_and_option(tmp_path, caplog):
    path = tmp_path / "old.pt"
    with caplog.at_level("WARNING", logger="omnids"):
        r = resolve_model_input(path, _ckpt(), 0.5, SMALL, None)
    assert r.size == InputSize(48, 50) and "records no training input size" in caplog.text
    with pytest.raises(InputSizeError) as e:  # the tiny preset's 0.125 on 1/8-scale data: 12x12.5
        resolve_model_input(path, _ckpt(), 0.125, SMALL, None)
    assert str(path) in str(e.value) and "--input-size" in str(e.value) and "12x12.5" in str(e.value)
    assert resolve_model_input(path, _ckpt(), 0.125, SMALL, InputSize(96, 100)).image_scale == 1.0


@pytest.mark.slow  # two predictions of the shipped model (about 30 s on the shared machine)
def test_shipped_model_runs_at_its_training_size_on_eighth_scale_data(toy, tmp_path, caplog):
    shipped = run.default_checkpoint()
    if shipped is None:
        pytest.skip("the shipped model omnids/weights/omnids-cpu.pt is not in this checkout")
    found, source = training_input(shipped, torch.load(shipped, weights_only=True))
    assert found["image_size"] == InputSize(192, 200) and "training record" in source
    # the version-1 model predates the record: its sidecar omnids-cpu-v1.record.json says 96x100
    v1 = shipped.with_name("omnids-cpu-v1.pt")
    found, source = training_input(v1, torch.load(v1, weights_only=True))
    assert found["image_size"] == InputSize(96, 100) and "omnids-cpu-v1.record.json" in source
    run._SHIPPED_ANNOUNCED.clear()
    with caplog.at_level("INFO", logger="omnids"):
        for k in (1, 2):
            run.run_predict(str(toy), str(tmp_path / f"p{k}"), frames="2", progress=False)
    doc = json.loads((tmp_path / "p1" / "prediction.json").read_text())
    assert doc["input_size_px"] == [192, 200] and "training input size" in doc["input_size_from"]
    assert caplog.text.count("using the shipped CPU-trained model") == 1  # once per run, not once per call
    assert "network input: 192x200 px per camera" in caplog.text


@pytest.mark.slow  # a 1-step training run and a prediction (about 40 s on the shared machine)
def test_train_records_its_input_and_predict_uses_it(toy, tmp_path, caplog):
    """A 1-step tiny run at 48x50 stores record.training_input; predict feeds 48x50 again by default."""
    run.run_train(
        "tiny",
        [str(toy)],
        str(tmp_path / "run"),
        ["model.input.image_scale=0.5", "train.steps=1", "train.batch_size=1", "model.update.iters=1"],
        augment=False,
        progress=False,
    )
    ckpt = torch.load(tmp_path / "run" / "model.pt", weights_only=True)
    assert ckpt["record"]["training_input"]["image_size_px"] == [48, 50]
    assert ckpt["record"]["training_input"]["data_image_size_px"] == [96, 100]
    with caplog.at_level("INFO", logger="omnids"):
        run.run_predict(str(toy), str(tmp_path / "p"), checkpoint=str(tmp_path / "run" / "model.pt"), progress=False)
    assert "network input: 48x50 px per camera (the checkpoint's training input size, from its training record" in (
        caplog.text
    )


def test_training_input_record_round_trip(tmp_path):
    """The fast variant of the training test: what a run stores is what predict reads back."""
    rec = training_input_record(SMALL.scaled(0.5), SMALL)
    assert rec == {
        "image_size_px": [48, 50],
        "data_image_size_px": [96, 100],
        "cameras": 4,
        "camera_models": ["ocam"] * 4,
    }
    found, source = training_input(tmp_path / "m.pt", {"record": {"training_input": rec}})
    assert found["image_size"] == InputSize(48, 50) and source == "its training record"
    with pytest.raises(InputSizeError, match="record.training_input.*image_size_px"):
        training_input(tmp_path / "m.pt", {"record": {"training_input": {"image_size_px": [48, "x"]}}})


def test_tiny_preset_on_eighth_scale_data_names_the_knob(toy, tmp_path):
    with pytest.raises(run.OmniDSConfigError) as e:
        run.run_train("tiny", [str(toy)], str(tmp_path / "run"), ["train.steps=1"], progress=False)
    msg = str(e.value)
    assert "--config tiny" in msg and "12x12.5" in msg and "model.input.image_scale=1.0" in msg
    assert not (tmp_path / "run" / "model.pt").exists()


def test_frames_outside_the_dataset_are_refused_up_front(toy, tmp_path, user_error):
    msg = user_error(
        main, ["predict", "--method", "sweep", "--data", toy, "--out", tmp_path / "p", "--frames", "701-1000"]
    )
    assert "frames 1-2" in msg and "train 1" in msg and "test 2" in msg and ".png" not in msg
    assert not (tmp_path / "p").exists()


def test_image_scale_is_converted_to_an_input_size(toy, caplog):
    ds = run.OmniMVSDataset.open(toy)
    with caplog.at_level("WARNING", logger="omnids"):
        assert requested_input_size(ds.config, None, 0.5) == InputSize(48, 50)
    assert "converted to --input-size 48x50" in caplog.text
    assert (
        requested_input_size(ds.config, "48x50") == InputSize(48, 50) and requested_input_size(ds.config, None) is None
    )
    with pytest.raises(InputSizeError, match="12x12.5"):
        requested_input_size(ds.config, None, 0.125)
    for bad in (0.0, -0.5, float("nan")):
        with pytest.raises(InputSizeError, match="--image-scale"):
            requested_input_size(ds.config, None, bad)
    with pytest.raises(InputSizeError, match="aspect ratio"):
        requested_input_size(ds.config, "96x96")
    with pytest.raises(run.OmniDSConfigError, match="one of them"):
        run.run_predict(str(toy), "unused", method="sweep", image_scale=0.5, input_size="48x50")


def _recorded_tiny_checkpoint(path, rig_config, trained_px=(48, 50)):
    """A seeded random `tiny` model whose stored model.input.image_scale (1.0: 96x100 on the toy data) and
    training record (`trained_px`) disagree, as for any checkpoint trained at another data scale."""
    from omnids import factory
    from omnids.checkpoint import save_checkpoint

    torch.manual_seed(0)
    model = factory.build_model(run.load_run_config("tiny", ["model.input.image_scale=1.0"]).model, rig_config)
    record = training_input_record(rig_config.scaled(trained_px[0] / 96), rig_config)
    assert record["image_size_px"] == list(trained_px)
    save_checkpoint(path, model, record={"training_input": record})
    return path


@pytest.mark.filterwarnings("ignore")  # the random DINO stream is announced loudly; it is what we want here
def test_export_and_predict_default_to_the_same_input_size(toy, tmp_path, monkeypatch, capsys):
    """`omnids export` builds the file for the input size `omnids predict --checkpoint` feeds by default (both ask
    omnids.input_size.checkpoint_input): the checkpoint's training size 48x50, not its stored relative
    image_scale applied to the data (96x100), and prints it. The ONNX conversion itself is the slow tests' part:
    here it is replaced by a recorder of the model it is given."""
    import omnids.export

    cfg = run.OmniMVSDataset.open(toy).config
    ckpt = _recorded_tiny_checkpoint(tmp_path / "m.pt", cfg)
    chosen = checkpoint_input(ckpt, cfg)
    assert chosen.size == InputSize(48, 50) and "training record" in chosen.reason

    run.run_predict(str(toy), str(tmp_path / "p"), checkpoint=str(ckpt), frames="2", progress=False)
    predicted = json.loads((tmp_path / "p" / "prediction.json").read_text())["input_size_px"]

    seen = {}

    def recorder(model, rig_config, *args, **kwargs):
        seen["image_hw"] = list(model.image_hw)
        summary = omnids.export.ExportSummary(None, 1, 0.0, "recorded", 0.0, ["CPUExecutionProvider"])
        return omnids.export.ExportedModel(b"onnx", None, None, (), [], summary)

    monkeypatch.setattr(omnids.export, "export_model", recorder)
    out = tmp_path / "m.onnx"
    assert main(["export", "--checkpoint", str(ckpt), "--data", str(toy), "--out", str(out)]) == 0
    printed = capsys.readouterr().out
    assert seen["image_hw"] == predicted == [48, 50]
    assert "network input: 48x50 px per camera (the checkpoint's training input size" in printed
    # an explicit size still wins, in both spellings
    out.unlink()
    assert (
        main(["export", "--checkpoint", str(ckpt), "--data", str(toy), "--out", str(out), "--input-size", "96x100"])
        == 0
    )
    assert (
        seen["image_hw"] == [96, 100]
        and "network input: 96x100 px per camera (--input-size)" in capsys.readouterr().out
    )
