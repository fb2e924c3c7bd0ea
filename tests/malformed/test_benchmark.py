"""The omnibench malformed-input corpus: every bad prediction file, results file, compare option and output
path gives exit 2 with one line naming the file or option, no traceback, nothing written (conftest
`user_error`)."""

import json

import numpy as np
import pytest
from _hostile import huge_header_npy, huge_header_tiff, run_cli_bounded

from benchmark.synthetic import write_gt_only_dataset
from omnirig.cli.omnibench import main
from rigsim.dataset import OmniMVSDataset, encode_invdepth_tiff, write_invdepth_tiff
from rigsim.erp import ErpGrid
from rigsim.invdepth import gt_index_and_valid

GRID = ErpGrid.parse("16x64@90")


@pytest.fixture(scope="module")
def ws(tmp_path_factory):
    """A 2-frame dataset, good .npy index predictions and their results (full and legacy protocol)."""
    root = tmp_path_factory.mktemp("malformed")
    write_gt_only_dataset(root / "ds", GRID, {f: np.full(GRID.shape, 0.25, np.float32) for f in (1, 2)})
    ds = OmniMVSDataset.open(root / "ds")
    (root / "pred").mkdir()
    for f in (1, 2):
        gi, _ = gt_index_and_valid(ds.read_gt_invdepth(f, GRID.width), ds.index, erp_height=GRID.height)
        np.save(root / "pred" / f"{f:05d}.npy", gi + np.float32(0.5))
    base = [
        "--data",
        str(root / "ds"),
        "--pred-kind",
        "index",
        "--grid",
        "gt",
        "--no-progress",
        "--no-cache",
        "--regions",
        "latitude",
    ]
    assert main(["score", *base, "--pred", str(root / "pred"), "--out", str(root / "full.json")]) == 0
    assert (
        main(["score", *base, "--pred", str(root / "pred"), "--protocol", "legacy", "--out", str(root / "legacy.json")])
        == 0
    )
    return {
        "root": root,
        "score": ["score", *base[:2], *base[2:]],
        "full": root / "full.json",
        "legacy": root / "legacy.json",
    }


def _tiff_bytes(array: np.ndarray) -> bytes:
    return encode_invdepth_tiff(array)


def _pred_dir(tmp_path, files: dict) -> str:
    d = tmp_path / "p"
    d.mkdir(parents=True)
    for name, content in files.items():
        if isinstance(content, bytes):
            (d / name).write_bytes(content)
        elif name.lower().endswith((".tiff", ".tif")):
            write_invdepth_tiff(d / name, content)
        else:
            np.save(d / name, content, allow_pickle=True)
    return str(d)


def _score(ws, pred, out, *extra):
    return [*ws["score"], "--pred", pred, "--out", str(out), *extra]


good = np.full(GRID.shape, 60.0, np.float32)
PREDICTION_CASES = {
    "three-d": ({"00001.npy": np.zeros((2, 16, 64), np.float32)}, ("00001.npy", "2-D")),
    "integer": ({"00001.npy": np.zeros((16, 64), np.int32)}, ("00001.npy", "floating-point")),
    "both": ({"00001.npy": good, "00001.tiff": good}, ("00001.npy", "00001.tiff")),
    "truncated-npy": ({"00001.npy": b"\x93NUMPY\x01\x00v\x00{'descr': '<f4', 'fortran_order'"}, ("00001.npy",)),
    "pickled-npy": ({"00001.npy": np.array([{"a": 1}], dtype=object)}, ("00001.npy", "cannot read")),
    "garbage-tiff": ({"00001.tiff": b"II*\x00garbage"}, ("00001.tiff",)),
    "png-only": ({"00001.png": b"\x89PNG\r\n\x1a\n", "00002.npy": good}, ("00001.png", "PNG")),
    "wrong-size": ({"00001.npy": np.zeros((8, 32), np.float32), "00002.npy": good}, ("00001.npy", "evaluation grid")),
    # issue 28: names in another spelling or format are refused by name, never silently ignored
    "tif-spelling": ({"00001.tif": good, "00002.npy": good}, ("00001.tif", "rename it to 00001.tiff")),
    "TIFF-upper-case": ({"00001.TIFF": good, "00002.npy": good}, ("00001.TIFF", "rename it to 00001.tiff")),
    "exr": ({"00001.exr": b"v/1\x01", "00002.npy": good}, ("00001.exr", "does not read .exr")),
    "npz": ({"00001.npz": b"PK\x03\x04", "00002.npy": good}, ("00001.npz", "does not read .npz")),
}


@pytest.mark.parametrize("case", sorted(PREDICTION_CASES))
def test_bad_prediction_files(ws, tmp_path, user_error, case):
    files, names = PREDICTION_CASES[case]
    pred = _pred_dir(tmp_path, files)  # "pickled-npy" holds a pickle: np.load(allow_pickle=False) refuses it
    user_error(main, _score(ws, pred, tmp_path / "out" / "r.json"), names=names)


def _npy_bytes(array: np.ndarray) -> bytes:
    import io

    buf = io.BytesIO()
    np.save(buf, array)
    return buf.getvalue()


def test_truncated_and_huge_prediction_files(ws, tmp_path, user_error):
    """Declared sizes are checked before reading: a truncated .npy or TIFF, and headers declaring a
    100000x100000 map (74.5 GiB of float64, 37 GiB of float32), are one-line errors."""
    full = _npy_bytes(good)
    cases = {
        "short": ({"00001.npy": full[: len(full) // 2]}, ("00001.npy", "truncated")),
        "tiff-half": ({"00001.tiff": _tiff_bytes(good)[: len(_tiff_bytes(good)) // 2]}, ("00001.tiff",)),
    }
    for i, (files, names) in enumerate(cases.values()):
        user_error(main, _score(ws, _pred_dir(tmp_path / str(i), files), tmp_path / "out" / "r.json"), names=names)
    big = tmp_path / "big"
    big.mkdir()
    huge_header_npy(big / "00001.npy")
    user_error(main, _score(ws, str(big), tmp_path / "out" / "r.json"), names=("00001.npy", "100000x100000"))
    # under the pixel limit but not the evaluation grid: refused from the header, before 512 MB are read
    huge_header_npy(big / "00001.npy", shape=(8000, 8000))
    user_error(main, _score(ws, str(big), tmp_path / "out" / "r.json"), names=("8000x8000", "evaluation grid"))
    (big / "00001.npy").unlink()
    huge_header_tiff(big / "00001.tiff")
    user_error(main, _score(ws, str(big), tmp_path / "out" / "r.json"), names=("00001.tiff", "100000x100000"))


@pytest.mark.parametrize("kind", ["npy", "tiff"])
def test_huge_prediction_headers_stay_within_memory(ws, tmp_path, kind):
    """Asserted by the harness: `omnibench score` on a 100000x100000 header, in a fresh process limited to
    MEMORY_LIMIT_BYTES of address space, refuses it (exit 2, one line) instead of a MemoryError."""
    pred = tmp_path / "pred"
    pred.mkdir()
    (huge_header_npy if kind == "npy" else huge_header_tiff)(pred / f"00001.{kind}")
    rc, _, err = run_cli_bounded("omnirig.cli.omnibench", _score(ws, str(pred), tmp_path / "out" / "r.json"))
    assert rc == 2, err
    assert "100000x100000" in err and "Traceback" not in err and "MemoryError" not in err
    assert not (tmp_path / "out").exists()


def test_missing_predictions_and_folders(ws, tmp_path, user_error):
    pred = _pred_dir(tmp_path, {"00001.npy": good})
    user_error(main, _score(ws, pred, tmp_path / "r.json", "--frames", "1-2"), names=("no prediction for 1 of 2",))
    user_error(main, _score(ws, str(tmp_path / "nowhere"), tmp_path / "r.json"), names=("nowhere", "does not exist"))


@pytest.mark.parametrize(
    "extra, names",
    [
        (["--grid", "12by40"], ("--grid", "12by40")),
        (["--pred-grid", "huge"], ("--pred-grid",)),
        (["--jobs", "0"], ("--jobs",)),
        (["--regions", "latitude,nonsense"], ("--regions", "nonsense")),
    ],
)
def test_bad_score_options(ws, tmp_path, user_error, extra, names):
    user_error(main, _score(ws, str(ws["root"] / "pred"), tmp_path / "r.json", *extra), names=names)


def test_bad_score_outputs(ws, tmp_path, user_error):
    (tmp_path / "afile").write_text("keep me")
    user_error(main, _score(ws, str(ws["root"] / "pred"), tmp_path / "afile" / "r.json"), names=("afile",))
    (tmp_path / "folder").mkdir()
    user_error(main, _score(ws, str(ws["root"] / "pred"), tmp_path / "folder"), names=("folder", "--out"))
    user_error(main, _score(ws, str(ws["root"] / "pred"), tmp_path / "r.txt"), names=("r.txt", ".json"))
    assert (tmp_path / "afile").read_text() == "keep me"


def _mutated(ws, tmp_path, name, mutate):
    doc = json.loads(ws["full"].read_text())
    mutate(doc)
    p = tmp_path / name
    p.write_text(json.dumps(doc))
    return p


RESULTS_CASES = {
    "per-frame-row": (lambda d: d["per_frame"].__setitem__(0, "frame one"), "per_frame[0]"),
    "per-frame-frame": (lambda d: d["per_frame"][0].__setitem__("frame", "1"), "per_frame[0]"),
    "nan-metric": (lambda d: d["summary"]["legacy"].__setitem__("MAE", float("nan")), "summary.legacy"),
    "text-metric": (lambda d: d["summary"]["pooled"].__setitem__("RMS", "low"), "summary.pooled"),
    "region-count": (lambda d: d["regions"]["latitude"]["labels"][0].pop("count"), "regions.latitude.labels[0]"),
    "frames-list": (lambda d: d["frames"].__setitem__("scored", "1-2"), "frames.scored"),
    "region-row-stats": (lambda d: d["per_frame_regions"][0]["stats"].pop("n_valid"), "per_frame_regions[0]"),
    "schema": (lambda d: d.__setitem__("schema", "omnibench-results/99"), "schema"),
    "protocol": (lambda d: d.__setitem__("protocol", "paper"), "protocol"),
}


@pytest.mark.parametrize("case", sorted(RESULTS_CASES))
def test_bad_results_files(ws, tmp_path, user_error, case):
    mutate, field = RESULTS_CASES[case]
    bad = _mutated(ws, tmp_path, f"{case}.json", mutate)
    msg = user_error(main, ["compare", bad, ws["full"]], names=(f"{case}.json", field))
    assert "field" in msg
    user_error(main, ["report", bad, "--out", tmp_path / "rep"], names=(f"{case}.json", field))
    user_error(main, ["record", bad, "--db", f"sqlite:///{tmp_path / 'h.sqlite'}"], names=(f"{case}.json", field))


def test_rows_copied_from_the_baseline_are_refused_by_compare(ws, tmp_path, user_error):
    """Issue 28: a file whose summary says one thing and whose per-frame rows (copied from the baseline) say
    another passed `--gate significant`; now refused naming the file and the field."""

    def forge(d):
        d["summary"]["frame_mean"]["coverage"] -= 12.0

    bad = _mutated(ws, tmp_path, "forged.json", forge)
    for gate in ("mean", "significant"):
        user_error(
            main, ["compare", bad, ws["full"], "--gate", gate], names=("forged.json", "summary.frame_mean.coverage")
        )


def test_unreadable_results_files(ws, tmp_path, user_error):
    (tmp_path / "broken.json").write_text("{not json")
    user_error(main, ["compare", tmp_path / "broken.json", ws["full"]], names=("broken.json", "not valid JSON"))
    (tmp_path / "list.json").write_text("[1, 2]")
    user_error(main, ["compare", tmp_path / "list.json", ws["full"]], names=("list.json", "JSON object"))
    user_error(main, ["compare", tmp_path / "missing.json", ws["full"]], names=("missing.json",))
    user_error(main, ["compare", ws["full"], tmp_path / "nobase.json"], names=("nobase.json", "--record"))
    user_error(main, ["compare", ws["legacy"], ws["full"]], names=("protocol differs",))


@pytest.mark.parametrize(
    "extra, names",
    [
        (["--tolerance", "nan"], ("--tolerance", "nan")),
        (["--tolerance", "-0.1"], ("--tolerance", "-0.1")),
        (["--rel-tolerance", "inf"], ("--rel-tolerance",)),
        (["--metric-tolerance", "coverage=nan"], ("--metric-tolerance coverage",)),
        (["--metric-tolerance", "MAE=-1"], ("--metric-tolerance MAE",)),
        (["--metric-tolerance", "MAEE=0.1"], ("MAEE", "unknown metric")),
        (["--metric-tolerance", "MAE"], ("--metric-tolerance", "NAME=TOL")),
        (["--resamples", "-5"], ("--resamples",)),
        (["--confidence", "2"], ("--confidence",)),
        (["--min-region-pixels", "-1"], ("--min-region-pixels",)),
        (["--seed", "-1"], ("--seed", "-1")),  # issue 28: used to be a traceback
    ],
)
def test_bad_compare_options(ws, tmp_path, user_error, extra, names):
    user_error(main, ["compare", ws["full"], ws["full"], *extra], names=names)


def test_report_out_on_an_existing_file(ws, tmp_path, user_error):
    (tmp_path / "index.html").write_text("someone's page")
    user_error(main, ["report", ws["full"], "--out", tmp_path / "index.html"], names=("index.html", "--out"))
    assert (tmp_path / "index.html").read_text() == "someone's page"
    user_error(main, ["report", ws["full"], "--out", tmp_path / "r", "--frames", "x-y"], names=("x-y",))


def test_bad_history_inputs(ws, tmp_path, user_error):
    user_error(main, ["record", ws["full"], "--db", "not a url"], names=("--db", "not a url"))
    user_error(main, ["record", ws["full"], "--db", "nosuchdialect://host/db"], names=("--db",))
    user_error(main, ["history", "--db", f"sqlite:///{tmp_path / 'none.sqlite'}"], names=("none.sqlite",))
    user_error(main, ["history", "--metric", "MAEE"], names=("--metric", "MAEE"))
    user_error(main, ["history", "--region", "latitude"], names=("--region", "SET=LABEL"))


def _damaged_db(ws, tmp_path, how: str):
    path = tmp_path / "db" / "h.sqlite"
    for _ in range(4):
        assert main(["record", str(ws["full"]), "--db", f"sqlite:///{path}"]) == 0
    data = bytearray(path.read_bytes())
    if how == "garbage":
        data = bytearray(b"this is not a database at all " * 200)
    elif how == "truncated":
        data = data[: len(data) // 2]
    else:  # page-damaged: page 3 onwards overwritten, the header intact
        page = int.from_bytes(data[16:18], "big")
        data[2 * page : 4 * page] = b"\xa5" * (2 * page)
    path.write_bytes(bytes(data))
    return path


@pytest.mark.parametrize("how", ["garbage", "truncated", "page-damaged"])
def test_damaged_history_database(ws, tmp_path, user_error, capsys, monkeypatch, how):
    """Issue 28: a corrupt, truncated or page-damaged database is one line naming it for record and history,
    and `omnibench report` (whose history section is optional) still writes its report."""
    path = _damaged_db(ws, tmp_path, how)
    capsys.readouterr()
    url = f"sqlite:///{path}"
    user_error(main, ["history", "--db", url], names=("h.sqlite", "database"), may_write=("db",))
    user_error(main, ["record", ws["full"], "--db", url], names=("h.sqlite", "database"), may_write=("db",))
    monkeypatch.setenv("OMNIBENCH_DB", url)  # the default database of report
    assert main(["report", str(ws["full"]), "--out", str(tmp_path / "rep")]) == 0
    assert (tmp_path / "rep" / "index.html").is_file()


def test_bad_tag_is_refused(ws, tmp_path, user_error):
    db = f"sqlite:///{tmp_path / 'db' / 'h.sqlite'}"
    user_error(main, ["record", ws["full"], "--db", db, "--tag", "a\x1b[2Jb"], names=("--tag",), may_write=("db",))


def test_report_refuses_a_bad_dataset_or_predictions_folder(ws, tmp_path, user_error):
    """A --data or --pred folder the user names must exist: a report without frame images and exit 0 hid the typo."""
    user_error(
        main, ["report", ws["full"], "--out", tmp_path / "r", "--data", tmp_path / "nope"], names=("nope", "dataset")
    )
    user_error(
        main, ["report", ws["full"], "--out", tmp_path / "r", "--pred", tmp_path / "gone"], names=("gone", "--pred")
    )


def test_report_history_command_is_shell_quoted(ws, tmp_path):
    """The copy-paste history command of the report survives a database path with spaces and shell characters."""
    import hashlib
    import shlex

    from benchmark.history import History
    from benchmark.report import history_section
    from benchmark.results import Results

    folder = tmp_path / "my db; echo PWNED $(id)"
    folder.mkdir()
    url = f"sqlite:///{folder / 'h.sqlite'}"
    assert main(["record", str(ws["full"]), "--db", url]) == 0
    section = history_section(Results.read(ws["full"]), ws["full"].read_bytes(), url)
    assert section is not None
    argv = shlex.split(section["command"])
    assert argv[:3] == ["omnibench", "history", "--db"] and argv[-2:] == ["--metric", "MAE"] and len(argv) == 8
    with History(argv[3], create=False) as h:  # the quoted --db opens the database that holds the run
        assert h.find(hashlib.sha256(ws["full"].read_bytes()).hexdigest())


# -- issue 28: `omnibench robustness` options refused before anything is written; temporaries of a killed cell --
@pytest.mark.parametrize(
    "extra, names",
    [
        (["--seed", "-1"], ["--seed"]),
        (["--device", "bogus"], ["--device", "bogus"]),
        (["--device", "cuda:7"], ["--device", "cuda:7"]),
    ],
    ids=["seed-negative", "device-bogus", "device-cuda-7"],
)
def test_robustness_options(tmp_path, user_error, extra, names):
    import torch

    if "cuda:7" in extra and torch.cuda.device_count() > 7:
        pytest.skip("this machine has a CUDA GPU 7")
    argv = ["robustness", "--data", tmp_path / "ds", "--method", "sweep", "--no-progress"]
    user_error(main, [*argv, *extra, "--out", tmp_path / "rob"], names=names)
    assert not (tmp_path / "rob").exists()


def test_robustness_out_that_is_a_file(tmp_path, user_error):
    f = tmp_path / "notes.txt"
    f.write_text("mine")
    argv = ["robustness", "--data", tmp_path / "ds", "--method", "sweep", "--out", f]
    user_error(main, argv, names=[str(f), "is a file"])
    assert f.read_text() == "mine"


def test_temporaries_of_a_killed_cell_are_removed_before_it_is_rebuilt(tmp_path):
    """A run killed (SIGKILL) while it wrote a cell leaves `.NAME.*.tmp` files of atomic_write_bytes; the next
    build of that cell deletes them (and nothing else)."""
    from omnirig.robustness import remove_cell_temporaries

    cell = tmp_path / "data" / "noise" / "s3"
    (cell / "cam1").mkdir(parents=True)
    stale = [cell / "cam1" / ".0001.png.k2j3h.tmp", cell / ".config.yaml.x1.tmp"]
    for p in stale:
        p.write_bytes(b"half")
    kept = [cell / "cam1" / "0001.png", cell / "notes.tmp"]
    for p in kept:
        p.write_bytes(b"whole")
    assert sorted(remove_cell_temporaries(cell)) == sorted(stale)
    assert all(p.exists() for p in kept) and not any(p.exists() for p in stale)
    assert remove_cell_temporaries(tmp_path / "missing") == []
