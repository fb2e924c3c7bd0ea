"""`render_dataset`: the layout the foundation reader loads, determinism, resume after a crash, failures."""

from __future__ import annotations

import dataclasses
import hashlib
import os
import sys
from pathlib import Path

import numpy as np
import pytest
from tree_hash import tree_sha256

from rigsim import OmniMVSDataset, extras, gt_index_and_valid
from rigsim.dataset import DatasetError, read_png
from rigsim.erp import ERP_PRESETS, ErpGrid
from rigsim.render import generate as gen
from rigsim.render.frame import RenderSettings, render_settings_from_plain
from rigsim.render.generate import DatasetJob, SceneSource, render_dataset
from rigsim.render.groundtruth import GroundTruthSettings

pytestmark = pytest.mark.render

SCENE = SceneSource("analytic", {"shape": "spheres", "texture_res": 32, "subdivisions": 2})


def _job(out: Path, frames=(1, 2), **kw) -> DatasetJob:
    settings = kw.pop("settings", RenderSettings(spp=2, max_depth=3, gt=GroundTruthSettings(ErpGrid(40, 80, 90.0))))
    return DatasetJob(
        out=out,
        rig_source="omnimvs-urban",
        scene=kw.pop("scene", SCENE),
        frames=tuple(frames),
        seed=kw.pop("seed", 7),
        scale=kw.pop("scale", 0.0625),
        settings=settings,
        progress=False,
        **kw,
    )


_hashes = tree_sha256  # every file's SHA-256 (tests/support/tree_hash.py)


@pytest.fixture(scope="module")
def reference(tmp_path_factory) -> Path:
    """Frames 1-3 rendered in one run, one process: what every other way of rendering must reproduce."""
    out = tmp_path_factory.mktemp("ds") / "reference"
    summary = render_dataset(_job(out, (1, 2, 3)), log=lambda m: None)
    assert summary.ok and summary.rendered == [1, 2, 3]
    return out


def test_scaled_dataset_loads_through_the_foundation_reader(tmp_path):
    out = tmp_path / "quarter"
    job = _job(out, (1, 2), settings=RenderSettings(spp=1, max_depth=2), test_frames=(2,), scale=0.25)
    assert render_dataset(job, log=lambda m: None).ok
    ds = OmniMVSDataset.open(out)
    cfg = ds.config
    assert ds.num_cameras == 4 and ds.frames("train") == [1] and ds.frames("test") == [2]
    assert cfg.frame_list() == [1, 2] and cfg.min_depth_m == 1.65
    r = cfg.rigsim
    assert r["format"] == "rigsim-dataset/1" and r["sky_invdepth"] == 0.0 and r["num_cameras"] == 4
    assert r["gt_erp"] == {"height": 320, "width": 640, "phi_max_deg": 90.0}
    assert r["thin_width_px"] == 4 and r["visibility_range_tol"] == 1e-3
    for folder in r["extras"]:
        assert (out / extras.GT_ROOT / folder).is_dir(), folder
    for k, cam in enumerate(ds.rig.cameras):
        assert cam.image_size == (192, 200)
        np.testing.assert_array_equal(ds.invalid_mask(k), cam.invalid_mask())
    images = ds.read_images(1)
    assert all(img.shape == (192, 200, 3) and img.dtype == np.uint8 for img in images)
    assert ds.read_images(1, grey=True)[0].ndim == 2
    gt = ds.read_gt_invdepth(1)
    assert gt.shape == (320, 640) and gt.dtype == np.float32
    index, valid = ds.gt_index(1)  # the reference's 160-row crop (spec 5.3, 6.3)
    assert index.shape == (160, 640) and valid.mean() > 0.99
    np.testing.assert_array_equal(index, gt_index_and_valid(gt, ds.index, 160)[0])
    # extra ground truth: dtypes and agreement with the TIFF
    inst = extras.read_extra(out, "instance_erp", 1)
    assert inst.dtype == np.uint16 and set(np.unique(inst)) == {1, 2}
    assert extras.read_extra(out, "semantic_erp", 1).dtype == np.uint16
    normal = extras.read_extra(out, "normal_erp", 1)
    assert normal.shape == (320, 640, 3) and np.allclose(np.linalg.norm(normal, axis=-1), 1.0, atol=1e-5)
    vis = extras.read_extra(out, "visibility_erp", 1)
    assert vis.dtype == np.uint8 and extras.bit_planes(vis, 4).sum(axis=0).min() >= 1
    assert extras.read_extra(out, "thin_erp", 1).dtype == np.uint8
    rng = extras.read_extra(out, "range_cam%d", 1, cam_index=0)
    assert rng.shape == (192, 200) and rng.dtype == np.float32 and rng.min() > 0
    assert extras.read_extra(out, "instance_cam%d", 1, cam_index=3).dtype == np.uint16
    rec = extras.read_frame_record(out, 1)
    assert rec["seed"]["base"] == 7 and rec["seed"]["frame"] == 1
    assert rec["scene"]["generator"] == "analytic" and rec["render"]["spp"] == 1
    assert rec["scene"]["instances"]["2"]["name"] == "object_sphere"
    assert rec["render"]["variant"] and {"mitsuba", "drjit", "numpy", "rigsim", "trimesh"} <= set(rec["versions"])
    # the render settings as recorded: their plain mapping (denoising on by default), in the record and config.yaml
    assert rec["render"]["denoise"] == "oidn" and "pyoidn" in rec["versions"]
    assert render_settings_from_plain(rec["render"]) == job.settings
    assert (
        render_settings_from_plain(r["render"], source=str(out / "config.yaml"), prefix="rigsim.render") == job.settings
    )
    for rel, digest in rec["files"].items():
        assert hashlib.sha256((out / rel).read_bytes()).hexdigest() == digest
    assert extras.verify_frame(out, 1) == (True, "ok")


def test_same_seed_same_bytes_in_any_order(reference, tmp_path):
    other = tmp_path / "reference"  # same folder name: the name is not part of the data
    assert render_dataset(_job(other, (3,)), log=lambda m: None).ok
    assert render_dataset(_job(other, (2, 1)), log=lambda m: None).ok
    assert _hashes(other) == _hashes(reference)


@pytest.mark.slow
def test_same_seed_same_bytes_in_spawned_processes(reference, tmp_path):
    """The --jobs 2 pool (two spawned processes importing Mitsuba: the slow part; the Ray tests and the fast
    test above cover other processes and frame orders)."""
    spawned = tmp_path / "spawned" / "reference"
    summary = render_dataset(_job(spawned, (1, 2, 3), jobs=2), log=lambda m: None)
    assert summary.ok, [f.message for f in summary.failed]
    assert _hashes(spawned) == _hashes(reference)


def test_a_different_seed_gives_different_frames(reference, tmp_path):
    out = tmp_path / "reference"
    assert render_dataset(_job(out, (1,), seed=8), log=lambda m: None).ok
    a, b = (read_png(root / "cam1" / "0001.png") for root in (reference, out))
    assert not np.array_equal(a, b)


def test_resume_after_a_crash_mid_frame(reference, tmp_path, monkeypatch):
    out = tmp_path / "reference"
    real_write = gen.atomic_write_bytes
    frame2_files = []

    def crashing_write(path, data):
        if "0002" in Path(path).name:
            frame2_files.append(path)
            if len(frame2_files) == 5:
                # die between writing and renaming the 5th file of frame 2, as a Ctrl-C would
                def interrupted_fsync(fd):
                    raise KeyboardInterrupt

                real_fsync = os.fsync
                os.fsync = interrupted_fsync
                try:
                    real_write(path, data)
                finally:
                    os.fsync = real_fsync
        real_write(path, data)

    monkeypatch.setattr(gen, "atomic_write_bytes", crashing_write)
    summary = render_dataset(_job(out, (1, 2, 3)), log=lambda m: None)
    monkeypatch.setattr(gen, "atomic_write_bytes", real_write)
    assert summary.interrupted and summary.rendered == [1]
    assert not [p for p in out.rglob("*.tmp")], "a temporary file survived the interruption"
    assert not (out / extras.record_relpath(2)).exists()
    assert extras.verify_frame(out, 2)[0] is False
    assert not (out / gen.RUNS_FILE).exists()  # the interrupted run forgot its tag: nothing of it is left
    resumed = render_dataset(_job(out, (1, 2, 3)), log=lambda m: None)
    assert resumed.ok and resumed.skipped == [1] and resumed.rendered == [2, 3]
    assert _hashes(out) == _hashes(reference)


def test_corrupted_file_is_detected_and_the_frame_redone(reference, tmp_path):
    out = tmp_path / "reference"
    assert render_dataset(_job(out, (1, 2, 3)), log=lambda m: None).ok
    victim = out / "rigsim_gt" / "range_cam2" / "00003.exr"
    victim.write_bytes(victim.read_bytes()[:100])
    ok, why = extras.verify_frame(out, 3)
    assert not ok and "range_cam2/00003.exr" in why
    again = render_dataset(_job(out, (1, 2, 3)), log=lambda m: None)
    assert again.skipped == [1, 2] and again.rendered == [3]
    assert _hashes(out) == _hashes(reference)


def test_a_failing_frame_is_reported_and_the_others_go_on(tmp_path, monkeypatch):
    real = gen.render_frame_files

    def flaky(ctx, frame):
        if frame == 2:
            raise ValueError("simulated failure")
        return real(ctx, frame)

    monkeypatch.setattr(gen, "render_frame_files", flaky)
    summary = render_dataset(_job(tmp_path / "a", (1, 2, 3)), log=lambda m: None)
    assert summary.rendered == [1, 3] and [f.frame for f in summary.failed] == [2]
    msg = summary.failed[0].message
    assert "generator 'analytic'" in msg and "base seed 7" in msg and "ValueError: simulated failure" in msg
    stopped = render_dataset(_job(tmp_path / "b", (1, 2, 3), fail_fast=True), log=lambda m: None)
    assert stopped.rendered == [1] and [f.frame for f in stopped.failed] == [2]


def test_other_settings_in_the_same_folder_are_refused(reference, tmp_path):
    out = tmp_path / "reference"
    assert render_dataset(_job(out, (1,)), log=lambda m: None).ok
    other = RenderSettings(spp=4, max_depth=3, gt=GroundTruthSettings(ErpGrid(40, 80, 90.0)))
    with pytest.raises(DatasetError, match="render"):
        render_dataset(_job(out, (2,), settings=other), log=lambda m: None)


def test_another_denoise_setting_in_the_same_folder_is_refused(tmp_path):
    out = tmp_path / "ds"
    plain = RenderSettings(spp=1, max_depth=2, denoise="none", gt=GroundTruthSettings(ErpGrid(40, 80, 90.0)))
    assert render_dataset(_job(out, (1,), settings=plain), log=lambda m: None).ok
    assert OmniMVSDataset.open(out).config.rigsim["render"]["denoise"] == "none"
    with pytest.raises(DatasetError, match="these differ: render"):
        render_dataset(_job(out, (2,), settings=dataclasses.replace(plain, denoise="oidn")), log=lambda m: None)


def test_frame_seeds_depend_only_on_seed_and_frame():
    a_rng, a_seed = gen.frame_seeds(3, 10)
    b_rng, b_seed = gen.frame_seeds(3, 10)
    assert a_seed == b_seed and a_rng.random() == b_rng.random()
    assert gen.frame_seeds(3, 11)[1] != a_seed and gen.frame_seeds(4, 10)[1] != a_seed
    with pytest.raises(ValueError):
        gen.frame_seeds(-1, 1)


def test_legacy_erp_option_writes_160_rows(tmp_path):
    settings = RenderSettings(spp=1, max_depth=2, gt=GroundTruthSettings(ERP_PRESETS["legacy"], fisheye_maps=False))
    out = tmp_path / "legacy"
    assert render_dataset(_job(out, (1,), settings=settings), log=lambda m: None).ok
    ds = OmniMVSDataset.open(out)
    assert ds.read_gt_invdepth(1).shape == (160, 640)
    assert "range_cam1" not in ds.config.rigsim["extras"]


def test_rig_fingerprint_is_computed_once_per_run_not_per_frame(reference, tmp_path, monkeypatch):
    """It serialises the rig and, for non-OCam cameras, refits OCam (about 0.1-0.4 s): once for the settings
    fingerprint and once for the frames' provenance, whatever the number of frames."""
    calls = []
    real = gen.rig_fingerprint
    monkeypatch.setattr(gen, "rig_fingerprint", lambda cfg: calls.append(1) or real(cfg))
    out = tmp_path / "reference"
    assert render_dataset(_job(out, (1, 2, 3)), log=lambda m: None).ok
    assert len(calls) == 2
    assert _hashes(out) == _hashes(reference)


_KILLED_PARENT = """
import sys
from pathlib import Path
from rigsim.erp import ErpGrid
from rigsim.render.frame import RenderSettings
from rigsim.render.generate import DatasetJob, SceneSource, render_dataset
from rigsim.render.groundtruth import GroundTruthSettings

job = DatasetJob(
    out=Path(sys.argv[1]), rig_source="omnimvs-urban",
    scene=SceneSource("analytic", {"shape": "spheres", "texture_res": 32, "subdivisions": 2}),
    frames=tuple(range(1, 13)), seed=7, scale=0.0625,
    settings=RenderSettings(spp=2, max_depth=3, gt=GroundTruthSettings(ErpGrid(40, 80, 90.0))),
    jobs=2, progress=False,
)
render_dataset(job, log=lambda m: None)
"""


def _tree_state(root: Path) -> dict[str, tuple[int, int]]:
    """(size, mtime_ns) of every file under `root`: any write, rename or deletion changes it."""
    return {
        p.relative_to(root).as_posix(): (p.stat().st_size, p.stat().st_mtime_ns)
        for p in sorted(root.rglob("*"))
        if p.is_file()
    }


@pytest.mark.slow
def test_jobs_workers_die_with_a_killed_parent(reference, tmp_path):
    """kill -9 of a `--jobs 2` render: its workers stop writing at once (they die with the parent), and a new
    run takes the lock and finishes with the bytes of an uninterrupted run."""
    import subprocess
    import time

    out = tmp_path / "reference"
    repo = Path(__file__).resolve().parents[3]
    env = {**os.environ, "PYTHONPATH": str(repo) + os.pathsep + os.environ.get("PYTHONPATH", "")}
    parent = subprocess.Popen([sys.executable, "-c", _KILLED_PARENT, str(out)], env=env, cwd=repo)
    try:
        deadline = time.monotonic() + 240
        while not any((out / "rigsim_gt" / "frames").glob("*.json")):
            assert parent.poll() is None, "the render ended before it could be killed"
            assert time.monotonic() < deadline, "no frame written within 240 s"
            time.sleep(0.05)
    finally:
        parent.kill()  # SIGKILL: no handler, no cleanup, the kernel frees the lock
        parent.wait()
    time.sleep(0.5)
    before = _tree_state(out)
    time.sleep(3.0)
    assert _tree_state(out) == before, "files changed after the parent was killed: orphaned workers still write"
    summary = render_dataset(_job(out, tuple(range(1, 13))), log=lambda m: None)
    assert summary.ok, [f.message for f in summary.failed]
    assert len(summary.rendered) + len(summary.skipped) == 12 and summary.rendered
    mine, ref = _hashes(out), _hashes(reference)
    frame_files = [k for k in ref if k not in ("config.yaml", "splits.yaml") and not k.startswith("rigsim_gt/.")]
    assert frame_files and all(mine[k] == ref[k] for k in frame_files)


def _set_immutable(root: Path, on: bool) -> None:
    """chattr +i / -i on every folder and file under `root`: unlike chmod, this stops root too."""
    import subprocess

    paths = [str(root), *(str(p) for p in root.rglob("*"))]
    subprocess.run(["chattr", "+i" if on else "-i", *paths], check=True, capture_output=True)


def test_a_complete_dataset_on_a_read_only_folder_renders_without_writing(reference, tmp_path):
    """A rerun of a finished dataset that cannot be written (an immutable folder stands in for a read-only
    mount, which the tests, running as root, cannot get from chmod) reports every frame done; one that would
    have to write stops with a one-line WriteError before anything else."""
    import shutil
    import subprocess

    from omnicore.files import WriteError

    out = tmp_path / "reference"
    shutil.copytree(reference, out)
    try:
        _set_immutable(out, True)
    except (OSError, subprocess.CalledProcessError) as exc:
        pytest.skip(f"cannot make a folder immutable here (chattr +i: {exc}); the read-only case needs it")
    try:
        before = _tree_state(out)
        lines: list[str] = []
        summary = render_dataset(_job(out, (1, 2, 3)), log=lines.append)
        assert summary.ok and summary.rendered == [] and summary.skipped == [1, 2, 3]
        assert "3 frame(s) already rendered and verified: skipped" in lines
        with pytest.raises(WriteError, match="cannot write"):
            render_dataset(_job(out, (1, 2, 3, 4)), log=lambda m: None)
        assert _tree_state(out) == before
    finally:
        _set_immutable(out, False)
    assert _hashes(out) == _hashes(reference)


@pytest.mark.parametrize("denoise", ["oidn", "none"])
def test_rigsim_study_renders_with_the_denoise_setting_given(tmp_path, denoise):
    """`rigsim study --denoise` reaches the study's render settings (and so its datasets' rigsim: section)."""
    import argparse

    from omnirig import study

    p = argparse.ArgumentParser()
    study.configure_parser(p)
    args = p.parse_args(["--rig", "omnimvs-urban", "--scene", "things", "--out", str(tmp_path), "--denoise", denoise])
    cfg = study.config_from_args(args)
    assert cfg.denoise == denoise
    assert study._render_settings(cfg, prior_train=False).denoise == denoise


def test_a_deleted_config_yaml_is_written_again_and_the_render_resumes(reference, tmp_path):
    """A partly rendered dataset whose config.yaml was deleted: its frame records of this run's settings
    make it a rigsim dataset again (no --force), config.yaml is rebuilt from the job and the rest rendered."""
    import shutil

    out = tmp_path / "reference"
    shutil.copytree(reference, out)
    (out / "config.yaml").unlink()
    (out / extras.record_relpath(3)).unlink()  # frame 3 was interrupted before its record
    lines: list[str] = []
    summary = render_dataset(_job(out, (2, 3)), log=lines.append)  # frame 1 is not in this run's --frames
    assert summary.ok and summary.skipped == [2] and summary.rendered == [3]
    assert any(ln.startswith("config.yaml was missing: written again") for ln in lines)
    assert _hashes(out) == _hashes(reference)  # config.yaml byte-identical, frame 1 still listed

    other = tmp_path / "other" / "reference"
    shutil.copytree(reference, other)
    (other / "config.yaml").unlink()
    with pytest.raises(DatasetError, match="not a rigsim dataset"):  # records of other settings: not ours
        render_dataset(_job(other, (1, 2, 3), seed=8), log=lambda m: None)


def test_progress_lines_go_to_the_module_logger_and_the_cli_shows_them_as_before(reference, tmp_path, capsys):
    """render_dataset logs through logging.getLogger('rigsim.render.generate') (no print callback needed);
    the `rigsim render` CLI shows those lines on stderr exactly as it printed them before."""
    import logging
    import shutil

    from omnirig.cli import rigsim as rigsim_cli

    out = tmp_path / "reference"
    shutil.copytree(reference, out)
    render_logger = logging.getLogger("rigsim.render")
    saved = (list(render_logger.handlers), render_logger.level, render_logger.propagate)
    try:
        rigsim_cli._show_render_log()
        rigsim_cli._show_render_log()  # twice: still one handler, every line once
        assert render_dataset(_job(out, (1, 2, 3))).ok
    finally:
        render_logger.handlers[:] = saved[0]
        render_logger.setLevel(saved[1])
        render_logger.propagate = saved[2]
    lines = capsys.readouterr().err.splitlines()
    assert len(lines) == 2 and lines[0].startswith("note: the reference loaders read GT only for folders named")
    assert lines[1] == "3 frame(s) already rendered and verified: skipped"
    assert gen.logger.name == "rigsim.render.generate"
