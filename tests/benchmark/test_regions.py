"""Region definitions on analytic ground truth: a cube in front of a wall, a thin pole, an edge-on plate.

The scene (benchmark.synthetic.box_wall_scene) is intersected exactly, so which cameras see which GT
point is known in closed form; the derived regions (from the GT depth and the rig alone) and the
rigsim-extras regions are both checked against it.
"""

import math
from pathlib import Path

import numpy as np
import pytest
from scipy import ndimage

from benchmark import score_predictions
from benchmark.geometry import EvalGeometry
from benchmark.regions import (
    GtSurface,
    RegionCache,
    RegionComputer,
    RegionConfig,
    depth_discontinuities,
    edge_band_labels,
    edge_pixels,
    semantic_class_names,
    thin_mask,
)
from benchmark.synthetic import (
    SEMANTIC,
    box_wall_scene,
    exact_visibility,
    render_erp,
    small_rig_config,
    thin_truth,
    write_box_wall_dataset,
)
from rigsim.dataset import OmniMVSDataset
from rigsim.erp import ErpGrid
from rigsim.invdepth import gt_index_and_valid

GRID = ErpGrid(160, 640, 90.0)


@pytest.fixture(scope="module")
def datasets(tmp_path_factory):
    root = tmp_path_factory.mktemp("regions")
    cfg = small_rig_config(32)
    extras = write_box_wall_dataset(root / "extras", cfg, GRID, frames=1, images=False)
    derived = write_box_wall_dataset(root / "derived", cfg, GRID, frames=1, images=False, extras=False)
    return OmniMVSDataset.open(extras), OmniMVSDataset.open(derived)


def region_maps(ds, cfg=None, cache=None):
    gt = ds.read_gt_invdepth(1, GRID.width)
    geo = EvalGeometry.resolve(ds, "gt", gt.shape)
    _, valid = gt_index_and_valid(gt, ds.index, erp_height=geo.eval_grid.height)
    comp = RegionComputer(ds, geo, cfg or RegionConfig(), cache)
    return {m.name: m for m in comp.compute(1, gt, valid, "digest-1")}, valid, comp


def pixel_of(point):
    pix, _ = GRID.dir_to_pixel(np.asarray(point, float))
    return int(round(pix[1])), int(round(pix[0]))


# Known camera sets (0-based: cam1 front, cam2 right, cam3 back, cam4 left), derived by hand in the scene:
KNOWN = [
    # cube front face at x = 0.2: cam2's segment crosses the edge-on plate at z = 1.875; cam3 is behind.
    ((0.2, 0.0, 2.5), {0, 3}, "conflict"),
    # wall 15 deg right: the cube blocks cam1 and cam4; cam2 sees it past the cube; cam3 out of view.
    ((2.14, 0.0, 8.0), {1}, "conflict"),
    # wall far left: cam1 and cam4 see it, cam2 and cam3 have it outside their 220 deg.
    ((-6.0, 0.0, 8.0), {0, 3}, "consistent"),
]


@pytest.mark.parametrize("which", ["extras", "derived"])
def test_visibility_of_known_points(datasets, which):
    ds = datasets[0] if which == "extras" else datasets[1]
    maps, valid, comp = region_maps(ds)
    assert comp.source["cams_seeing"] == ("rigsim" if which == "extras" else "derived")
    truth = render_erp(box_wall_scene(), GRID)
    _, sees, _ = exact_visibility(box_wall_scene(), ds.rig, truth)
    for point, cams, vis in KNOWN:
        r, c = pixel_of(point)
        assert set(np.flatnonzero(sees[:, r, c])) == cams, point  # the oracle agrees with the hand derivation
        assert maps["cams_seeing"].labels[maps["cams_seeing"].label_map[r, c]] == str(len(cams)), point
        assert maps["visibility"].labels[maps["visibility"].label_map[r, c]] == vis, point


def test_derived_visibility_matches_exact_geometry(datasets):
    ds = datasets[1]
    maps, valid, _ = region_maps(ds)
    truth = render_erp(box_wall_scene(), GRID)
    _, sees, _ = exact_visibility(box_wall_scene(), ds.rig, truth)
    agree = maps["cams_seeing"].label_map[valid] == sees.sum(0)[valid]
    # The GT mesh is an open shell: behind the cube's sides (not in the GT) it lets rays through that the
    # solid cube stops. Everywhere else the counts agree.
    assert agree.mean() > 0.98


def test_depth_edges_on_the_cube_silhouette(datasets):
    ds = datasets[1]
    maps, valid, _ = region_maps(ds)
    lab = maps["depth_edge"]
    names = lab.labels
    truth = render_erp(box_wall_scene(), GRID)
    cube = truth.instance == 3
    r, c = pixel_of((0.0, 0.0, 2.5))
    col_edge = c - np.flatnonzero(~cube[r, : c + 1][::-1])[0]  # first wall pixel left of the cube's centre
    assert names[lab.label_map[r, col_edge + 1]] == "edge_near_side"  # cube side (the plate is on the right)
    assert names[lab.label_map[r, col_edge]] == "edge_far_side"  # wall side
    assert names[lab.label_map[r, col_edge - 3]] == "edge_far_side"  # band of 3 pixels
    assert names[lab.label_map[r, col_edge - 4]] == "interior"
    assert names[lab.label_map[r, c - 5]] == "interior"
    # The ground, seen at grazing angles down to the horizon, has no edge inside it.
    ground = truth.instance == 2
    inner = ground & np.roll(ground, 1, 0) & np.roll(ground, -1, 0) & np.roll(ground, 1, 1) & np.roll(ground, -1, 1)
    surf = GtSurface.from_gt(ds.read_gt_invdepth(1, 640), ds.index)
    cut_h, cut_v = depth_discontinuities(surf)
    assert not (cut_h & inner & np.roll(inner, -1, 1)).any()
    assert not (cut_v & inner[:-1] & inner[1:]).any()


def test_thin_structures_derived_and_extras(datasets):
    truth = render_erp(box_wall_scene(), GRID)
    pole = thin_truth(box_wall_scene(), truth)
    for ds in datasets:
        maps, valid, _ = region_maps(ds)
        thin = maps["thin"].label_map == 0
        assert thin[pole & valid].mean() > 0.9
        # Elsewhere only the narrow wedges that the plate's corners cut out of the cube are thin: nothing
        # more than 5 pixels from where one object meets another.
        inst = truth.instance
        boundary = np.zeros(inst.shape, bool)
        boundary[:, :-1] |= inst[:, :-1] != inst[:, 1:]
        boundary[:-1] |= inst[:-1] != inst[1:]
        far_from_boundary = ndimage.distance_transform_edt(~boundary) > 5
        assert not thin[valid & ~pole & far_from_boundary].any()


def test_thin_mask_widths():
    h, w = 30, 60
    inv = np.full((h, w), 0.1)
    inv[:, 10:13] = 0.5  # a 3-pixel stripe in front
    inv[:, 30:35] = 0.5  # a 5-pixel stripe
    inv[:, 45:49] = 0.5  # a 4-pixel stripe
    surf = GtSurface(inv)
    cut_h, cut_v = depth_discontinuities(surf)
    for k, thin_cols, thick_cols in ((5, [10, 45], [30, 20]), (4, [10], [45, 30, 20]), (3, [], [10, 45, 30])):
        t = thin_mask(surf, cut_h, cut_v, k)
        for col in thin_cols:
            assert t[15, col], (k, col)
        for col in thick_cols:
            assert not t[15, col], (k, col)


def test_edge_band_widths_and_wraparound():
    inv = np.full((20, 40), 0.1)
    inv[:, 38:] = 0.5
    inv[:, :2] = 0.5  # a foreground block across the column seam
    surf = GtSurface(inv)
    near, far = edge_pixels(surf, *depth_discontinuities(surf))
    assert near[5, 1] and near[5, 38] and far[5, 2] and far[5, 37]
    lab = edge_band_labels(near, far, 2)
    assert lab[5, 0] == 0 and lab[5, 4] == 1 and lab[5, 5] == 2 and lab[5, 35] == 1 and lab[5, 20] == 2


def test_self_occlusion_semantic_and_partitions(datasets):
    ds = datasets[0]
    maps, valid, comp = region_maps(ds)
    truth = render_erp(box_wall_scene(), GRID)
    plate = truth.instance == 5
    back = maps["self_occlusion"].label_map == 0
    assert back[plate & valid].mean() > 0.9 and not back[valid & ~plate].any()  # cam2 sees the plate's back
    sem = maps["semantic"]
    names = semantic_class_names()
    obj = sem.labels.index(names.get(SEMANTIC["object"], f"class_{SEMANTIC['object']}"))
    assert (sem.label_map[valid] == obj).sum() == (truth.semantic[valid] == SEMANTIC["object"]).sum()
    for m in maps.values():
        m.check_partition(valid)
    assert set(comp.available) == {
        "cams_seeing",
        "visibility",
        "self_occlusion",
        "thin",
        "semantic",
        "transparent",
        "depth_edge",
        "latitude",
        "distance",
    }


def test_transparent_marks_glass_and_mirror_pixels(datasets, tmp_path):
    """The transparent set: semantic class glass or mirror -> 'transparent', anything else -> 'opaque'."""
    import shutil

    from rigsim import extras
    from scenes import SEMANTIC_CLASSES

    root = tmp_path / "glass"
    shutil.copytree(datasets[0].root, root)
    sem = extras.read_extra(root, "semantic_erp", 1)
    sem = sem.copy()
    sem[:, :40] = SEMANTIC_CLASSES["glass"]
    sem[:, 40:60] = SEMANTIC_CLASSES["mirror"]
    extras.write_extra(root, "semantic_erp", 1, sem)
    maps, valid, comp = region_maps(OmniMVSDataset.open(root), RegionConfig(sets="transparent"))
    tr = maps["transparent"]
    assert comp.source["transparent"] == "rigsim" and tr.labels == ("transparent", "opaque")
    tr.check_partition(valid)
    want = np.zeros(valid.shape, bool)
    want[:, :60] = True
    assert np.array_equal(tr.label_map[valid] == 0, want[valid]) and (tr.label_map[valid] == 0).sum() > 100
    _, _, derived_comp = region_maps(datasets[1], RegionConfig(sets="transparent"))
    assert "transparent" in derived_comp.unavailable and "semantic_erp" in derived_comp.unavailable["transparent"]


def test_region_config_is_a_typed_config_that_round_trips():
    from omnicore.typed import TypedConfigError, from_mapping, to_plain

    cfg = RegionConfig(sets=("thin", "transparent"), edge_band_px=5, distance_edges_m=(0.0, 3.0, math.inf))
    assert from_mapping(RegionConfig, to_plain(cfg)) == cfg
    assert RegionConfig.from_dict(cfg.to_dict()) == cfg
    assert cfg.to_dict()["distance_edges_m"][-1] == "inf"
    assert RegionConfig.from_dict(RegionConfig().to_dict()) == RegionConfig()
    with pytest.raises(TypedConfigError, match=r"unknown config key\(s\) \['edge_band'\]"):
        RegionConfig.from_dict({"edge_band": 3})
    with pytest.raises(TypedConfigError, match=r"'edge_band_px': expected an integer"):
        RegionConfig.from_dict({"edge_band_px": 1.5})


def test_region_sets_are_one_registry():
    from benchmark.regions import RAYCAST_SETS, REGION_DESCRIPTIONS, REGION_SET_NAMES, REGION_SETS

    assert REGION_SET_NAMES == tuple(REGION_SETS) and set(REGION_DESCRIPTIONS) == set(REGION_SETS)
    assert RAYCAST_SETS == {"cams_seeing", "visibility"}
    for name, rs in REGION_SETS.items():
        assert rs.name == name and rs.description and callable(rs.compute)
        assert rs.source in ("rigsim", "derived", "geometry")


def test_latitude_and_distance_bins(datasets):
    ds = datasets[0]
    maps, valid, _ = region_maps(ds)
    lat = maps["latitude"]
    assert lat.labels[lat.label_map[0, 0]] == "+60..+90 deg"  # row 0 looks up
    assert lat.labels[lat.label_map[159, 0]] == "-90..-60 deg"
    truth = render_erp(box_wall_scene(), GRID)
    r, c = pixel_of((0.0, 0.0, 2.5))
    dist = maps["distance"]
    assert dist.labels[dist.label_map[r, c]] == "2-5 m" and 1 / truth.invdepth[r, c] == pytest.approx(2.5, rel=1e-3)


def test_regions_through_scoring_partition_the_valid_pixels(datasets):
    for ds in datasets:
        gt = ds.read_gt_invdepth(1, 640)
        pred = {1: np.where(gt > 0, gt * 1.02, 0).astype(np.float32)}
        res = score_predictions(ds.root, pred, grid="gt", progress=False, cache=False)
        total = res.summary["pooled"]["valid"]
        assert total == (gt > 0).sum()
        for name, rs in res.regions.items():
            assert sum(lab["count"] for lab in rs["labels"]) == total, name
            assert sum(lab["share"] for lab in rs["labels"]) == pytest.approx(1.0), name
    assert "semantic" in res.regions_unavailable  # the derived dataset has no semantic maps


def test_basic_and_cache(datasets, tmp_path):
    ds = datasets[1]
    maps, _, comp = region_maps(ds, RegionConfig(sets="basic"))
    assert "cams_seeing" not in maps and "cams_seeing" in comp.unavailable
    cache = RegionCache(tmp_path / "cache")
    first, _, _ = region_maps(ds, cache=cache)
    assert len(list((tmp_path / "cache").rglob("*.npz"))) == 1
    again, _, _ = region_maps(ds, cache=cache)
    for name in ("cams_seeing", "thin", "depth_edge"):
        assert np.array_equal(first[name].label_map, again[name].label_map)
    with pytest.raises(ValueError, match="unknown region set"):
        RegionConfig(sets="visibility,nonsense")


# Shadow rays through rigsim.render.raycast.MeshOcclusion (the benchmark never imports Mitsuba itself).
# The same checks run in this process's variant and, in a child process, in scalar_rgb.
def check_mesh_occlusion_known_answers() -> None:
    from rigsim.render.raycast import MeshOcclusion

    # a 2 x 2 m square at z = 2 (two triangles), seen from the origin
    square = MeshOcclusion(
        np.array([[-1, -1, 2], [1, -1, 2], [1, 1, 2], [-1, 1, 2]], np.float64),
        np.array([[0, 1, 2], [0, 2, 3]], np.int64),
    )
    z, x = np.array([0.0, 0, 1]), np.array([1.0, 0, 0])
    tilted = np.array([0.3, -0.2, 1.0]) / np.linalg.norm([0.3, -0.2, 1.0])  # meets z = 2 at t = 2.14
    dirs = np.stack([z, z, x, tilted, tilted, [np.nan, 0, 1], z, z])
    maxt = np.array([3.0, 1.9, 50.0, 2.2, 2.1, 3.0, 0.0, np.nan])
    assert square.occluded([0, 0, 0], dirs, maxt).tolist() == [True, False, False, True, False, False, False, False]
    assert square.occluded([0, 0, 4], -z, np.inf)  # the back side occludes too
    assert not square.occluded([0, 0, 4], z, np.inf)
    # per-ray origins, batch shape kept, scalar maxt broadcast
    origins = np.array([[[0, 0, 0], [5, 0, 0]], [[0, 0, 4], [0.5, 0.5, 1]]], np.float64)
    rays = np.array([[z, z], [-z, z]])
    hit = square.occluded(origins, rays, 10.0)
    assert hit.shape == (2, 2) and hit.tolist() == [[True, False], [True, True]]
    assert square.occluded([0, 0, 0], np.empty((0, 3)), 1.0).shape == (0,)
    # no faces: nothing is occluded; bad faces are refused
    empty = MeshOcclusion(np.zeros((0, 3)), np.zeros((0, 3), np.uint32))
    assert not empty.occluded([0, 0, 0], dirs, 10.0).any()
    with pytest.raises(ValueError, match="indices"):
        MeshOcclusion(np.zeros((3, 3)), np.array([[0, 1, 3]]))
    with pytest.raises(ValueError, match="must be"):
        MeshOcclusion(np.zeros((3, 2)), np.array([[0, 1, 2]]))


def test_mesh_occlusion_known_answers():
    check_mesh_occlusion_known_answers()


def test_mesh_occlusion_scalar_variant():
    import os
    import subprocess
    import sys

    from mi_variant import child_env

    env = child_env("scalar_rgb")
    here = Path(__file__).resolve().parent
    env["PYTHONPATH"] = os.pathsep.join([str(here), str(here.parents[1]), env.get("PYTHONPATH", "")])
    code = (
        "import test_regions as t; t.check_mesh_occlusion_known_answers(); "
        "from rigsim.render.variant import active_choice; print(active_choice().variant)"
    )
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, timeout=300)
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert proc.stdout.split()[-1] == "scalar_rgb"


def test_unoccluded_segments_stop_short_of_their_target():
    from benchmark.raycast import SurfaceMesh, unoccluded

    mesh = SurfaceMesh(
        np.array([[-1, -1, 2], [1, -1, 2], [1, 1, 2], [-1, 1, 2]], np.float32),
        np.array([[0, 1, 2], [0, 2, 3]], np.uint32),
    )
    origins = np.array([[0.0, 0, 0], [0, 0, 5], [1.5, 0, 0]])
    # behind the square, on it (its own surface must not occlude it), in front of it, beside it, the origin
    targets = np.array([[0.0, 0, 4], [0.5, 0.5, 2], [0, 0, 1], [3, 0, 4], [0, 0, 0]])
    free = unoccluded(mesh, origins, targets)
    assert free.tolist() == [
        [False, True, True, True, True],
        [True, True, False, True, False],
        [False, True, True, True, True],
    ]
    no_faces = SurfaceMesh(mesh.vertices, np.zeros((0, 3), np.uint32))
    assert unoccluded(no_faces, origins, targets).all()
