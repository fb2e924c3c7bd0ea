"""`rigsim render`: a dataset folder, frame by frame, reproducible, resumable and crash-safe.

* Frame k is a pure function of (base seed, k): `frame_seeds` derives the scene's numpy Generator and
  Mitsuba's sampler seed from SeedSequence([seed, k]), so frames can be rendered in any order, by any
  process, with any Dr.Jit thread count, and give the same bytes (tested).
* Every file goes to a temporary name and is renamed (`omnicore.files.atomic_write_bytes`); the frame
  record `rigsim_gt/frames/%05d.json`, which lists the SHA-256 of every file of the frame, is written
  last. A rerun skips the frames whose record verifies against the files on disk and the current
  settings, and renders every other frame again (including a frame interrupted half way).
* `jobs > 1` uses spawned processes (Dr.Jit is not fork-safe), each with cores / jobs Dr.Jit threads.
  A failing frame is reported with its scene, seed and cause; the others go on unless `fail_fast`.
* Ctrl-C (and SIGTERM, which the CLI turns into the same interrupt): the main process stops, terminates the
  workers and returns a summary marked `interrupted` (exit status 130 from the CLI). Final files are always
  complete. Every temporary file of a run carries the run's tag, recorded in `rigsim_gt/.rigsim-runs` before
  the first write; a process killed mid-write can leave such a file, and the next run deletes exactly the
  temporaries of the recorded tags (never a user's file that merely looks like one).
* One render at a time per folder: the dataset folder itself is locked with `fcntl.flock` (the kernel
  releases it when the holder dies, however it dies). `--out` must be empty, new, or a rigsim dataset;
  anything else is refused unless `force`.
* `--jobs` workers die with the process that started them (PR_SET_PDEATHSIG on Linux, and a parent-pid
  check before each frame's writes): an orphan never writes into a folder whose lock is free again.
* A folder whose config.yaml was deleted but that holds frame records of this run's settings is resumed
  (config.yaml rebuilt from the job); a complete dataset is verified without writing (read-only mounts).
* Progress lines go to `logger` (`rigsim.render.generate`, INFO); the CLI shows them on stderr.
* `executor`: another way to run `_run_frame` on the frames still to do, e.g. a Ray cluster
  (`rigsim.render.ray_executor.RayExecutor`, docs/scale-out.md). Everything else (lock, settings check,
  skipping verified frames, the progress bar, the summary) is this module's, whatever the executor.
"""

from __future__ import annotations

import dataclasses
import logging
import os
import re
import secrets
import signal
import sys
import time
import traceback
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Protocol

import numpy as np

from omnicore import interrupt
from omnicore.errors import UserError
from omnicore.files import WriteError, atomic_write_bytes, confined_path, sha256_bytes, sha256_json, temp_tag
from omnicore.typed import to_plain
from scenes import Scene, SceneError, build_scene, list_generators, load_scene_file, make_params

from .. import extras
from ..config import RigConfig, config_to_dict, read_config
from ..dataset import (
    OFFICIAL_SPLITS,
    SPLIT_FILE,
    DatasetError,
    DatasetLock,
    DatasetWriter,
    read_split_file,
)
from ..erp import ErpGrid
from ..presets import load_rig
from ..section import DATASET_FORMAT, RigsimSection
from .frame import RenderSettings, RigRenderer, encode_frame, frame_record, package_versions

logger = logging.getLogger(__name__)
"""`render_dataset`'s progress lines (INFO): the `rigsim render` CLI shows them on stderr as they are."""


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

    def check(self, rig_radius_m: float) -> None:
        """Refuse bad generator parameters (a SceneError naming the generator and the parameter) before
        anything is written: a typo must not fail frame after frame and leave half a dataset."""
        if self.generator is not None:
            make_params(self.generator, self.effective_params(rig_radius_m))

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
        return {"scene_file": str(self.scene_file), "scene_file_sha256": sha256_bytes(text)}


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
    force: bool = False  # render into a non-empty folder that is not a rigsim dataset
    run_tag: str = ""  # set by render_dataset: the tag of this run's temporary files

    def __post_init__(self) -> None:
        if not self.frames:
            raise DatasetError("--frames: no frames to render")
        if min(self.frames) < 1:
            raise DatasetError(f"--frames: frame numbers are 1-based (spec 1.1), got {min(self.frames)}")
        if self.jobs < 1:
            raise DatasetError(f"--jobs: expected a number of processes >= 1, got {self.jobs}")
        outside = sorted(set(self.test_frames) - set(self.frames))
        if outside:
            shown = ", ".join(map(str, outside[:5])) + (", ..." if len(outside) > 5 else "")
            raise DatasetError(
                f"--test-frames: {len(outside)} frame(s) are not among --frames ({shown}); the test "
                "split can only hold rendered frames"
            )

    def rig_config(self) -> RigConfig:
        """The rig as rendered: loaded, scaled, with the overrides applied once (a new config every call)."""
        cfg = load_rig(self.rig_source)
        if self.scale != 1.0:
            cfg = cfg.scaled(self.scale)
        return cfg.with_overrides(min_depth_m=self.min_depth_m)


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
    """The `rigsim:` mapping of config.yaml, built through its one schema (rigsim.section.RigsimSection)."""
    s = job.settings
    erp = s.gt.erp
    extra_kinds = list(extras.ERP_EXTRAS)
    if s.gt.fisheye_maps:
        extra_kinds += [k % (i + 1) for k in extras.CAMERA_EXTRAS for i in range(len(cfg.cameras))]
    extra_kinds.append(extras.RECORDS)
    section = RigsimSection(
        format=DATASET_FORMAT,
        gt_erp=ErpGrid(erp.height, erp.width, float(erp.phi_max_deg)),
        sky_invdepth=0.0,
        num_cameras=len(cfg.cameras),
        extras=tuple(extra_kinds),
        thin_width_px=s.gt.thin_width_px,
        visibility_range_tol=float(s.gt.visibility_range_tol),
        scene=job.scene.to_dict(cfg.rig.radius_m()),
        seed=int(job.seed),
        rig={"source": str(job.rig_source), "scale": float(job.scale)},
        render={**s.to_dict(), "variant": variant},
        settings_sha256=settings_sha256,
    )
    return {k: v for k, v in to_plain(section).items() if v is not None}


def rig_fingerprint(cfg: RigConfig) -> str:
    """SHA-256 of the rig part of a config (cameras, min depth), without the frame range and rigsim: section.
    (`config_to_dict` builds new mappings; the config is not touched.)"""
    rig_dict = config_to_dict(cfg)
    rig_dict.pop("dataset", None)
    rig_dict.pop("rigsim", None)
    return sha256_json(rig_dict)


def settings_fingerprint(job: DatasetJob, cfg: RigConfig, variant: str) -> str:
    """SHA-256 of everything that determines the bytes of a frame besides its number."""
    return sha256_json(
        {
            "scene": job.scene.to_dict(cfg.rig.radius_m()),
            "seed": int(job.seed),
            "rig": rig_fingerprint(cfg),
            "render": job.settings.to_dict(),
            "variant": variant,
            "versions": package_versions(),
        }
    )


def _existing_config(out: Path) -> RigConfig | None:
    p = out / "config.yaml"
    return read_config(p) if p.is_file() else None


def recorded_frames(out: Path, fingerprint: str) -> list[int]:
    """The frames whose record (rigsim_gt/frames/NNNNN.json) names the settings `fingerprint` (records that
    are unreadable or of other settings do not count; their files are not checked here)."""
    found = []
    for path in sorted((out / extras.GT_ROOT / extras.RECORDS).glob("*.json")):
        if not path.stem.isdigit():
            continue
        try:
            rec = extras.read_frame_record(out, int(path.stem))
        except DatasetError:
            continue
        if isinstance(rec, dict) and rec.get("settings_sha256") == fingerprint:
            found.append(int(path.stem))
    return found


def check_output_folder(out: Path, force: bool = False, fingerprint: str | None = None) -> None:
    """Refuse an --out that is a file, or a non-empty folder that is not a rigsim dataset (unless `force`):
    dataset files must not be mixed into a folder of the user's. A folder whose config.yaml was deleted but
    that holds frame records of this run's settings (`fingerprint`) is a rigsim dataset: `prepare_dataset`
    writes its config.yaml again."""
    if out.exists() and not out.is_dir():
        raise DatasetError(f"{out}: --out is a file; give a folder (new, empty, or a rigsim dataset)")
    if not out.is_dir() or not any(out.iterdir()) or _only_our_leftovers(out):
        return
    cfg_path = out / "config.yaml"
    if fingerprint is not None and not cfg_path.exists() and recorded_frames(out, fingerprint):
        return
    fmt = None
    if cfg_path.is_file():
        try:
            fmt = read_config(cfg_path).rigsim.get("format")
        except UserError as exc:  # a foreign config.yaml, unreadable as ours
            if not force:
                raise DatasetError(
                    f"{cfg_path}: --out holds a config.yaml that is not a rigsim dataset's "
                    f"({exc}); render into a new folder, or pass --force"
                ) from None
    if fmt != DATASET_FORMAT and not force:
        raise DatasetError(
            f"{out}: --out is a non-empty folder that is not a rigsim dataset (no config.yaml with "
            f"rigsim.format {DATASET_FORMAT!r}); render into a new or empty folder, or pass --force "
            "to add the dataset's files to it"
        )


def prepare_dataset(job: DatasetJob, cfg: RigConfig, variant: str, fingerprint: str | None = None) -> str:
    """Write config.yaml (with the rigsim: section), masks and splits.yaml; return the settings SHA-256.

    An existing dataset folder must have been rendered with the same settings (else DatasetError):
    its frame range and splits are then extended.
    """
    out = job.out
    fingerprint = fingerprint or settings_fingerprint(job, cfg, variant)  # given: computed by the caller already
    existing = _existing_config(out)
    frames = set(job.frames)
    if existing is not None:
        old = existing.rigsim.get("settings_sha256")
        if old != fingerprint:
            mine = _rigsim_section(job, cfg, variant, fingerprint)
            diff = [k for k in ("scene", "seed", "rig", "render", "gt_erp") if existing.rigsim.get(k) != mine.get(k)]
            why = f"these differ: {', '.join(diff)}" if diff else "package versions or the rig calibration differ"
            raise DatasetError(
                f"{out}: already holds a dataset rendered with other settings ({why}); "
                "render into another --out folder, or delete this one"
            )
        frames |= set(existing.frame_list())
    else:  # config.yaml deleted (or never written): the frames already recorded with these settings stay listed
        frames |= set(recorded_frames(out, fingerprint))
    cfg = dataclasses.replace(
        cfg,
        dataset={**cfg.dataset, "start": min(frames), "step": 1, "end": max(frames)},
        rigsim=_rigsim_section(job, cfg, variant, fingerprint),
        header="# OmniMVS-layout dataset written by `rigsim render` (docs/dataset-format.md)\n",
    )
    writer = DatasetWriter(out, cfg)
    writer.mask_paths()  # every path a config names is checked before the first file is written
    for k in range(len(cfg.cameras)):
        for f in (min(frames), max(frames)):
            writer.image_path(k, f)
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


RUNS_FILE = f"{extras.GT_ROOT}/.rigsim-runs"
"""The tags of the runs that may have left temporary files (one per line; removed after a clean run)."""
_TAG_RE = re.compile(r"^[0-9a-f]{16}$")


def new_run_tag() -> str:
    return secrets.token_hex(8)


def record_run_tag(out: Path, tag: str) -> None:
    """Append `tag` to the runs file (flushed to disk) before the run writes any temporary file."""
    path = out / RUNS_FILE
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        with open(path, "a", encoding="ascii") as f:
            f.write(tag + "\n")
            f.flush()
            os.fsync(f.fileno())
    except OSError as exc:
        raise WriteError(f"{path}: cannot write: {exc.strerror or exc}") from None


def recorded_run_tags(out: Path) -> list[str]:
    try:
        lines = (out / RUNS_FILE).read_text(encoding="ascii", errors="replace").splitlines()
    except FileNotFoundError:
        return []
    return [t for t in dict.fromkeys(ln.strip() for ln in lines) if _TAG_RE.match(t)]


def _temporary_pattern(tags: list[str]) -> re.Pattern:
    """Names `atomic_write_bytes` gives temporaries under `omnicore.files.temp_tag(tag)`, for these tags only."""
    return re.compile(r"^\..+\.[A-Za-z0-9_]{8}\.(" + "|".join(map(re.escape, tags)) + r")\.tmp$")


def _only_our_leftovers(out: Path) -> bool:
    """True when `out` holds no file but what a run stopped before config.yaml leaves: the runs file and
    the temporaries of its recorded tags (folders, empty, do not count)."""
    tags = recorded_run_tags(out)
    pattern = _temporary_pattern(tags) if tags else None
    for dirpath, _, names in os.walk(out):
        for name in names:
            rel = (Path(dirpath) / name).relative_to(out).as_posix()
            if rel != RUNS_FILE and not (pattern and pattern.match(name)):
                return False
    return True


def remove_stale_temporaries(out: Path, tags: list[str] | None = None) -> list[Path]:
    """Delete the temporary files that runs with these tags (default: every recorded tag) left behind:
    `.NAME.<8 random characters>.TAG.tmp` exactly, nothing else. Returns what was removed."""
    tags = recorded_run_tags(out) if tags is None else [t for t in tags if t]
    if not tags:
        return []
    pattern = _temporary_pattern(tags)
    removed = []
    for dirpath, _, names in os.walk(out):
        for name in names:
            if pattern.match(name):
                p = Path(dirpath) / name
                p.unlink(missing_ok=True)
                removed.append(p)
    return removed


def forget_run_tags(out: Path) -> None:
    """After a run that left nothing behind: the runs file is no longer needed."""
    (out / RUNS_FILE).unlink(missing_ok=True)


# ==================================================================================================
# Per-frame work (runs in the main process or in a spawned worker)
# ==================================================================================================
@dataclass
class _Context:
    job: DatasetJob
    cfg: RigConfig
    fingerprint: str
    renderer: RigRenderer | None = None
    _rig_sha256: str | None = None

    @property
    def rig_sha256(self) -> str:
        """`rig_fingerprint(cfg)`, computed once per context (it refits OCam for non-OCam cameras)."""
        if self._rig_sha256 is None:
            self._rig_sha256 = rig_fingerprint(self.cfg)
        return self._rig_sha256


_CTX: _Context | None = None


def _provenance(ctx: _Context, frame: int, variant: str) -> dict[str, Any]:
    job = ctx.job
    return {
        "seed": {"base": int(job.seed), "frame": int(frame)},
        "scene_source": job.scene.to_dict(ctx.cfg.rig.radius_m()),
        "rig": {
            "source": str(job.rig_source),
            "scale": float(job.scale),
            "num_cameras": len(ctx.cfg.cameras),
            "rig_sha256": ctx.rig_sha256,
        },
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
    files[extras.record_relpath(frame)] = record  # dicts keep order: the record is written last
    timings = {"scene": t_scene, **result.seconds, "encode": time.perf_counter() - t1}
    return files, timings


def write_frame_files(out: Path, files: dict[str, bytes], run_tag: str = "") -> None:
    """Write every file atomically, in order (the record, last in `files`, marks the frame complete); each
    path must stay inside `out` (symlinks followed); temporaries carry `run_tag`."""
    with temp_tag(run_tag):
        for rel, data in files.items():
            atomic_write_bytes(confined_path(out, rel, out / "config.yaml", "dataset.img_fmt / extras"), data)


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
        _exit_if_orphaned()
        write_frame_files(ctx.job.out, files, ctx.job.run_tag)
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
_PARENT_PID: int | None = None
"""In a `--jobs` worker: the pid of the process that started it (checked before every frame's writes)."""
_PR_SET_PDEATHSIG = 1  # <linux/prctl.h>


def _die_with_parent(parent_pid: int) -> None:
    """Make this worker die when `parent_pid` does: on Linux the kernel sends SIGKILL when the parent dies
    (prctl PR_SET_PDEATHSIG); everywhere, `_exit_if_orphaned` also checks the parent before each frame's
    writes. An orphan would otherwise go on writing into a folder whose lock the kernel already released."""
    global _PARENT_PID
    _PARENT_PID = parent_pid
    if sys.platform.startswith("linux"):
        import ctypes

        try:
            libc = ctypes.CDLL(None, use_errno=True)
            libc.prctl(_PR_SET_PDEATHSIG, int(signal.SIGKILL), 0, 0, 0)
        except (OSError, AttributeError):  # no prctl in this libc: the pid check below still applies
            pass
    _exit_if_orphaned()  # the parent may have died before prctl took effect


def _exit_if_orphaned() -> None:
    if _PARENT_PID is not None and os.getppid() != _PARENT_PID:
        os._exit(1)


def _init_worker(
    job: DatasetJob, cfg: RigConfig, fingerprint: str, env: dict[str, str], threads: int, parent_pid: int | None = None
) -> None:
    global _CTX, _INIT_ERROR
    if parent_pid is not None:
        _die_with_parent(parent_pid)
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

    def run(
        self,
        job: DatasetJob,
        cfg: RigConfig,
        fingerprint: str,
        variant: str,
        frames: list[int],
        handle: Callable[[FrameOutcome], bool],
        note: Callable[[str], None],
    ) -> None: ...


def _line_sink(log: Callable[[str], None] | None) -> Callable[[str], None]:
    """Each progress line goes to this module's logger at INFO, and to `log` too when a caller gives one."""

    def emit(text: str) -> None:
        logger.info(text)
        if log is not None:
            log(text)

    return emit


def render_dataset(
    job: DatasetJob, log: Callable[[str], None] | None = None, executor: FrameExecutor | None = None
) -> RenderSummary:
    """Render `job` (see the module docstring). Returns a summary; raises DatasetError for unusable
    inputs (another dataset in the folder, a locked folder) before any frame is rendered.

    Progress lines ("N frame(s) already rendered and verified: skipped", ...) are logged at INFO by
    `logging.getLogger("rigsim.render.generate")`; `log`, if given, receives each of them as well (for a
    caller that collects or forwards them). Failed frames are written above the progress bar.
    executor: None renders here (`job.jobs` processes); else e.g. a `ray_executor.RayExecutor`.
    """
    from .variant import mitsuba

    log = _line_sink(log)

    t_start = time.perf_counter()
    cfg = job.rig_config()
    job.scene.check(cfg.rig.radius_m())
    variant = executor.driver_variant() if executor is not None else mitsuba().variant()
    fingerprint = settings_fingerprint(job, cfg, variant)
    check_output_folder(job.out, job.force, fingerprint)
    done = _already_complete(job, fingerprint)
    if done is not None:  # nothing to write: a complete dataset on a read-only mount renders "nothing to do"
        summary = RenderSummary(variant=variant, executor="local" if executor is None else executor.name)
        summary.skipped = done
        _note_official_splits(job.out, log)
        log(f"{len(done)} frame(s) already rendered and verified: skipped")
        summary.seconds = time.perf_counter() - t_start
        return summary
    try:
        job.out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise WriteError(f"{job.out}: cannot create the output folder: {exc.strerror or exc}") from None
    summary = RenderSummary(variant=variant, executor="local" if executor is None else executor.name)
    with DatasetLock(job.out):
        check_output_folder(job.out, job.force, fingerprint)  # again, now that no other render can change it
        stale = remove_stale_temporaries(job.out)
        if stale:
            log(f"removed {len(stale)} temporary file(s) left by an interrupted run")
        forget_run_tags(job.out)
        job = dataclasses.replace(job, run_tag=new_run_tag())
        record_run_tag(job.out, job.run_tag)
        try:
            _render_pending(job, cfg, variant, fingerprint, executor, summary, log)
        finally:
            # Every process of this run has stopped: its temporaries (of killed workers) can go, and the tag.
            remove_stale_temporaries(job.out, [job.run_tag])
            forget_run_tags(job.out)
    summary.seconds = time.perf_counter() - t_start
    return summary


def _already_complete(job: DatasetJob, fingerprint: str) -> list[int] | None:
    """The frames of `job` when the folder already holds all of them, verified, with this run's settings,
    its config.yaml, masks and splits as this run would write them, and no temporaries of an interrupted run
    to delete; else None (the run then goes through the writing path). Reads only, takes the lock only to
    read consistently: such a dataset renders on a read-only mount."""
    out = job.out
    if not (out / "config.yaml").is_file() or (out / RUNS_FILE).exists():
        return None
    try:
        with DatasetLock(out):
            existing = _existing_config(out)
            if existing is None or existing.rigsim.get("settings_sha256") != fingerprint:
                return None
            if not set(job.frames) <= set(existing.frame_list()):
                return None
            if not all(p.is_file() for p in DatasetWriter(out, existing).mask_paths()):
                return None
            split_path = out / SPLIT_FILE
            if not split_path.is_file():
                return None
            splits = read_split_file(split_path)
            test, train = set(splits.get("test", ())), set(splits.get("train", ()))
            wanted_test = set(job.test_frames)
            if not wanted_test <= test or not (set(job.frames) - wanted_test) <= (train | test):
                return None
            frames = sorted(set(job.frames))
            if not all(extras.verify_frame(out, f, fingerprint)[0] for f in frames):
                return None
            return frames
    except UserError:  # unreadable or locked: the writing path reports it the way it always has
        return None


def _note_official_splits(out: Path, log: Callable[[str], None]) -> None:
    """The reminder that the reference loaders need a split-named folder (every run prints it)."""
    if Path(os.path.abspath(out)).name not in OFFICIAL_SPLITS:
        log(
            f"note: the reference loaders read GT only for folders named {sorted(OFFICIAL_SPLITS)} "
            f"(spec 1.3); rigsim's own loaders use {SPLIT_FILE}"
        )


def _render_pending(
    job: DatasetJob,
    cfg: RigConfig,
    variant: str,
    fingerprint: str,
    executor: FrameExecutor | None,
    summary: RenderSummary,
    log,
) -> None:
    """Inside the lock, with the run's tag recorded: write the dataset files, then every frame not yet done."""
    global _CTX
    from tqdm import tqdm

    from .variant import INHERITED_ENV, LLVM_ENV

    rebuild = not (job.out / "config.yaml").exists()
    with temp_tag(job.run_tag):
        prepare_dataset(job, cfg, variant, fingerprint)
    recorded = recorded_frames(job.out, fingerprint) if rebuild else []
    if recorded:
        log(f"config.yaml was missing: written again from these settings ({len(recorded)} frame record(s) found)")
    _note_official_splits(job.out, log)
    pending = []
    for f in sorted(set(job.frames)):
        ok, _ = extras.verify_frame(job.out, f, fingerprint)
        (summary.skipped if ok else pending).append(f)
    if summary.skipped:
        log(f"{len(summary.skipped)} frame(s) already rendered and verified: skipped")
    jobs = min(job.jobs, max(1, len(pending)))
    cores = available_cores()
    bar = tqdm(
        total=len(pending),
        unit="frame",
        desc=f"render {job.out.name}",
        disable=not job.progress,
        dynamic_ncols=True,
        file=sys.stderr,
    )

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
                interrupt.raise_if_requested()  # a Ctrl-C / SIGTERM that a library swallowed mid-frame
        else:
            import multiprocessing as mp

            env = {k: os.environ[k] for k in (INHERITED_ENV, LLVM_ENV) if k in os.environ}
            threads = max(1, cores // jobs)
            pool = mp.get_context("spawn").Pool(
                jobs, initializer=_init_worker, initargs=(job, cfg, fingerprint, env, threads, os.getpid())
            )
            try:
                for outcome in pool.imap_unordered(_run_frame, pending):
                    if not handle(outcome):
                        break
                    interrupt.raise_if_requested()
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


__all__ = [
    "SceneSource",
    "DatasetJob",
    "FrameOutcome",
    "RenderSummary",
    "frame_seeds",
    "render_dataset",
    "FrameExecutor",
    "frame_failure_message",
    "check_output_folder",
    "DatasetLock",
    "RUNS_FILE",
    "prepare_dataset",
    "settings_fingerprint",
    "rig_fingerprint",
    "remove_stale_temporaries",
    "render_frame_files",
    "write_frame_files",
    "available_cores",
    "record_run_tag",
    "recorded_run_tags",
    "forget_run_tags",
]
