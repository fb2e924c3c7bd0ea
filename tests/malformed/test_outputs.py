"""No command writes into a dataset it was not asked to write (issue 28): every --out in or below a folder holding
a dataset (config.yaml with the OmniMVS layout or a `rigsim:` section) is refused with one line naming the
dataset, before anything is read or written; `rigsim render` and `rigsim masks` write their own dataset into
--out and refuse only a parent folder holding another one."""

from __future__ import annotations

from pathlib import Path

import pytest
import yaml

from benchmark.history import History
from omnirig import demo, robustness, study
from omnirig.cli import omnibench, omnids, rigsim
from rigsim import DatasetWriter, load_rig
from rigsim.dataset import InsideDatasetError, dataset_kind, refuse_inside_dataset


def _dataset(root: Path, rigsim_section: bool = False) -> Path:
    """A dataset folder someone cares about: config.yaml (OmniMVS layout), a mask and a ground-truth file."""
    cfg = load_rig("omnimvs-urban")
    DatasetWriter(root, cfg).write_config()
    if rigsim_section:
        doc = yaml.safe_load((root / "config.yaml").read_text())
        doc["rigsim"] = {"scene": "things"}
        (root / "config.yaml").write_text(yaml.safe_dump(doc))
    (root / "omnidepth_gt_640").mkdir()
    (root / "omnidepth_gt_640" / "00001.tiff").write_bytes(b"ground truth nobody may overwrite")
    return root


# (CLI, argv with {out} for the refused --out, {mine} for a dataset the command is asked to read)
COMMANDS = {
    "omnids train": (omnids.main, ["train", "--config", "tiny", "--data", "{mine}", "--out", "{out}"]),
    "omnids distill": (omnids.main, ["distill", "--teacher", "t.pt", "--data", "{mine}", "--out", "{out}"]),
    "omnids predict": (omnids.main, ["predict", "--method", "sweep", "--data", "{mine}", "--out", "{out}"]),
    "omnids eval": (omnids.main, ["eval", "--method", "sweep", "--data", "{mine}", "--out", "{out}"]),
    "omnids export": (omnids.main, ["export", "--rig", "omnimvs-urban", "--out", "{out}/model.onnx"]),
    "omnids demo": (omnids.main, ["demo", "--out", "{out}"]),
    "omnibench score": (omnibench.main, ["score", "--data", "{mine}", "--pred", "{mine}", "--out", "{out}/r.json"]),
    "omnibench report": (omnibench.main, ["report", "results.json", "--out", "{out}"]),
    "omnibench regions": (omnibench.main, ["regions", "--data", "{mine}", "--out", "{out}"]),
    "omnibench robustness": (omnibench.main, ["robustness", "--data", "{mine}", "--out", "{out}"]),
    "omnibench history": (omnibench.main, ["history", "--out", "{out}"]),
    "rigsim masks": (rigsim.main, ["masks", "omnimvs-urban", "--out", "{out}"]),
    "rigsim preview": (rigsim.main, ["preview", "--scene", "things", "--rig", "omnimvs-urban", "--out", "{out}/p.png"]),
    "rigsim study": (rigsim.main, ["study", "--rig", "omnimvs-urban", "--scene", "things", "--out", "{out}"]),
    # the workflows' own entry points (python -m omnirig.demo|study|robustness)
    "omnirig.demo": (demo.main, ["--out", "{out}"]),
    "omnirig.study": (study.main, ["--rig", "omnimvs-urban", "--scene", "things", "--out", "{out}"]),
    "omnirig.robustness": (robustness.main, ["--data", "{mine}", "--out", "{out}"]),
    "rigsim render": (
        rigsim.main,
        ["render", "--scene", "things", "--rig", "omnimvs-urban", "--frames", "1", "--out", "{out}"],
    ),
}


@pytest.mark.parametrize("where", ["gt", "root", "below"])
@pytest.mark.parametrize("command", sorted(COMMANDS))
def test_out_inside_another_dataset_is_refused(command, where, tmp_path, user_error, monkeypatch):
    mine = _dataset(tmp_path / "mine")
    victim = _dataset(tmp_path / "victim", rigsim_section=where == "below")
    out = {"gt": victim / "omnidepth_gt_640", "root": victim, "below": victim / "runs" / "new"}[where]
    if command in ("rigsim render", "rigsim masks") and where == "root":
        out = victim / "cam1"  # --out itself is theirs to write; a parent holding a dataset is not
    monkeypatch.chdir(tmp_path)
    main, argv = COMMANDS[command]
    argv = [a.format(out=out, mine=mine) for a in argv]
    msg = user_error(main, argv, names=("--out", str(victim.resolve()), "dataset"))
    assert "config.yaml" in msg
    assert (victim / "omnidepth_gt_640" / "00001.tiff").read_bytes() == b"ground truth nobody may overwrite"
    assert not (tmp_path / "victim" / "runs").exists()


def test_symlink_into_a_dataset_is_inside_it(tmp_path, user_error):
    victim = _dataset(tmp_path / "victim")
    (tmp_path / "link").symlink_to(victim / "omnidepth_gt_640")
    user_error(omnibench.main, ["history", "--out", tmp_path / "link"], names=("--out", "victim"))


def test_dataset_kind_tells_datasets_from_other_config_files(tmp_path):
    assert dataset_kind(_dataset(tmp_path / "omnimvs")) == "an OmniMVS dataset"
    assert dataset_kind(_dataset(tmp_path / "ours", rigsim_section=True)) == "a rigsim dataset"
    run = tmp_path / "run"  # a training run folder: its config.yaml is the resolved model config
    run.mkdir()
    (run / "config.yaml").write_text("version: 2\nencoder: {channels: 32}\ntrain: {steps: 10}\n")
    assert dataset_kind(run) is None
    broken = tmp_path / "broken"  # a damaged config.yaml beside the layout's folders is still a dataset
    (broken / "cam1").mkdir(parents=True)
    (broken / "config.yaml").write_text("cameras: [unclosed\n")
    assert dataset_kind(broken) == "a dataset (unreadable config.yaml)"
    (tmp_path / "notes").mkdir()
    (tmp_path / "notes" / "config.yaml").write_text("key: [unclosed\n")
    assert dataset_kind(tmp_path / "notes") is None
    refuse_inside_dataset(run / "predictions")  # not a dataset: allowed
    refuse_inside_dataset(tmp_path / "notes" / "x")


def test_allowed_outputs_still_work(tmp_path, capsys):
    ds = _dataset(tmp_path / "ds")
    refuse_inside_dataset(tmp_path / "pred")  # beside a dataset: fine
    refuse_inside_dataset(ds, allow=ds)  # rigsim render into its own dataset folder
    with pytest.raises(InsideDatasetError, match="lies inside an OmniMVS dataset"):
        refuse_inside_dataset(ds / "sub", allow=ds / "sub")  # ... but not below another one
    with pytest.raises(InsideDatasetError, match="is the folder of an OmniMVS dataset"):
        refuse_inside_dataset(ds)
    # rigsim masks writes config.yaml and the masks; writing them again into its own folder is allowed
    out = tmp_path / "masks"
    small = ["masks", "omnimvs-urban", "--scale", "0.125", "--erp", "40x80", "--out", str(out)]
    assert rigsim.main(small) == 0
    assert dataset_kind(out) == "an OmniMVS dataset"
    assert rigsim.main([*small, "--force"]) == 0
    # omnibench history --out beside the dataset (an empty results database: no plot, exit 0)
    with History(None, create=True):
        pass
    assert omnibench.main(["history", "--out", str(tmp_path / "trend")]) == 0
    assert "no plot" in capsys.readouterr().out
