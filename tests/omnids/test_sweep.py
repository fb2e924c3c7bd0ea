"""The sweep baseline recovers analytic scenes; its memory is bounded by the chunk size."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from omnids.sweep import SphericalSweep, SweepConfig
from rigsim import ErpGrid, load_rig


def _texture(points: np.ndarray) -> np.ndarray:
    """A smooth random-looking texture on the unit sphere of directions (sum of sinusoids)."""
    d = points / np.linalg.norm(points, axis=-1, keepdims=True)
    rng = np.random.default_rng(3)
    freqs = rng.normal(size=(24, 3)) * 9.0
    phases = rng.uniform(0, 2 * np.pi, 24)
    return 0.5 + 0.5 * np.sin(d @ freqs.T + phases).mean(-1) * 2.0


def render_sphere(rig, radius_m: float) -> np.ndarray:
    """Grey images of a textured sphere of `radius_m` centred on the rig origin (exact ray casts)."""
    out = []
    for k in range(rig.num_cameras):
        c, dirs, _ = rig.pixel_rays_rig(k)
        b = dirs @ c
        t = -b + np.sqrt(b * b - (c @ c - radius_m**2))  # the camera is inside the sphere: far root
        out.append(_texture(c + t[..., None] * dirs).astype(np.float32))
    return np.stack(out)


@pytest.fixture(scope="module")
def small_rig():
    return load_rig("omnimvs-urban").scaled(0.25)


@pytest.mark.parametrize("aggregation", ["box", "sgm"])
def test_sweep_recovers_a_textured_sphere(small_rig, aggregation):
    radius = 4.0
    images = render_sphere(small_rig.rig, radius)
    invalid = np.stack([c.camera.invalid_mask() for c in small_rig.cameras])
    erp = ErpGrid(40, 160, 45.0)
    sweep = SphericalSweep(
        small_rig.rig, erp, small_rig.index, SweepConfig(aggregation=aggregation, window=5, hypothesis_stride=1)
    )
    res = sweep(torch.from_numpy(images), torch.from_numpy(invalid))
    true_index = small_rig.index.invdepth_to_index(1 / radius)
    err = (res.inv_index - true_index).abs()[res.valid]
    assert res.valid.float().mean() > 0.95
    assert err.median() < 0.5  # index units (of 192)
    # one index unit is ~0.1 px of disparity at this 1/4 scale; 5.76 units is the benchmark's ">3" threshold
    # Errors concentrate in the directions along camera baselines, where no pair has parallax.
    assert (err < 5.76).float().mean() > 0.85


def test_sweep_chunks_give_identical_results(small_rig):
    images = torch.from_numpy(render_sphere(small_rig.rig, 6.0))
    invalid = torch.from_numpy(np.stack([c.camera.invalid_mask() for c in small_rig.cameras]))
    erp = ErpGrid(20, 80, 45.0)
    a = SphericalSweep(small_rig.rig, erp, small_rig.index, SweepConfig(chunk=4, hypothesis_stride=2))(images, invalid)
    b = SphericalSweep(small_rig.rig, erp, small_rig.index, SweepConfig(chunk=48, hypothesis_stride=2))(images, invalid)
    torch.testing.assert_close(a.inv_index, b.inv_index)


def test_sweep_works_on_at_most_one_chunk_at_a_time(small_rig, monkeypatch):
    """The large intermediates (samples, ZNCC terms) hold one chunk of hypotheses, whatever their total."""
    import omnids.sweep as sw

    images = torch.from_numpy(render_sphere(small_rig.rig, 6.0))
    invalid = torch.from_numpy(np.stack([c.camera.invalid_mask() for c in small_rig.cameras]))
    seen_shapes = []
    original = sw.zncc_cost

    def spy(samples, seen, *args):
        seen_shapes.append(tuple(samples.shape))
        return original(samples, seen, *args)

    monkeypatch.setattr(sw, "zncc_cost", spy)
    sweep = SphericalSweep(
        small_rig.rig, ErpGrid(20, 80, 45.0), small_rig.index, SweepConfig(chunk=8, hypothesis_stride=1)
    )
    cost, _ = sweep.cost_volume(images, invalid)
    assert cost.shape == (192, 20, 80)
    assert len(seen_shapes) == 192 // 8 and all(s == (4, 8, 20, 80) for s in seen_shapes)


def test_kept_geometry_gives_the_same_numbers_as_projecting_every_frame(small_rig):
    """Keeping the sampling positions (the default) is only a speed-up: a sweep that projects again for
    every frame (cache_mb=0), a second frame and a changed invalid mask all give what a fresh sweep gives."""
    images = torch.from_numpy(render_sphere(small_rig.rig, 5.0))
    invalid = torch.from_numpy(np.stack([c.camera.invalid_mask() for c in small_rig.cameras]))
    erp = ErpGrid(20, 80, 45.0)
    kept = SphericalSweep(small_rig.rig, erp, small_rig.index)
    again = SphericalSweep(small_rig.rig, erp, small_rig.index, SweepConfig(cache_mb=0))
    assert kept.keeps_geometry and not again.keeps_geometry
    first = kept(images, invalid)
    torch.testing.assert_close(kept(images, invalid).inv_index, first.inv_index, rtol=0, atol=0)
    torch.testing.assert_close(again(images, invalid).inv_index, first.inv_index, rtol=0, atol=0)
    more_invalid = invalid.clone()
    more_invalid[:, :, : invalid.shape[-1] // 2] = True  # the left half of every camera masked
    masked = kept(images, more_invalid)
    fresh = SphericalSweep(small_rig.rig, erp, small_rig.index)(images, more_invalid)
    torch.testing.assert_close(masked.inv_index, fresh.inv_index, rtol=0, atol=0)
    assert torch.equal(masked.valid, fresh.valid) and masked.valid.sum() < first.valid.sum()


def test_opencv_box_filter_matches_the_torch_one():
    """The CPU box filter (OpenCV) is the torch one (circular columns, replicated rows) up to rounding."""
    import torch.nn.functional as F

    from omnids.sweep import _box

    x = torch.from_numpy(np.random.default_rng(1).normal(size=(3, 7, 11, 16)).astype(np.float32))
    for k in (3, 5, 7):
        r = k // 2
        y = F.pad(x.reshape(-1, 1, 11, 16), (r, r, 0, 0), mode="circular")
        y = F.avg_pool2d(F.pad(y, (0, 0, r, r), mode="replicate"), k, stride=1).reshape(x.shape)
        torch.testing.assert_close(_box(x, k), y, rtol=0, atol=1e-6)


def test_sweep_config_round_trips_and_names_bad_keys():
    from omnicore.errors import UserError
    from omnids.sweep import SweepConfigError

    cfg = SweepConfig.from_mapping({"window": 7, "aggregation": "box", "sgm_p1": 1})
    assert cfg == SweepConfig(window=7, aggregation="box", sgm_p1=1.0) and isinstance(cfg.sgm_p1, float)
    assert SweepConfig.from_mapping(cfg.to_plain()) == cfg
    assert SweepConfig.from_mapping(SweepConfig().to_plain()) == SweepConfig()
    with pytest.raises(AttributeError):
        cfg.window = 3  # frozen
    for bad, words in (
        ({"window": 4}, "window: expected a positive odd"),
        ({"window": 5.0}, "'window': expected an integer"),
        ({"aggregation": "median"}, "'aggregation': expected one of"),
        ({"chunks": 4}, "unknown config key(s) ['chunks']"),
        ({"threads": 0}, "threads: expected an integer >= 1"),
    ):
        with pytest.raises(SweepConfigError) as err:
            SweepConfig.from_mapping(bad, source="--sweep")
        assert isinstance(err.value, UserError) and words in str(err.value) and "--sweep" in str(err.value)


def test_sweep_restores_the_torch_thread_count(small_rig):
    images = torch.from_numpy(render_sphere(small_rig.rig, 5.0))
    invalid = torch.from_numpy(np.stack([c.camera.invalid_mask() for c in small_rig.cameras]))
    before = torch.get_num_threads()
    SphericalSweep(small_rig.rig, ErpGrid(10, 40, 45.0), small_rig.index, SweepConfig(threads=1))(images, invalid)
    assert torch.get_num_threads() == before


def test_sgm_row_paths_wrap_around_at_odd_widths():
    """A single low cost at one column must give the lowest aggregated cost exactly there (w = 5 and 6)."""
    from omnids.sweep import sgm_aggregate

    for w in (5, 6):
        cost = torch.ones(3, 1, w)
        cost[1, 0, 2] = -20.0
        agg = sgm_aggregate(cost, p1=0.1, p2=1.0)
        assert int(agg[1, 0].argmin()) == 2
        assert agg[1, 0, 2] < agg[1, 0].sort().values[1] - 10


def test_consistency_check_flags_disagreement(small_rig):
    """Two disjoint camera-pair sets agree far more often on a textured scene than on noise. With four
    cameras both sets see only part of the sphere (about a third at this scale), so the check is partial."""
    images = torch.from_numpy(render_sphere(small_rig.rig, 4.0))
    invalid = torch.from_numpy(np.stack([c.camera.invalid_mask() for c in small_rig.cameras]))
    sweep = SphericalSweep(
        small_rig.rig,
        ErpGrid(40, 160, 45.0),
        small_rig.index,
        SweepConfig(consistency=True, window=5, aggregation="box"),
    )
    res = sweep(images, invalid)
    noise = torch.from_numpy(np.random.default_rng(0).uniform(size=images.shape).astype(np.float32))
    res_noise = sweep(noise, invalid)
    assert res.consistent is not None
    assert not (res.valid & ~res.consistent).any()  # inconsistent pixels are dropped
    assert res.consistent.float().mean() > 5 * res_noise.consistent.float().mean()
