"""Helpers for the calibration-format tests (tests/rigsim/test_calib_*.py): projection comparisons on a grid
of rays, and a tiny render of an imported rig that is then scored against its own ground truth."""

from __future__ import annotations

import numpy as np

from rigsim.config import RigConfig


def ray_grid_points(n_lat: int = 41, n_lon: int = 80, ranges_m=(0.7, 3.0, 25.0)) -> np.ndarray:
    """Rig-frame points on spheres of several radii around the rig centre: a lat-long grid of directions."""
    lat = np.linspace(-np.pi / 2, np.pi / 2, n_lat)
    lon = np.linspace(-np.pi, np.pi, n_lon, endpoint=False)
    la, lo = np.meshgrid(lat, lon, indexing="ij")
    dirs = np.stack([np.cos(la) * np.sin(lo), np.sin(la), np.cos(la) * np.cos(lo)], -1).reshape(-1, 3)
    return np.concatenate([dirs * r for r in ranges_m])


def projection_difference_px(a: RigConfig, b: RigConfig, points: np.ndarray | None = None) -> float:
    """Largest pixel distance between two rigs' projections of the grid points; validity must agree exactly."""
    points = ray_grid_points() if points is None else points
    pa, va = a.rig.project_all(points)
    pb, vb = b.rig.project_all(points)
    assert (va == vb).all(), f"validity differs for {(va != vb).sum()} of {va.size} (camera, point) pairs"
    assert va.any(), "no point projects into any camera"
    return float(np.hypot(*(pa - pb)[va].T).max())


def render_and_score(cfg: RigConfig, seed: int = 0, fuse_with: RigConfig | None = None) -> dict[str, float]:
    """Render one tiny frame of an analytic scene with the rig (1 spp, direct light, a 20x40 GT ERP) and score,
    with the benchmark's reference metrics, a prediction fused from the rendered per-camera range maps: each ERP
    point is projected into the cameras through the rig's `ray_to_pixel` and the range the renderer traced at
    that pixel gives the point back. Agreement needs the renderer's rays and the rig's projection to be the same
    geometry. The blind prior (one inverse depth everywhere, the GT mean) is scored alongside as the baseline.
    Returns MAE (% of the index range) of both and the share of ERP pixels the fusion covered.
    `fuse_with`: another rig's geometry for the fusion (to measure how far a wrong geometry moves the score)."""
    import scenes
    from benchmark.metrics import legacy_metrics
    from rigsim.erp import ErpGrid
    from rigsim.invdepth import gt_index_and_valid
    from rigsim.render.frame import RenderSettings, RigRenderer
    from rigsim.render.groundtruth import GroundTruthSettings

    grid = ErpGrid(20, 40, 90.0)
    settings = RenderSettings(spp=1, max_depth=2, gt=GroundTruthSettings(grid))
    scene = scenes.build_scene(
        "analytic", {"shape": "spheres", "texture_res": 16, "subdivisions": 1}, np.random.default_rng(seed)
    )
    rig = cfg.rig
    res = RigRenderer(rig, settings).render(scene, seed)
    assert all(img.shape[:2] == cam.image_size for img, cam in zip(res.images, rig.cameras))
    gt = res.erp.invdepth.astype(np.float32)
    index = cfg.index
    gt_index, valid = gt_index_and_valid(gt, index)
    rig = (fuse_with or cfg).rig
    with np.errstate(divide="ignore"):
        points = grid.directions() / np.where(gt > 0, gt, np.nan)[..., None]  # rig-frame points, metres
    fused = np.full(gt.shape, np.nan)
    best_err = np.full(gt.shape, np.inf)
    for k, cam in enumerate(rig.cameras):
        pix, ok = rig.project(np.nan_to_num(points), k)
        ok &= np.isfinite(points).all(-1) & cam.in_image(pix)
        col = np.clip(np.rint(pix[..., 0]), 0, cam.width - 1).astype(int)
        row = np.clip(np.rint(pix[..., 1]), 0, cam.height - 1).astype(int)
        range_cam = res.fisheye.range_m[k][row, col].astype(np.float64)
        rays, ray_ok = cam.pixel_to_ray(np.stack([col, row], -1).astype(np.float64))
        seen = rig.poses[k].cam_to_rig(rays * range_cam[..., None])  # what camera k traced at that pixel
        err = np.abs(np.linalg.norm(seen, axis=-1) - np.linalg.norm(np.nan_to_num(points), axis=-1))
        take = ok & ray_ok & (range_cam > 0) & (err < best_err)
        fused[take] = 1.0 / np.linalg.norm(seen[take], axis=-1)
        best_err[take] = err[take]
    pred_index = index.invdepth_to_index(fused.astype(np.float32))
    ours = legacy_metrics(pred_index, gt_index, valid, index.num_invdepth)
    prior = np.full(gt.shape, float(gt[valid].mean()), np.float32)
    blind = legacy_metrics(index.invdepth_to_index(prior), gt_index, valid, index.num_invdepth)
    return {
        "mae_fused": float(ours.mae_pct),
        "mae_blind_prior": float(blind.mae_pct),
        "coverage": float(np.isfinite(fused)[valid].mean()),
    }


def write_text(path, text: str):
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(text)
    return path
