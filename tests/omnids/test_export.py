"""`omnids export --format onnx`: the full OmniDS network and the distilled student as ONNX files whose
onnxruntime predictions match PyTorch's to 1e-3 inverse-index units, on the real Sunny frame and on a rendered
frame; `omnids predict --onnx` writes the same predictions as `omnids predict --checkpoint`."""

from __future__ import annotations

import json
import warnings
from pathlib import Path

import numpy as np
import pytest
import torch

from omnids import factory
from omnids.checkpoint import load_checkpoint, save_checkpoint
from omnids.config import config_from_dict
from omnids.data import OmniFrames
from omnids.export import PARITY_TOLERANCE_INDEX, export_onnx
from omnids.input_size import checkpoint_input
from omnids.onnx_model import OnnxRunner, check_dataset_fit, load_onnx_model, onnx_frames, onnx_predictor
from omnids.predict import model_predictor
from omnids.run import default_checkpoint, load_run_config
from omnirig.cli.omnids import main as omnids_main
from rigsim import ErpGrid, OmniMVSDataset, read_invdepth_tiff

TINY = ["model.input.image_scale=1.0"]  # the rendered dataset is already at 1/8 scale (96 x 100 px)


def tiny_checkpoint(path: Path, rig_config, overrides: list[str]) -> Path:
    """A seeded random-weight `tiny` model for `rig_config` (the values only need to be the same in both runtimes)."""
    torch.manual_seed(0)
    cfg = load_run_config("tiny", overrides).model
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # the random DINO stream is announced loudly; it is what we want here
        model = factory.build_model(cfg, rig_config)
    save_checkpoint(path, model)
    return path


def parity_index_units(checkpoint: Path, onnx_path: Path, data: Path) -> tuple[float, int]:
    """Largest |onnxruntime - PyTorch| inverse index over every ERP pixel of every frame of `data`, and the pixel
    count compared: PyTorch through the suite's predictor, ONNX through the contract's reader and runner."""
    ds = OmniMVSDataset.open(data)
    # at the input size `omnids predict --checkpoint` feeds by default, the one the export is built for
    model, _ = load_checkpoint(checkpoint, ds.config, image_scale=checkpoint_input(checkpoint, ds.config).image_scale)
    m = config_from_dict(model.config, str(checkpoint)).model
    frames = OmniFrames(
        data, None, erp=ErpGrid.parse(m.erp.grid), use_rgb=m.input.use_rgb, require_gt=False,
        image_scale=m.input.image_scale, with_intensities=m.dino_reads_intensities,
    )  # fmt: skip
    torch_predict = model_predictor(model, "cpu", None, frames.index.num_invdepth)
    info = load_onnx_model(onnx_path)
    oframes = onnx_frames(info, str(data), None)
    check_dataset_fit(info, oframes.rig, oframes.index)
    onnx_predict = onnx_predictor(OnnxRunner(info), oframes.index)
    worst, count = 0.0, 0
    for i in range(len(frames)):
        ref, ref_ok = torch_predict(frames.get(i))
        got, got_ok = onnx_predict(oframes.get(i))
        assert ref.shape == got.shape and np.array_equal(ref_ok, got_ok)
        worst = max(worst, float(np.max(np.abs(got.astype(np.float64) - ref))))
        count += ref.size
    return worst, count


# --------------------------------------------------------------------------------------------------
# fast: options refused before anything is built
# --------------------------------------------------------------------------------------------------
def test_export_refuses_bad_options_in_one_line(tmp_path, user_error):
    if default_checkpoint() is None:
        pytest.skip("the shipped model omnids/weights/omnids-cpu.pt is not in this checkout")
    (tmp_path / "taken.onnx").write_bytes(b"x")
    (tmp_path / "folder.onnx").mkdir()
    base = ["export", "--format", "onnx", "--rig", "omnimvs-urban"]
    user_error(omnids_main, [*base, "--out", tmp_path / "taken.onnx"], names=("taken.onnx", "--force"))
    user_error(omnids_main, [*base, "--out", tmp_path / "folder.onnx"], names=("folder.onnx", "folder"))
    user_error(omnids_main, [*base, "--out", tmp_path / "no" / "m.onnx"], names=("m.onnx", "does not exist"))
    user_error(omnids_main, [*base, "--out", tmp_path / "m.onnx", "--iters", "0"], names=("--iters",))
    user_error(omnids_main, [*base, "--out", tmp_path / "m.onnx", "--opset", "13"], names=("--opset",))
    assert (tmp_path / "taken.onnx").read_bytes() == b"x"


# --------------------------------------------------------------------------------------------------
# slow: real exports
# --------------------------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def rendered(tmp_path_factory) -> Path:
    """One frame rendered by rigsim (Mitsuba) with the urban rig at 1/8 scale."""
    from rigsim.render.frame import RenderSettings
    from rigsim.render.generate import DatasetJob, SceneSource, render_dataset
    from rigsim.render.groundtruth import GroundTruthSettings

    out = tmp_path_factory.mktemp("rendered") / "ds"
    job = DatasetJob(
        out=out, rig_source="omnimvs-urban",
        scene=SceneSource("analytic", {"shape": "spheres", "texture_res": 32, "subdivisions": 2}), frames=(1,),
        seed=7, scale=0.125, settings=RenderSettings(spp=2, max_depth=3, gt=GroundTruthSettings(ErpGrid(40, 80, 90.0))),
        progress=False,
    )  # fmt: skip
    assert render_dataset(job, log=lambda m: None).ok
    return out


@pytest.mark.slow
@pytest.mark.render
@pytest.mark.timeout(1200)
@pytest.mark.parametrize(
    "encoder, overrides",
    [
        ("dual", TINY),  # the full network: CNN + DINOv3 streams, deformable DINO context, both volumes
        ("student", [*TINY, "model.encoder=student"]),  # the distilled MobileNetV2 student
    ],
)
def test_export_matches_pytorch_on_a_rendered_frame(encoder, overrides, rendered, tmp_path, capsys):
    ckpt = tiny_checkpoint(tmp_path / "model.pt", OmniMVSDataset.open(rendered).config, overrides)
    out = tmp_path / "model.onnx"
    argv = ["export", "--checkpoint", ckpt, "--format", "onnx", "--data", rendered, "--out", out]
    assert omnids_main([str(a) for a in argv]) == 0
    printed = capsys.readouterr().out
    assert "4 cameras x 1 channel(s) x 96 x 100 px" in printed and "32x128@45" in printed
    info = load_onnx_model(out)
    assert "intensities" in info.inputs  # tiny's DINO context is ImageNet-normalised: the pipeline reads intensities
    assert f"({'student' if encoder == 'student' else 'dual'}" in info.contract.model
    worst, count = parity_index_units(ckpt, out, rendered)
    assert count == 32 * 128 and worst <= PARITY_TOLERANCE_INDEX, worst


@pytest.mark.slow
@pytest.mark.timeout(1200)
def test_the_shipped_model_matches_pytorch_on_the_sunny_frame(reference_dir, tmp_path):
    """The shipped (trained, full-network) CPU model on the real Sunny frame, through the CLI: exported at the
    input size `omnids predict --checkpoint` feeds by default (the 192 x 200 its training record names, not its
    stored image scale 1 of the 768 x 800 images), `omnids predict --onnx` writes the predictions `omnids
    predict --checkpoint` writes with no size given. Until the ERP projector
    kept index 0's inverse depth as a tensor, onnxruntime computed it as 0 (points at infinity, NaN pixels, views
    dropped from the context) where the estimate went below 0: 1,538 of 6,400 pixels off by up to 1.73."""
    if default_checkpoint() is None:
        pytest.skip("the shipped model omnids/weights/omnids-cpu.pt is not in this checkout")
    sunny = reference_dir / "sunny_single"
    summary = export_onnx(default_checkpoint(), OmniMVSDataset.open(sunny).config, tmp_path / "cpu.onnx")
    assert "192 x 200 px" in summary.description and summary.parity_max_abs_index <= PARITY_TOLERANCE_INDEX
    assert str(summary.input_size) == "192x200" and "training input size" in summary.input_size_from
    worst, count = parity_index_units(default_checkpoint(), tmp_path / "cpu.onnx", sunny)
    assert count == 80 * 320 and worst <= PARITY_TOLERANCE_INDEX, worst

    for name, extra in (
        ("onnx", ["--onnx", tmp_path / "cpu.onnx"]),
        ("torch", ["--checkpoint", default_checkpoint()]),  # predict's default size: the export's
    ):
        argv = ["predict", "--data", sunny, "--out", tmp_path / name, *extra]
        assert omnids_main([str(a) for a in argv]) == 0
    record = json.loads((tmp_path / "onnx" / "prediction.json").read_text())
    assert record["method"] == "onnx" and record["contract"]["rig_probe"] is True
    a, b = (read_invdepth_tiff(tmp_path / name / "00001.tiff") for name in ("onnx", "torch"))
    index = OmniMVSDataset.open(sunny).index
    assert np.array_equal(np.isnan(a), np.isnan(b))
    assert float(np.nanmax(np.abs(a - b))) <= PARITY_TOLERANCE_INDEX * index.step  # 1e-3 index units, in 1/m


@pytest.mark.slow
@pytest.mark.timeout(1200)
def test_a_student_exported_for_sunny_matches_pytorch_on_the_sunny_frame(reference_dir, tmp_path):
    sunny = reference_dir / "sunny_single"
    ckpt = tiny_checkpoint(tmp_path / "student.pt", OmniMVSDataset.open(sunny).config, ["model.encoder=student"])
    export_onnx(ckpt, OmniMVSDataset.open(sunny).config, tmp_path / "student.onnx")
    worst, count = parity_index_units(ckpt, tmp_path / "student.onnx", sunny)
    assert count == 32 * 128 and worst <= PARITY_TOLERANCE_INDEX, worst
