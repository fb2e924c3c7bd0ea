"""OmniDS and the sweep baseline on rigs of N >= 2 cameras: equidistant rings of 2, 3, 4, 6 and 8 cameras
and a non-ring layout (two back-to-back 220 deg fisheyes stacked vertically).

Images are rendered analytically from the contract (rigsim pixel rays, exact ray casts onto a textured
sphere around the rig), so the ground truth is known: inverse depth 1 / radius everywhere.
"""

from __future__ import annotations

import math
import warnings

import numpy as np
import pytest
import torch

from omnids.config import load_config
from omnids.data import normalize_image
from omnids.factory import build_model, scaled_rig_config
from omnids.losses import sequence_loss
from omnids.models.context import ViewWeighting
from omnids.models.geometry import camera_azimuths_deg, interleaved_camera_sets
from omnids.models.volumes import CameraBlend, SweepVolume, consensus_signals
from omnids.sweep import SphericalSweep, SweepConfig
from rigsim import EquidistantCamera, ErpGrid, Pose, Rig, RigConfig, load_rig
from rigsim.presets import equidistant_ring

IMAGE = (384, 400)  # the rigs' image size; the tiny preset runs at 1/8 of it (48 x 50)
RADIUS_M = 6.0


def stacked_pair(baseline_m: float = 0.4) -> RigConfig:
    """Two back-to-back 220 deg equidistant fisheyes on the vertical axis: camera 0 above (Y down, so at
    -Y) looking to the front, camera 1 below looking to the back."""
    h, w = IMAGE
    cam = EquidistantCamera(
        image_size=(h, w),
        max_fov_deg=220.0,
        focal_px=0.995 * (h / 2) / math.radians(110),
        principal_point=((w - 1) / 2, (h - 1) / 2),
    )
    poses = (
        Pose(rotvec=(0.0, 0.0, 0.0), translation_m=(0.0, -baseline_m / 2, 0.0)),
        Pose(rotvec=(0.0, math.pi, 0.0), translation_m=(0.0, baseline_m / 2, 0.0)),
    )
    return RigConfig.from_rig(Rig((cam, cam), poses), min_depth_m=1.65, img_fmt="cam%d/%05d.png")


RIGS = {f"ring{n}": (lambda n=n: equidistant_ring(num_cameras=n, image_size=IMAGE)) for n in (2, 3, 4, 6, 8)}
RIGS["stacked"] = stacked_pair
# the default suite runs the small rigs; the 6- and 8-camera variants of the slower tests are marked slow
RIG_PARAMS = [pytest.param(n, marks=pytest.mark.slow) if n in ("ring6", "ring8") else n for n in RIGS]


def _texture(points: np.ndarray) -> np.ndarray:
    d = points / np.linalg.norm(points, axis=-1, keepdims=True)
    rng = np.random.default_rng(3)
    freqs = rng.normal(size=(24, 3)) * 9.0
    phases = rng.uniform(0, 2 * np.pi, 24)
    return 0.5 + np.sin(d @ freqs.T + phases).mean(-1)


def render_sphere(rig: Rig, radius_m: float) -> np.ndarray:
    """(N, H, W) grey images in about [0, 1] of a textured sphere centred on the rig origin."""
    out = []
    for k in range(rig.num_cameras):
        c, dirs, _ = rig.pixel_rays_rig(k)
        b = dirs @ c
        t = -b + np.sqrt(b * b - (c @ c - radius_m**2))  # inside the sphere: the far root
        out.append(_texture(c + t[..., None] * dirs).astype(np.float32))
    return np.stack(out)


def _tiny(rig_config: RigConfig, overrides=()):
    cfg = load_config("tiny", list(overrides))
    with torch.random.fork_rng():
        torch.manual_seed(0)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", UserWarning)  # the random-init DINO warning
            model = build_model(cfg, rig_config)
    rc = scaled_rig_config(cfg, rig_config)
    masks = torch.from_numpy(np.stack([e.camera.invalid_mask() for e in rc.cameras]))
    return model, masks, rc


def _sample(model, masks, rc):
    """A rendered, spec-7.3 normalised input (1, N, 1, H, W) and its GT index on the output grid."""
    grey = render_sphere(rc.rig, RADIUS_M)
    images = np.stack([normalize_image(g, m.numpy(), use_rgb=False) for g, m in zip(grey, masks)])
    gt = float(rc.index.invdepth_to_index(np.float64(1.0 / RADIUS_M)))
    return torch.from_numpy(images)[None], torch.full((1, *model.output_erp.shape), gt)


# -- camera sets ------------------------------------------------------------------------------------
def test_interleaved_sets_alternate_around_the_rig():
    assert interleaved_camera_sets(load_rig("omnimvs-urban").rig) == ((0, 2), (1, 3))  # RomniStereo's
    expect = {
        2: ((0,), (1,)),
        3: ((0, 2), (1,)),
        4: ((0, 2), (1, 3)),
        6: ((0, 2, 4), (1, 3, 5)),
        8: ((0, 2, 4, 6), (1, 3, 5, 7)),
    }
    for n, sets in expect.items():
        rig = RIGS[f"ring{n}"]().rig
        np.testing.assert_allclose(camera_azimuths_deg(rig), np.arange(n) * 360 / n, atol=1e-9)
        assert interleaved_camera_sets(rig) == sets
    stacked = stacked_pair().rig  # centres on the vertical axis: the optical axes decide
    np.testing.assert_allclose(camera_azimuths_deg(stacked), [0, 180], atol=1e-9)
    assert interleaved_camera_sets(stacked) == ((0,), (1,))
    # Camera order in the file does not matter, only the azimuths: a shuffled ring still alternates.
    ring = RIGS["ring6"]().rig
    perm = [0, 3, 1, 5, 2, 4]
    shuffled = Rig(tuple(ring.cameras[k] for k in perm), tuple(ring.poses[k] for k in perm))
    ref, tgt = interleaved_camera_sets(shuffled)
    assert sorted(perm[k] for k in ref) == [0, 2, 4] and sorted(perm[k] for k in tgt) == [1, 3, 5]


def _same_set_neighbours(n: int, ref: tuple[int, ...]) -> list[tuple[int, int]]:
    """The pairs of ring neighbours (k, k + 1 mod n) of an equidistant n-ring that fall in one set."""
    return [(k, (k + 1) % n) for k in range(n) if (k in ref) == ((k + 1) % n in ref)]


@pytest.mark.parametrize("n", [3, 5])
def test_odd_rings_put_one_neighbour_pair_in_one_set_the_fewest_possible(n):
    """Decision (docs/model.md, "Fidelity decisions"): on an odd ring exactly one pair of neighbours shares a
    set, camera 0 and the last camera (positions 0 and n - 1 by azimuth, both reference). That is intended:
    a ring of odd length cannot be split into two sets without such a pair (checked here over every split),
    and the reference set, which holds camera 0, gets the extra camera."""
    import itertools

    rig = equidistant_ring(num_cameras=n, image_size=IMAGE).rig
    ref, tgt = interleaved_camera_sets(rig)
    print(f"ring of {n}: reference {ref}, target {tgt}, neighbours in one set {_same_set_neighbours(n, ref)}")
    assert ref == tuple(range(0, n, 2)) and tgt == tuple(range(1, n, 2))
    assert _same_set_neighbours(n, ref) == [(n - 1, 0)]
    fewest = min(
        len(_same_set_neighbours(n, tuple(c))) for size in range(1, n) for c in itertools.combinations(range(n), size)
    )
    assert fewest == 1
    even = equidistant_ring(num_cameras=n + 1, image_size=IMAGE).rig  # the even neighbours: none
    assert _same_set_neighbours(n + 1, interleaved_camera_sets(even)[0]) == []


# -- blending with K members -------------------------------------------------------------------------
def _sweep(n=3, c=4, d=3, h=2, w=5, seed=0, p_valid=0.6):
    g = torch.Generator().manual_seed(seed)
    valid = torch.rand(1, n, d, h, w, generator=g) < p_valid
    feats = torch.randn(1, n, c, d, h, w, generator=g, dtype=torch.float64) * valid[:, :, None]
    grid = torch.rand(n, d, h, w, 2, generator=g, dtype=torch.float64) * 2 - 1
    return SweepVolume.from_stacked(feats, valid, grid)


def _version1_two_camera_blend(blend: CameraBlend, sweep: SweepVolume):
    """The two-camera CameraBlend before the N-camera change, transcribed (RomniStereo's arrangement with
    the version-1 pass-through where one camera is invalid)."""
    a, b_ = blend.cameras
    va, vb = sweep.features[:, a], sweep.features[:, b_]
    ma, mb = sweep.valid[:, a], sweep.valid[:, b_]

    def coords(k, m):
        g = sweep.grid[k].permute(3, 0, 1, 2)[None]
        return torch.cat([g * m[:, None], m[:, None].to(g.dtype)], 1)

    logit = blend.mlp(torch.cat([va, vb, coords(a, ma), coords(b_, mb)], 1))[:, 0]
    wa = torch.sigmoid(logit)
    wa_v1 = torch.where(ma & mb, wa, ma.to(logit.dtype))[:, None]
    return wa_v1 * va + (1 - wa_v1) * vb, wa[:, None] * va + (1 - wa[:, None]) * vb, ma | mb


def test_two_member_blend_is_the_four_camera_arrangement_exactly():
    sweep = _sweep(n=4)
    for cams in ((0, 2), (1, 3)):
        torch.manual_seed(1)
        old_mode = CameraBlend(cameras=cams, channels=4, hidden=8, mode="both_valid").double()
        new_mode = CameraBlend(cameras=cams, channels=4, hidden=8, mode="everywhere").double()
        new_mode.load_state_dict(old_mode.state_dict())  # same parameters in both modes
        v1, everywhere, valid = _version1_two_camera_blend(old_mode, sweep)
        # to float64 rounding: the blend runs its 1x1x1 convolutions as one matrix product (pointwise_conv3d)
        out, out_valid = old_mode(sweep)
        torch.testing.assert_close(out, v1, rtol=1e-12, atol=1e-12)
        assert torch.equal(out_valid, valid)
        out, out_valid = new_mode(sweep)
        torch.testing.assert_close(out, everywhere, rtol=1e-12, atol=1e-12)
        assert torch.equal(out_valid, valid)
        single = ~(sweep.valid[:, cams[0]] & sweep.valid[:, cams[1]]) & valid  # one member sees the voxel
        assert single.any() and not torch.allclose(everywhere[:, :, single[0]], v1[:, :, single[0]])


@pytest.mark.parametrize("mode", ["everywhere", "both_valid"])
def test_k_member_blend_is_a_softmax_over_the_members(mode):
    sweep = _sweep(n=5, seed=2)
    cams = (0, 2, 4)
    torch.manual_seed(2)
    blend = CameraBlend(cameras=cams, channels=4, hidden=8, mode=mode).double()
    out, valid = blend(sweep)
    w = blend.weights(sweep)
    m = sweep.valid[:, list(cams)]
    # brute force: logits from the MLP, the last member's logit 0, softmax over all / over the valid members
    inp = [sweep.features[:, k] for k in cams] + [
        torch.cat([sweep.grid[k].permute(3, 0, 1, 2)[None] * m[:, i, None], m[:, i, None].double()], 1)
        for i, k in enumerate(cams)
    ]
    logits = torch.cat([blend.mlp(torch.cat(inp, 1)), torch.zeros_like(m[:, :1], dtype=torch.float64)], 1)
    if mode == "both_valid":
        e = torch.exp(logits) * m
        ref_w = e / e.sum(1, keepdim=True).clamp(min=1e-300)
    else:
        ref_w = torch.softmax(logits, 1)
    torch.testing.assert_close(w, ref_w)
    ref = sum(ref_w[:, i, None] * sweep.features[:, k] for i, k in enumerate(cams))
    torch.testing.assert_close(out, ref)
    assert torch.equal(valid, m.any(1))
    if mode == "both_valid":  # a voxel with one valid member passes it through
        one = m.sum(1) == 1
        k = m.float().argmax(1)
        picked = torch.stack([sweep.features[:, c] for c in cams], 1).gather(
            1, k[:, None, None].expand(-1, 1, 4, -1, -1, -1)
        )[:, 0]
        torch.testing.assert_close(out.permute(0, 2, 3, 4, 1)[one], picked.permute(0, 2, 3, 4, 1)[one])


# -- consensus and context take any number of views ----------------------------------------------------
def _consensus_brute_force(feats, valid, groups, variance):
    b, n, c, d, h, w = feats.shape
    out_c = groups + (groups if variance == "group" else c) + 1
    out = torch.zeros(b, out_c, d, h, w, dtype=feats.dtype)
    for idx in np.ndindex(b, d, h, w):
        bi, di, hi, wi = idx
        cams = [k for k in range(n) if valid[bi, k, di, hi, wi]]
        out[bi, -1, di, hi, wi] = len(cams) / n
        if len(cams) < 2:
            continue
        v = torch.stack([feats[bi, k, :, di, hi, wi] for k in cams])  # (n_valid, C)
        pairs = [(i, j) for i in range(len(cams)) for j in range(i + 1, len(cams))]
        prod = torch.stack([v[i] * v[j] for i, j in pairs]).mean(0)  # (C,)
        out[bi, :groups, di, hi, wi] = prod.view(groups, -1).mean(1)
        var = v.var(0, unbiased=False)
        out[bi, groups:-1, di, hi, wi] = var.view(groups, -1).mean(1) if variance == "group" else var
    return out


@pytest.mark.parametrize("n", [2, 3, 6, 8])
@pytest.mark.parametrize("variance", ["group", "channel"])
def test_consensus_volume_for_any_view_count(n, variance):
    sweep = _sweep(n=n, c=8, seed=n)
    got = consensus_signals(sweep, groups=4, variance=variance)
    torch.testing.assert_close(got, _consensus_brute_force(sweep.features, sweep.valid, 4, variance))


@pytest.mark.parametrize("mode", ["concat", "pooled"])
def test_view_weighting_for_any_view_count(mode):
    for n in (2, 3, 6, 8):
        g = torch.Generator().manual_seed(n)
        valid = torch.rand(1, n, 3, 4, generator=g) < 0.6
        views = torch.randn(1, n, 4, 3, 4, generator=g) * valid[:, :, None]
        torch.manual_seed(0)
        fused, weights = ViewWeighting(channels=4, num_views=n, hidden=8, mode=mode)(views, valid)
        assert fused.shape == (1, 4, 3, 4)
        assert (weights[~valid] == 0).all()
        s = weights.sum(1)
        torch.testing.assert_close(s[valid.any(1)], torch.ones_like(s[valid.any(1)]))
        assert (s[~valid.any(1)] == 0).all()
        torch.testing.assert_close(fused, (weights[:, :, None] * views).sum(1))


# -- the whole network on every rig ---------------------------------------------------------------
@pytest.mark.parametrize("name", RIG_PARAMS)
def test_forward_backward_on_every_rig(name):
    # bias_hidden 16 (tiny: 4): with 4 ReLU units on a 1-D input, all can start dead for some seeds
    model, masks, rc = _tiny(RIGS[name](), ["model.context.bias_hidden=16"])
    n = rc.rig.num_cameras
    assert model.num_cameras == n and model.image_hw == (48, 50)
    ref, tgt = model.correlation.reference.cameras, model.correlation.target.cameras
    assert (ref, tgt) == interleaved_camera_sets(rc.rig)
    x, gt = _sample(model, masks, rc)
    model.train()
    preds = model(x, masks, iters=1)  # one iteration reaches every module
    assert len(preds) == 1 and all(p.shape == (1, 32, 128) and torch.isfinite(p).all() for p in preds)
    out = sequence_loss(preds, gt, torch.ones_like(gt, dtype=torch.bool), gamma=0.9)
    out.loss.backward()
    trainable = {k: p for k, p in model.named_parameters() if p.requires_grad}
    no_grad = [
        k for k, p in trainable.items() if p.grad is None or not torch.isfinite(p.grad).all() or p.grad.abs().sum() == 0
    ]
    assert no_grad == []
    # the blends have parameters exactly when they have two or more members
    for blend in (model.correlation.reference, model.correlation.target):
        assert (blend.mlp is None) == (len(blend.cameras) == 1)


def _train_steps(name: str, steps: int) -> list[float]:
    model, masks, rc = _tiny(RIGS[name](), ["model.context.use_dino=false", "model.context.deformable=false"])
    x, gt = _sample(model, masks, rc)
    valid = torch.ones_like(gt, dtype=torch.bool)
    opt = torch.optim.AdamW([p for p in model.parameters() if p.requires_grad], lr=3e-3)
    model.train()
    losses = []
    for _ in range(steps):
        loss = sequence_loss(model(x, masks, iters=1), gt, valid, gamma=0.9).loss
        losses.append(loss.item())
        opt.zero_grad()
        loss.backward()
        opt.step()
    return losses


@pytest.mark.parametrize("name", ["ring3", "stacked"])
def test_a_few_training_steps_lower_the_loss(name):
    losses = _train_steps(name, 4)
    assert all(math.isfinite(v) for v in losses) and losses[-1] < losses[0]


@pytest.mark.slow
@pytest.mark.parametrize("name", ["ring2", "ring4", "ring6", "ring8"])
def test_a_few_training_steps_lower_the_loss_slow(name):
    losses = _train_steps(name, 6)
    assert losses[-1] < 0.9 * losses[0]


# -- the sweep baseline on the same rigs -------------------------------------------------------------
@pytest.mark.parametrize("name", RIG_PARAMS)
def test_sweep_baseline_on_every_rig(name):
    rc = RIGS[name]().scaled(0.25)  # 96 x 100 images
    rig = rc.rig
    erp = ErpGrid(32, 128, 45.0)
    # no aggregation, 3x3 ZNCC: on the two-camera rigs the views overlap in ~30 deg bands only, and a
    # wider window or box filter reaches past a camera's FOV edge, where the ZNCC is biased
    sweep = SphericalSweep(rig, erp, rc.index, SweepConfig(aggregation="none", window=3, hypothesis_stride=2))
    n = rig.num_cameras
    # every pair of cameras that sees a common point of the spheres takes part; others are dropped
    assert set(sweep.pairs) <= {(a, b) for a in range(n) for b in range(a + 1, n)} and sweep.pairs
    images = torch.from_numpy(render_sphere(rig, RADIUS_M))
    invalid = torch.from_numpy(np.stack([e.camera.invalid_mask() for e in rc.cameras]))
    res = sweep(images, invalid)
    gt = float(rc.index.invdepth_to_index(np.float64(1.0 / RADIUS_M)))
    # two ~30 deg bands on the 2-camera rigs; on the 3-ring each camera's axis is seen by it alone
    assert res.valid.float().mean() > {2: 0.2, 3: 0.8}.get(n, 0.95)
    err = (res.inv_index - gt).abs()[res.valid]
    assert float(err.median()) < 1.0, f"{name}: median index error {float(err.median()):.2f} (of 192)"
    if len(sweep.pairs) >= 2:  # the consistency check needs two disjoint pair sets
        a, b = sweep.pair_sets
        assert a and b and not set(a) & set(b)
    else:
        with pytest.raises(ValueError, match="consistency"):
            SphericalSweep(rig, erp, rc.index, SweepConfig(consistency=True))


def test_per_channel_variance_option_builds_and_runs():
    """The literal reading of the paper's variance (per channel, not averaged into the groups)."""
    model, masks, rc = _tiny(
        RIGS["ring3"](),
        ["model.similarity.variance=channel", "model.context.use_dino=false", "model.context.deformable=false"],
    )
    cfg = load_config("tiny")
    g, c = cfg.model.similarity.groups, cfg.model.cnn.channels
    assert model.consensus.in_channels == g + c + 1
    assert model.consensus.unet.stem[0][0].in_channels == g + c + 1
    x, _ = _sample(model, masks, rc)
    model.eval()
    with torch.no_grad():
        assert model(x, masks, iters=1)[-1].shape == (1, 32, 128)
