"""`rigsim render`: a dataset folder, frame by frame, reproducible, resumable and crash-safe.

* Frame k is a pure function of (base seed, k): `frame_seeds` derives the scene's numpy Generator and
  Mitsuba's sampler seed from SeedSequence([seed, k]), so frames can be rendered in any order, by any
  process, with any Dr.Jit thread count, and give the same bytes (tested).
* Every file goes to a temporary name and is renamed (`rigsim.config.atomic_write_bytes`); the frame
  record `rigsim_gt/frames/%05d.json`, which lists the SHA-256 of every file of the frame, is written
  last. A rerun skips the frames whose record verifies against the files on disk and the current
  settings, and renders every other frame again (including a frame interrupted half way).
* `jobs > 1` uses spawned processes (Dr.Jit is not fork-safe), each with cores / jobs Dr.Jit threads.
  A failing frame is reported with its scene, seed and cause; the others go on unless `fail_fast`.
* Ctrl-C: the main process stops, terminates the workers and returns a summary marked `interrupted`
  (exit status 130 from the CLI). Final files are always complete; a worker killed mid-write can leave a
  temporary file, which the next run deletes before it starts.
* `executor`: another way to run `_run_frame` on the frames still to do, e.g. a Ray cluster
  (`rigsim.render.ray_executor.RayExecutor`, docs/scale-out.md). Everything else (lock, settings check,
  skipping verified frames, the progress bar, the summary) is this module's, whatever the executor.
"""

from __future__ import annotations

import copy
import os
import re
import signal
import sys
import time
import traceback
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Protocol

import numpy as np

from scenes import Scene, SceneError, build_scene, list_generators, load_scene_file

from ..config import RigConfig, atomic_write_bytes, config_to_dict, read_config
from ..dataset import (
    OFFICIAL_SPLITS,
    SPLIT_FILE,
    DatasetError,
    DatasetWriter,
    read_split_file,
)
from ..presets import load_rig
from . import gt_io
from .frame import RenderSettings, RigRenderer, encode_frame, frame_record, package_versions, sha256_json


# ==================================================================================================
# Inputs
# ==================================================================================================
@dataclass(frozen=True)
class SceneSource:
    """Where a frame's scene comes from: a registered generator with parameters, or a scene file."""

    generator: str | None = None
    params: dict[str, Any] = field(default_factory=dict)
    scene_file: str | None = None
    allow_outside: bool = False

    def __post_init__(self) -> None:
        if (self.generator is None) == (self.scene_file is None):
            raise ValueError("give exactly one of a scene generator name or a scene file")

    def describe(self) -> str:
        return f"generator {self.generator!r}" if self.generator else f"scene file {self.scene_file}"

    def effective_params(self, rig_radius_m: float) -> dict[str, Any]:
        """The generator parameters, with `rig_radius_m` set to the rig's when the generator has that
        parameter and the user did not set it (its clearance checks then use the real rig)."""
        params = dict(self.params)
        if self.generator is not None and "rig_radius_m" not in params:
            info = list_generators().get(self.generator)
            if info is not None and any(p.name == "rig_radius_m" for p in info.params()):
                params["rig_radius_m"] = round(float(rig_radius_m), 6)
        return params

    def build(self, rng: np.random.Generator, rig_radius_m: float) -> Scene:
        if self.generator is not None:
            return build_scene(self.generator, self.effective_params(rig_radius_m), rng)
        scene = load_scene_file(self.scene_file, rng, allow_outside=self.allow_outside)
        scene.metadata.setdefault("generator", None)
        scene.metadata.setdefault("scene_file", str(self.scene_file))
        return scene

    def to_dict(self, rig_radius_m: float) -> dict[str, Any]:
        if self.generator is not None:
            return {"generator": self.generator, "params": self.effective_params(rig_radius_m)}
        text = Path(self.scene_file).read_bytes()
        return {"scene_file": str(self.scene_file), "scene_file_sha256": gt_io.sha256_bytes(text)}


def frame_seeds(seed: int, frame: int) -> tuple[np.random.Generator, int]:
    """(scene Generator, Mitsuba sampler seed) of one frame: two children of SeedSequence([seed, frame])."""
    if seed < 0 or frame < 0:
        raise ValueError(f"seed and frame must be >= 0, got seed={seed}, frame={frame}")
    scene_ss, render_ss = np.random.SeedSequence([int(seed), int(frame)]).spawn(2)
    return np.random.default_rng(scene_ss), int(render_ss.generate_state(1, np.uint32)[0])


@dataclass(frozen=True)
class DatasetJob:
    """A `rigsim render` invocation (see `rigsim render --help`)."""

    out: Path
    rig_source: str
    scene: SceneSource
    frames: tuple[int, ...]
    seed: int = 0
    scale: float = 1.0
    settings: RenderSettings = RenderSettings()
    min_depth_m: float | None = None
    test_frames: tuple[int, ...] = ()
    jobs: int = 1
    fail_fast: bool = False
    progress: bool = True

    def __post_init__(self) -> None:
        if not self.frames:
            raise ValueError("no frames to render")
        if min(self.frames) < 1:
            raise ValueError(f"frame numbers are 1-based (spec 1.1), got {min(self.frames)}")
        if self.jobs < 1:
            raise ValueError(f"jobs must be >= 1, got {self.jobs}")

    def rig_config(self) -> RigConfig:
        cfg = load_rig(self.rig_source)
        if self.scale != 1.0:
            cfg = cfg.scaled(self.scale)
        cfg = copy.deepcopy(cfg)
        if self.min_depth_m is not None:
            if not self.min_depth_m > 0:
                raise ValueError(f"min depth must be > 0 m, got {self.min_depth_m}")
            cfg.min_depth_m = float(self.min_depth_m)
            cfg.dataset.pop("min_depth", None)
        return cfg


@dataclass
class FrameOutcome:
    frame: int
    ok: bool
    message: str = ""
    seconds: float = 0.0
    timings: dict[str, float] = field(default_factory=dict)
    attempts: int = 1  # > 1 only with an executor that retries (ray)


@dataclass
class RenderSummary:
    rendered: list[int] = field(default_factory=list)
    skipped: list[int] = field(default_factory=list)
    failed: list[FrameOutcome] = field(default_factory=list)
    seconds: float = 0.0
    variant: str = ""
    interrupted: bool = False
    retried: list[int] = field(default_factory=list)  # frames that needed more than one attempt
    executor: str = "local"

    @property
    def ok(self) -> bool:
        return not self.failed and not self.interrupted


# ==================================================================================================
# Dataset-level files
# ==================================================================================================
def _rigsim_section(job: DatasetJob, cfg: RigConfig, variant: str, settings_sha256: str) -> dict[str, Any]:
    s = job.settings
    erp = s.gt.erp
    extras = list(gt_io.ERP_EXTRAS)
    if s.gt.fisheye_maps:
        extras += [k % (i + 1) for k in gt_io.CAMERA_EXTRAS for i in range(len(cfg.cameras))]
    extras.append(gt_io.RECORDS)
    return {
        "format": gt_io.DATASET_FORMAT,
        "gt_erp": {"height": erp.height, "width": erp.width, "phi_max_deg": float(erp.phi_max_deg)},
        "sky_invdepth": 0.0,
        "num_cameras": len(cfg.cameras),
        "extras": extras,
        "thin_width_px": s.gt.thin_width_px,
        "visibility_range_tol": float(s.gt.visibility_range_tol),
        "scene": job.scene.to_dict(cfg.rig.radius_m()),
        "seed": int(job.seed),
        "rig": {"source": str(job.rig_source), "scale": float(job.scale)},
        "render": {**s.to_dict(), "variant": variant},
        "settings_sha256": settings_sha256,
    }


def rig_fingerprint(cfg: RigConfig) -> str:
    """SHA-256 of the rig part of a config (cameras, min depth), without the frame range and rigsim: section."""
    rig_dict = config_to_dict(copy.deepcopy(cfg))
    rig_dict.pop("dataset", None)
    rig_dict.pop("rigsim", None)
    return sha256_json(rig_dict)


def settings_fingerprint(job: DatasetJob, cfg: RigConfig, variant: str) -> str:
    """SHA-256 of everything that determines the bytes of a frame besides its number."""
    return sha256_json({
        "scene": job.scene.to_dict(cfg.rig.radius_m()), "seed": int(job.seed), "rig": rig_fingerprint(cfg),
        "render": job.settings.to_dict(), "variant": variant, "versions": package_versions(),
    })


def _existing_config(out: Path) -> RigConfig | None:
    p = out / "config.yaml"
    return read_config(p) if p.is_file() else None


def prepare_dataset(job: DatasetJob, cfg: RigConfig, variant: str) -> str:
    """Write config.yaml (with the rigsim: section), masks and splits.yaml; return the settings SHA-256.

    An existing dataset folder must have been rendered with the same settings (else DatasetError):
    its frame range and splits are then extended.
    """
    out = job.out
    fingerprint = settings_fingerprint(job, cfg, variant)
    existing = _existing_config(out)
    frames = set(job.frames)
    if existing is not None:
        old = existing.rigsim.get("settings_sha256")
        if old != fingerprint:
            mine = _rigsim_section(job, cfg, variant, fingerprint)
            diff = [k for k in ("scene", "seed", "rig", "render", "gt_erp") if existing.rigsim.get(k) != mine.get(k)]
            why = f"these differ: {', '.join(diff)}" if diff else "package versions or the rig calibration differ"
            raise DatasetError(f"{out}: already holds a dataset rendered with other settings ({why}); "
                               "render into another --out folder, or delete this one")
        frames |= set(existing.frame_list())
    cfg = copy.deepcopy(cfg)
    cfg.dataset.update(start=min(frames), step=1, end=max(frames))
    cfg.rigsim = _rigsim_section(job, cfg, variant, fingerprint)
    cfg.header = "# OmniMVS-layout dataset written by `rigsim render` (docs/dataset-format.md)\n"
    writer = DatasetWriter(out, cfg)
    writer.write_config()
    writer.write_masks()
    splits: dict[str, set[int]] = {"train": set(), "test": set()}
    split_path = out / SPLIT_FILE
    if split_path.is_file():
        for name, fr in read_split_file(split_path).items():
            splits.setdefault(name, set()).update(fr)
    test = set(job.test_frames)
    splits["test"] |= test & set(job.frames)
    splits["train"] |= set(job.frames) - test
    splits["train"] -= splits["test"]
    writer.write_splits({k: sorted(v) for k, v in splits.items()})
    return fingerprint


_TMP_RE = re.compile(r"^\..+\.[A-Za-z0-9_]{8}\.tmp$")


def remove_stale_temporaries(out: Path) -> list[Path]:
    """Delete temporary files left by a process killed while writing (names of atomic_write_bytes)."""
    removed = []
    for dirpath, _, names in os.walk(out):
        for name in names:
            if _TMP_RE.match(name):
                p = Path(dirpath) / name
                p.unlink(missing_ok=True)
                removed.append(p)
    return removed


class DatasetLock:
    """`rigsim_gt/render.lock` holding the writer's pid: two renders into one folder would race."""

    def __init__(self, out: Path) -> None:
        self.path = out / gt_io.GT_ROOT / "render.lock"

    def __enter__(self) -> DatasetLock:
        self.path.parent.mkdir(parents=True, exist_ok=True)
        for _ in range(2):
            try:
                fd = os.open(self.path, os.O_CREAT | os.O_EXCL | os.O_WRONLY)
            except FileExistsError:
                try:
                    pid = int(self.path.read_text().strip() or "0")
                except (OSError, ValueError):
                    pid = 0
                if pid > 0 and pid != os.getpid() and _pid_alive(pid):
                    raise DatasetError(f"{self.path.parent.parent}: another `rigsim render` (pid {pid}) is writing "
                                       f"this dataset; wait for it, or delete {self.path} if it is gone") from None
                self.path.unlink(missing_ok=True)
                continue
            with os.fdopen(fd, "w") as f:
                f.write(f"{os.getpid()}\n")
            return self
        raise DatasetError(f"{self.path}: cannot take the dataset lock")

    def __exit__(self, *exc) -> None:
        self.path.unlink(missing_ok=True)


def _pid_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


# ==================================================================================================
# Per-frame work (runs in the main process or in a spawned worker)
# ==================================================================================================
@dataclass
class _Context:
    job: DatasetJob
    cfg: RigConfig
    fingerprint: str
    renderer: RigRenderer | None = None


_CTX: _Context | None = None


def _provenance(ctx: _Context, frame: int, variant: str) -> dict[str, Any]:
    job = ctx.job
    return {
        "seed": {"base": int(job.seed), "frame": int(frame)},
        "scene_source": job.scene.to_dict(ctx.cfg.rig.radius_m()),
        "rig": {"source": str(job.rig_source), "scale": float(job.scale), "num_cameras": len(ctx.cfg.cameras),
                "rig_sha256": rig_fingerprint(ctx.cfg)},
        "render": {**job.settings.to_dict(), "variant": variant},
        "versions": package_versions(),
    }


def render_frame_files(ctx: _Context, frame: int) -> tuple[dict[str, bytes], dict[str, float]]:
    """Render one frame and encode its files; returns ({relpath: bytes} including the record, timings)."""
    if ctx.renderer is None:
        ctx.renderer = RigRenderer(ctx.cfg.rig, ctx.job.settings)
    renderer = ctx.renderer
    rng, mitsuba_seed = frame_seeds(ctx.job.seed, frame)
    t0 = time.perf_counter()
    scene = ctx.job.scene.build(rng, ctx.cfg.rig.radius_m())
    t_scene = time.perf_counter() - t0
    result = renderer.render(scene, mitsuba_seed)
    t1 = time.perf_counter()
    files = encode_frame(result, ctx.cfg, frame)
    record = frame_record(frame, files, result, _provenance(ctx, frame, renderer.variant), ctx.fingerprint)
    files[gt_io.record_relpath(frame)] = record  # dicts keep order: the record is written last
    timings = {"scene": t_scene, **result.seconds, "encode": time.perf_counter() - t1}
    return files, timings


def write_frame_files(out: Path, files: dict[str, bytes]) -> None:
    """Write every file atomically, in order (the record, last in `files`, marks the frame complete)."""
    for rel, data in files.items():
        atomic_write_bytes(out / rel, data)


def frame_failure_message(job: DatasetJob, frame: int, cause: str) -> str:
    """'frame N failed: <scene>, base seed S (Mitsuba seed M): <cause>', what a user needs to redo it."""
    _, seed = frame_seeds(job.seed, frame)
    return f"frame {frame} failed: {job.scene.describe()}, base seed {job.seed} (Mitsuba seed {seed}): {cause}"


def _run_frame(frame: int) -> FrameOutcome:
    ctx = _CTX
    if ctx is None:
        return FrameOutcome(frame, False, f"frame {frame} failed: {_INIT_ERROR or 'worker not initialised'}")
    t0 = time.perf_counter()
    try:
        files, timings = render_frame_files(ctx, frame)
        t_w = time.perf_counter()
        write_frame_files(ctx.job.out, files)
        timings["write"] = time.perf_counter() - t_w
    except (KeyboardInterrupt, SystemExit):
        raise
    except Exception as exc:  # a failing frame must not stop the others (issue 4)
        where = traceback.extract_tb(exc.__traceback__)[-1]
        cause = f"{type(exc).__name__}: {exc} (at {Path(where.filename).name}:{where.lineno})"
        if isinstance(exc, SceneError):
            cause = f"scene error: {exc}"
        return FrameOutcome(frame, False, frame_failure_message(ctx.job, frame, cause), time.perf_counter() - t0)
    return FrameOutcome(frame, True, "", time.perf_counter() - t0, timings)


_INIT_ERROR: str | None = None


def _init_worker(job: DatasetJob, cfg: RigConfig, fingerprint: str, env: dict[str, str], threads: int) -> None:
    global _CTX, _INIT_ERROR
    os.environ.update(env)
    # The parent handles Ctrl-C and terminates the pool (SIGTERM, default action: die at once). A worker
    # killed while writing leaves at most a temporary file, never a partial final one (the rename is
    # atomic); the next run deletes such files. Turning SIGTERM into SystemExit instead was tried: raised
    # at an arbitrary point (inside Dr.Jit or a queue lock) it deadlocked the worker.
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    # An exception escaping a Pool initializer makes multiprocessing restart the worker forever: keep it
    # and report it as the failure of every frame instead.
    try:
        from .variant import mitsuba, set_thread_count

        mitsuba()
        set_thread_count(threads)
        _CTX = _Context(job, cfg, fingerprint)
    except Exception as exc:
        _INIT_ERROR = f"worker start-up failed: {type(exc).__name__}: {exc}"


def available_cores() -> int:
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # not Linux
        return os.cpu_count() or 1


# ==================================================================================================
# The loop
# ==================================================================================================
class FrameExecutor(Protocol):
    """Runs the frames of a dataset elsewhere than in this process or its `--jobs` pool.

    `driver_variant()` decides the Mitsuba variant in this process (it is part of the settings
    fingerprint). `run` renders `frames` (none of them verified yet) with `_run_frame`'s machinery and
    calls `handle(outcome)` once per frame with its final outcome, stopping as soon as it returns False;
    `note(text)` prints above the progress bar. KeyboardInterrupt must propagate.
    """

    name: str

    def driver_variant(self) -> str: ...

    def run(self, job: DatasetJob, cfg: RigConfig, fingerprint: str, variant: str, frames: list[int],
            handle: Callable[[FrameOutcome], bool], note: Callable[[str], None]) -> None: ...


def render_dataset(job: DatasetJob, log=print, executor: FrameExecutor | None = None) -> RenderSummary:
    """Render `job` (see the module docstring). Returns a summary; raises DatasetError for unusable
    inputs (another dataset in the folder, a locked folder) before any frame is rendered.

    executor: None renders here (`job.jobs` processes); else e.g. a `ray_executor.RayExecutor`.
    """
    global _CTX
    from tqdm import tqdm

    from .variant import INHERITED_ENV, LLVM_ENV, mitsuba

    t_start = time.perf_counter()
    variant = executor.driver_variant() if executor is not None else mitsuba().variant()
    cfg = job.rig_config()
    job.out.mkdir(parents=True, exist_ok=True)
    summary = RenderSummary(variant=variant, executor="local" if executor is None else executor.name)
    with DatasetLock(job.out):
        stale = remove_stale_temporaries(job.out)
        if stale:
            log(f"removed {len(stale)} temporary file(s) left by an interrupted run")
        fingerprint = prepare_dataset(job, cfg, variant)
        if Path(os.path.abspath(job.out)).name not in OFFICIAL_SPLITS:
            log(f"note: the reference loaders read GT only for folders named {sorted(OFFICIAL_SPLITS)} "
                f"(spec 1.3); rigsim's own loaders use {SPLIT_FILE}")
        pending = []
        for f in sorted(set(job.frames)):
            ok, _ = gt_io.verify_frame(job.out, f, fingerprint)
            (summary.skipped if ok else pending).append(f)
        if summary.skipped:
            log(f"{len(summary.skipped)} frame(s) already rendered and verified: skipped")
        jobs = min(job.jobs, max(1, len(pending)))
        cores = available_cores()
        bar = tqdm(total=len(pending), unit="frame", desc=f"render {job.out.name}", disable=not job.progress,
                   dynamic_ncols=True, file=sys.stderr)

        def handle(outcome: FrameOutcome) -> bool:
            bar.update(1)
            if outcome.attempts > 1:
                summary.retried.append(outcome.frame)
            if outcome.ok:
                summary.rendered.append(outcome.frame)
                return True
            summary.failed.append(outcome)
            bar.write(outcome.message)
            return not job.fail_fast

        try:
            if executor is not None:
                if pending:  # frames already verified are never scheduled
                    executor.run(job, cfg, fingerprint, variant, pending, handle, bar.write)
            elif jobs <= 1:
                _CTX = _Context(job, cfg, fingerprint)
                for f in pending:
                    if not handle(_run_frame(f)):
                        break
            else:
                import multiprocessing as mp

                env = {k: os.environ[k] for k in (INHERITED_ENV, LLVM_ENV) if k in os.environ}
                threads = max(1, cores // jobs)
                pool = mp.get_context("spawn").Pool(jobs, initializer=_init_worker,
                                                    initargs=(job, cfg, fingerprint, env, threads))
                try:
                    for outcome in pool.imap_unordered(_run_frame, pending):
                        if not handle(outcome):
                            break
                    pool.close()
                except BaseException:
                    pool.terminate()
                    raise
                finally:
                    pool.join()
        except KeyboardInterrupt:
            summary.interrupted = True
            bar.write("interrupted: every file written so far is complete; rerun the same command to resume")
        finally:
            bar.close()
            _CTX = None
    summary.seconds = time.perf_counter() - t_start
    return summary


__all__ = ["SceneSource", "DatasetJob", "FrameOutcome", "RenderSummary", "frame_seeds", "render_dataset",
           "FrameExecutor", "frame_failure_message",
           "prepare_dataset", "settings_fingerprint", "rig_fingerprint", "remove_stale_temporaries", "render_frame_files",
           "write_frame_files", "available_cores"]
