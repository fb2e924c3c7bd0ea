"""YAML alias bombs ('billion laughs') and deep nesting at every entry point that reads YAML: scene files, rig
configs, omnids run configs, `train.KEY=VALUE` overrides, `-p KEY=VALUE` generator parameters and a dataset's
splits.yaml. Each is refused by the one loader (`omnicore.typed.safe_load_yaml`) while it is parsed: exit 2, one
line naming the file or option, nothing written (conftest `user_error`). The bounded variants run the command in
a fresh process under an address-space limit and a timeout far above the refusal's time (tests/support/_hostile.py).
"""

from __future__ import annotations

import numpy as np
import pytest
from _hostile import deep_yaml, run_cli_bounded, yaml_bomb, yaml_bomb_value

from benchmark.synthetic import write_gt_only_dataset
from omnirig.cli import omnibench, omnids, rigsim
from rigsim.erp import ErpGrid

SCENE_HEAD = "format: omnirig-scene/1\n"
HOSTILE = {
    "bomb": (yaml_bomb(), "alias"),
    "deep-flow": ("x: " + "[" * 5000 + "]" * 5000 + "\n", "nest"),  # used to be a RecursionError
    "deep-block": ("x:\n" + deep_yaml(100), "nested deeper"),
}


def _scene_argv(tmp_path, text):
    scene = tmp_path / "scenes" / "hostile.yaml"
    scene.parent.mkdir(exist_ok=True)
    scene.write_text(text)
    return ["preview", "--scene-file", scene, "--scale", "0.125", "--spp", "1", "--out", tmp_path / "out" / "p.png"]


@pytest.mark.parametrize("kind", sorted(HOSTILE))
def test_scene_file(user_error, tmp_path, kind):
    text, what = HOSTILE[kind]
    msg = user_error(
        rigsim.main, _scene_argv(tmp_path, SCENE_HEAD + "description: x\n" + text), names=("hostile.yaml", what)
    )
    assert len(msg) < 400


@pytest.mark.parametrize("kind", sorted(HOSTILE))
def test_rig_config(user_error, tmp_path, kind):
    text, what = HOSTILE[kind]
    cfg = tmp_path / "rig" / "config.yaml"
    cfg.parent.mkdir()
    cfg.write_text("version: 2\n" + text)
    msg = user_error(rigsim.main, ["info", cfg], names=("config.yaml", what))
    assert len(msg) < 400


@pytest.mark.parametrize("kind", sorted(HOSTILE))
def test_generator_parameter(user_error, tmp_path, kind):
    value = yaml_bomb_value() if kind == "bomb" else "[" * 900 + "]" * 900
    what = "alias" if kind == "bomb" else "YAML"
    msg = user_error(
        rigsim.main,
        ["preview", "--scene", "urban", "-p", f"weather={value}", "--out", tmp_path / "p.png"],
        names=("weather", what),
    )
    assert len(msg) < 400  # the echoed value is capped


def test_study_generator_parameter(user_error, tmp_path):
    argv = ["study", "--rig", "omnimvs-urban", "--scene", "urban", "-p", f"weather={yaml_bomb_value()}"]
    msg = user_error(rigsim.main, [*argv, "--frames", "1", "--out", tmp_path / "study"], names=("weather", "alias"))
    assert len(msg) < 400


@pytest.fixture(scope="module")
def toy(tmp_path_factory):
    from _training_support import make_toy_dataset

    root = tmp_path_factory.mktemp("yaml_limits") / "toy"
    make_toy_dataset(root, frames=(1, 2))
    return root


@pytest.mark.parametrize("kind", sorted(HOSTILE))
def test_omnids_run_config(user_error, tmp_path, toy, kind):
    text, what = HOSTILE[kind]
    cfg = tmp_path / "run.yaml"
    cfg.write_text(text)
    msg = user_error(
        omnids.main, ["train", "--config", cfg, "--data", toy, "--out", tmp_path / "run"], names=("run.yaml", what)
    )
    assert len(msg) < 400


def test_omnids_override(user_error, tmp_path, toy):
    msg = user_error(
        omnids.main,
        ["train", "--config", "tiny", "--data", toy, "--out", tmp_path / "run", f"train.steps={yaml_bomb_value()}"],
        names=("train.steps", "alias"),
    )
    assert len(msg) < 400


GRID = ErpGrid.parse("8x32@90")


@pytest.mark.parametrize("kind", sorted(HOSTILE))
def test_splits_file(user_error, tmp_path, kind):
    text, what = HOSTILE[kind]
    ds = write_gt_only_dataset(tmp_path / "ds", GRID, {f: np.full(GRID.shape, 0.25, np.float32) for f in (1, 2)})
    (ds / "splits.yaml").write_text("format: rigsim-splits/1\n" + text)
    (tmp_path / "pred").mkdir()
    argv = ["score", "--data", ds, "--pred", tmp_path / "pred", "--frames", "test", "--out", tmp_path / "r.json"]
    msg = user_error(omnibench.main, [*argv, "--no-progress", "--no-cache"], names=("splits.yaml", what))
    assert len(msg) < 400


def test_scene_bomb_is_refused_within_bounds(tmp_path):
    """Asserted by the harness: the 387-million-string bomb under a 6 GiB address-space limit and a 120 s
    timeout (it used to take 45-94 s, or hit MemoryError, and print a 140-297 MB message)."""
    argv = _scene_argv(tmp_path, SCENE_HEAD + yaml_bomb())
    rc, out, err = run_cli_bounded("omnirig.cli.rigsim", argv)
    assert rc == 2, err[-2000:]
    assert "alias" in err and len(err) < 1000 and "Traceback" not in err
    assert not (tmp_path / "out").exists()


@pytest.mark.slow
@pytest.mark.parametrize("entry", ["rig_config", "omnids_config", "override"])
def test_other_bombs_are_refused_within_bounds(tmp_path, toy, entry):
    if entry == "rig_config":
        cfg = tmp_path / "config.yaml"
        cfg.write_text(yaml_bomb())
        module, argv = "omnirig.cli.rigsim", ["info", cfg]
    elif entry == "omnids_config":
        cfg = tmp_path / "run.yaml"
        cfg.write_text(yaml_bomb())
        module, argv = "omnirig.cli.omnids", ["train", "--config", cfg, "--data", toy, "--out", tmp_path / "run"]
    else:
        module = "omnirig.cli.omnids"
        argv = ["train", "--config", "tiny", "--data", toy, "--out", tmp_path / "run", f"train.lr={yaml_bomb_value()}"]
    rc, _, err = run_cli_bounded(module, argv)
    assert rc == 2, err[-2000:]
    assert "alias" in err and len(err) < 1000
