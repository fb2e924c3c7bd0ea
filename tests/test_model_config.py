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
    cfg = load_config("tiny", ["model.context.deformable=false", "model.update.iters=5", "model.dino.weights=/w.pth",
                               "model.similarity.unet_channels=[2, 4, 4]", "loss.gamma=0.8"])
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
