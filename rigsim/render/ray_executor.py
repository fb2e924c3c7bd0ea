"""`rigsim render --executor ray`: the frames of a dataset as Ray tasks on a cluster (issue 9).

The only module that imports Ray, and only inside functions: `import rigsim.render.ray_executor` works
without Ray installed (Ray is the optional extra `omnirig[distributed]`).

What runs where:

* The driver (this process, `render_dataset` with `executor=RayExecutor(...)`) does everything it does
  for a local run: the dataset lock, the settings check, config.yaml / masks / splits.yaml, skipping the
  frames whose record verifies, the progress bar and the summary. Only the frames still to do become
  tasks, so a dataset started locally can be finished on Ray and the other way round.
* A task renders one frame (or `frames_per_task` consecutive frames) with `generate._run_frame`, the
  function a local `--jobs` worker runs: scene from `frame_seeds(seed, frame)`, atomic writes, the frame
  record last. A frame is a pure function of (settings, seed, frame), so its bytes do not depend on the
  executor, the worker, the order or the thread count (tested against a local `--jobs 1` run).
* The driver re-verifies every frame a task reports done (SHA-256 of each file, read on the driver's
  storage): a frame counts as rendered only if the driver can read it back. Failures (an exception in
  the frame, a worker or node that died, a frame that does not verify) are retried `retries` times,
  then reported with the frame's seeds and every cause; `render_dataset` returns them as failed (exit
  status 1 from the CLI).

Ray's own task retries are off (`max_retries=0`): retrying here makes the number of attempts bounded
and visible, and applies to exceptions and lost workers alike.

Each worker checks, once per run, what would silently break determinism or the dataset: the same
Mitsuba variant and package versions as the driver (they are part of the settings fingerprint), and
the output folder's config.yaml with the driver's fingerprint (i.e. `--out` is on shared storage).
"""

from __future__ import annotations

import logging
import os
import re
import socket
import uuid
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

from omnicore.errors import UserError

from .. import extras
from ..config import RigConfig, read_config
from . import generate as gen
from .generate import DatasetJob, FrameOutcome, frame_failure_message

INSTALL_HINT = "pip install 'omnirig[distributed]' (or `pip install -e '.[distributed]'` in a checkout)"
TASK_NAME = "rigsim-render"
"""Ray task name prefix (the dashboard and the worker's process title show `ray::rigsim-render-<frames>`)."""


class RayExecutorError(UserError, RuntimeError):
    """Ray is missing, the cluster cannot be reached, or a worker's environment does not match the driver's."""


@dataclass(frozen=True)
class RayOptions:
    """How `rigsim render --executor ray` uses the cluster.

    address: None: `$RAY_ADDRESS` if set, else a new single-machine Ray started (and stopped) here;
        'auto': the cluster this machine is a node of; 'HOST:PORT' a head node's GCS; 'ray://HOST:10001'
        Ray Client. An already initialised Ray (`ray.init` called by the caller) is used as it is.
    retries: extra attempts of a failing frame after the first (0: none).
    cpus_per_task: Ray CPUs a task reserves; also the task's Dr.Jit thread count (at least 1).
    gpus_per_task: Ray GPUs a task reserves (> 0 renders with a CUDA variant, `cuda_ad_rgb` by default).
    frames_per_task: consecutive frames per task (amortises the worker's start-up: Mitsuba import and
        kernel compilation, which Ray repeats for every GPU task since it does not reuse GPU workers).
    """

    address: str | None = None
    retries: int = 2
    cpus_per_task: float = 1.0
    gpus_per_task: float = 0.0
    frames_per_task: int = 1

    def __post_init__(self) -> None:
        if self.retries < 0:
            raise RayExecutorError(f"--retries: expected a count >= 0, got {self.retries}")
        if not self.cpus_per_task > 0:
            raise RayExecutorError(f"--cpus-per-task: expected a number > 0, got {self.cpus_per_task}")
        if self.gpus_per_task < 0:
            raise RayExecutorError(f"--gpus-per-task: expected a number >= 0, got {self.gpus_per_task}")
        if self.frames_per_task < 1:
            raise RayExecutorError(f"--frames-per-task: expected a count >= 1, got {self.frames_per_task}")

    @property
    def threads_per_task(self) -> int:
        """Dr.Jit threads of a task: its reserved CPUs (Ray does not pin cores; this keeps tasks from
        oversubscribing a node). The thread count does not change a frame's bytes."""
        return max(1, int(self.cpus_per_task))


def import_ray():
    """The `ray` module, or RayExecutorError naming the extra to install."""
    try:
        import ray
    except ImportError as exc:
        raise RayExecutorError(f"--executor ray needs Ray ({exc}); install it with {INSTALL_HINT}") from None
    return ray


# ==================================================================================================
# Worker side
# ==================================================================================================
@dataclass(frozen=True)
class _RunSpec:
    """Everything a task needs besides its frame numbers; put in the object store once per run."""

    run_id: str
    job: DatasetJob  # `out` absolute: a worker's working directory is not the driver's
    cfg: RigConfig
    fingerprint: str
    variant: str
    versions: dict[str, str]
    driver_cwd: str
    threads: int
    env: dict[str, str] = field(default_factory=dict)


@dataclass
class _TaskResult:
    outcomes: list[FrameOutcome]
    node: str  # IP address of the node that ran the task
    pid: int


_WORKER_RUN: str | None = None
"""run_id whose context `generate._CTX` holds in this worker process."""


def _check_shared_storage(spec: _RunSpec, node: str) -> None:
    path = Path(spec.job.out) / "config.yaml"
    if not path.is_file():
        raise RayExecutorError(
            f"{path} does not exist on node {node}: --out must be a folder on storage that every "
            "node mounts at the same path (docs/scale-out.md)"
        )
    theirs = read_config(path).rigsim.get("settings_sha256")
    if theirs != spec.fingerprint:
        raise RayExecutorError(
            f"{path} on node {node} holds another dataset (settings_sha256 {theirs!r}, the driver "
            f"wrote {spec.fingerprint!r}): this node sees a different folder at that path"
        )


def _worker_context(spec: _RunSpec, node: str) -> gen._Context:
    """Set up (once per run and worker process) what `generate._run_frame` reads: `generate._CTX`.

    The RigRenderer of a previous run with the same settings fingerprint is kept (same rig, settings,
    variant and versions): it saves the sensor set-up and the kernel compilation.
    """
    global _WORKER_RUN
    if _WORKER_RUN == spec.run_id and gen._CTX is not None:
        return gen._CTX
    from .frame import package_versions
    from .variant import mitsuba, set_thread_count

    # A Ray worker starts in some folder of its node; relative paths of the job (a scene file and the
    # textures it names) are the driver's, and appear verbatim in the frame record, so they cannot be
    # made absolute without changing the bytes. Resolve them from the driver's directory instead.
    scene_file = spec.job.scene.scene_file
    if os.path.isdir(spec.driver_cwd):
        os.chdir(spec.driver_cwd)
    elif scene_file is not None and not os.path.isabs(scene_file):
        raise RayExecutorError(
            f"scene file {scene_file!r} is relative to the driver's folder {spec.driver_cwd}, "
            f"which does not exist on node {node}: give an absolute path on shared storage"
        )
    os.environ.update(spec.env)  # Ray's runtime_env set these before the worker started; this is a no-op then
    mi = mitsuba()
    if mi.variant() != spec.variant:
        raise RayExecutorError(
            f"this worker renders with Mitsuba variant {mi.variant()!r}, the dataset with "
            f"{spec.variant!r} (a worker process keeps its first variant)"
        )
    set_thread_count(spec.threads)
    mine = package_versions()
    differ = {
        k: (spec.versions.get(k), mine.get(k))
        for k in sorted(set(mine) | set(spec.versions))
        if spec.versions.get(k) != mine.get(k)
    }
    if differ:
        text = ", ".join(f"{k} {a} on the driver but {b} here" for k, (a, b) in differ.items())
        raise RayExecutorError(
            f"node {node} has other package versions than the driver ({text}): the bytes of a frame "
            "may differ; install the same environment on every node"
        )
    _check_shared_storage(spec, node)
    previous = gen._CTX
    renderer = previous.renderer if previous is not None and previous.fingerprint == spec.fingerprint else None
    gen._CTX = gen._Context(spec.job, spec.cfg, spec.fingerprint, renderer)
    _WORKER_RUN = spec.run_id
    return gen._CTX


def _render_frames_task(spec: _RunSpec, frames: tuple[int, ...]) -> _TaskResult:
    """The Ray task: render `frames` in order into `spec.job.out`; one outcome per frame."""
    import ray

    node = ray.util.get_node_ip_address()
    try:
        _worker_context(spec, node)
    except Exception as exc:  # reported per frame, like a `--jobs` worker's start-up failure
        cause = f"worker start-up failed: {type(exc).__name__}: {exc}"
        outcomes = [FrameOutcome(f, False, frame_failure_message(spec.job, f, cause)) for f in frames]
        return _TaskResult(outcomes, node, os.getpid())
    return _TaskResult([gen._run_frame(f) for f in frames], node, os.getpid())


# ==================================================================================================
# Driver side
# ==================================================================================================
def probe_address(address: str | None, timeout_s: float = 5.0) -> None:
    """Fail fast (RayExecutorError) when a 'HOST:PORT' or 'ray://HOST:PORT' address (or $RAY_ADDRESS) does
    not accept TCP connections: `ray.init` itself keeps retrying for minutes. 'auto', 'local' and None
    without $RAY_ADDRESS are left to Ray."""
    address = address or os.environ.get("RAY_ADDRESS")
    if not address or address in ("auto", "local"):
        return
    hostport = address.removeprefix("ray://")
    host, sep, port = hostport.rpartition(":")
    if not sep or not port.isdigit() or not host:
        raise RayExecutorError(f"Ray address {address!r}: expected 'auto', HOST:PORT or ray://HOST:PORT")
    try:
        socket.create_connection((host.strip("[]"), int(port)), timeout=timeout_s).close()
    except OSError as exc:
        raise RayExecutorError(
            f"cannot reach the Ray head node at {address} ({exc}): is `ray start --head` running "
            "there, and is the port open from this machine?"
        ) from None


def _batches(frames: list[int], size: int) -> list[tuple[int, ...]]:
    return [tuple(frames[i : i + size]) for i in range(0, len(frames), size)]


_TMP_NAME = re.compile(r"\.[^/\s'\"]+\.[A-Za-z0-9_]{8}(\.[0-9a-f]{16})?\.tmp")
"""A temporary file name of `atomic_write_bytes` inside an error message."""


def _first_line(text: str, limit: int = 300) -> str:
    line = next((ln.strip() for ln in str(text).splitlines() if ln.strip()), "")
    return line if len(line) <= limit else line[: limit - 3] + "..."


@dataclass
class _Attempt:
    cause: str  # what went wrong, without the 'frame N failed: scene, seeds:' prefix
    where: str  # 'node 10.0.0.3 pid 123' or 'unknown node'


class RayExecutor:
    """`generate.FrameExecutor` on a Ray cluster (see the module docstring).

    Usage::

        render_dataset(job, executor=RayExecutor(RayOptions(address="auto", cpus_per_task=4)))
    """

    name = "ray"

    def __init__(self, options: RayOptions | None = None) -> None:
        self.options = options or RayOptions()
        self._env: dict[str, str] = {}

    # -- the variant ---------------------------------------------------------------------------------
    def driver_variant(self) -> str:
        """Decide the Mitsuba variant here, as a local run does; the workers get it through their environment.

        A CUDA variant (forced with RIGSIM_MI_VARIANT / --variant, or implied by gpus_per_task > 0) is only
        named here, not set: the driver (often a head node without a GPU) never renders.
        """
        from .variant import INHERITED_ENV, LLVM_ENV, VARIANT_ENV, mitsuba

        if not import_ray().is_initialized():
            probe_address(self.options.address)  # before the dataset folder is touched
        forced = os.environ.get(VARIANT_ENV)
        gpus = self.options.gpus_per_task
        if gpus > 0 and not forced:
            forced = "cuda_ad_rgb"
        if gpus > 0 and not forced.startswith("cuda"):
            raise RayExecutorError(
                f"--gpus-per-task {gpus:g} asks for GPUs, but {VARIANT_ENV}={forced!r} is not a CUDA "
                "variant: use --variant cuda_ad_rgb, or no GPUs"
            )
        if forced and forced.startswith("cuda"):
            if gpus <= 0:
                # Ray hides every GPU (CUDA_VISIBLE_DEVICES='') from a task that reserves none.
                raise RayExecutorError(f"Mitsuba variant {forced!r} renders on a GPU: give --gpus-per-task (e.g. 1)")
            variant = forced
        else:
            variant = mitsuba().variant()  # probes here unless forced; exports DRJIT_LIBLLVM_PATH if it had to search
        # Both names: a node's own RIGSIM_MI_VARIANT would otherwise win over the inherited decision.
        self._env = {VARIANT_ENV: variant, INHERITED_ENV: variant}
        if LLVM_ENV in os.environ:
            self._env[LLVM_ENV] = os.environ[LLVM_ENV]
        return variant

    def task_options(self) -> dict[str, Any]:
        """Options of the Ray remote function (resources, no Ray-side retries, the variant's environment)."""
        opts: dict[str, Any] = {
            "num_cpus": float(self.options.cpus_per_task),
            "max_retries": 0,
            "retry_exceptions": False,
            "runtime_env": {"env_vars": dict(self._env)},
        }
        if self.options.gpus_per_task > 0:
            opts["num_gpus"] = float(self.options.gpus_per_task)
        return opts

    # -- the cluster ---------------------------------------------------------------------------------
    def _connect(self, ray) -> bool:
        """Initialise Ray unless the caller did; True when this call did (and must shut it down)."""
        if ray.is_initialized():
            return False
        address = self.options.address
        try:
            ray.init(address=address, logging_level=logging.WARNING, log_to_driver=True)
        except (ConnectionError, RuntimeError, ValueError) as exc:
            where = address or os.environ.get("RAY_ADDRESS") or "a new local instance"
            raise RayExecutorError(f"cannot start or reach Ray ({where}): {_first_line(exc)}") from None
        return True

    def _check_resources(self, ray, note: Callable[[str], None]) -> None:
        res = ray.cluster_resources()
        cpus, gpus = res.get("CPU", 0.0), res.get("GPU", 0.0)
        want_cpu, want_gpu = self.options.cpus_per_task, self.options.gpus_per_task
        if cpus < want_cpu or gpus < want_gpu:
            note(
                f"warning: the Ray cluster offers {cpus:g} CPU(s) and {gpus:g} GPU(s) now, a task asks for "
                f"{want_cpu:g} CPU(s) and {want_gpu:g} GPU(s): tasks wait until the autoscaler adds such a node"
            )
        else:
            slots = int(min(cpus // want_cpu, gpus // want_gpu if want_gpu else float("inf")))
            note(f"ray: {cpus:g} CPU(s), {gpus:g} GPU(s) in the cluster: up to {slots} task(s) at a time")

    # -- the loop ------------------------------------------------------------------------------------
    def run(
        self,
        job: DatasetJob,
        cfg: RigConfig,
        fingerprint: str,
        variant: str,
        frames: list[int],
        handle: Callable[[FrameOutcome], bool],
        note: Callable[[str], None],
    ) -> None:
        """Render `frames` on the cluster; `handle` gets each frame's final outcome (generate.FrameExecutor)."""
        ray = import_ray()
        if not self._env:  # driver_variant() not called (direct use): take the variant given
            from .variant import INHERITED_ENV, LLVM_ENV, VARIANT_ENV

            self._env = {
                VARIANT_ENV: variant,
                INHERITED_ENV: variant,
                **({LLVM_ENV: os.environ[LLVM_ENV]} if LLVM_ENV in os.environ else {}),
            }
        started = self._connect(ray)
        try:
            self._check_resources(ray, note)
            self._run(ray, job, cfg, fingerprint, variant, frames, handle, note)
        finally:
            if started:
                ray.shutdown()

    def _run(self, ray, job, cfg, fingerprint, variant, frames, handle, note) -> None:
        from .frame import package_versions

        opts = self.options
        job = replace(job, out=Path(os.path.abspath(job.out)))
        spec = _RunSpec(
            run_id=uuid.uuid4().hex,
            job=job,
            cfg=cfg,
            fingerprint=fingerprint,
            variant=variant,
            versions=package_versions(),
            driver_cwd=os.getcwd(),
            threads=opts.threads_per_task,
            env=dict(self._env),
        )
        spec_ref = ray.put(spec)
        remote = ray.remote(**self.task_options())(_render_frames_task)
        pending: dict[Any, tuple[int, ...]] = {}
        attempts: dict[int, list[_Attempt]] = {f: [] for f in frames}
        crashed = False

        def submit(batch: tuple[int, ...]) -> None:
            name = f"{TASK_NAME}-{batch[0]}" + (f"-{batch[-1]}" if len(batch) > 1 else "")
            pending[remote.options(name=name).remote(spec_ref, batch)] = batch

        def prefix(frame: int) -> str:
            return frame_failure_message(job, frame, "")

        def cancel_all() -> None:
            refs = list(pending)
            for ref in refs:
                ray.cancel(ref, force=True)
            if refs:  # let the killed tasks settle, so that nothing of this run writes after we return
                ray.wait(refs, num_returns=len(refs), timeout=30.0)
            pending.clear()

        def finish(outcome: FrameOutcome) -> bool:
            outcome.attempts = len(attempts[outcome.frame]) + (1 if outcome.ok else 0)
            return handle(outcome)

        for batch in _batches(frames, opts.frames_per_task):
            submit(batch)
        try:
            while pending:
                done, _ = ray.wait(list(pending), num_returns=1)
                for ref in done:
                    batch = pending.pop(ref)
                    lost = "the task returned no outcome for this frame"
                    try:
                        result: _TaskResult = ray.get(ref)
                        where = f"node {result.node} pid {result.pid}"
                        by_frame = {o.frame: o for o in result.outcomes}
                    except Exception as exc:  # the worker or its node died, out of memory, cancelled, ...
                        crashed = True
                        where, by_frame = "unknown node", {}
                        lost = f"{type(exc).__name__}: {_first_line(exc)}"
                    retry: list[int] = []
                    for f in batch:
                        outcome = by_frame.get(f)
                        if outcome is None:
                            # a batch task that died may have finished some of its frames before
                            ok, _ = extras.verify_frame(job.out, f, fingerprint)
                            outcome = FrameOutcome(f, True) if ok else FrameOutcome(f, False, prefix(f) + lost)
                        elif outcome.ok:
                            ok, why = extras.verify_frame(job.out, f, fingerprint)
                            if not ok:
                                outcome = FrameOutcome(
                                    f,
                                    False,
                                    prefix(f) + "the worker wrote it, but it does not "
                                    f"verify on the driver's storage ({why})",
                                    outcome.seconds,
                                )
                        if outcome.ok:
                            if not finish(outcome):
                                cancel_all()
                                return
                            continue
                        cause = outcome.message.removeprefix(prefix(f))
                        attempts[f].append(_Attempt(cause, where))
                        if len(attempts[f]) <= opts.retries:
                            note(
                                f"frame {f}: attempt {len(attempts[f])} of {opts.retries + 1} failed on {where} "
                                f"({_first_line(cause, 200)}); retrying"
                            )
                            retry.append(f)
                        elif not finish(
                            FrameOutcome(f, False, self._final_message(job, f, attempts[f]), outcome.seconds)
                        ):
                            cancel_all()
                            return
                    if retry:
                        submit(tuple(retry))
        except BaseException:  # Ctrl-C, or a bug here: stop the cluster's work on this dataset first
            cancel_all()
            raise
        if crashed:
            # Every task of this run has ended; a killed worker may have left a temporary file (never a
            # final one): delete them now rather than at the next run.
            removed = gen.remove_stale_temporaries(job.out, [job.run_tag])
            if removed:
                note(f"removed {len(removed)} temporary file(s) left by lost workers")

    @staticmethod
    def _final_message(job: DatasetJob, frame: int, attempts: list[_Attempt]) -> str:
        last = attempts[-1]
        text = frame_failure_message(job, frame, f"{last.cause} (on {last.where})")
        n = len(attempts)
        if n == 1:
            return text
        if len({_TMP_NAME.sub(".TMP", a.cause) for a in attempts}) == 1:  # temporary names are random
            return f"{text}; {n} attempts, each failing the same way"
        earlier = "; ".join(
            f"attempt {i + 1}: {_first_line(a.cause, 200)} (on {a.where})" for i, a in enumerate(attempts[:-1])
        )
        return f"{text}; {n} attempts, earlier: {earlier}"


def make_executor(kind: str, options: RayOptions | None = None) -> RayExecutor | None:
    """The one factory of render executors: None for 'local' (frames rendered in this process or its
    `--jobs` workers), a `RayExecutor` for 'ray' (RayExecutorError, a UserError, when Ray is missing)."""
    if kind == "local":
        return None
    if kind != "ray":
        raise RayExecutorError(f"executor: expected 'local' or 'ray', got {kind!r}")
    import_ray()
    return RayExecutor(options or RayOptions())


__all__ = ["RayOptions", "RayExecutor", "RayExecutorError", "import_ray", "make_executor", "INSTALL_HINT", "TASK_NAME"]
