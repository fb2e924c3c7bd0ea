"""Faults during `rigsim render`: simultaneous starters, kill -9, SIGTERM and a full disk.

Each interrupted render is resumed by rerunning the same command and must end with exactly the bytes of
an uninterrupted run (and no temporary or bookkeeping file left). The lock is an OS lock on the dataset
folder: of many processes starting at the same instant exactly one gets it, and it goes with its holder.
"""

from __future__ import annotations

import errno
import multiprocessing as mp
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from _lock_support import hold_lock_then_wait, lock_contender
from tiny_render import TINY_RENDER
from tree_hash import tree_sha256

from omnirig.cli.rigsim import main
from rigsim.dataset import DatasetLock

RUNS_FILE = "rigsim_gt/.rigsim-runs"

pytestmark = pytest.mark.render

REPO = Path(__file__).resolve().parents[3]
ARGS = ["render", *TINY_RENDER]
# the signal tests interrupt the render once frame 1 is written: 11 frames more (about 0.2 s each without the
# denoiser) keep it running for 2 s or more, so the signal finds it running also on a busy machine
FRAMES = "1-12"


_hashes = tree_sha256  # every file's SHA-256 (tests/support/tree_hash.py)


@pytest.fixture(scope="module")
def reference(tmp_path_factory) -> dict[str, str]:
    """The uninterrupted run of FRAMES (in this process)."""
    out = tmp_path_factory.mktemp("ref") / "ds"
    assert main([*ARGS, "--frames", FRAMES, "--out", str(out)]) == 0
    return _hashes(out)


def _start(out: Path) -> subprocess.Popen:
    env = {**os.environ, "PYTHONPATH": str(REPO) + os.pathsep + os.environ.get("PYTHONPATH", "")}
    return subprocess.Popen(
        [sys.executable, "-m", "omnirig.cli.rigsim", *ARGS, "--frames", FRAMES, "--out", str(out)],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env=env,
    )


def _wait_for_frame(proc: subprocess.Popen, out: Path, frame: int, timeout_s: float = 240.0) -> None:
    record = out / "rigsim_gt" / "frames" / f"{frame:05d}.json"
    t0 = time.monotonic()
    while not record.exists():
        if proc.poll() is not None:
            pytest.fail(f"render ended (exit {proc.returncode}) before frame {frame}: {proc.stderr.read()}")
        if time.monotonic() - t0 > timeout_s:
            proc.kill()
            pytest.fail(f"frame {frame} not rendered within {timeout_s} s")
        time.sleep(0.02)


def _resume_and_compare(out: Path, reference: dict[str, str]) -> None:
    assert main([*ARGS, "--frames", FRAMES, "--out", str(out)]) == 0
    got = _hashes(out)
    assert not [k for k in got if k.endswith(".tmp")]
    assert RUNS_FILE not in got
    assert got == reference


def test_kill_9_during_render_resumes_to_the_same_bytes(tmp_path, reference):
    out = tmp_path / "ds"
    proc = _start(out)
    _wait_for_frame(proc, out, 1)
    proc.send_signal(signal.SIGKILL)
    proc.wait(timeout=60)
    assert proc.returncode == -signal.SIGKILL
    assert (out / RUNS_FILE).is_file(), "the run's tag must be recorded before it writes"
    _resume_and_compare(out, reference)


def test_sigterm_is_handled_like_ctrl_c_and_resumes(tmp_path, reference):
    out = tmp_path / "ds"
    proc = _start(out)
    _wait_for_frame(proc, out, 1)
    proc.send_signal(signal.SIGTERM)
    out_text, err = proc.communicate(timeout=120)
    assert proc.returncode == 130, err
    assert "interrupted" in out_text + err and "Traceback" not in err
    assert not list(out.rglob("*.tmp")), "SIGTERM left a temporary file"
    _resume_and_compare(out, reference)


def test_full_disk_during_frames_then_resume(tmp_path, reference, monkeypatch, capsys):
    """ENOSPC from fsync (as a full disk gives) on the 30th file: that frame fails, nothing half-written."""
    out = tmp_path / "ds"
    real_fsync = os.fsync
    calls = {"n": 0}

    def full_disk_fsync(fd):
        calls["n"] += 1
        if calls["n"] == 30:
            raise OSError(errno.ENOSPC, "No space left on device")
        return real_fsync(fd)

    monkeypatch.setattr(os, "fsync", full_disk_fsync)
    rc = main([*ARGS, "--frames", FRAMES, "--out", str(out)])
    monkeypatch.setattr(os, "fsync", real_fsync)
    err = capsys.readouterr().err
    assert rc == 1 and "No space left on device" in err and "Traceback" not in err
    assert not list(out.rglob("*.tmp"))
    _resume_and_compare(out, reference)


def test_full_disk_while_writing_config_and_masks(tmp_path, reference, monkeypatch, capsys):
    out = tmp_path / "ds"
    real_fsync = os.fsync
    calls = {"n": 0}

    def full_disk_fsync(fd):  # the run's tag (the first write) still fits; config.yaml does not
        calls["n"] += 1
        if calls["n"] == 1:
            return real_fsync(fd)
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(os, "fsync", full_disk_fsync)
    rc = main([*ARGS, "--frames", FRAMES, "--out", str(out)])
    monkeypatch.setattr(os, "fsync", real_fsync)
    lines = [ln for ln in capsys.readouterr().err.splitlines() if "error" in ln]
    assert rc == 2 and len(lines) == 1 and "config.yaml" in lines[0] and "No space left" in lines[0]
    assert not list(out.rglob("*.tmp")) and not (out / "config.yaml").exists() and not (out / RUNS_FILE).exists()
    _resume_and_compare(out, reference)


# --------------------------------------------------------------------------------------------------
# The lock
# --------------------------------------------------------------------------------------------------
@pytest.mark.parametrize("trials, n", [(30, 4), pytest.param(200, 8, marks=pytest.mark.slow)])
def test_many_simultaneous_starters_exactly_one_proceeds(tmp_path, trials, n):
    for t in range(trials):
        (tmp_path / f"t{t}").mkdir()
    ctx = mp.get_context("spawn")
    start, done, results = ctx.Barrier(n), ctx.Barrier(n), ctx.Queue()
    procs = [ctx.Process(target=lock_contender, args=(str(tmp_path), trials, start, done, results)) for _ in range(n)]
    for p in procs:
        p.start()
    got: dict[int, int] = {}
    for _ in range(trials * n):
        t, ok = results.get(timeout=120)
        got[t] = got.get(t, 0) + int(ok)
    for p in procs:
        p.join(timeout=60)
    assert got == {t: 1 for t in range(trials)}


def test_the_lock_goes_with_its_holder_and_a_second_render_is_refused(tmp_path, capsys):
    out = tmp_path / "ds"
    out.mkdir()
    ctx = mp.get_context("spawn")
    ready = ctx.Event()
    holder = ctx.Process(target=hold_lock_then_wait, args=(str(out), ready))
    holder.start()
    assert ready.wait(60)
    rc = main([*ARGS, "--frames", "1", "--out", str(out)])
    err = capsys.readouterr().err
    assert rc == 2 and "another `rigsim render`" in err and not any(out.iterdir())
    os.kill(holder.pid, signal.SIGKILL)
    holder.join(timeout=30)
    with DatasetLock(out):  # no stale lock after kill -9
        pass


def test_only_recorded_temporaries_are_removed(tmp_path):
    """A user's file that looks like a temporary is never touched; ours (tagged, recorded) are removed."""
    from rigsim.render.generate import RUNS_FILE as runs_file
    from rigsim.render.generate import record_run_tag, remove_stale_temporaries

    assert runs_file == RUNS_FILE
    out = tmp_path / "ds"
    (out / "cam1").mkdir(parents=True)
    users = [out / ".report.Ab3xY9qZ.tmp", out / "cam1" / ".0001.png.abcdefgh.tmp"]
    tag = "0123456789abcdef"
    ours = out / "cam1" / f".0002.png.k2j4h5g6.{tag}.tmp"
    other_tag = out / "cam1" / ".0003.png.k2j4h5g6.fedcba9876543210.tmp"
    for p in [*users, ours, other_tag]:
        p.write_bytes(b"x")
    record_run_tag(out, tag)
    assert remove_stale_temporaries(out) == [ours]
    assert all(p.exists() for p in [*users, other_tag]) and not ours.exists()
