"""The `rigsim` command line: every subcommand end to end on tiny inputs."""

from __future__ import annotations

import json

import numpy as np
import pytest
from tiny_render import TINY_RIG, TINY_SCENE

from omnirig.cli.rigsim import build_parser, main
from rigsim import OmniMVSDataset, load_rig
from rigsim.dataset import read_png, read_split_file
from rigsim.riginfo import coverage_palette


def test_help_of_every_subcommand(capsys):
    for cmd in ([], ["doctor"], ["scenes"], ["info"], ["masks"], ["render"], ["preview"]):
        with pytest.raises(SystemExit) as exc:
            main([*cmd, "--help"])
        assert exc.value.code == 0
    text = capsys.readouterr().out
    assert "first steps" in text and "--scene-file" in text and "--spp" in text


def test_info_prints_the_spec_numbers_of_the_sunny_rig(capsys):
    assert main(["info", "omnimvs-urban"]) == 0
    out = capsys.readouterr().out
    # invalid-pixel counts of spec 3.7 and the 0.6 sqrt(2) / 1.2 m baselines of spec 4.2
    for count in ("201591", "141482", "189043", "196475"):
        assert count in out
    assert "cam1-cam2 0.8485" in out and "cam1-cam3 1.2000" in out
    assert main(["info", "equidistant-220", "--json"]) == 0
    info = json.loads(capsys.readouterr().out)
    assert info["num_cameras"] == 4 and info["cameras"][0]["model"] == "equidistant"


def test_masks_writes_masks_config_and_coverage(tmp_path, capsys):
    out = tmp_path / "masks"
    assert main(["masks", "omnimvs-urban", "--out", str(out), "--scale", "0.25", "--erp", "40x80"]) == 0
    text = capsys.readouterr().out
    assert "coverage at 10 m" in text
    cfg = load_rig("omnimvs-urban").scaled(0.25)
    ds = OmniMVSDataset.open(out)
    for k, entry in enumerate(cfg.cameras):
        np.testing.assert_array_equal(read_png(out / f"mask{k + 1}.png") != 0, entry.camera.invalid_mask())
        assert ds.config.cameras[k].camera.image_size == (192, 200)
    cov = read_png(out / "coverage_erp.png")  # the 40x80 map with its legend (one swatch per camera count) below
    assert cov.shape[0] > 40 and cov.shape[1] >= 80 and cov.shape[2] == 3
    palette = (coverage_palette(4) * 255).round().astype(np.uint8)
    for colour in palette:  # the legend shows every count's colour, 0 to 4 cameras, whether seen or not
        assert (np.abs(cov[..., :3].astype(int) - colour).max(axis=-1) <= 1).any()


def test_scenes_lists_generators_and_parameters(capsys):
    assert main(["scenes"]) == 0
    out = capsys.readouterr().out
    assert "analytic" in out and "things" in out
    assert main(["scenes", "analytic"]) == 0
    assert "sphere_radius_m" in capsys.readouterr().out
    assert main(["scenes", "nope"]) == 2


def test_doctor_json(capsys):
    assert main(["doctor", "--json", "--no-cuda"]) == 0
    rep = json.loads(capsys.readouterr().out)
    assert rep["decision"]["variant"] in ("llvm_ad_rgb", "scalar_rgb")
    assert rep["probes"] and rep["mitsuba"]


@pytest.mark.render
def test_render_then_rerun_skips_everything(tmp_path, capsys):
    out = tmp_path / "tiny"
    argv = [
        "render",
        *TINY_SCENE,
        *TINY_RIG,
        "--frames",
        "1-2",
        "--out",
        str(out),
        "--seed",
        "5",
        "--spp",
        "2",
        "--max-depth",
        "3",
        "--erp",
        "40x80",
        "--test-frames",
        "2",
        "--no-progress",
    ]
    assert main(argv) == 0
    assert "2 frame(s) rendered" in capsys.readouterr().out
    assert main(argv) == 0
    assert "0 frame(s) rendered, 2 already done" in capsys.readouterr().out
    assert read_split_file(out / "splits.yaml") == {"train": [1], "test": [2]}
    assert OmniMVSDataset.open(out).read_gt_invdepth(1, erp_width=80).shape == (40, 80)
    # other settings into the same folder: a clear error, exit status 2
    assert main([*argv[:-1], "--spp", "4"]) == 2
    assert "other settings" in capsys.readouterr().err


@pytest.mark.render
def test_preview_writes_one_contact_sheet(tmp_path, capsys):
    sheet = tmp_path / "sheet.png"
    assert (
        main(
            [
                "preview",
                "--scene",
                "analytic",
                "-p",
                "shape=box",
                "--rig",
                "omnimvs-urban",
                "--scale",
                "0.125",
                "--spp",
                "1",
                "--erp",
                "80x160",
                "--out",
                str(sheet),
            ]
        )
        == 0
    )
    img = read_png(sheet)
    assert img.ndim == 3 and img.shape[1] >= 4 * 100 and img.std() > 0
    assert "wrote" in capsys.readouterr().out


def test_usage_errors_exit_2_with_a_message(tmp_path, capsys):
    assert main(["render", "--scene", "no_such_scene", "--frames", "1", "--out", str(tmp_path / "x")]) == 2
    assert "unknown scene generator" in capsys.readouterr().err
    assert main(["render", "--scene", "analytic", "-p", "oops", "--frames", "1", "--out", str(tmp_path / "x")]) == 2
    assert "KEY=VALUE" in capsys.readouterr().err
    assert main(["info", "no-such-rig"]) == 2
    assert "unknown rig" in capsys.readouterr().err
    assert main(["render", "--scene", "analytic", "--frames", "3-1", "--out", str(tmp_path / "x")]) == 2


def test_parser_defaults():
    args = build_parser().parse_args(["render", "--scene", "things", "--frames", "1-64", "--out", "d"])
    assert (args.spp, args.scale, args.erp, args.jobs, args.rig, args.pixel_filter) == (
        16,
        1.0,
        "full",
        1,
        "omnimvs-urban",
        "box",
    )
    args = build_parser().parse_args(["preview", "--scene", "things", "--out", "p.png"])
    assert (args.spp, args.scale) == (4, 0.5)


def test_min_depth_override_is_the_same_for_masks_preview_and_render(tmp_path):
    """Issue 13 bug: with dataset.min_depth: 3 in the rig, `--min-depth 2` gave 3.0 in masks/preview but
    2.0 in render. The override is applied once (RigConfig.with_overrides) and the loaded config is untouched."""
    import yaml

    from omnirig.cli.rigsim import _load_cfg
    from rigsim import read_config
    from rigsim.render.generate import DatasetJob, SceneSource

    src = load_rig("omnimvs-urban")
    rig = tmp_path / "rig"
    rig.mkdir()
    data = yaml.safe_load(_preset_path().read_text())
    data["dataset"]["min_depth"] = 3
    (rig / "config.yaml").write_text(yaml.safe_dump(data, sort_keys=False))
    loaded = read_config(rig / "config.yaml")
    assert loaded.index.min_depth_m == 3.0
    over = loaded.with_overrides(min_depth_m=2.0)
    assert over.index.min_depth_m == 2.0 and over.min_depth_m == 2.0 and "min_depth" not in over.dataset
    assert loaded.index.min_depth_m == 3.0 and loaded.dataset["min_depth"] == 3  # not mutated
    # masks and preview (_load_cfg) and render (DatasetJob.rig_config) give the same config
    cli_cfg = _load_cfg(str(rig), 0.0625, 2.0)
    job = DatasetJob(
        out=tmp_path / "o",
        rig_source=str(rig),
        scene=SceneSource("analytic"),
        frames=(1,),
        scale=0.0625,
        min_depth_m=2.0,
    )
    assert cli_cfg.index == job.rig_config().index and cli_cfg.index.min_depth_m == 2.0
    assert main(["masks", str(rig), "--scale", "0.0625", "--min-depth", "2", "--out", str(tmp_path / "m")]) == 0
    written = read_config(tmp_path / "m" / "config.yaml")
    assert written.index.min_depth_m == 2.0 and written.min_depth_m == 2.0
    assert src.index.min_depth_m == 1.65


def _preset_path():
    from importlib import resources

    return resources.files("rigsim.presets") / "omnimvs-urban.yaml"
