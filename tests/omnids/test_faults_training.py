"""Faults during training: SIGTERM, SIGINT, kill -9 and a full disk leave a usable checkpoint, and the
resumed run ends with the same weights, losses and CSV log as an uninterrupted one (toy network, so each
case takes seconds; the child process runs tests/support/_training_support.py)."""

from __future__ import annotations

import csv
import errno
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import _training_support as support
import pytest
import torch

from omnids.checkpoint import CheckpointWriteError
from omnids.engine import read_training_state

STEPS = 12
SUPPORT = Path(support.__file__)


@pytest.fixture(scope="module")
def toy_root(tmp_path_factory):
    root = tmp_path_factory.mktemp("faults") / "toy"
    support.make_toy_dataset(root, frames=(1, 2, 3, 4))
    return root


@pytest.fixture(scope="module")
def reference(toy_root, tmp_path_factory):
    """The uninterrupted run, in this process with one thread (as the child runs)."""
    out = tmp_path_factory.mktemp("faults") / "reference"
    _in_process([str(toy_root), str(out), str(STEPS)])
    return out


def _in_process(argv: list[str]) -> int:
    threads = torch.get_num_threads()
    try:
        return support.main(argv)
    finally:
        torch.set_num_threads(threads)


def _rows(run: Path) -> list[dict[str, str]]:
    """The CSV log minus the wall-clock column."""
    with open(run / "train_log.csv", newline="") as f:
        return [{k: v for k, v in r.items() if k != "seconds"} for r in csv.DictReader(f)]


def _assert_same_run(a: Path, b: Path) -> None:
    ca, cb = read_training_state(a / "last.pt"), read_training_state(b / "last.pt")
    assert ca["step"] == cb["step"] == STEPS
    assert ca["model"].keys() == cb["model"].keys()
    for k in ca["model"]:
        assert torch.equal(ca["model"][k], cb["model"][k]), k
    assert [h["loss"] for h in ca["history"]] == [h["loss"] for h in cb["history"]]
    assert _rows(a) == _rows(b) and len(_rows(a)) == STEPS


def _start_child(toy_root: Path, out: Path) -> subprocess.Popen:
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    return subprocess.Popen(
        [sys.executable, str(SUPPORT), str(toy_root), str(out), str(STEPS), "--sleep", "0.4"],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env=env,
    )


def _wait_for_rows(proc: subprocess.Popen, out: Path, rows: int, timeout_s: float = 120.0) -> None:
    t0 = time.monotonic()
    while time.monotonic() - t0 < timeout_s:
        if proc.poll() is not None:
            pytest.fail(f"the child ended early ({proc.returncode}): {proc.stderr.read()[-2000:]}")
        log = out / "train_log.csv"
        if log.is_file() and log.read_text().count("\n") >= rows + 1:
            return
        time.sleep(0.05)
    proc.kill()
    pytest.fail("the child made no progress")


@pytest.mark.parametrize("signum", [signal.SIGTERM, signal.SIGINT], ids=["SIGTERM", "SIGINT"])
def test_signal_writes_a_checkpoint_and_resume_is_exact(signum, toy_root, reference, tmp_path):
    out = tmp_path / "run"
    proc = _start_child(toy_root, out)
    _wait_for_rows(proc, out, 4)
    proc.send_signal(signum)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 128 + signum, err[-2000:]
    stopped = read_training_state(out / "last.pt")["step"]
    assert 4 <= stopped < STEPS  # the step it was in when the signal came, not the last periodic one
    assert f"stopped by {signal.Signals(signum).name} after step {stopped}" in (out / "train.log").read_text()
    assert _in_process([str(toy_root), str(out), str(STEPS), "--resume"]) == 0
    assert f"resumed from step {stopped}" in (out / "train.log").read_text()
    _assert_same_run(reference, out)


def test_kill_9_keeps_the_previous_checkpoint_and_resume_is_exact(toy_root, reference, tmp_path):
    out = tmp_path / "run"
    proc = _start_child(toy_root, out)
    _wait_for_rows(proc, out, 5)
    proc.kill()  # SIGKILL: no handler runs
    proc.communicate(timeout=60)
    assert proc.returncode == -signal.SIGKILL
    state = read_training_state(out / "last.pt")  # whole and readable: atomic writes
    assert state["step"] in (3, 6, 9)
    assert _in_process([str(toy_root), str(out), str(STEPS), "--resume"]) == 0
    _assert_same_run(reference, out)


class _FullDiskOs:
    """omnicore.files' `os`, except that writing the Nth temporary file whose name holds `name` (default
    last.pt's) fails half-way with ENOSPC (as a full disk does)."""

    def __init__(self, fail_at: int, name: str = ".last.pt.") -> None:
        self.count, self.fail_at, self.name = 0, fail_at, name

    def __getattr__(self, name):
        return getattr(os, name)

    def fdopen(self, fd, mode="r", *args, **kw):
        f = os.fdopen(fd, mode, *args, **kw)
        if self.name not in os.readlink(f"/proc/self/fd/{fd}"):
            return f
        self.count += 1
        if self.count != self.fail_at:
            return f
        real_write = f.write

        def write(data):
            real_write(data[: len(data) // 2])
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))

        f.write = write
        return f


@pytest.mark.skipif(not Path("/proc/self/fd").is_dir(), reason="needs /proc to name the file being written")
def test_full_disk_keeps_the_previous_checkpoint_and_resume_is_exact(toy_root, reference, tmp_path, monkeypatch):
    import omnicore.files

    out = tmp_path / "run"
    monkeypatch.setattr(omnicore.files, "os", _FullDiskOs(fail_at=2))  # the checkpoint of step 6
    with pytest.raises(CheckpointWriteError, match=r"last\.pt.*No space left on device.*previous checkpoint"):
        _in_process([str(toy_root), str(out), str(STEPS)])
    monkeypatch.undo()
    assert read_training_state(out / "last.pt")["step"] == 3
    assert not [p.name for p in out.iterdir() if p.name.endswith(".tmp")]
    assert _in_process([str(toy_root), str(out), str(STEPS), "--resume"]) == 0
    _assert_same_run(reference, out)


def test_cli_exit_status_after_a_signal_and_for_a_bug(monkeypatch, capsys, tmp_path):
    """`omnids train` exits 128 + signal with one line after a stop by a signal; a bug (not a UserError)
    keeps its traceback instead of becoming an exit-2 message."""
    from omnids import run
    from omnids.engine import TrainingInterrupted
    from omnirig.cli import omnids as cli

    def stopped(*args, **kw):
        raise TrainingInterrupted(signal.SIGTERM, 5, tmp_path / "run/last.pt")

    monkeypatch.setattr(run, "run_train", stopped)
    argv = ["train", "--data", str(tmp_path), "--out", str(tmp_path / "run")]
    assert cli.main(argv) == 143
    err = capsys.readouterr().err.strip().splitlines()
    assert err == [
        f"omnids train: stopped by SIGTERM after step 5; checkpoint {tmp_path}/run/last.pt (continue with --resume)"
    ]

    def bug(*args, **kw):
        raise ValueError("an internal inconsistency")

    monkeypatch.setattr(run, "run_train", bug)
    with pytest.raises(ValueError, match="internal inconsistency"):
        cli.main(argv)


def _snapshot_run(toy_root: Path, out: Path, resume: bool = False) -> None:
    """STEPS toy steps with a snapshot every 3 steps; the toy task's export writes the model's weights
    through omnids.checkpoint (ToyDepthNet is no OmniDS, so SupervisedTask.export would write nothing)."""
    from omnids.checkpoint import write_checkpoint
    from omnids.data import OmniFrames
    from omnids.engine import train

    task = support.toy_task()
    task.export = lambda path, step, record: write_checkpoint(path, {"step": step, "model": task.model.state_dict()})
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        cfg = support.toy_config(STEPS, snapshot_every=3)
        train(task, [OmniFrames(toy_root, "train")], [1.0], cfg, out, {"test": True}, resume=resume, progress=False)
    finally:
        torch.set_num_threads(threads)


@pytest.mark.skipif(not Path("/proc/self/fd").is_dir(), reason="needs /proc to name the file being written")
def test_full_disk_during_a_snapshot_is_redone_on_resume(toy_root, reference, tmp_path, monkeypatch):
    """Issue 28: the disk fills while the snapshot of step 6 is written; --resume writes that snapshot (the
    step's checkpoint was not written, so the step is redone) and the run equals an uninterrupted one."""
    import omnicore.files

    uninterrupted = tmp_path / "uninterrupted"
    _snapshot_run(toy_root, uninterrupted)
    out = tmp_path / "run"
    monkeypatch.setattr(omnicore.files, "os", _FullDiskOs(fail_at=2, name=".step_"))  # step_000006.pt
    with pytest.raises(CheckpointWriteError, match=r"step_000006\.pt.*No space left on device"):
        _snapshot_run(toy_root, out)
    monkeypatch.undo()
    assert sorted(p.name for p in (out / "snapshots").iterdir()) == ["step_000003.pt"]
    assert read_training_state(out / "last.pt")["step"] == 3
    _snapshot_run(toy_root, out, resume=True)
    snaps = ["step_000003.pt", "step_000006.pt", "step_000009.pt", "step_000012.pt"]
    assert sorted(p.name for p in (out / "snapshots").iterdir()) == snaps
    for name in snaps:  # every snapshot holds the weights of the uninterrupted run at that step
        a = torch.load(out / "snapshots" / name, weights_only=True)
        b = torch.load(uninterrupted / "snapshots" / name, weights_only=True)
        assert a["step"] == b["step"] and all(torch.equal(a["model"][k], b["model"][k]) for k in b["model"]), name
    _assert_same_run(reference, out)
