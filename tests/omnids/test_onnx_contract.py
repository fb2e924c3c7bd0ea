"""Bring your own model: a non-OmniDS torch module exported to ONNX under the contract (docs/model.md) is
predicted with `omnids predict --onnx` and scored with `omnibench score`, with no code of its own; and every
file the contract does not allow is refused with one line naming the file and the key."""

from __future__ import annotations

import json
import math
import warnings
from pathlib import Path

import numpy as np
import onnx
import pytest
import torch
import torch.nn.functional as F
from onnx import TensorProto, helper
from torch import nn

from benchmark.results import Results
from benchmark.synthetic import small_rig_config, write_box_wall_dataset
from omnids.data import OmniFrames
from omnids.onnx_model import (
    CONTRACT,
    OnnxModelError,
    OnnxRunner,
    check_dataset_fit,
    load_onnx_model,
    rig_probe,
)
from omnirig.cli.omnibench import main as omnibench_main
from omnirig.cli.omnids import main as omnids_main
from rigsim import ERP_PRESETS, OmniMVSDataset, read_invdepth_tiff, write_invdepth_tiff
from rigsim.erp import ErpGrid

GT_GRID = ERP_PRESETS["legacy"]  # the reference evaluation grid: GT, model output and scoring on one grid
MODEL_GRID = ERP_PRESETS["legacy"]  # 160 x 640, +-45 deg: what predictions are written on, so no resampling
IMAGE_PX = 32


class ErpResampleNet(nn.Module):
    """Not OmniDS: two convolutions per camera, a resample onto the ERP grid at a fixed 3 m sphere (the
    cameras' pixels of every ERP ray, computed once from the rig), a mean over the cameras that see the point
    and a 1x1 head -> inverse depth in 1/m (softplus); NaN (no estimate) where no camera sees the ERP pixel and
    on the 4 rows next to each latitude limit."""

    def __init__(self, rig, grid: ErpGrid) -> None:
        super().__init__()
        gen = torch.Generator().manual_seed(3)
        self.conv1 = nn.Conv2d(1, 4, 3, padding=1)
        self.conv2 = nn.Conv2d(4, 4, 3, padding=1)
        self.head = nn.Conv2d(4, 1, 1)
        with torch.no_grad():
            for p in self.parameters():
                p.copy_(torch.randn(p.shape, generator=gen) * 0.3)
        points = grid.directions().reshape(-1, 3) * 3.0
        pix, valid = rig.project_all(points)  # (N, h*w, 2), (N, h*w)
        coords, seen = [], []
        for k, cam in enumerate(rig.cameras):
            ok = valid[k] & cam.in_image(pix[k])
            g = np.where(ok[:, None], pix[k] / np.array([cam.width - 1, cam.height - 1]) * 2 - 1, 0.0)
            coords.append(g.reshape(grid.height, grid.width, 2))
            seen.append(ok.reshape(grid.height, grid.width))
        self.register_buffer("coords", torch.tensor(np.stack(coords), dtype=torch.float32))
        self.register_buffer("seen", torch.tensor(np.stack(seen), dtype=torch.float32))
        rows = torch.arange(grid.height)[:, None].expand(grid.height, grid.width)
        self.register_buffer("estimate", (self.seen.sum(0) > 0) & (rows >= 4) & (rows < grid.height - 4))

    def forward(self, images: torch.Tensor, invalid: torch.Tensor) -> torch.Tensor:
        x = images[0] * (~invalid[0]).unsqueeze(1).float()  # (N, 1, H, W)
        f = torch.relu(self.conv2(torch.relu(self.conv1(x))))
        erp = F.grid_sample(f, self.coords, mode="bilinear", padding_mode="zeros", align_corners=True)
        count = self.seen.sum(0)
        mean = (erp * self.seen[:, None]).sum(0, keepdim=True) / count.clamp(min=1)  # (1, 4, h, w)
        invdepth = F.softplus(self.head(mean))[:, 0] * 0.5  # (1, h, w) 1/m
        return torch.where(self.estimate[None], invdepth, torch.full_like(invdepth, float("nan")))


def contract_props(**over: str) -> dict[str, str]:
    props = {
        "omnirig.contract": CONTRACT,
        "omnirig.output": "invdepth_per_m",
        "omnirig.erp_grid": "160x640@45",
        "omnirig.input_norm": "spec7.3",
        "omnirig.model": "ErpResampleNet (test)",
    }
    props.update(over)
    return {k: v for k, v in props.items() if v is not None}


def export_foreign(module: nn.Module, path: Path, props: dict[str, str]) -> Path:
    """What a user does with their own model: torch.onnx.export, then the contract's metadata_props with onnx."""
    images = torch.zeros(1, 4, 1, IMAGE_PX, IMAGE_PX)
    invalid = torch.zeros(1, 4, IMAGE_PX, IMAGE_PX, dtype=torch.bool)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        torch.onnx.export(
            module, (images, invalid), str(path), dynamo=False, input_names=["images", "invalid"],
            output_names=["invdepth"], opset_version=17,
        )  # fmt: skip
    model = onnx.load(str(path))
    helper.set_model_props(model, props)
    onnx.save(model, str(path))
    return path


@pytest.fixture(scope="module")
def workspace(tmp_path_factory):
    root = tmp_path_factory.mktemp("byom")
    cfg = small_rig_config(IMAGE_PX)
    ds_root = write_box_wall_dataset(root / "ds", cfg, GT_GRID, frames=2)
    net = ErpResampleNet(OmniMVSDataset.open(ds_root).rig, MODEL_GRID).eval()
    onnx_path = export_foreign(net, root / "foreign.onnx", contract_props())
    return {"root": root, "ds": ds_root, "net": net, "onnx": onnx_path}


def test_a_foreign_model_is_predicted_and_scored_like_its_torch_outputs(workspace, tmp_path):
    ds, net = workspace["ds"], workspace["net"]
    pred = tmp_path / "pred"
    argv = ["predict", "--onnx", workspace["onnx"], "--data", ds, "--out", pred, "--frames", "1-2"]
    assert omnids_main([str(a) for a in argv]) == 0
    record = json.loads((pred / "prediction.json").read_text())
    assert record["method"] == "onnx" and record["providers"][0] == "CPUExecutionProvider"
    assert record["contract"]["output"] == "invdepth_per_m"

    # the same module in torch, on the same inputs, written by hand as a user would without the suite
    frames = OmniFrames(ds, [1, 2], erp=MODEL_GRID, require_gt=False)
    index = frames.index
    by_hand = tmp_path / "by_hand"
    for i, frame in enumerate(frames.frames):
        s = frames.get(i)
        with torch.no_grad():
            invd = net(s.images[None], s.invalid[None])[0].double().numpy()
        idx = np.clip(index.invdepth_to_index(invd), 0, index.num_invdepth - 1)
        expected = np.where(np.isfinite(invd), index.index_to_invdepth(idx), np.nan).astype(np.float32)
        got = read_invdepth_tiff(pred / f"{frame:05d}.tiff")
        assert got.shape == MODEL_GRID.shape
        assert np.array_equal(np.isnan(got), np.isnan(expected)) and np.isnan(got).any()  # NaN = no estimate
        np.testing.assert_allclose(got, expected, rtol=1e-5, atol=1e-6, equal_nan=True)
        write_invdepth_tiff(by_hand / f"{frame:05d}.tiff", expected)

    scores = {}
    for name, folder in (("onnx", pred), ("by_hand", by_hand)):
        out = tmp_path / f"{name}.json"
        argv = ["score", "--dataset", ds, "--pred", folder, "--quiet", "--out", out]
        assert omnibench_main([str(a) for a in argv + ["--cache-dir", tmp_path / "cache"]]) == 0
        scores[name] = Results.read(out)
    assert scores["onnx"].frames["scored"] == [1, 2]
    mae = scores["onnx"].metric("MAE")
    assert mae is not None and math.isfinite(mae) and mae > 0
    assert mae == pytest.approx(scores["by_hand"].metric("MAE"), rel=1e-4)


def test_external_data_beside_the_model_is_read(workspace, tmp_path):
    model = onnx.load(str(workspace["onnx"]))
    onnx.save_model(
        model, str(tmp_path / "ext.onnx"), save_as_external_data=True, all_tensors_to_one_file=True,
        location="ext.data", size_threshold=0,
    )  # fmt: skip
    assert (tmp_path / "ext.data").stat().st_size > (tmp_path / "ext.onnx").stat().st_size
    info = load_onnx_model(tmp_path / "ext.onnx")
    assert info.num_cameras == 4 and info.image_hw == (IMAGE_PX, IMAGE_PX) and info.grid == MODEL_GRID
    rng = np.random.default_rng(0)
    feeds = {
        "images": rng.standard_normal((1, 4, 1, IMAGE_PX, IMAGE_PX)).astype(np.float32),
        "invalid": np.zeros((1, 4, IMAGE_PX, IMAGE_PX), bool),
    }
    folded = OnnxRunner(info).run(feeds)
    plain = OnnxRunner(load_onnx_model(workspace["onnx"])).run(feeds)
    np.testing.assert_array_equal(folded, plain)


# --------------------------------------------------------------------------------------------------
# files the contract refuses
# --------------------------------------------------------------------------------------------------
def tiny_graph(
    props: dict[str, str] | None = None,
    images_shape=(1, 4, 1, IMAGE_PX, IMAGE_PX),
    out_shape=(1, 160, 640),
    extra_inputs=(),
    node_domain: str = "",
    opset: int = 18,
) -> onnx.ModelProto:
    """A valid minimal model: the mean of the images, broadcast onto the ERP grid."""
    inputs = [helper.make_tensor_value_info("images", TensorProto.FLOAT, list(images_shape))]
    inputs += [helper.make_tensor_value_info(n, TensorProto.FLOAT, [1]) for n in extra_inputs]
    shape3 = helper.make_tensor("shape3", TensorProto.INT64, [3], [1, 1, 1])
    target = helper.make_tensor("target", TensorProto.INT64, [3], list(out_shape))
    nodes = [
        helper.make_node("ReduceMean", ["images"], ["m"], keepdims=1),
        helper.make_node("Reshape", ["m", "shape3"], ["m3"]),
        helper.make_node("Expand", ["m3", "target"], ["out"], domain=node_domain),
    ]
    graph = helper.make_graph(
        nodes, "tiny", inputs, [helper.make_tensor_value_info("out", TensorProto.FLOAT, list(out_shape))],
        initializer=[shape3, target],
    )  # fmt: skip
    opsets = [helper.make_opsetid("", opset)] + ([helper.make_opsetid(node_domain, 1)] if node_domain else [])
    model = helper.make_model(graph, opset_imports=opsets)
    model.ir_version = 8
    helper.set_model_props(model, contract_props(**(props or {})) if props is not False else {})
    return model


def save(model: onnx.ModelProto, path: Path) -> Path:
    path.write_bytes(model.SerializeToString())
    return path


def test_the_minimal_graph_is_accepted(tmp_path):
    info = load_onnx_model(save(tiny_graph(), tmp_path / "ok.onnx"))
    assert info.contract.output == "invdepth_per_m" and "invalid" not in info.inputs


@pytest.mark.parametrize(
    "kwargs, key",
    [
        ({"props": False}, "omnirig.contract"),
        ({"props": {"omnirig.contract": "omnirig-onnx/0"}}, "omnirig.contract"),
        ({"props": {"omnirig.output": "depth_m"}}, "omnirig.output"),
        ({"props": {"omnirig.input_norm": "imagenet"}}, "omnirig.input_norm"),
        ({"props": {"omnirig.erp_grid": "a lot"}}, "omnirig.erp_grid"),
        ({"props": {"omnirig.erp_grid": "80x320@45"}}, "omnirig.erp_grid"),
        ({"props": {"omnirig.output": "inv_index"}}, "omnirig.min_depth_m"),
        ({"props": {"omnirig.output": "inv_index", "omnirig.min_depth_m": "near", "omnirig.num_invdepth": "192"}},
         "omnirig.min_depth_m"),
        ({"props": {"omnirig.image_scale": "-1"}}, "omnirig.image_scale"),
        ({"props": {"omnirig.colour": "blue"}}, "colour"),
        ({"props": {"omnirig.rig_probe": "{not json"}}, "omnirig.rig_probe"),
        ({"extra_inputs": ("gt_depth",)}, "gt_depth"),
        ({"images_shape": (1, 4, 2, IMAGE_PX, IMAGE_PX)}, "images"),
        ({"images_shape": ("batch", 4, 1, IMAGE_PX, IMAGE_PX)}, "images"),
        ({"out_shape": (1, 160, 641)}, "erp_grid"),
        ({"node_domain": "com.example.custom"}, "com.example.custom"),
        ({"opset": 9}, "opset_import"),
    ],
)  # fmt: skip
def test_a_model_outside_the_contract_is_refused(kwargs, key, tmp_path):
    path = save(tiny_graph(**kwargs), tmp_path / "bad.onnx")
    with pytest.raises(OnnxModelError) as e:
        load_onnx_model(path)
    msg = str(e.value)
    assert str(path) in msg and key in msg and "\n" not in msg, msg


def test_damaged_empty_and_oversized_files_are_refused(tmp_path):
    good = tiny_graph().SerializeToString()
    for name, data, expected in (
        ("empty.onnx", b"", "empty"),
        ("junk.onnx", b"\xff\xfe not a protobuf at all \x00" * 10, "not an ONNX model"),
        ("cut.onnx", good[: len(good) // 2], "not an ONNX model"),
    ):
        (tmp_path / name).write_bytes(data)
        with pytest.raises(OnnxModelError, match=expected):
            load_onnx_model(tmp_path / name)
    (tmp_path / "big.onnx").write_bytes(good)
    with pytest.raises(OnnxModelError, match="more than the 100"):
        load_onnx_model(tmp_path / "big.onnx", max_bytes=100)


def _with_external(model: onnx.ModelProto, location: str) -> onnx.ModelProto:
    t = model.graph.initializer[1]  # 'target'
    raw = onnx.numpy_helper.to_array(t).tobytes()
    del t.int64_data[:]
    t.ClearField("raw_data")
    t.data_location = TensorProto.EXTERNAL
    for k, v in (("location", location), ("offset", "0"), ("length", str(len(raw)))):
        e = t.external_data.add()
        e.key, e.value = k, v
    return model, raw


def test_external_data_outside_the_models_folder_is_refused(tmp_path):
    (tmp_path / "models").mkdir()
    model, raw = _with_external(tiny_graph(), "../secret.bin")
    (tmp_path / "secret.bin").write_bytes(raw)
    path = save(model, tmp_path / "models" / "up.onnx")
    with pytest.raises(OnnxModelError, match="outside the model's folder") as e:
        load_onnx_model(path)
    assert str(path) in str(e.value) and "external_data" in str(e.value)

    (tmp_path / "models" / "link.bin").symlink_to(tmp_path / "secret.bin")
    model, _ = _with_external(tiny_graph(), "link.bin")
    with pytest.raises(OnnxModelError, match="outside the model's folder"):
        load_onnx_model(save(model, tmp_path / "models" / "link.onnx"))

    model, _ = _with_external(tiny_graph(), str(tmp_path / "secret.bin"))  # absolute
    with pytest.raises(OnnxModelError, match="outside the model's folder"):
        load_onnx_model(save(model, tmp_path / "models" / "abs.onnx"))

    (tmp_path / "models" / "short.bin").write_bytes(raw[:4])
    model, _ = _with_external(tiny_graph(), "short.bin")
    with pytest.raises(OnnxModelError, match="outside short.bin"):
        load_onnx_model(save(model, tmp_path / "models" / "short.onnx"))

    (tmp_path / "models" / "ok.bin").write_bytes(raw)
    model, _ = _with_external(tiny_graph(), "ok.bin")
    assert load_onnx_model(save(model, tmp_path / "models" / "ok.onnx")).contract.contract == CONTRACT


def test_a_model_for_another_dataset_is_refused(workspace, tmp_path):
    info = load_onnx_model(workspace["onnx"])
    other = small_rig_config(IMAGE_PX * 2)
    with pytest.raises(OnnxModelError, match="images"):
        check_dataset_fit(info, other.rig, other.index)
    model = onnx.load(str(workspace["onnx"]))
    ds_rig = OmniMVSDataset.open(workspace["ds"]).rig
    props = contract_props(
        **{"omnirig.rig_probe": rig_probe(ds_rig), "omnirig.output": "invdepth_per_m", "omnirig.min_depth_m": "2.5"}
    )
    helper.set_model_props(model, props)
    info = load_onnx_model(save(model, tmp_path / "probe.onnx"))
    with pytest.raises(OnnxModelError, match="omnirig.min_depth_m"):
        check_dataset_fit(info, ds_rig, OmniMVSDataset.open(workspace["ds"]).index)
    # the probe: the same rig passes, a ring of a larger radius does not
    from rigsim.presets import equidistant_ring

    wider = equidistant_ring(radius_m=0.7, num_cameras=4, image_size=(IMAGE_PX, IMAGE_PX), min_depth_m=2.5)
    del model.metadata_props[:]
    helper.set_model_props(model, contract_props(**{"omnirig.rig_probe": rig_probe(ds_rig)}))
    info = load_onnx_model(save(model, tmp_path / "probe2.onnx"))
    check_dataset_fit(info, ds_rig, OmniMVSDataset.open(workspace["ds"]).index)
    with pytest.raises(OnnxModelError, match="omnirig.rig_probe.*another rig"):
        check_dataset_fit(info, wider.rig, wider.index)


def test_the_cli_refuses_a_bad_model_in_one_line(workspace, tmp_path, user_error):
    bad = save(tiny_graph({"omnirig.output": "metres"}), tmp_path / "bad.onnx")
    user_error(
        omnids_main,
        ["predict", "--onnx", bad, "--data", workspace["ds"], "--out", tmp_path / "pred"],
        names=(bad, "omnirig.output"),
    )
    user_error(
        omnids_main,
        [
            "predict",
            "--onnx",
            workspace["onnx"],
            "--checkpoint",
            bad,
            "--data",
            workspace["ds"],
            "--out",
            tmp_path / "p",
        ],
        names=("--onnx", "--checkpoint"),
    )


def test_unit_range_input_is_the_8_bit_images_over_255(workspace, tmp_path):
    """`omnirig.input_norm: unit`: the model reads intensities in [0, 1], 0 at invalid pixels (here its output is
    their mean, in 1/m)."""
    from omnids.onnx_model import onnx_prediction

    path = save(tiny_graph({"omnirig.input_norm": "unit"}), tmp_path / "unit.onnx")
    frames, predict, record = onnx_prediction(str(path), str(workspace["ds"]), [1])
    assert record["contract"]["input_norm"] == "unit"
    ds = OmniMVSDataset.open(workspace["ds"])
    images = np.stack([ds.read_image(k, 1).astype(np.float64) / 255 for k in range(4)])
    invalid = np.stack([frames.invalid[k] for k in range(4)])
    expected = float(np.where(invalid, 0.0, images).mean())
    idx, valid = predict(frames.get(0))
    assert valid.all() and 0 < expected < ds.index.max_invdepth
    np.testing.assert_allclose(idx, ds.index.invdepth_to_index(expected), rtol=1e-5)
