"""`rigsim study` (omnirig.study): one tiny study (two rigs, one frame, 1/8 scale, 2 spp) run through
`main(argv)`, checked against `omnibench score` on the same files; the geometry helpers against
closed-form answers; bad rig specifications."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from omnirig import study
from rigsim import rigdesign

ARGS = [
    "--scene",
    "things",
    "-p",
    "n_objects_min=4",
    "-p",
    "n_objects_max=8",
    "--frames",
    "1",
    "--scale",
    "0.125",
    "--spp",
    "2",
    "--seed",
    "3",
    "--prior-frames",
    "1",
    "--no-progress",
]


@pytest.fixture(scope="module")
def tiny_study(tmp_path_factory):
    pytest.importorskip("mitsuba")
    from omnids.run import default_checkpoint

    out = tmp_path_factory.mktemp("study") / "s"
    argv = ["--rig", "omnimvs-urban", "--rig", "ring:n=3", *ARGS, "--out", str(out)]
    ckpt = default_checkpoint()
    if ckpt is not None:
        argv += ["--checkpoint", f"omnimvs-urban={ckpt}"]
    assert study.main(argv) == 0
    return out, argv, json.loads((out / "study.json").read_text())


def test_same_world_and_files(tiny_study):
    out, _, s = tiny_study
    rigs = s["rigs"]
    assert list(rigs) == ["omnimvs-urban", "ring3"]
    hashes = [r["scene_hashes"] for r in rigs.values()]
    assert hashes[0] == hashes[1] and set(hashes[0]) == {"1"}
    # the hashes are the frame records' own
    from rigsim.extras import read_frame_record

    for label, r in rigs.items():
        assert read_frame_record(out / "data" / label, 1)["scene"]["content_hash"] == r["scene_hashes"]["1"]
    assert rigs["omnimvs-urban"]["cost"]["cameras"] == 4 and rigs["ring3"]["cost"]["cameras"] == 3
    assert rigs["ring3"]["cost"]["pixels"] == 3 * 96 * 100
    assert (out / "index.html").stat().st_size > 10_000
    assert (out / "rigs" / "ring3" / "config.yaml").is_file()
    cfg = (out / "study_config.yaml").read_text()
    assert "ring:n=3" in cfg and "scale: 0.125" in cfg
    g = rigs["ring3"]["geometry"]
    assert math.isclose(sum(g["cams_seeing_share"].values()), 1.0, rel_tol=1e-9)
    assert 0 < g["stereo_share"] <= 1 and g["best_angle_deg"]["median"] > 0
    # no OmniDS model exists for the ring: skipped with the reason, the sweep ran
    assert "sweep" in rigs["ring3"]["methods"] and "omnids" in rigs["ring3"]["skipped"]
    assert "--checkpoint ring3=PATH" in rigs["ring3"]["skipped"]["omnids"]
    # the blind prior on every rig, trained on a frame of another seed (the same for every rig of one world)
    assert all("prior" in r["methods"] for r in rigs.values())
    assert read_frame_record(out / "data" / "prior-train", 1)["scene"]["content_hash"] != hashes[0]["1"]


@pytest.mark.parametrize("protocol", ["legacy", "full"])
def test_numbers_equal_omnibench_score(tiny_study, tmp_path, protocol):
    from benchmark.results import Results
    from omnirig.cli.omnibench import main as omnibench

    out, _, s = tiny_study
    checked = 0
    for label, r in s["rigs"].items():
        for method, m in r["methods"].items():
            res_path = tmp_path / f"{label}-{method}.json"
            assert (
                omnibench(
                    [
                        "score",
                        "--dataset",
                        str(out / "data" / label),
                        "--pred",
                        m["predictions"],
                        "--protocol",
                        protocol,
                        "--out",
                        str(res_path),
                        "--quiet",
                        "--cache-dir",
                        str(tmp_path / "cache"),
                    ]
                )
                == 0
            )
            res = Results.read(res_path)
            if protocol == "legacy":
                assert m["legacy"] == res.summary["legacy"]
            else:
                assert m["full"]["frame_mean"] == res.summary["frame_mean"]
                assert m["full"]["pooled"] == res.summary["pooled"]
                for name, reg in res.regions.items():
                    assert [(x["label"], x["share"], x["metrics"]) for x in m["regions"][name]] == [
                        (x["label"], x["share"], x["metrics"]) for x in reg["labels"]
                    ]
                assert {"latitude", "cams_seeing"} <= set(m["regions"])
            checked += 1
    assert checked >= 2


def test_rerun_resumes(tiny_study, capsys):
    out, argv, s = tiny_study
    pred = out / "pred" / "ring3" / "sweep" / "00001.tiff"
    before = pred.stat().st_mtime_ns
    assert study.main(argv) == 0
    assert pred.stat().st_mtime_ns == before
    again = json.loads((out / "study.json").read_text())
    assert again["rigs"]["ring3"]["methods"]["sweep"]["legacy"] == s["rigs"]["ring3"]["methods"]["sweep"]["legacy"]


def test_back_to_back_and_fov_specs(tmp_path):
    b2b = study.parse_rig_spec("back-to-back:fov=200,separation=0.4", tmp_path)
    assert b2b.label == "b2b-fov200-s0.4"
    rig = b2b.config.rig
    np.testing.assert_allclose(rig.centres_m(), [[0, -0.2, 0], [0, 0.2, 0]], atol=1e-12)
    axes = [p.rotation @ [0, 0, 1] for p in rig.poses]
    np.testing.assert_allclose(axes, [[0, 0, 1], [0, 0, -1]], atol=1e-12)
    assert {c.max_fov_deg for c in rig.cameras} == {200.0}
    narrow = study.parse_rig_spec("u190=omnimvs-urban:fov=190", tmp_path)
    assert narrow.label == "u190" and {c.max_fov_deg for c in narrow.config.rig.cameras} == {190.0}
    from rigsim import load_rig

    assert narrow.source == str(tmp_path / "rigs" / "u190" / "config.yaml")
    assert not Path(narrow.source).exists()  # written only when the study runs
    study.write_rig_config(narrow)
    assert load_rig(narrow.source).rig.poses == load_rig("omnimvs-urban").rig.poses
    # fewer valid pixels with the narrower lens, same image
    assert (
        rigdesign.rig_cost(narrow.config)["valid_pixels"]
        < rigdesign.rig_cost(load_rig("omnimvs-urban"))["valid_pixels"]
    )


@pytest.mark.parametrize(
    "spec, field",
    [
        ("ring:radius=0.5", "n=NUMBER"),
        ("ring:n=3,speed=2", "speed"),
        ("nosuchrig", "nosuchrig"),
        ("bad label=ring:n=3", "label"),
        ("omnimvs-urban:fov=x", "fov"),
    ],
)
def test_bad_rig_specs(user_error, tmp_path, spec, field):
    msg = user_error(study.main, ["--rig", spec, "--scene", "things", "--out", str(tmp_path / "o")], names=(field,))
    assert spec in msg


def test_ray_executor_is_the_render_one(tmp_path):
    """--executor ray hands rigsim render's RayExecutor (built, not started) to the same render call."""
    pytest.importorskip("ray")
    from rigsim.render.ray_executor import RayExecutor

    cfg = study.StudyConfig(
        rigs=("omnimvs-urban",), scene="things", out=str(tmp_path), executor="ray", address="ray://head:10001"
    )
    ex = study._executor(cfg)
    assert isinstance(ex, RayExecutor) and ex.name == "ray" and ex.options.address == "ray://head:10001"
    assert study._executor(study.StudyConfig(rigs=("omnimvs-urban",), scene="things", out=str(tmp_path))) is None
    with pytest.raises(study.StudyError, match="--ray-address"):
        study.StudyConfig(rigs=("omnimvs-urban",), scene="things", out=str(tmp_path), address="auto")


def test_config_path_labels(tmp_path):
    from rigsim import load_rig, write_config

    folder = tmp_path / "myrig"
    folder.mkdir()
    write_config(load_rig("omnimvs-urban"), folder / "config.yaml")
    assert study.parse_rig_spec(str(folder), tmp_path).label == "myrig"
    assert study.parse_rig_spec(str(folder / "config.yaml"), tmp_path).label == "myrig"
    assert study.parse_rig_spec(f"{folder}/config.yaml:fov=200", tmp_path).label == "myrig-fov200"
    assert study.parse_rig_spec(str(folder), tmp_path).source == str(folder)
