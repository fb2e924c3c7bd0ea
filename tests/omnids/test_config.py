"""OmniDS config: presets, overrides, validation errors, round trips."""

from __future__ import annotations

import dataclasses

import pytest

from omnids.config import (
    PRESET_NAMES,
    OmniDSConfig,
    OmniDSConfigError,
    config_from_dict,
    config_to_dict,
    load_config,
    save_config,
)


@pytest.mark.parametrize("name", PRESET_NAMES)
def test_presets_load_and_round_trip(name, tmp_path):
    cfg = load_config(name)
    assert cfg.preset == name
    assert config_from_dict(config_to_dict(cfg)) == cfg
    save_config(cfg, tmp_path / "resolved.yaml")
    assert load_config(tmp_path / "resolved.yaml") == cfg


def test_paper_preset_spells_out_the_defaults():
    # paper.yaml lists every key; it must agree with the dataclass defaults (the paper's values).
    assert config_to_dict(load_config("paper")) == config_to_dict(OmniDSConfig(preset="paper"))


def test_paper_values():
    m = load_config("paper").model
    assert (m.cnn.channels, m.dino.out_channels) == (32, 32)
    assert m.dino.model_name == "vit_small_patch16_dinov3" and m.dino.depth is None
    assert (m.similarity.groups, m.similarity.pyramid_levels, m.similarity.radius) == (8, 4, 4)
    assert (m.context.heads, m.context.points) == (4, 4)
    assert m.similarity.sweep_stride == 2 and m.erp.grid == "legacy"
    assert load_config("paper").loss.gamma == 0.9


def test_overrides_are_typed_and_checked():
    cfg = load_config(
        "tiny",
        [
            "model.context.deformable=false",
            "model.update.iters=5",
            "model.dino.weights=/w.pth",
            "model.similarity.unet_channels=[2, 4, 4]",
            "loss.gamma=0.8",
        ],
    )
    assert cfg.model.context.deformable is False and cfg.model.update.iters == 5
    assert cfg.model.dino.weights == "/w.pth" and cfg.model.similarity.unet_channels == (2, 4, 4)
    assert cfg.loss.gamma == 0.8
    with pytest.raises(OmniDSConfigError, match="unknown key 'model.context.deformabel'"):
        load_config("tiny", ["model.context.deformabel=false"])
    with pytest.raises(OmniDSConfigError, match="'model.update.iters': expected an integer"):
        load_config("tiny", ["model.update.iters=many"])
    with pytest.raises(OmniDSConfigError, match="one of"):
        load_config("tiny", ["model.similarity.features=rgb"])
    with pytest.raises(OmniDSConfigError, match="dotted.key=value"):
        load_config("tiny", ["model.update.iters"])


def test_cross_field_validation_names_the_keys():
    with pytest.raises(OmniDSConfigError, match="context.deformable"):
        load_config("tiny", ["model.context.use_dino=false"])  # deformable attention needs DINO
    with pytest.raises(OmniDSConfigError, match="at least one similarity volume"):
        load_config("tiny", ["model.similarity.correlation=false", "model.similarity.consensus=false"])
    with pytest.raises(OmniDSConfigError, match="similarity.groups"):
        load_config("tiny", ["model.similarity.groups=3"])


def test_yaml_file_errors_name_the_file(tmp_path):
    p = tmp_path / "bad.yaml"
    p.write_text("model:\n  cnn: {channels: 8, width: 3}\n")
    with pytest.raises(OmniDSConfigError, match=r"bad\.yaml.*unknown config key\(s\) \['width'\] under 'model.cnn'"):
        load_config(p)
    with pytest.raises(OmniDSConfigError, match="not a preset"):
        load_config(tmp_path / "missing.yaml")


def test_config_is_frozen():
    cfg = load_config("tiny")
    with pytest.raises(dataclasses.FrozenInstanceError):
        cfg.model.update.iters = 3  # type: ignore[misc]


# -- the training config (omnids.engine.TrainConfig, omnids/presets/train/*.yaml) ---------------------
from omnids.engine import TrainConfig  # noqa: E402
from omnids.run import load_run_config, resolved_config_yaml, train_preset_names  # noqa: E402


def test_training_presets_load_and_are_typed():
    names = train_preset_names()
    assert {"tiny", "small", "paper", "paper-things", "paper-finetune", "distill", "sunny-ablation"} <= set(names)
    for name in names:
        run = load_run_config(name)
        assert isinstance(run.train, TrainConfig) and run.source.endswith(f"train/{name}.yaml")
    tiny = load_run_config("tiny")
    assert tiny.model == load_config("tiny") and (tiny.train.steps, tiny.train.batch_size, tiny.train.lr) == (
        2000,
        2,
        1e-3,
    )
    paper = load_run_config("paper-things")
    assert paper.model.model == load_config("paper").model and paper.train.epochs == 30
    # RomniStereo's recipe (train.py): batch 1, one-cycle peak 5e-4; 30 epochs of OmniThings' 9216 frames
    assert (paper.train.batch_size, paper.train.lr, paper.train.weight_decay) == (1, 5e-4, 1e-5)
    assert paper.train.resolved(9216).steps == 276480 and paper.train.resolved(9216, world=4).steps == 69120
    assert load_run_config("paper-finetune").train.lr == 5e-4
    assert load_run_config("paper-finetune").recipe.requires_init
    # the CPU recipes of docs/results.md fine-tune a checkpoint (block 2, and the shipped model on every family)
    for name, steps, lr in (("cpu-finetune", 300, 1e-4), ("cpu-mix", 2000, 2e-4)):
        run = load_run_config(name)
        assert run.recipe.requires_init and (run.train.steps, run.train.batch_size, run.train.lr) == (steps, 2, lr)
    assert load_run_config("distill").train.epochs == 1 and load_run_config("distill").train.lr == 5e-4


def test_train_overrides_are_typed_and_named():
    run = load_run_config("tiny", ["train.steps=500", "train.amp=false", "train.lr=3.0e-4", "model.update.iters=3"])
    assert (run.train.steps, run.train.amp, run.train.lr, run.model.model.update.iters) == (500, False, 3e-4, 3)
    for bad, match in (
        ("train.steps=1.5", r"'train.steps': expected an integer, got 1.5"),
        ("train.amp=1", r"'train.amp': expected true or false, got 1"),
        ("train.stepz=1", r"unknown key 'train.stepz'"),
        ("train.epochs=-2", r"'train.epochs': expected null or a positive number"),
        ("train.pct_start=1", r"'train.pct_start'"),
    ):
        with pytest.raises(OmniDSConfigError, match=match):
            load_run_config("tiny", [bad])
    # an explicit step count replaces a recipe's epochs, unless epochs are given too
    assert load_run_config("paper", ["train.steps=10"]).train.resolved(9216).steps == 10
    # epochs win over steps: 2 epochs of 8 frames at the paper recipe's batch 1 (RomniStereo's) are 16 steps
    assert load_run_config("paper", ["train.steps=10", "train.epochs=2"]).train.resolved(8).steps == 16
    with pytest.raises(dataclasses.FrozenInstanceError):
        run.train.steps = 3  # type: ignore[misc]


def test_sunny_ablation_variants_are_the_table_rows():
    rows = load_run_config("sunny-ablation").recipe.variants
    assert sorted(rows) == ["t3a", "t3b", "t3c", "t3d", "t3e", "t3f", "t4a", "t4b", "t4c"]
    full = load_run_config("sunny-ablation").model.model
    models = {name: load_run_config("sunny-ablation", variant=name).model.model for name in rows}
    assert models["t3f"] == models["t4c"] == full
    assert models["t3a"].similarity.features == "dino" and not models["t3a"].context.use_cnn
    assert not models["t3b"].context.use_dino and not models["t3b"].similarity.consensus
    assert models["t3e"].similarity.consensus and not models["t3e"].context.deformable
    assert not models["t4a"].similarity.spatial_aggregation and not models["t4a"].similarity.consensus
    assert load_run_config("sunny-ablation", variant="t3b").model.preset == "sunny-ablation:t3b"


def test_run_config_files_base_and_resolved_round_trip(tmp_path):
    p = tmp_path / "mine.yaml"
    p.write_text("base: tiny\nmodel_preset: tiny\nmodel: {update: {iters: 2}}\ntrain: {batch_size: 1}\n")
    run = load_run_config(str(p))
    assert run.train.steps == 2000 and run.train.batch_size == 1 and run.model.model.update.iters == 2
    assert run.model.model.cnn == load_config("tiny").model.cnn and run.model.preset == "mine"
    (tmp_path / "config.yaml").write_bytes(resolved_config_yaml(run.model, run.train))
    again = load_run_config(str(tmp_path / "config.yaml"))
    assert again.train == run.train and again.model.model == run.model.model
    # the shipped model's training file (base: tiny, model sections from the defaults) still resolves
    shipped = load_run_config("omnids/weights/omnids-cpu-things.train.yaml", ["train.steps=400"])
    assert (shipped.train.steps, shipped.train.lr, shipped.train.batch_size) == (400, 5e-4, 2)


def test_a_run_config_file_reads_yaml12_floats_like_the_command_line(tmp_path):
    """Issue 25's bug: `train.lr=1e-5` worked on the command line while `lr: 1e-5` in a file was refused (YAML 1.1
    reads it as a string). One loader reads both."""
    from omnids.run import load_run_config

    path = tmp_path / "run.yaml"
    path.write_text("base: tiny\ntrain:\n  lr: 1e-5\n  weight_decay: 3e-4\n")
    from_file = load_run_config(str(path))
    from_cli = load_run_config("tiny", ["train.lr=1e-5", "train.weight_decay=3e-4"])
    assert from_file.train.lr == from_cli.train.lr == 1e-5
    assert from_file.train.weight_decay == from_cli.train.weight_decay == 3e-4
