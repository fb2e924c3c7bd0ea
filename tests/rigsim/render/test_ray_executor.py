"""`rigsim render --executor ray` (issue 9): same bytes as a local run, retries, reports, resume across executors.

A 2-CPU Ray instance is started once for the module. Frames are tiny (4 x 48 x 50 px, ERP 40 x 80, 2 spp).
"""

from __future__ import annotations

import logging
import os
import signal
import socket
import threading
import time
from pathlib import Path

import pytest
from tiny_render import TINY_RENDER
from tree_hash import tree_sha256

from omnirig.cli.rigsim import main
from rigsim import extras
from rigsim.erp import ErpGrid
from rigsim.render import generate as gen
from rigsim.render import ray_executor
from rigsim.render.frame import RenderSettings, package_versions
from rigsim.render.generate import DatasetJob, SceneSource, render_dataset
from rigsim.render.groundtruth import GroundTruthSettings
from rigsim.render.ray_executor import (
    TASK_NAME,
    RayExecutor,
    RayExecutorError,
    RayOptions,
    _RunSpec,
    _worker_context,
    probe_address,
)
from rigsim.render.variant import VARIANT_ENV, mitsuba

ray = pytest.importorskip("ray")

pytestmark = pytest.mark.render

SCENE = SceneSource("analytic", {"shape": "spheres", "texture_res": 32, "subdivisions": 2})
# no denoiser, as in TINY_RENDER (the CLI tests compare with these settings' bytes): tests/support/tiny_render.py
SETTINGS = RenderSettings(spp=2, max_depth=3, denoise="none", gt=GroundTruthSettings(ErpGrid(40, 80, 90.0)))
CLI_SCENE = TINY_RENDER


def _job(out: Path, frames=(1, 2, 3), seed: int = 7, **kw) -> DatasetJob:
    return DatasetJob(
        out=out,
        rig_source="omnimvs-urban",
        scene=SCENE,
        frames=tuple(frames),
        seed=seed,
        scale=0.0625,
        settings=SETTINGS,
        progress=False,
        **kw,
    )


_hashes = tree_sha256  # every file's SHA-256 (tests/support/tree_hash.py)


def _quiet(msg: str) -> None:
    pass


@pytest.fixture(scope="module")
def ray_cluster():
    ray.init(num_cpus=2, include_dashboard=False, logging_level=logging.WARNING)
    yield
    ray.shutdown()


@pytest.fixture(scope="module")
def reference(tmp_path_factory) -> Path:
    """Frames 1-3, local executor, one process: the bytes every Ray run must reproduce."""
    out = tmp_path_factory.mktemp("local") / "reference"
    summary = render_dataset(_job(out), log=_quiet)
    assert summary.ok and summary.rendered == [1, 2, 3]
    return out


def test_ray_frames_are_byte_identical_to_a_local_run(ray_cluster, reference, tmp_path):
    for per_task in (1, 2):  # one frame per task, and batches (2 + 1 frames)
        out = tmp_path / f"batch{per_task}" / "reference"  # same folder name: it is in no file
        summary = render_dataset(_job(out), log=_quiet, executor=RayExecutor(RayOptions(frames_per_task=per_task)))
        assert summary.ok, [f.message for f in summary.failed]
        assert sorted(summary.rendered) == [1, 2, 3] and summary.executor == "ray" and not summary.retried
        assert _hashes(out) == _hashes(reference)


def test_a_half_local_dataset_is_finished_on_ray(ray_cluster, reference, tmp_path):
    out = tmp_path / "reference"
    assert render_dataset(_job(out, (1,)), log=_quiet).ok
    summary = render_dataset(_job(out), log=_quiet, executor=RayExecutor())
    assert summary.ok and summary.skipped == [1] and sorted(summary.rendered) == [2, 3]
    assert _hashes(out) == _hashes(reference)


class _MustNotRun(RayExecutor):
    def run(self, *args, **kwargs):
        raise AssertionError("verified frames were scheduled")


def test_verified_frames_are_not_scheduled(reference, tmp_path):
    out = tmp_path / "reference"
    assert render_dataset(_job(out, (1, 2)), log=_quiet).ok
    summary = render_dataset(_job(out, (1, 2)), log=_quiet, executor=_MustNotRun())
    assert summary.ok and summary.skipped == [1, 2] and summary.rendered == []


def _ray_task_pids() -> dict[int, str]:
    """pid -> process title of the Ray workers running a rigsim task now ('ray::rigsim-render-3')."""
    found = {}
    for entry in os.scandir("/proc"):
        if entry.name.isdigit():
            try:
                title = Path(entry.path, "cmdline").read_bytes().split(b"\0")[0].decode(errors="replace")
            except OSError:
                continue
            if title.startswith(f"ray::{TASK_NAME}-"):
                found[int(entry.name)] = title
    return found


@pytest.mark.skipif(not os.path.isdir("/proc"), reason="finds the Ray worker through /proc")
def test_a_killed_worker_is_retried_and_the_bytes_are_unchanged(ray_cluster, tmp_path):
    # Seed 9: settings no worker has rendered yet, so the first tasks take long enough to be caught.
    local = tmp_path / "local" / "ds"
    assert render_dataset(_job(local, (1, 2), seed=9), log=_quiet).ok
    out = tmp_path / "ray" / "ds"
    result = {}
    thread = threading.Thread(
        target=lambda: result.update(
            summary=render_dataset(_job(out, (1, 2), seed=9), log=_quiet, executor=RayExecutor(RayOptions(retries=2)))
        )
    )
    thread.start()
    killed = None
    deadline = time.monotonic() + 90
    while killed is None and thread.is_alive() and time.monotonic() < deadline:
        for pid, title in _ray_task_pids().items():
            os.kill(pid, signal.SIGKILL)
            killed = title
            break
        time.sleep(0.005)
    thread.join(timeout=120)
    assert killed is not None, "no Ray task was seen running"
    summary = result["summary"]
    frame = int(killed.rsplit("-", 1)[1])
    assert summary.ok, [f.message for f in summary.failed]
    assert sorted(summary.rendered) == [1, 2] and summary.retried == [frame]
    assert _hashes(out) == _hashes(local)  # nothing left behind by the killed worker either


def test_a_failing_frame_is_retried_reported_and_then_resumed_locally(ray_cluster, reference, tmp_path):
    out = tmp_path / "reference"
    blocker = out / "cam1" / "0002.png"
    blocker.mkdir(parents=True)  # frame 2's first file cannot be renamed into place, on any attempt
    summary = render_dataset(_job(out), log=_quiet, executor=RayExecutor(RayOptions(retries=1)))
    assert not summary.ok and sorted(summary.rendered) == [1, 3]
    assert [f.frame for f in summary.failed] == [2] and summary.retried == [2]
    msg = summary.failed[0].message
    assert msg.startswith("frame 2 failed: generator 'analytic', base seed 7 (Mitsuba seed ")
    assert (
        "cannot write: Is a directory" in msg and "2 attempts, each failing the same way" in msg and "on node " in msg
    )
    assert summary.failed[0].attempts == 2
    # --fail-fast: the first frame out of attempts stops the run and cancels the tasks still queued or running
    other = tmp_path / "fail_fast"
    (other / "cam1" / "0001.png").mkdir(parents=True)
    stopped = render_dataset(
        _job(other, range(1, 7), fail_fast=True), log=_quiet, executor=RayExecutor(RayOptions(retries=0))
    )
    assert [f.frame for f in stopped.failed] == [1] and stopped.failed[0].attempts == 1
    assert set(stopped.rendered) <= {2, 3, 4, 5, 6} and not (other / gen.RUNS_FILE).exists()
    blocker.rmdir()
    resumed = render_dataset(_job(out), log=_quiet)
    assert resumed.ok and resumed.skipped == [1, 3] and resumed.rendered == [2]
    assert _hashes(out) == _hashes(reference)


def test_cli_ray_then_local(ray_cluster, reference, tmp_path, capsys):
    out = tmp_path / "reference"
    (out / "cam3" / "0003.png").mkdir(parents=True)
    argv = ["render", *CLI_SCENE, "--frames", "1-3", "--out", str(out)]
    assert main([*argv, "--executor", "ray", "--retries", "0", "--cpus-per-task", "1"]) == 1
    cap = capsys.readouterr()
    assert "2 frame(s) rendered, 0 already done, 1 failed (" in cap.out and ", ray, 0 retried, " in cap.out
    assert "frame 3 failed" in cap.err and "base seed 7" in cap.err and "cannot write: Is a directory" in cap.err
    (out / "cam3" / "0003.png").rmdir()
    assert main(argv) == 0
    assert "1 frame(s) rendered, 2 already done, 0 failed" in capsys.readouterr().out
    assert _hashes(out) == _hashes(reference)


def test_cli_rejects_options_of_the_other_executor(tmp_path, capsys, mi_variant):
    mi_variant("llvm_ad_rgb")  # restored after the test; --variant below sets it too
    base = ["render", *CLI_SCENE, "--frames", "1", "--out", str(tmp_path / "x")]
    assert main([*base, "--retries", "1"]) == 2
    assert "--retries apply to --executor ray only" in capsys.readouterr().err
    assert main([*base, "--executor", "ray", "--jobs", "2"]) == 2
    assert "--jobs is for --executor local" in capsys.readouterr().err
    assert main([*base, "--executor", "ray", "--gpus-per-task", "1", "--variant", "llvm_ad_rgb"]) == 2
    assert "not a CUDA variant" in capsys.readouterr().err
    assert main([*base, "--executor", "ray", "--cpus-per-task", "0"]) == 2
    assert "--cpus-per-task: expected a number > 0" in capsys.readouterr().err
    assert not (tmp_path / "x").exists()


def test_gpu_tasks_name_a_cuda_variant_without_setting_it_here(mi_variant):
    mi_variant(None)
    ex = RayExecutor(RayOptions(gpus_per_task=1, cpus_per_task=4))
    assert ex.driver_variant() == "cuda_ad_rgb"
    opts = ex.task_options()
    assert opts["num_gpus"] == 1 and opts["num_cpus"] == 4 and opts["max_retries"] == 0
    assert opts["runtime_env"]["env_vars"][VARIANT_ENV] == "cuda_ad_rgb"
    mi_variant("cuda_ad_rgb")
    with pytest.raises(RayExecutorError, match="--gpus-per-task"):
        RayExecutor(RayOptions()).driver_variant()
    assert "num_gpus" not in RayExecutor(RayOptions()).task_options()
    with pytest.raises(RayExecutorError, match="--retries"):
        RayOptions(retries=-1)


def _closed_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_an_unreachable_cluster_fails_fast_before_the_folder_is_touched(tmp_path, capsys, monkeypatch):
    address = f"127.0.0.1:{_closed_port()}"
    with pytest.raises(RayExecutorError, match="cannot reach the Ray head node"):
        probe_address(address, timeout_s=2)
    with pytest.raises(RayExecutorError, match="expected 'auto', HOST:PORT"):
        probe_address("headnode")
    probe_address("auto")  # left to Ray
    # An initialised Ray (this module's) is used as it is, whatever the address: pretend there is none.
    monkeypatch.setattr(ray, "is_initialized", lambda: False)
    out = tmp_path / "x"
    assert (
        main(["render", *CLI_SCENE, "--frames", "1", "--out", str(out), "--executor", "ray", "--address", address]) == 2
    )
    assert "cannot reach the Ray head node" in capsys.readouterr().err and not out.exists()


def _spec(out: Path, **kw) -> _RunSpec:
    job = _job(out)
    fields = dict(
        run_id=f"test-{time.monotonic_ns()}",
        job=job,
        cfg=job.rig_config(),
        fingerprint="f" * 64,
        variant=mitsuba().variant(),
        versions=package_versions(),
        driver_cwd=os.getcwd(),
        threads=1,
        env={},
    )
    fields.update(kw)
    return _RunSpec(**fields)


@pytest.fixture
def worker_globals():
    """`_worker_context` called in this process sets the worker's globals: put them back."""
    saved = gen._CTX, ray_executor._WORKER_RUN
    yield
    gen._CTX, ray_executor._WORKER_RUN = saved


def test_a_worker_refuses_other_versions_another_variant_or_unshared_storage(reference, tmp_path, worker_globals):
    with pytest.raises(RayExecutorError, match=r"mitsuba 0\.0\.1 on the driver"):
        _worker_context(_spec(reference, versions={**package_versions(), "mitsuba": "0.0.1"}), "node-a")
    with pytest.raises(RayExecutorError, match="variant"):
        _worker_context(_spec(reference, variant="scalar_spectral"), "node-a")
    missing = tmp_path / "not-shared"
    with pytest.raises(RayExecutorError, match="does not exist on node node-a: --out must be a folder on storage"):
        _worker_context(_spec(missing), "node-a")
    with pytest.raises(RayExecutorError, match="holds another dataset"):
        _worker_context(_spec(reference), "node-a")  # fingerprint 'fff...' is not the reference's
    real = extras.read_frame_record(reference, 1)["settings_sha256"]
    ctx = _worker_context(_spec(reference, fingerprint=real), "node-a")
    assert ctx.job.out == reference and ctx.fingerprint == real
