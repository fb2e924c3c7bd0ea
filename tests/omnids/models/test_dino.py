"""The frozen DINOv3 stream: local weight files (Meta and timm formats), clear errors, frozen behaviour."""

from __future__ import annotations

import warnings

import pytest
import safetensors.torch
import timm
import torch

from omnids.models.dino import RANDOM_INIT, DinoBackbone, DinoStream, DinoWeightsError

NAME = "vit_small_patch16_dinov3"


def _reference_vit(depth: int, seed: int):
    with torch.random.fork_rng():
        torch.manual_seed(seed)  # timm initialises from the global generator; keep it local to this test
        vit = timm.create_model(NAME, pretrained=False, num_classes=0, depth=depth)
        for p in vit.parameters():  # layer-scale gammas start at 1e-5: make every tensor distinctive
            p.data.normal_()
    return vit


def _to_meta_format(state: dict[str, torch.Tensor]) -> dict[str, torch.Tensor]:
    """timm names -> Meta's DINOv3 names, plus the buffers Meta ships (mask token, rope periods, zero qkv bias)."""
    meta = {}
    for k, v in state.items():
        k = k.replace("reg_token", "storage_tokens").replace("gamma_1", "ls1.gamma").replace("gamma_2", "ls2.gamma")
        meta[k] = v.clone()
        if k.endswith("attn.qkv.weight"):
            meta[k.replace("weight", "bias")] = torch.zeros(v.shape[0])
            meta[k.replace("weight", "bias_mask")] = torch.ones(v.shape[0])
    meta["mask_token"] = torch.zeros(1, state["cls_token"].shape[-1])
    meta["rope_embed.periods"] = torch.arange(16, dtype=torch.float32)
    return meta


def _assert_same_weights(a: torch.nn.Module, b: torch.nn.Module):
    sa, sb = a.state_dict(), b.state_dict()
    assert sa.keys() == sb.keys()
    for k in sa:
        assert torch.equal(sa[k], sb[k]), k


@pytest.mark.parametrize("fmt", ["meta_pth", "timm_safetensors", "timm_pth_nested"])
def test_loads_local_weights(tmp_path, fmt):
    ref = _reference_vit(depth=2, seed=1)
    state = ref.state_dict()
    if fmt == "meta_pth":
        path = tmp_path / "dinov3_vits16_pretrain.pth"
        torch.save(_to_meta_format(state), path)
    elif fmt == "timm_safetensors":
        path = tmp_path / "model.safetensors"
        safetensors.torch.save_file({k: v.contiguous() for k, v in state.items()}, str(path))
    else:
        path = tmp_path / "timm.pth"
        torch.save({"state_dict": state}, path)
    backbone = DinoBackbone(model_name=NAME, image_hw=(32, 48), weights=str(path), depth=2)
    _assert_same_weights(backbone.vit, ref)
    assert str(path.resolve()) in backbone.provenance and "sha256" in backbone.provenance


def test_truncated_vit_keeps_the_first_blocks(tmp_path):
    ref = _reference_vit(depth=3, seed=2)
    path = tmp_path / "meta.pth"
    torch.save(_to_meta_format(ref.state_dict()), path)
    backbone = DinoBackbone(model_name=NAME, image_hw=(32, 32), weights=str(path), depth=1)
    assert len(backbone.vit.blocks) == 1
    assert torch.equal(backbone.vit.blocks[0].mlp.fc1.weight, ref.blocks[0].mlp.fc1.weight)
    assert "kept blocks 0-0 of 3" in backbone.provenance


def test_wrong_files_give_clear_errors(tmp_path):
    with pytest.raises(DinoWeightsError, match="no such file"):
        DinoBackbone(model_name=NAME, image_hw=(32, 32), weights=str(tmp_path / "missing.pth"), depth=1)
    text = tmp_path / "notes.pth"
    text.write_text("not a checkpoint")
    with pytest.raises(DinoWeightsError, match=r"notes\.pth.*cannot be read as a state dict"):
        DinoBackbone(model_name=NAME, image_hw=(32, 32), weights=str(text), depth=1)
    other = tmp_path / "resnet.pth"
    with torch.random.fork_rng():
        torch.manual_seed(0)
        torch.save(timm.create_model("resnet10t", pretrained=False).state_dict(), other)
    with pytest.raises(DinoWeightsError, match=r"resnet\.pth.*does not match timm model"):
        DinoBackbone(model_name=NAME, image_hw=(32, 32), weights=str(other), depth=1)
    wider = tmp_path / "vitb.safetensors"
    with torch.random.fork_rng():
        torch.manual_seed(0)
        sd = timm.create_model("vit_base_patch16_dinov3", pretrained=False, depth=1).state_dict()
    safetensors.torch.save_file({k: v.contiguous() for k, v in sd.items()}, str(wider))
    with pytest.raises(DinoWeightsError, match=r"vitb\.safetensors.*wrong shape.*width 384"):
        DinoBackbone(model_name=NAME, image_hw=(32, 32), weights=str(wider), depth=1)


def test_random_init_warns_and_records_provenance():
    with pytest.warns(UserWarning, match="NO pretrained weights"):
        backbone = DinoBackbone(model_name=NAME, image_hw=(32, 32), depth=1)
    assert backbone.provenance == RANDOM_INIT == "none (random init)"


def test_unknown_model_name():
    with pytest.raises(ValueError, match="DINOv3 models"):
        DinoBackbone(model_name="vit_small_patch16_224", image_hw=(32, 32))


def test_input_preparation_and_feature_shape():
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        backbone = DinoBackbone(model_name=NAME, image_hw=(90, 100), depth=1)
    assert backbone.padded_hw == (96, 112) and backbone.feature_hw == (6, 7)
    x = torch.randn(2, 1, 90, 100)
    prepared = backbone.prepare(x)
    assert prepared.shape == (2, 3, 96, 112)
    assert torch.equal(prepared[:, 1, :90, :100], x[:, 0]) and (prepared[:, :, 90:] == 0).all()
    assert backbone(x).shape == (2, 384, 6, 7)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        half = DinoBackbone(model_name=NAME, image_hw=(96, 100), depth=1, input_scale=0.5)
    assert half.resized_hw == (48, 50) and half.feature_hw == (3, 4)


def test_frozen_in_train_mode_and_after_an_optimiser_step():
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        stream = DinoStream(
            backbone=DinoBackbone(model_name=NAME, image_hw=(32, 48), depth=1), out_channels=8, head_hidden=16
        )
    stream.train()
    assert stream.training and not stream.backbone.vit.training
    assert all(not m.training for m in stream.backbone.vit.modules())
    assert not any(p.requires_grad for p in stream.backbone.parameters())
    before = {k: v.clone() for k, v in stream.backbone.state_dict().items()}
    opt = torch.optim.AdamW([p for p in stream.parameters() if p.requires_grad], lr=1e-1)
    out = stream(torch.randn(2, 1, 32, 48))
    assert out.shape == (2, 8, 2, 3)
    out.square().mean().backward()
    opt.step()
    assert all(p.grad is None for p in stream.backbone.parameters())
    assert all(p.grad is not None and p.grad.abs().sum() > 0 for p in stream.head.parameters())
    for k, v in stream.backbone.state_dict().items():
        assert torch.equal(v, before[k]), k


def test_imagenet_normalised_input():
    """dino.input_norm 'imagenet': intensities in [0, 1] (grey replicated) are normalised with DINOv3's
    ImageNet mean / std; the spec-7.3 network input is fed as it is; 'spec' refuses intensities."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        backbone = DinoBackbone(model_name=NAME, image_hw=(32, 32), depth=1)
        spec = DinoBackbone(model_name=NAME, image_hw=(32, 32), depth=1, input_norm="spec")
    assert backbone.input_norm == "imagenet"
    # timm's own record of how DINOv3 was trained
    assert tuple(backbone.vit.pretrained_cfg["mean"]) == pytest.approx((0.485, 0.456, 0.406))
    assert tuple(backbone.vit.pretrained_cfg["std"]) == pytest.approx((0.229, 0.224, 0.225))
    rgb = torch.rand(2, 3, 32, 32, generator=torch.Generator().manual_seed(0))
    prepared = backbone.prepare(rgb, intensities=True)
    mean = torch.tensor([0.485, 0.456, 0.406]).view(1, 3, 1, 1)
    std = torch.tensor([0.229, 0.224, 0.225]).view(1, 3, 1, 1)
    torch.testing.assert_close(prepared, (rgb - mean) / std)
    grey = rgb[:, :1]
    torch.testing.assert_close(backbone.prepare(grey, intensities=True), (grey.expand(-1, 3, -1, -1) - mean) / std)
    normalised = torch.randn(2, 1, 32, 32)
    assert torch.equal(backbone.prepare(normalised), spec.prepare(normalised))  # no intensities: as before
    with pytest.raises(ValueError, match="input_norm"):
        spec.prepare(rgb, intensities=True)


def test_network_feeds_dino_the_intensities():
    import numpy as np

    from omnids.config import load_config
    from omnids.factory import build_model, scaled_rig_config
    from rigsim import load_rig

    rc = load_rig("omnimvs-urban")
    cfg = load_config("tiny", ["model.similarity.consensus=false"])
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        torch.manual_seed(0)
        model = build_model(cfg, rc).eval()
    masks = torch.from_numpy(np.stack([e.camera.invalid_mask() for e in scaled_rig_config(cfg, rc).cameras]))
    g = torch.Generator().manual_seed(0)
    raw = torch.rand(1, 4, 3, *model.image_hw, generator=g)
    x = torch.randn(1, 4, 1, *model.image_hw, generator=g)
    stream = model.encoder.dino
    with torch.no_grad():
        feats = model.encode(x, dino_images=raw)
        ref = stream(raw.flatten(0, 1), intensities=True).unflatten(0, (1, 4))
        torch.testing.assert_close(feats.dino, ref)
        assert not torch.allclose(model.encode(x).dino, ref)
        assert model(x, masks, iters=1, dino_images=raw)[-1].shape == (1, 32, 128)
