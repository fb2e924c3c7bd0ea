"""The network's geometry equals the rig contract: sweep grids, context projection, sampling conventions."""

from __future__ import annotations

import numpy as np
import pytest
import torch
import torch.nn.functional as F

from omnids.models.context import ErpProjector
from omnids.models.geometry import FeatureGrid, RigFrames, mask_lookup, masked_softmax, project_points, radial_distance
from omnids.models.volumes import FeatureSweep
from rigsim import ErpGrid, load_rig
from rigsim.presets import equidistant_ring


@pytest.fixture(scope="module")
def rig_config():
    return load_rig("omnimvs-urban").scaled(0.125)  # 96 x 100 fisheyes


def test_feature_grid_pairs_with_its_inverse():
    g = torch.Generator().manual_seed(0)
    pix = torch.rand(50, 2, generator=g, dtype=torch.float64) * 100
    for fg in (
        FeatureGrid.image_aligned((96, 100), (48, 50)),
        FeatureGrid.patch_cells((90, 100), (45, 50), 16, (3, 4)),
    ):
        assert torch.allclose(fg.grid_to_pixel(fg.pixel_to_grid(pix)), pix, atol=1e-9)


def test_image_aligned_grid_is_spec_3_2():
    fg = FeatureGrid.image_aligned((96, 100), (48, 50))
    pix = torch.tensor([[0.0, 0.0], [99.0, 95.0], [49.5, 47.5]], dtype=torch.float64)
    expected = torch.stack([pix[:, 0] / 99 * 2 - 1, pix[:, 1] / 95 * 2 - 1], -1)
    assert torch.allclose(fg.pixel_to_grid(pix), expected)


def test_patch_cell_grid_reads_the_patch_containing_the_pixel():
    # A 48 x 64 image padded to 48 x 64 (no pad), patch 16 -> 3 x 4 cells; cell (i, j) holds 10 i + j.
    fg = FeatureGrid.patch_cells((48, 64), (48, 64), 16, (3, 4))
    cells = (10 * torch.arange(3)[:, None] + torch.arange(4)[None]).double()[None, None]
    centres = torch.tensor([[16 * j + 7.5, 16 * i + 7.5] for i in range(3) for j in range(4)], dtype=torch.float64)
    out = F.grid_sample(cells, fg.pixel_to_grid(centres).view(1, 1, -1, 2), align_corners=True)
    assert torch.allclose(out.flatten(), cells.flatten())
    # With a resize by 1/2, the patch covers 32 original pixels: its centre is at original pixel 31.5 - 16.
    fg2 = FeatureGrid.patch_cells((96, 128), (48, 64), 16, (3, 4))
    out2 = F.grid_sample(
        cells,
        fg2.pixel_to_grid(torch.tensor([[32 * 2 + 15.5, 32 * 1 + 15.5]], dtype=torch.float64)).view(1, 1, 1, 2),
        align_corners=True,
    )
    assert out2.item() == pytest.approx(12.0)


def test_sweep_grids_equal_the_contract_projection(rig_config):
    rig, index = rig_config.rig, rig_config.index
    erp = ErpGrid(16, 64, 45.0)
    h_img, w_img = rig_config.cameras[0].camera.image_size
    sweep = FeatureSweep(
        rig=rig, erp=erp, index=index, stride=2, feature_grid=FeatureGrid.image_aligned((h_img, w_img), (48, 50))
    )
    assert sweep.grid.shape == (4, 96, 16, 64, 2) and sweep.num_spheres == 96
    rng = np.random.default_rng(0)
    checked = 0
    for _ in range(200):
        k, d, r, c = rng.integers(4), rng.integers(96), rng.integers(16), rng.integers(64)
        # Independent recomputation: ERP ray (spec 4.3) / hypotheses[2d] (spec 6.1-6.2), contract projection.
        direction = erp.pixel_to_dir(np.array([c, r], dtype=np.float64))
        point = direction / index.hypotheses[2 * d]
        pix, fov = rig.project(point, int(k))
        inside = 0 <= pix[0] <= w_img - 1 and 0 <= pix[1] <= h_img - 1
        assert bool(sweep.fov_valid[k, d, r, c]) == bool(fov and inside)
        if fov and inside:
            expected = [pix[0] / (w_img - 1) * 2 - 1, pix[1] / (h_img - 1) * 2 - 1]  # spec 3.2
            assert sweep.grid[k, d, r, c].tolist() == pytest.approx(expected, abs=2e-6)
            checked += 1
        else:
            assert sweep.grid[k, d, r, c].tolist() == [0.0, 0.0]
    assert checked > 50


def test_sweep_samples_the_projected_pixel(rig_config):
    """End to end: a feature map whose value is the image column reads back the contract's column."""
    rig, index = rig_config.rig, rig_config.index
    erp = ErpGrid(8, 32, 45.0)
    h, w = rig_config.cameras[0].camera.image_size
    sweep = FeatureSweep(
        rig=rig, erp=erp, index=index, stride=2, feature_grid=FeatureGrid.image_aligned((h, w), (h, w))
    )
    cols = torch.arange(w, dtype=torch.float32).view(1, 1, 1, 1, w).expand(1, 4, 1, h, w).contiguous()
    valid_image = torch.ones(1, 4, h, w, dtype=torch.bool)
    vol = sweep(cols, valid_image)
    pix, fov = rig.project_all(erp.directions()[None] / index.sweep_invdepths(2)[:, None, None, None])
    m = vol.valid[0].numpy()
    assert m.sum() > 1000
    np.testing.assert_allclose(vol.features[0, :, 0].numpy()[m], pix[..., 0][m], atol=2e-3)
    assert (vol.features[0, :, 0].numpy()[~m] == 0).all()


def test_sweep_validity_includes_the_invalid_mask(rig_config):
    rig, index = rig_config.rig, rig_config.index
    h, w = rig_config.cameras[0].camera.image_size
    sweep = FeatureSweep(
        rig=rig, erp=ErpGrid(8, 32, 45.0), index=index, stride=2, feature_grid=FeatureGrid.image_aligned((h, w), (h, w))
    )
    valid_image = torch.ones(1, 4, h, w, dtype=torch.bool)
    valid_image[0, 1] = False  # camera 2 fully masked
    vol = sweep(torch.ones(1, 4, 3, h, w), valid_image)
    assert not vol.valid[0, 1].any() and (vol.features[0, 1] == 0).all()
    assert vol.valid[0, 0].any()


def test_sweep_gradient_by_the_sparse_adjoint_equals_grid_sample(rig_config):
    """The sweep's values are grid_sample's, per camera and batch element, masked; the features' gradient
    (computed on CPU by the sparse adjoint of the sampling, not by grid_sample's backward) is the same to
    float rounding; the volumes are separate per-camera tensors."""

    rig, index = rig_config.rig, rig_config.index
    h, w = rig_config.cameras[0].camera.image_size
    fh, fw = h // 8, w // 8
    grid = FeatureGrid.image_aligned((h, w), (fh, fw))
    sweep = FeatureSweep(rig=rig, erp=ErpGrid(8, 32, 45.0), index=index, stride=4, feature_grid=grid)
    g = torch.Generator().manual_seed(0)
    feats = torch.randn(2, 4, 3, fh, fw, generator=g, requires_grad=True)
    valid_image = torch.rand(2, 4, h, w, generator=g) > 0.1
    vol = sweep(feats, valid_image)
    weights = [torch.randn(v.shape, generator=g) for v in vol.volumes]
    (got,) = torch.autograd.grad(sum((v * wt).sum() for v, wt in zip(vol.volumes, weights)), feats)
    ref_sum = 0
    d, (eh, ew) = sweep.num_spheres, sweep.erp_hw
    for k in range(4):
        ref = (
            F.grid_sample(
                feats[:, k], sweep.grid[k].reshape(1, d * eh, ew, 2).expand(2, -1, -1, -1), align_corners=True
            ).view(2, 3, d, eh, ew)
            * vol.valid[:, k, None]
        )
        assert torch.equal(vol.volumes[k], ref)
        ref_sum = ref_sum + (ref * weights[k]).sum()
    (expected,) = torch.autograd.grad(ref_sum, feats)
    assert expected.abs().max() > 1
    torch.testing.assert_close(got, expected, rtol=1e-5, atol=1e-5)
    assert len(vol.volumes) == 4 and torch.equal(vol.features, torch.stack(vol.volumes, 1))


def test_context_projection_lands_on_the_contract_pixel(rig_config):
    rig, index = rig_config.rig, rig_config.index
    erp = ErpGrid(16, 64, 45.0)
    h, w = rig_config.cameras[0].camera.image_size
    proj = ErpProjector(rig=rig, erp=erp, index=index, stride=2, image_hw=(h, w))
    # A known 3-D point: 4 m along the ray of inner-ERP pixel (col 37, row 9) (right-front, slightly down).
    r, c, range_m = 9, 37, 4.0
    point = erp.pixel_to_dir(np.array([c, r], dtype=np.float64)) * range_m
    sweep_bins = index.invdepth_to_index(1 / range_m) / 2  # the estimate, in the 96-bin units
    est = torch.full((1, 1, 16, 64), float(sweep_bins))
    out = proj(est, torch.ones(1, 4, h, w, dtype=torch.bool))
    seen = 0
    for k in range(4):
        pix, fov = rig.project(point, k)
        inside = 0 <= pix[0] <= w - 1 and 0 <= pix[1] <= h - 1
        assert bool(out.valid[0, k, r, c]) == bool(fov and inside)
        if fov and inside:
            assert out.pixels[0, k, r, c].tolist() == pytest.approx(pix.tolist(), abs=5e-3)
            seen += 1
    assert seen >= 2  # the point is seen by the front and right cameras at least


@pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
def test_precomputed_rig_frames_project_exactly_like_the_rig(rig_config, dtype):
    """RigFrames (poses read once) gives rigsim.Rig.project's pixels and validity bit for bit, on the OCam rig
    and on an equidistant ring, in float32 and float64, including points behind and near the rig."""
    g = torch.Generator().manual_seed(0)
    points = (torch.randn(2, 7, 9, 3, generator=g) * torch.tensor([5.0, 2.0, 5.0])).to(dtype)
    points[0, 0, 0] = 0.0  # the rig origin
    for rig, hw in (
        (rig_config.rig, rig_config.cameras[0].camera.image_size),
        (equidistant_ring(num_cameras=3, image_size=(96, 100)).rig, (96, 100)),
    ):
        ref_pix, ref_valid = project_points(rig, points, hw)
        pix, valid = project_points(rig, points, hw, RigFrames.of(rig))
        assert pix.dtype == dtype and torch.equal(valid, ref_valid) and torch.equal(pix, ref_pix)
        assert valid.any() and not valid.all()


def test_context_projection_traces_as_one_graph(rig_config):
    """No scipy / numpy inside the per-iteration projection: torch.compile's tracer makes one graph of it."""
    h, w = rig_config.cameras[0].camera.image_size
    proj = ErpProjector(rig=rig_config.rig, erp=ErpGrid(8, 32, 45.0), index=rig_config.index, stride=2, image_hw=(h, w))
    est = torch.linspace(0, 95, 8 * 32).view(1, 1, 8, 32)
    explained = torch._dynamo.explain(proj)(est, torch.ones(1, 4, h, w, dtype=torch.bool))
    torch._dynamo.reset()
    assert explained.graph_count == 1 and explained.graph_break_count == 0


def test_context_projection_at_infinity_is_finite(rig_config):
    rig, index = rig_config.rig, rig_config.index
    h, w = rig_config.cameras[0].camera.image_size
    proj = ErpProjector(rig=rig, erp=ErpGrid(8, 32, 45.0), index=index, stride=2, image_hw=(h, w))
    out = proj(torch.full((1, 1, 8, 32), -3.0), torch.ones(1, 4, h, w, dtype=torch.bool))  # clamped to 0
    assert torch.isfinite(out.pixels).all() and out.valid.any()


def test_masked_softmax():
    logits = torch.tensor([[1.0, 2.0, 3.0], [5.0, -1.0, 0.0], [1.0, 1.0, 1.0]])
    valid = torch.tensor([[True, False, True], [False, False, False], [True, True, True]])
    w = masked_softmax(logits, valid, dim=1)
    assert w[0, 1] == 0 and w[0].sum() == pytest.approx(1.0)
    assert w[0, 2] / w[0, 0] == pytest.approx(np.e**2, rel=1e-5)
    assert (w[1] == 0).all()  # nothing valid: zero weights, no NaN
    assert torch.allclose(w[2], torch.full((3,), 1 / 3))
    big = masked_softmax(torch.tensor([[1e4, -1e4]]), torch.tensor([[False, True]]), dim=1)
    assert big.tolist() == [[0.0, 1.0]]


def test_mask_lookup_and_radial_distance():
    valid = torch.zeros(1, 2, 4, 5, dtype=torch.bool)
    valid[0, 0, 2, 3] = True
    pix = torch.tensor([[[3.2, 1.7], [0.0, 0.0]], [[3.0, 2.0], [3.0, 2.0]]])[None]  # (1, 2, 2, 2)
    assert mask_lookup(valid, pix).tolist() == [[[True, False], [False, False]]]
    r = radial_distance(torch.tensor([[49.5, 47.5], [0.0, 47.5], [0.0, 0.0]]), (96, 100))
    assert r.tolist() == pytest.approx([0.0, 1.0, 1.0])


def test_context_projection_stays_float32_under_autocast(rig_config):
    h, w = rig_config.cameras[0].camera.image_size
    proj = ErpProjector(rig=rig_config.rig, erp=ErpGrid(8, 32, 45.0), index=rig_config.index, stride=2, image_hw=(h, w))
    est = torch.linspace(0, 95, 8 * 32).view(1, 1, 8, 32)
    valid_image = torch.ones(1, 4, h, w, dtype=torch.bool)
    ref = proj(est, valid_image)
    with torch.autocast("cpu", dtype=torch.bfloat16):
        amp = proj(est, valid_image)
    assert amp.pixels.dtype == torch.float32
    assert torch.equal(amp.valid, ref.valid) and torch.allclose(amp.pixels, ref.pixels, atol=1e-3)
