"""Malformed input to the omnids CLI: checkpoints, options and training configs. Each case must end with
exit status 2 and one line naming the file and the field, no traceback, and nothing written outside
--out (the `user_error` fixture of conftest.py checks all of that)."""

from __future__ import annotations

import pickle
import shutil
from pathlib import Path

import pytest
import torch
from _training_support import make_toy_dataset

from omnicore import typed
from omnids import factory
from omnids.checkpoint import save_checkpoint
from omnids.config import load_config
from omnids.run import load_run_config
from omnirig.cli.omnids import main

# a CNN-only tiny model for the 96x100 images of the toy dataset (no DINO stream: fast to build)
V1 = Path(__file__).resolve().parents[2] / "omnids" / "weights" / "omnids-cpu-v1.pt"  # shipped before the record
TINY = ["model.input.image_scale=1.0", "model.context.use_dino=false", "model.context.deformable=false"]


@pytest.fixture(scope="module")
def good(tmp_path_factory):
    """(dataset root, a valid checkpoint, its contents) outside the tests' tmp_path."""
    base = tmp_path_factory.mktemp("malformed")
    rig_config = make_toy_dataset(base / "toy", frames=(1, 2))
    torch.manual_seed(0)
    model = factory.build_model(load_config("tiny", TINY), rig_config)
    save_checkpoint(base / "good.pt", model)
    return base / "toy", base / "good.pt", torch.load(base / "good.pt", weights_only=True)


class _Planted:
    def __init__(self, marker):
        self.marker = str(marker)

    def __reduce__(self):
        return (open, (self.marker, "w"))


def _variant(ckpt: dict, case: str, tmp_path) -> dict | list:
    """A damaged copy of the good checkpoint. Except in the integrity cases, the recorded SHA-256 is dropped, as
    in a checkpoint written elsewhere or before it was recorded, so that the case's own check is reached."""
    if case == "bit_flip":  # the weights changed after writing, the record kept
        sd = {k: v.clone() for k, v in ckpt["state_dict"].items()}
        name = next(k for k, v in sd.items() if v.is_floating_point() and v.numel() > 1)
        sd[name].view(-1)[0] = -sd[name].view(-1)[0] + 1.0
        return {**ckpt, "state_dict": sd}
    if case == "hash_not_hex":
        return {**ckpt, "weights_sha256": {"state_dict": "not a hash"}}
    ckpt = {k: v for k, v in ckpt.items() if k != "weights_sha256"}
    sd = dict(ckpt["state_dict"])
    name = next(k for k, v in sd.items() if v.is_floating_point() and v.ndim >= 2)
    if case == "missing_key":
        del sd[name]
    elif case == "unexpected_key":
        sd["extra.weight"] = torch.zeros(2)
    elif case == "wrong_shape":
        sd[name] = torch.zeros(*sd[name].shape[:-1], sd[name].shape[-1] + 1)
    elif case == "nan_weights":
        sd[name] = sd[name].clone()
        sd[name].view(-1)[0] = float("nan")
    elif case == "no_state_dict":
        return {k: v for k, v in ckpt.items() if k != "state_dict"}
    elif case == "non_dict":
        return [1, 2, 3]
    elif case == "config_not_mapping":
        return {**ckpt, "config": "tiny"}
    elif case == "config_unknown_key":
        return {**ckpt, "config": {**ckpt["config"], "modle": {}}}
    elif case == "planted_pickle":
        return {**ckpt, "provenance": _Planted(tmp_path / "PWNED")}
    elif case == "huge_weights":  # finite, yet every prediction would overflow to NaN
        sd[name] = torch.full_like(sd[name], 1e30)
    elif case == "config_version":
        return {**ckpt, "config": {**ckpt["config"], "version": 99}}
    return {**ckpt, "state_dict": sd}


CHECKPOINT_CASES = {  # case -> words the message must contain
    "missing_key": ("field 'state_dict'", "missing"),
    "unexpected_key": ("field 'state_dict'", "unexpected"),
    "wrong_shape": ("field 'state_dict.", "shape"),
    "nan_weights": ("field 'state_dict.", "NaN"),
    "no_state_dict": ("missing field", "state_dict"),
    "non_dict": ("expected a mapping", "list"),
    "config_not_mapping": ("field 'config'",),
    "config_unknown_key": ("field 'config'", "modle"),
    "planted_pickle": ("refused", "weights_only=True"),
    # issue 28
    "bit_flip": ("field 'state_dict'", "SHA-256", "changed or damaged"),
    "hash_not_hex": ("field 'weights_sha256'", "64 hex digits"),
    "huge_weights": ("field 'state_dict.", "exceed"),
    "config_version": ("field 'config'", "version"),
}


@pytest.mark.parametrize("case", sorted(CHECKPOINT_CASES))
def test_predict_refuses_a_bad_checkpoint(case, good, tmp_path, user_error):
    root, _, ckpt = good
    bad = tmp_path / f"{case}.pt"
    torch.save(_variant(ckpt, case, tmp_path), bad)
    user_error(
        main,
        ["predict", "--data", root, "--out", tmp_path / "pred", "--checkpoint", bad],
        names=(bad.name, *CHECKPOINT_CASES[case]),
    )
    assert not (tmp_path / "PWNED").exists() and not (tmp_path / "pred").exists()


@pytest.mark.parametrize("case", ["empty", "truncated", "garbage", "bare_pickle", "folder", "missing"])
def test_predict_refuses_an_unreadable_checkpoint(case, good, tmp_path, user_error):
    root, path, _ = good
    bad = tmp_path / f"{case}.pt"
    if case == "empty":
        bad.write_bytes(b"")
    elif case == "truncated":
        data = path.read_bytes()
        bad.write_bytes(data[: len(data) // 2])
    elif case == "garbage":
        bad.write_bytes(b"\x00\x01not a torch file" * 50)
    elif case == "bare_pickle":
        bad.write_bytes(pickle.dumps(_Planted(tmp_path / "PWNED")))
    elif case == "folder":
        bad.mkdir()
    expected = {
        "empty": "empty",
        "truncated": "truncated or corrupt",
        "garbage": "not a readable",
        "bare_pickle": "",
        "folder": "not found",
        "missing": "not found",
    }[case]
    user_error(
        main,
        ["eval" if case == "missing" else "predict", "--data", root, "--out", tmp_path / "pred", "--checkpoint", bad],
        names=(bad.name, expected),
    )
    assert not (tmp_path / "PWNED").exists()


def test_train_init_and_distill_teacher_refuse_bad_checkpoints(good, tmp_path, user_error):
    root, _, ckpt = good
    empty = tmp_path / "empty.pt"
    empty.write_bytes(b"")
    user_error(
        main,
        ["train", "--config", "tiny", "--data", root, "--init", empty, "--out", tmp_path / "ft"],
        names=("empty.pt", "empty"),
    )
    nan = tmp_path / "nan.pt"
    torch.save(_variant(ckpt, "nan_weights", tmp_path), nan)
    user_error(
        main, ["distill", "--teacher", nan, "--data", root, "--out", tmp_path / "student"], names=("nan.pt", "NaN")
    )
    future = tmp_path / "future.pt"  # a config version this suite does not know: the error names the checkpoint
    torch.save(_variant(ckpt, "config_version", tmp_path), future)
    for argv in (
        ["train", "--config", "tiny", "--data", root, "--init", future, "--out", tmp_path / "ft"],
        ["distill", "--teacher", future, "--data", root, "--out", tmp_path / "student"],
    ):
        user_error(main, argv, names=("future.pt", "field 'config'", "version"))


def test_a_bit_flipped_checkpoint_file_is_refused(good, tmp_path, user_error):
    """A single bit flipped in the stored bytes of a weight tensor (not in the zip structure) used to load
    silently; the recorded SHA-256 of the weights refuses it."""
    root, path, ckpt = good
    name, tensor = max(ckpt["state_dict"].items(), key=lambda kv: kv[1].numel())
    data = bytearray(path.read_bytes())
    at = data.find(tensor.numpy().tobytes()[:256])
    assert at > 0, "the tensor's bytes are stored as they are"
    data[at + 100] ^= 0x10
    bad = tmp_path / "flipped.pt"
    bad.write_bytes(bytes(data))
    user_error(
        main,
        ["predict", "--data", root, "--out", tmp_path / "pred", "--checkpoint", bad],
        names=("flipped.pt", "SHA-256"),
    )


def test_weights_that_overflow_every_output_are_refused(good, tmp_path, capsys):
    """Issue 28: finite weights below the magnitude limit can still overflow every output; `omnids predict` used
    to write an all-NaN prediction with exit 0. Now refused at the first frame: exit 2, one error line (besides
    the progress bar), no traceback, no prediction written."""
    root, _, ckpt = good
    sd = {
        k: (torch.full_like(v, 9e5) if v.is_floating_point() and v.ndim >= 2 else v)
        for k, v in ckpt["state_dict"].items()
    }
    bad = tmp_path / "overflow.pt"
    torch.save({**{k: v for k, v in ckpt.items() if k != "weights_sha256"}, "state_dict": sd}, bad)
    capsys.readouterr()
    rc = main([str(a) for a in ["predict", "--data", root, "--out", tmp_path / "pred", "--checkpoint", bad]])
    err = capsys.readouterr().err
    errors = [ln for ln in err.splitlines() if "error:" in ln]
    assert rc == 2 and "Traceback" not in err, err
    assert len(errors) == 1 and "NaN or infinite" in errors[0], err
    assert not list(tmp_path.rglob("*.tiff"))


def test_checkpoints_without_a_recorded_hash_still_load(good, tmp_path):
    """The version-1 shipped weights and every checkpoint written before the record existed have no
    `weights_sha256`."""
    from omnids.checkpoint import read_checkpoint

    assert "weights_sha256" not in torch.load(V1, weights_only=True)
    assert read_checkpoint(V1, ("state_dict",))["state_dict"]
    _, path, ckpt = good
    assert ckpt["weights_sha256"]["state_dict"]  # new checkpoints carry it
    legacy = tmp_path / "legacy.pt"
    torch.save({k: v for k, v in ckpt.items() if k != "weights_sha256"}, legacy)
    assert read_checkpoint(legacy, ("state_dict",))["config"] == ckpt["config"]


def test_train_resume_refuses_a_step_beyond_its_run(good, tmp_path, user_error):
    root, _, _ = good
    run = tmp_path / "run"
    run.mkdir()
    state = {
        "format": "omnids-checkpoint/1",
        "task": "stereo",
        "step": 10**12,
        "model": {},
        "optimizer": {},
        "scheduler": {},
        "rng": {"torch": torch.get_rng_state()},
        "train_config": {"steps": 2},
        "history": [],
    }
    torch.save(state, run / "last.pt")
    user_error(
        main,
        ["train", "--config", "tiny", "--data", root, "--out", run, "--resume", *TINY],
        names=("last.pt", "field 'step'", "1000000000000", "train_config.steps"),
        may_write=("run",),
    )


def test_train_resume_refuses_a_planted_last_pt(good, tmp_path, user_error):
    root, _, _ = good
    run = tmp_path / "run"
    run.mkdir()
    torch.save({"format": "omnids-checkpoint/1", "model": _Planted(tmp_path / "PWNED")}, run / "last.pt")
    user_error(
        main,
        ["train", "--config", "tiny", "--data", root, "--out", run, "--resume", *TINY],
        names=("last.pt", "refused"),
        may_write=("run",),
    )
    assert not (tmp_path / "PWNED").exists()


@pytest.mark.parametrize(
    "override, names",
    [
        ("train.steps=1.5", ("train.steps", "an integer")),
        ("train.amp=1", ("train.amp", "true or false")),
        ("train.stepz=3", ("train.stepz", "unknown")),
        ("train.lr=-1", ("train.lr", "positive")),
        ("train.batch_size=0", ("train.batch_size", ">= 1")),
        ("train.device=tpu", ("train.device", "cuda")),
        ("model.update.iters=many", ("model.update.iters", "an integer")),
    ],
)
def test_train_refuses_bad_overrides(override, names, good, tmp_path, user_error):
    root, _, _ = good
    user_error(main, ["train", "--config", "tiny", "--data", root, "--out", tmp_path / "run", override], names=names)


def test_train_refuses_a_training_frame_without_images_before_it_starts(tmp_path, user_error):
    """A frame of the training split whose images are missing (a render that failed for it) is named at the
    start, not when a step draws it hours later; nothing is written."""
    make_toy_dataset(tmp_path / "toy", frames=(1, 2, 3, 4))
    for k in range(1, 5):
        (tmp_path / "toy" / f"cam{k}" / "00002.png").unlink()
    argv = ["train", "--config", "tiny", "--data", tmp_path / "toy", "--out", tmp_path / "run", *TINY]
    user_error(main, argv, names=("toy", "--split train", "1 of 3 selected frames have no camera images (2)"))
    assert not (tmp_path / "run").exists()


@pytest.mark.parametrize(
    "text, names",
    [
        ("train: 5\n", ("run.yaml", "'train'", "mapping")),
        ("- a\n- b\n", ("run.yaml", "mapping")),
        ("train: {steps: [1\n", ("run.yaml", "YAML")),
        ("base: nope\n", ("run.yaml", "'base'")),
        ("train: {amp: yes please}\n", ("run.yaml", "train.amp")),
        ("model_preset: 3\n", ("run.yaml", "model_preset")),
        ("model_preset: huge\n", ("run.yaml", "model_preset", "tiny")),
        ("variants: {a: 1}\n", ("run.yaml", "variants.a")),
    ],
)
def test_train_refuses_bad_run_config_files(text, names, good, tmp_path, user_error):
    root, _, _ = good
    cfg = tmp_path / "run.yaml"
    cfg.write_text(text)
    user_error(main, ["train", "--config", cfg, "--data", root, "--out", tmp_path / "run"], names=names)


def test_train_refuses_bad_options(good, tmp_path, user_error):
    root, _, _ = good
    user_error(
        main,
        ["train", "--config", tmp_path / "nope.yaml", "--data", root, "--out", tmp_path / "run"],
        names=("nope.yaml", "--config"),
    )
    user_error(
        main,
        ["train", "--config", "sunny-ablation", "--variant", "t9z", "--data", root, "--out", tmp_path / "run"],
        names=("sunny-ablation.yaml", "t9z", "variants"),
    )
    user_error(
        main,
        ["train", "--config", "paper-finetune", "--data", root, "--out", tmp_path / "run"],
        names=("paper-finetune.yaml", "--init"),
    )
    user_error(
        main,
        ["train", "--config", "tiny", "--data", root, root, "--weights", "1", "--out", tmp_path / "run"],
        names=("--weights",),
    )
    user_error(
        main,
        ["train", "--config", "tiny", "--data", root, "--weights", "nan", "--out", tmp_path / "run"],
        names=("--weights",),
    )
    user_error(
        main,
        ["train", "--config", "tiny", "--data", root, "--val-frames", "-2", "--out", tmp_path / "run"],
        names=("--val-frames",),
    )
    (tmp_path / "afile").write_text("x")
    user_error(
        main, ["train", "--config", "tiny", "--data", root, "--out", tmp_path / "afile"], names=("afile", "is a file")
    )
    (tmp_path / "done").mkdir()
    (tmp_path / "done" / "last.pt").write_bytes(b"x")
    user_error(
        main, ["train", "--config", "tiny", "--data", root, "--out", tmp_path / "done"], names=("done", "--resume")
    )


def test_predict_refuses_to_write_into_the_dataset(good, tmp_path, user_error):
    root, path, _ = good
    for out in (root / "omnidepth_gt_640", root, root / "cam1" / "sub"):
        user_error(main, ["predict", "--data", root, "--out", out, "--checkpoint", path], names=(str(out), "--out"))
    user_error(main, ["eval", "--data", root, "--out", root, "--checkpoint", path], names=(str(root), "--out"))
    assert sorted(p.name for p in (root / "omnidepth_gt_640").iterdir()) == ["00001.tiff", "00002.tiff"]


def test_predict_refuses_bad_options(good, tmp_path, user_error):
    root, path, _ = good
    user_error(
        main,
        ["predict", "--data", root, "--out", tmp_path / "p", "--checkpoint", path, "--iters", "0"],
        names=("--iters",),
    )
    user_error(
        main,
        ["predict", "--data", root, "--out", tmp_path / "p", "--checkpoint", path, "--image-scale", "-1"],
        names=("--image-scale",),
    )
    user_error(
        main,
        ["predict", "--data", tmp_path / "nodata", "--out", tmp_path / "p", "--checkpoint", path],
        names=("nodata", "config.yaml"),
    )


def test_latency_refuses_bad_options(good, user_error):
    _, path, _ = good
    user_error(main, ["latency", "--checkpoint", path, "--rig", "omnimvs-urban", "--runs", "0"], names=("--runs",))
    user_error(main, ["latency", "--config", "tiny", "model.update.iters=0.5"], names=("model.update.iters",))


def test_train_resume_checks_the_step_against_the_run_being_resumed(good, tmp_path, user_error):
    """A last.pt whose own record does not bound its step (steps stored as a float) is still refused: its step is
    checked against the steps of the run being resumed."""
    root, _, _ = good
    run = tmp_path / "run"
    run.mkdir()
    overrides = [*TINY, "train.steps=3"]
    train_config = typed.to_plain(load_run_config("tiny", overrides).train)
    train_config["steps"] = 3.0  # equal to the run's steps, but not an int: the file's own check cannot bound it
    state = {
        "format": "omnids-checkpoint/1",
        "task": "stereo",
        "step": 10**12,
        "model": {},
        "optimizer": {},
        "scheduler": {},
        "rng": {"torch": torch.get_rng_state()},
        "train_config": train_config,
        "history": [],
    }
    torch.save(state, run / "last.pt")
    user_error(
        main,
        ["train", "--config", "tiny", "--data", root, "--out", run, "--resume", *overrides],
        names=("last.pt", "field 'step'", "1000000000000", "run being resumed", "train.steps"),
        may_write=("run",),
    )


def test_predict_never_reads_the_gt_and_eval_checks_it_first(good, tmp_path, user_error, capsys):
    """predict needs no GT: a damaged GT file does not stop it; eval scores every frame: a missing GT is refused
    before the first prediction (nothing written)."""
    root, path, _ = good
    data = tmp_path / "data"
    shutil.copytree(root, data)
    (data / "omnidepth_gt_640" / "00001.tiff").write_bytes(b"not a TIFF")
    argv = ["predict", "--data", data, "--out", tmp_path / "pred", "--checkpoint", path, "--frames", "1"]
    assert main([str(a) for a in argv]) == 0
    assert (tmp_path / "pred" / "00001.tiff").is_file()
    (data / "omnidepth_gt_640" / "00002.tiff").unlink()
    msg = user_error(
        main,
        ["eval", "--data", data, "--out", tmp_path / "ev", "--checkpoint", path, "--frames", "1-2"],
        names=("00002.tiff", "ground truth missing", "1 of 2"),
    )
    assert "omnids predict" in msg
    assert not (tmp_path / "ev").exists()
