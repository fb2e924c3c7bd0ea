"""The training loop: exact resume, NaN guard, checkpoints, logs, 2-process gloo (with a toy network, so the
loop is tested on its own; tests/omnids/test_training.py runs it on the real OmniDS tiny preset)."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch
from _training_support import ToyDepthNet, make_toy_dataset, toy_config

from omnicore import typed
from omnids.data import OmniFrames
from omnids.engine import (
    CHECKPOINT_FORMAT,
    RunFolderError,
    StepSampler,
    TrainingDiverged,
    read_training_state,
    train,
)
from omnids.tasks import SupervisedTask


@pytest.fixture()
def toy_data(tmp_path):
    make_toy_dataset(tmp_path / "toy", frames=(1, 2, 3, 4))
    return OmniFrames(tmp_path / "toy", "train")


def _run(toy_data, out, steps, resume=False, seed=0, stop_at_step=None, log_every=1, batch_size=2):
    torch.manual_seed(0)
    task = SupervisedTask(ToyDepthNet())
    cfg = toy_config(steps, batch_size=batch_size, log_every=log_every, seed=seed)
    return train(
        task, [toy_data], [1.0], cfg, out, {"test": True}, resume=resume, progress=False, stop_at_step=stop_at_step
    ), task


def test_loss_decreases(toy_data, tmp_path):
    res, _ = _run(toy_data, tmp_path / "run", 12)
    losses = [h["loss"] for h in res.history]
    assert np.mean(losses[-3:]) < np.mean(losses[:3])
    assert (tmp_path / "run/train_log.csv").read_text().count("\n") == 13  # header + 12 steps
    assert (tmp_path / "run/last.pt").is_file() and (tmp_path / "run/run.json").is_file()
    assert any((tmp_path / "run/tb").iterdir())


def test_resume_equals_uninterrupted(toy_data, tmp_path):
    full, task_full = _run(toy_data, tmp_path / "full", 12, log_every=5)
    _run(toy_data, tmp_path / "half", 12, stop_at_step=7, log_every=5)  # interrupted after step 7
    resumed, task_res = _run(toy_data, tmp_path / "half", 12, resume=True, log_every=5)
    for a, b in zip(task_full.model.state_dict().values(), task_res.model.state_dict().values()):
        assert torch.equal(a, b)
    assert [h["loss"] for h in full.history] == [h["loss"] for h in resumed.history]
    assert read_training_state(tmp_path / "half/last.pt")["step"] == 12
    assert "resumed from step 7" in (tmp_path / "half/train.log").read_text()

    def rows(p):  # the CSV minus the wall-clock column
        import csv

        return [{k: v for k, v in r.items() if k != "seconds"} for r in csv.DictReader(open(p))]

    assert rows(tmp_path / "full/train_log.csv") == rows(tmp_path / "half/train_log.csv")
    assert len(rows(tmp_path / "full/train_log.csv")) == 12


def test_resume_with_another_config_is_refused(toy_data, tmp_path):
    _run(toy_data, tmp_path / "run", 6, stop_at_step=3)
    with pytest.raises(RunFolderError, match="batch_size"):
        _run(toy_data, tmp_path / "run", 6, resume=True, batch_size=1)


def test_refuses_to_overwrite_a_run(toy_data, tmp_path):
    _run(toy_data, tmp_path / "run", 2)
    with pytest.raises(RunFolderError, match="--resume"):
        _run(toy_data, tmp_path / "run", 2)


def test_nan_guard_names_step_and_batch(toy_data, tmp_path):
    class NanNet(ToyDepthNet):
        def forward(self, images, invalid, iters=None):
            return [o * float("nan") for o in super().forward(images, invalid, iters)]

    task = SupervisedTask(NanNet())
    cfg = toy_config(3, batch_size=1)
    with pytest.raises(TrainingDiverged, match=r"step 0: loss is nan on batch frames \[\d\]"):
        train(task, [toy_data], [1.0], cfg, tmp_path / "nan", {}, progress=False)


def test_step_sampler_is_stateless():
    a = StepSampler([5, 3], [1.0, 1.0], 2, steps=10, seed=3)
    b = StepSampler([5, 3], [1.0, 1.0], 2, steps=10, seed=3, start_step=6)
    assert list(a)[6:] == list(b)
    r0 = list(StepSampler([5], [1.0], 2, steps=4, seed=0, rank=0, world=2))
    r1 = list(StepSampler([5], [1.0], 2, steps=4, seed=0, rank=1, world=2))
    assert r0 != r1


DDP_SCRIPT = r"""
import torch
from _training_support import ToyDepthNet
from omnicore import typed
from omnids.data import OmniFrames
from omnids.engine import TrainConfig, train
from omnids.tasks import SupervisedTask
import torch.distributed as dist
torch.manual_seed(0)


class Recording(SupervisedTask):
    frames = []

    def loss(self, module, batch, iters):
        self.frames.extend(batch["frame"])
        return super().loss(module, batch, iters)


task = Recording(ToyDepthNet())
res = train(task, [OmniFrames({data!r}, "train")], [1.0], TrainConfig(steps=3, batch_size=1, device="cpu"),
            {out!r}, {{}}, progress=False)
flat = torch.cat([p.detach().flatten() for p in task.model.parameters()])
gathered = [torch.zeros_like(flat) for _ in range(dist.get_world_size())]
dist.all_gather(gathered, flat)
assert all(torch.equal(gathered[0], g) for g in gathered), "ranks disagree"
seen = [None] * dist.get_world_size()
dist.all_gather_object(seen, task.frames)
assert seen[0] != seen[1], "both ranks drew the same samples"
print("RANK_OK", dist.get_rank(), res.step)
dist.destroy_process_group()
"""


@pytest.mark.slow  # two torch processes: ~25 s on 2 shared cores; test_step_sampler_is_stateless covers the ranks' draws
def test_two_process_gloo_run_agrees(toy_data, tmp_path):
    script = tmp_path / "ddp.py"
    script.write_text(DDP_SCRIPT.format(data=str(toy_data.ds.root), out=str(tmp_path / "ddp")))
    env = {
        **os.environ,
        "OMP_NUM_THREADS": "1",
        "PYTHONPATH": os.pathsep.join([str(Path(__file__).parents[1] / "support"), os.environ.get("PYTHONPATH", "")]),
    }
    proc = subprocess.run(
        [sys.executable, "-m", "torch.distributed.run", "--standalone", "--nproc-per-node=2", str(script)],
        capture_output=True,
        text=True,
        timeout=300,
        env=env,
    )
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert proc.stdout.count("RANK_OK") == 2


class _Planted:
    """What an attacker pickles into RUN/last.pt: unpickling it would create the marker file."""

    def __init__(self, marker):
        self.marker = str(marker)

    def __reduce__(self):
        return (open, (self.marker, "w"))


def test_planted_pickle_last_pt_is_refused_without_running(toy_data, tmp_path):
    run = tmp_path / "run"
    run.mkdir()
    marker = tmp_path / "PWNED"
    torch.save({"format": CHECKPOINT_FORMAT, "step": 1, "payload": _Planted(marker)}, run / "last.pt")
    with pytest.raises(Exception, match=r"last\.pt: refused: .*weights_only=True"):
        _run(toy_data, run, 4, resume=True)
    assert not marker.exists()
    import pickle

    (run / "last.pt").write_bytes(pickle.dumps(_Planted(marker)))  # a bare pickle, not a torch zip
    with pytest.raises(Exception, match=r"last\.pt"):
        _run(toy_data, run, 4, resume=True)
    assert not marker.exists()


def test_training_state_is_weights_only_and_plain(toy_data, tmp_path):
    _run(toy_data, tmp_path / "run", 4, stop_at_step=3)
    ckpt = torch.load(tmp_path / "run/last.pt", weights_only=True)  # would raise on any Python object
    assert ckpt["step"] == 3 and ckpt["rng"]["torch"].dtype == torch.uint8
    assert ckpt["train_config"] == typed.to_plain(toy_config(4)) | {"epochs": None}
    from omnids.checkpoint import write_checkpoint

    with pytest.raises(TypeError, match="weights_only"):
        write_checkpoint(tmp_path / "bad.pt", {"path": Path("/x")})
    assert not (tmp_path / "bad.pt").exists()


def test_epochs_resolve_the_step_count(toy_data, tmp_path):
    """3 epochs of the 3 training frames at batch 2: ceil(9 / 2) = 5 steps, recorded in run.json."""
    import json

    torch.manual_seed(0)
    cfg = toy_config(100, epochs=3.0)
    res = train(SupervisedTask(ToyDepthNet()), [toy_data], [1.0], cfg, tmp_path / "run", {}, progress=False)
    assert res.step == 5
    assert json.loads((tmp_path / "run/run.json").read_text())["train_config"]["steps"] == 5


def test_run_folder_that_is_a_file_is_refused(toy_data, tmp_path):
    (tmp_path / "run").write_text("not a folder")
    with pytest.raises(RunFolderError, match="is a file"):
        _run(toy_data, tmp_path / "run", 2)


def test_snapshots_keep_the_exported_model_of_every_kth_step(toy_data, tmp_path):
    """train.snapshot_every=K exports the model after steps K, 2K, ... under RUN/snapshots (learning curves)."""
    import dataclasses

    exported: list[tuple[Path, int]] = []

    class Recording(SupervisedTask):
        def export(self, path, **extra):
            exported.append((Path(path), extra["step"]))
            Path(path).parent.mkdir(parents=True, exist_ok=True)
            Path(path).write_bytes(b"model")

    torch.manual_seed(0)
    cfg = dataclasses.replace(toy_config(7, batch_size=1, log_every=1), snapshot_every=3, ckpt_every=5)
    train(Recording(ToyDepthNet()), [toy_data], [1.0], cfg, tmp_path / "run", {"test": True}, progress=False)
    snaps = sorted(p.name for p in (tmp_path / "run/snapshots").iterdir())
    assert snaps == ["step_000003.pt", "step_000006.pt"]
    assert [s for p, s in exported if p.parent.name == "snapshots"] == [3, 6]
    with pytest.raises(ValueError, match="snapshot_every"):
        dataclasses.replace(cfg, snapshot_every=-1)


def test_threads_are_set_for_the_run_recorded_and_restored(toy_data, tmp_path):
    import json

    from omnids.engine import auto_threads, parse_threads

    before = torch.get_num_threads()
    seen = []

    class Probe(SupervisedTask):
        def loss(self, module, batch, iters):
            seen.append(torch.get_num_threads())
            return super().loss(module, batch, iters)

    def run(threads, **kw):
        torch.manual_seed(0)
        cfg = toy_config(2, threads=threads)
        return train(Probe(ToyDepthNet()), [toy_data], [1.0], cfg, tmp_path / "run", {}, progress=False, **kw)

    run(1, stop_at_step=1)
    assert seen == [1] and torch.get_num_threads() == before
    record = json.loads((tmp_path / "run/run.json").read_text())
    assert record["torch_threads"] == 1 and record["train_config"]["threads"] == 1
    # another thread count may resume the run: it changes the speed, not what is computed
    assert run(2, resume=True).step == 2 and seen == [1, 2] and torch.get_num_threads() == before
    assert 1 <= auto_threads() <= torch.get_num_threads()
    assert parse_threads("3") == 3 and parse_threads("auto") == auto_threads()
    for bad in ("0", "-1", "two"):
        with pytest.raises(ValueError, match="--threads"):
            parse_threads(bad)


def test_schedule_of_logs_validation_snapshots_and_checkpoints():
    """_due: every K-th step of each schedule, and the last step logs, validates and checkpoints (no snapshot)."""
    import dataclasses

    from omnids.engine import _due

    cfg = dataclasses.replace(toy_config(11, log_every=3, ckpt_every=4), val_every=2, snapshot_every=5)
    steps = range(1, 12)
    assert [s for s in steps if _due(cfg, s, True).log] == [3, 6, 9, 11]
    assert [s for s in steps if _due(cfg, s, True).validate] == [2, 4, 6, 8, 10, 11]
    assert [s for s in steps if _due(cfg, s, True).snapshot] == [5, 10]
    assert [s for s in steps if _due(cfg, s, True).checkpoint] == [4, 8, 11]
    assert not any(_due(cfg, s, False).validate for s in steps)  # no validation function
    only_end = dataclasses.replace(cfg, val_every=0, snapshot_every=0)
    assert [s for s in steps if _due(only_end, s, True).validate] == [11]
    assert not any(_due(only_end, s, True).snapshot for s in steps)


def test_compile_runs_the_steps_through_torch_compile_and_saves_the_eager_module(toy_data, tmp_path, monkeypatch):
    """train.compile wraps the module the steps run in torch.compile (here a recorder, so the test does not
    spend minutes compiling; the slow test below compiles for real); checkpoints and snapshots hold the eager
    module's state_dict keys, and a run may switch it on or off when it resumes."""
    compiled = []

    def fake_compile(module, **kw):
        compiled.append(module)

        class Wrapped(torch.nn.Module):  # what torch.compile returns: a module whose state_dict keys differ
            def __init__(self):
                super().__init__()
                self._orig_mod = module

            def forward(self, *a, **k):
                return self._orig_mod(*a, **k)

        return Wrapped()

    monkeypatch.setattr(torch, "compile", fake_compile)

    def run(compile_steps, **kw):
        torch.manual_seed(0)
        task = SupervisedTask(ToyDepthNet())
        cfg = toy_config(4, compile=compile_steps, snapshot_every=2)
        return train(task, [toy_data], [1.0], cfg, tmp_path / "run", {}, progress=False, **kw), task

    run(True, stop_at_step=2)
    assert len(compiled) == 1 and isinstance(compiled[0], ToyDepthNet)
    state = read_training_state(tmp_path / "run/last.pt")
    assert not any(k.startswith("_orig_mod") for k in state["model"])
    assert set(state["model"]) == set(ToyDepthNet().state_dict())
    res, _ = run(False, resume=True)  # switched off on resume: allowed, like train.threads
    assert res.step == 4 and len(compiled) == 1


@pytest.mark.slow
def test_compiled_training_steps_match_eager_ones(toy_data, tmp_path):
    """torch.compile for real (inductor): the same losses as eager steps to float rounding."""
    losses = {}
    for flag in (False, True):
        torch.manual_seed(0)
        res = train(
            SupervisedTask(ToyDepthNet()),
            [toy_data],
            [1.0],
            toy_config(3, compile=flag),
            tmp_path / f"r{flag}",
            {},
            progress=False,
        )
        losses[flag] = [h["loss"] for h in res.history]
    np.testing.assert_allclose(losses[True], losses[False], rtol=1e-3)


class _Recording(SupervisedTask):
    """Records the weights each step starts from (= the weights after the step before) and what each export
    held, writing a stand-in file (the toy network is not an OmniDS, so the real export writes nothing)."""

    def __init__(self, model):
        super().__init__(model)
        self.step_weights: list[dict[str, torch.Tensor]] = []
        self.exports: dict[Path, dict[str, torch.Tensor]] = {}

    def loss(self, module, batch, iters):
        self.step_weights.append({k: v.detach().clone() for k, v in module.state_dict().items()})
        return super().loss(module, batch, iters)

    def export(self, path, **extra):
        self.exports[Path(path)] = {k: v.detach().clone() for k, v in self.model.state_dict().items()}
        Path(path).parent.mkdir(parents=True, exist_ok=True)
        Path(path).write_bytes(b"model")


def _ema_run(toy_data, out, steps, decay, **kw):
    torch.manual_seed(0)
    task = _Recording(ToyDepthNet())
    cfg = toy_config(steps, batch_size=1, ema_decay=decay, snapshot_every=2, ckpt_every=2)
    return train(task, [toy_data], [1.0], cfg, out, {}, progress=False, **kw), task


def test_weight_average_is_the_ema_of_the_trained_weights_and_leaves_them_untouched(toy_data, tmp_path):
    """train.ema_decay: last.pt's `ema` is avg_k = d * avg_(k-1) + (1 - d) * w_k over the weights w_k after each
    step (avg_0 = the start), the EMA snapshots and RUN/model_ema.pt hold it, and the trained weights, losses
    and model.pt are bit for bit those of a run without the average."""
    decay, steps = 0.6, 5
    res, task = _ema_run(toy_data, tmp_path / "ema", steps, decay)
    plain, plain_task = _ema_run(toy_data, tmp_path / "plain", steps, 0.0)
    assert [h["loss"] for h in res.history] == [h["loss"] for h in plain.history]
    for k, v in task.model.state_dict().items():
        assert torch.equal(v, plain_task.model.state_dict()[k])
    weights = [*task.step_weights, task.model.state_dict()]  # w_0 .. w_5
    expected = {k: v.double() for k, v in weights[0].items() if v.is_floating_point()}
    averages = {}
    for step, w in enumerate(weights[1:], start=1):
        expected = {k: decay * a + (1 - decay) * w[k].double() for k, a in expected.items()}
        averages[step] = expected
    state = read_training_state(tmp_path / "ema/last.pt")
    assert state["ema_info"] == {"decay": decay, "start_step": 0}
    assert set(state["ema"]) == {k for k, v in weights[0].items() if v.is_floating_point()}
    for k, v in state["ema"].items():
        torch.testing.assert_close(v.double(), averages[steps][k], rtol=1e-6, atol=1e-7)
        assert not torch.equal(v, task.model.state_dict()[k])  # an average, not the weights
    run = tmp_path / "ema"
    for step in (2, 4):  # the EMA snapshots, beside the trained weights' own
        snap = task.exports[run / f"snapshots/ema/step_{step:06d}.pt"]
        assert torch.equal(
            task.exports[run / f"snapshots/step_{step:06d}.pt"]["conv.weight"], weights[step]["conv.weight"]
        )
        torch.testing.assert_close(snap["conv.weight"].double(), averages[step]["conv.weight"], rtol=1e-6, atol=1e-7)
    torch.testing.assert_close(task.exports[run / "model_ema.pt"]["head.bias"], state["ema"]["head.bias"])
    assert tmp_path / "plain/model_ema.pt" not in plain_task.exports and not (tmp_path / "plain/snapshots/ema").exists()
    for bad in (1.0, -0.1, float("nan")):
        with pytest.raises(ValueError, match="ema_decay"):
            toy_config(2, ema_decay=bad)


def test_weight_average_resumes_exactly_and_may_be_switched_on_at_a_resume(toy_data, tmp_path):
    full, full_task = _ema_run(toy_data, tmp_path / "full", 6, 0.5)
    _ema_run(toy_data, tmp_path / "half", 6, 0.5, stop_at_step=3)
    _ema_run(toy_data, tmp_path / "half", 6, 0.5, resume=True)
    a, b = (read_training_state(tmp_path / f"{n}/last.pt") for n in ("full", "half"))
    assert a["ema_info"] == b["ema_info"] and all(torch.equal(a["ema"][k], b["ema"][k]) for k in a["ema"])
    # a run without the average, resumed with it: the average starts at the resumed step from its weights
    _ema_run(toy_data, tmp_path / "late", 6, 0.0, stop_at_step=4)
    resumed_from = read_training_state(tmp_path / "late/last.pt")["model"]
    _, late = _ema_run(toy_data, tmp_path / "late", 6, 0.5, resume=True)
    c = read_training_state(tmp_path / "late/last.pt")
    assert c["ema_info"] == {"decay": 0.5, "start_step": 4}
    w5, w6 = late.step_weights[1], late.model.state_dict()
    for k, v in c["ema"].items():
        expected = 0.25 * resumed_from[k].double() + 0.25 * w5[k].double() + 0.5 * w6[k].double()
        torch.testing.assert_close(v.double(), expected, rtol=1e-6, atol=1e-7)
    assert torch.equal(c["model"]["conv.weight"], a["model"]["conv.weight"])  # the trained weights: unchanged


def test_a_damaged_weight_average_in_last_pt_is_refused_naming_the_field(toy_data, tmp_path):
    from omnids.checkpoint import CheckpointError, write_checkpoint

    _ema_run(toy_data, tmp_path / "run", 4, 0.5, stop_at_step=2)
    good = read_training_state(tmp_path / "run/last.pt")
    damages = {
        "shape": lambda e: {**e, "conv.weight": torch.zeros(3)},
        "NaN": lambda e: {**e, "head.bias": torch.full_like(e["head.bias"], float("nan"))},
        "dtype": lambda e: {**e, "head.bias": e["head.bias"].double()},
        "missing": lambda e: {k: v for k, v in e.items() if k != "head.bias"},
    }
    for damage in damages.values():
        state = {k: v for k, v in good.items() if k != "weights_sha256"}
        state["ema"] = damage(dict(good["ema"]))
        write_checkpoint(tmp_path / "run/last.pt", state)  # hashes recomputed: the checks, not the hash, refuse
        with pytest.raises(CheckpointError, match=r"last\.pt: field 'ema"):
            _ema_run(toy_data, tmp_path / "run", 4, 0.5, resume=True)
    state = {k: v for k, v in good.items() if k != "weights_sha256"}
    state["ema_info"] = {"decay": 0.5, "start_step": 99}
    write_checkpoint(tmp_path / "run/last.pt", state)
    with pytest.raises(CheckpointError, match="ema_info.start_step"):
        _ema_run(toy_data, tmp_path / "run", 4, 0.5, resume=True)


def test_a_resume_with_other_training_data_is_recorded(toy_data, tmp_path, caplog):
    """run.json and last.pt record every dataset's frames; a resume on other frames goes on (the weights and
    schedule still fit) but warns and appends {step, before, after} to `data_changes`, which later resumes
    carry on."""
    import json

    from omnids.engine import read_training_state

    out = tmp_path / "run"
    _run(toy_data, out, 8, stop_at_step=4)
    rec = json.loads((out / "run.json").read_text())
    root = str((tmp_path / "toy").resolve())
    assert rec["training_data"] == {"datasets": [{"root": root, "frames": list(toy_data.frames)}], "weights": [1.0]}
    assert rec["data_changes"] == []
    fewer = OmniFrames(tmp_path / "toy", list(toy_data.frames[:-1]))
    with caplog.at_level("WARNING", logger="omnids.train"):
        _run(fewer, out, 8, resume=True, stop_at_step=6)
    assert "resumed at step 4 with other training data" in caplog.text
    assert f"toy: {len(toy_data.frames)} -> {len(fewer.frames)} frames" in caplog.text
    changes = json.loads((out / "run.json").read_text())["data_changes"]
    assert [c["step"] for c in changes] == [4]
    assert changes[0]["before"] == rec["training_data"] and changes[0]["after"]["datasets"][0]["frames"] == fewer.frames
    caplog.clear()
    with caplog.at_level("WARNING", logger="omnids.train"):
        _run(fewer, out, 8, resume=True)  # the same data again: nothing new, the earlier change carried on
    assert "other training data" not in caplog.text
    assert read_training_state(out / "last.pt")["record"]["data_changes"] == changes
