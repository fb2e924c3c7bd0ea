"""omnibench record/history: SQLite round trip, provenance, concurrent writers, schema versions, PostgreSQL."""

import hashlib
import json
import multiprocessing
import os
import shutil
import socket
import subprocess
import tempfile
import time
from pathlib import Path

import numpy as np
import pytest

from benchmark.evaluate import score_predictions
from benchmark.history import SCHEMA_VERSION, History, HistoryError, record_results
from benchmark.regions import RegionConfig
from benchmark.results import Results
from benchmark.synthetic import write_gt_only_dataset
from omnirig.cli.omnibench import main
from rigsim.dataset import OmniMVSDataset
from rigsim.erp import ErpGrid
from rigsim.invdepth import gt_index_and_valid

GRID = ErpGrid.parse("16x64@90")


@pytest.fixture(scope="module")
def results(tmp_path_factory):
    """Two results files (sigma 1 and 3 index noise) of a 3-frame dataset; the noisier one as if predicted by
    omnids (prediction.json naming a checkpoint file and a model config)."""
    root = tmp_path_factory.mktemp("history")
    lon = np.linspace(0, 2 * np.pi, GRID.width, endpoint=False)
    write_gt_only_dataset(
        root / "ds", GRID, {f: np.broadcast_to(0.2 + 0.1 * np.cos(lon + f), GRID.shape) for f in (1, 2, 3)}
    )
    ds = OmniMVSDataset.open(root / "ds")
    rng = np.random.default_rng(3)
    paths = {}
    for name, sigma in (("good", 1.0), ("bad", 3.0)):
        pdir = root / name
        pdir.mkdir()
        for f in (1, 2, 3):
            gi, _ = gt_index_and_valid(ds.read_gt_invdepth(f, GRID.width), ds.index, erp_height=GRID.height)
            np.save(pdir / f"{f:05d}.npy", (gi + rng.normal(0, sigma, gi.shape)).astype(np.float32))
        res = score_predictions(
            ds.root,
            pdir,
            pred_kind="index",
            grid="gt",
            progress=False,
            cache=False,
            regions=RegionConfig(sets="latitude"),
        )
        paths[name] = res.write(root / f"{name}.json")[0]
    (root / "model.pt").write_bytes(b"not really a checkpoint, only its bytes are hashed")
    (root / "bad" / "prediction.json").write_text(
        json.dumps(
            {
                "format": "omnids-predictions/1",
                "method": "omnids",
                "checkpoint": str(root / "model.pt"),
                "model_config": {"preset": "tiny", "iters": 4},
            }
        )
    )
    return paths


def test_record_and_history_round_trip(results, tmp_path, capsys):
    db = f"sqlite:///{tmp_path / 'h.sqlite'}"
    assert main(["record", str(results["good"]), "--db", db, "--tag", "base"]) == 0
    assert main(["record", str(results["bad"]), "--db", db]) == 0
    assert "as run 2 in sqlite" in capsys.readouterr().out
    good, bad = Results.read(results["good"]), Results.read(results["bad"])
    with History(db) as h:
        rows = h.query("MAE")
        assert [r.run_id for r in rows] == [1, 2] and [r.tag for r in rows] == ["base", None]
        assert [r.value for r in rows] == [good.legacy["MAE"], bad.legacy["MAE"]]  # the legacy block, exactly
        pooled = h.query("RMS", aggregation="pooled")
        assert [r.value for r in pooled] == [good.summary["pooled"]["RMS"], bad.summary["pooled"]["RMS"]]
        lab = bad.regions["latitude"]["labels"][0]
        region = h.query("MAE", region=f"latitude={lab['label']}")
        assert region[1].value == lab["metrics"]["MAE"]
        assert (
            h.query("MAE", region=f"latitude={lab['label']}", aggregation="frame_mean")[1].value
            == lab["frame_mean"]["MAE"]
        )
        assert h.query("MAE", dataset="no-such-dataset") == [] and len(h.query("MAE", tag="base")) == 1
        run = h.run(2)
        # provenance
        assert run["dataset_name"] == "ds" and run["dataset_config_sha256"] == bad.dataset["config_sha256"]
        assert run["gt_grid"] == "16x64@90" and run["eval_grid"] == "16x64@90" and run["protocol"] == "full"
        assert run["prediction_source"] == bad.predictions["source"] and run["prediction_kind"] == "index"
        assert run["method"] == "omnids"
        model_pt = Path(results["bad"]).parent / "model.pt"
        assert run["checkpoint_sha256"] == hashlib.sha256(model_pt.read_bytes()).hexdigest()
        assert json.loads(run["model_config"]) == {"preset": "tiny", "iters": 4}
        assert json.loads(run["software"])["numpy"] == np.__version__
        assert run["results_sha256"] == hashlib.sha256(Path(results["bad"]).read_bytes()).hexdigest()
        assert run["frames_scored"] == 3 and run["recorded_at"].endswith("+00:00")
        assert h.run(1)["checkpoint_sha256"] is None and h.run(1)["method"] is None
        assert h.find(run["results_sha256"]) == [2]
    # the history command: a table per metric and a trend plot per metric
    out = tmp_path / "trend"
    assert main(["history", "--db", db, "--metric", "MAE", "--metric", ">3", "--out", str(out)]) == 0
    text = capsys.readouterr().out
    assert "MAE (legacy, summary), 2 run(s)" in text and "base" in text
    for name in ("history_MAE.png", "history_gt3.png"):
        assert (out / name).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_score_record_and_report_link_the_run_to_its_history(results, tmp_path, capsys):
    ds_root = Results.read(results["good"]).dataset["root"]
    pred = Results.read(results["good"]).predictions["source"]
    out = tmp_path / "r.json"
    assert (
        main(
            [
                "score",
                "--dataset",
                ds_root,
                "--pred",
                pred,
                "--pred-kind",
                "index",
                "--grid",
                "gt",
                "--quiet",
                "--no-cache",
                "--regions",
                "none",
                "--out",
                str(out),
                "--record",
                "--tag",
                "ci",
            ]
        )
        == 0
    )
    assert "recorded as run 1" in capsys.readouterr().out  # the default database: $OMNIBENCH_DB
    assert main(["report", str(out), "--out", str(tmp_path / "rep"), "--num-frames", "1"]) == 0
    page = (tmp_path / "rep" / "index.html").read_text()
    assert 'id="history"' in page and "This run is run #1 of 1" in page
    # a report without a database says nothing about history and creates none
    assert (
        main(
            [
                "report",
                str(out),
                "--out",
                str(tmp_path / "rep2"),
                "--num-frames",
                "0",
                "--db",
                f"sqlite:///{tmp_path / 'none.sqlite'}",
            ]
        )
        == 0
    )
    assert not (tmp_path / "none.sqlite").exists()
    assert 'id="history"' not in (tmp_path / "rep2" / "index.html").read_text()


def _writer(args):
    db, path, n, start_at = args
    while time.time() < start_at:  # every process starts writing at the same moment
        time.sleep(0.001)
    return [record_results(path, db, tag=f"p{os.getpid()}")[0] for _ in range(n)]


def test_concurrent_writers(results, tmp_path):
    db = f"sqlite:///{tmp_path / 'shared.sqlite'}"
    procs, each = 6, 4
    ctx = multiprocessing.get_context("fork")
    start_at = time.time() + 1.5
    with ctx.Pool(procs) as pool:
        ids = pool.map(_writer, [(db, str(results["good"]), each, start_at)] * procs)
    flat = sorted(i for chunk in ids for i in chunk)
    assert flat == list(range(1, procs * each + 1))  # every run recorded once, ids unique
    with History(db) as h:
        assert h.count_runs() == procs * each and h.schema_version() == SCHEMA_VERSION
        values = [r.value for r in h.query("MAE")]
        assert len(values) == procs * each and len(set(values)) == 1
        with h.engine.connect() as conn:
            n_metrics = conn.exec_driver_sql("SELECT count(*) FROM run_metrics").scalar_one()
            per_run = conn.exec_driver_sql("SELECT count(*) FROM run_metrics WHERE run_id = 1").scalar_one()
            assert conn.exec_driver_sql("PRAGMA journal_mode").scalar_one() == "wal"
        assert n_metrics == per_run * procs * each and per_run > 50


def test_schema_versions(tmp_path):
    url = f"sqlite:///{tmp_path / 'v.sqlite'}"
    with History(url) as h:
        assert h.schema_version() == SCHEMA_VERSION
    with History(url) as h:  # reopening migrates nothing and keeps one version row
        with h.engine.connect() as conn:
            assert conn.exec_driver_sql("SELECT count(*) FROM omnibench_schema").scalar_one() == 1
        with h.engine.begin() as conn:
            conn.exec_driver_sql(f"UPDATE omnibench_schema SET version = {SCHEMA_VERSION + 1}")
    with pytest.raises(HistoryError, match="newer than this omnibench"):
        History(url)
    with pytest.raises(HistoryError, match="no results database here"):
        History(f"sqlite:///{tmp_path / 'missing.sqlite'}", create=False)
    with pytest.raises(HistoryError, match="not a database URL"):
        History("::nonsense::")


def _pg_bin() -> Path | None:
    for cand in [shutil.which("initdb"), *sorted(Path("/usr/lib/postgresql").glob("*/bin/initdb"), reverse=True)]:
        if cand and Path(cand).is_file() and shutil.which("pg_ctl", path=str(Path(cand).resolve().parent)):
            return Path(cand).resolve().parent
    return None


@pytest.mark.slow
def test_postgresql_server(results, tmp_path):
    """A real PostgreSQL server started for the test (initdb + pg_ctl), record and query through psycopg."""
    pytest.importorskip("psycopg", reason="psycopg is not installed")
    bindir = _pg_bin()
    if bindir is None:
        pytest.skip("PostgreSQL server binaries (initdb, pg_ctl) not installed: apt-get install postgresql")
    # a folder of our own outside pytest's (root-only) tmp tree, so that the server user can reach it
    top = Path(tempfile.mkdtemp(prefix="omnibench-pg-"))
    data = top / "pg"
    data.mkdir()
    as_user: list[str] = []
    if os.geteuid() == 0:  # initdb refuses to run as root: run the server as nobody
        if not shutil.which("runuser"):
            pytest.skip("running as root without runuser: cannot start PostgreSQL as another user")
        os.chmod(top, 0o755)
        shutil.chown(data, "nobody")
        as_user = ["runuser", "-u", "nobody", "--"]
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    run = dict(check=True, capture_output=True, cwd=top)
    subprocess.run(
        [*as_user, str(bindir / "initdb"), "-D", str(data), "-U", "omni", "--auth=trust", "-E", "UTF8"], **run
    )
    subprocess.run(
        [
            *as_user,
            str(bindir / "pg_ctl"),
            "-D",
            str(data),
            "-l",
            str(data / "server.log"),
            "-w",
            "-o",
            f"-p {port} -k {data} -c listen_addresses=127.0.0.1",
            "start",
        ],
        **run,
    )
    try:
        url = f"postgresql+psycopg://omni@127.0.0.1:{port}/postgres"
        assert main(["record", str(results["good"]), "--db", url, "--tag", "pg"]) == 0
        assert main(["record", str(results["bad"]), "--db", url]) == 0
        with History(url) as h:
            rows = h.query("MAE")
            assert [r.tag for r in rows] == ["pg", None] and h.schema_version() == SCHEMA_VERSION
            assert rows[1].value == Results.read(results["bad"]).legacy["MAE"]
            assert h.run(2)["method"] == "omnids"
        # concurrent writers against the server too
        ctx = multiprocessing.get_context("fork")
        with ctx.Pool(4) as pool:
            ids = pool.map(_writer, [(url, str(results["good"]), 3, time.time() + 1.0)] * 4)
        assert sorted(i for c in ids for i in c) == list(range(3, 15))
    finally:
        subprocess.run(
            [*as_user, str(bindir / "pg_ctl"), "-D", str(data), "-m", "fast", "-w", "stop"],
            capture_output=True,
            cwd=top,
        )
        shutil.rmtree(top, ignore_errors=True)


def _recorded_db(results, tmp_path, runs: int = 3) -> Path:
    path = tmp_path / "db" / "h.sqlite"
    for _ in range(runs):
        record_results(results["good"], f"sqlite:///{path}")
    assert not path.with_name("h.sqlite-wal").exists()  # checkpointed on close: the file holds everything
    return path


@pytest.mark.parametrize("version", ["'x'", "-5", "2.5"])
def test_impossible_schema_versions_are_refused(tmp_path, version):
    url = f"sqlite:///{tmp_path / 'v.sqlite'}"
    History(url).close()
    with History(url) as h, h.engine.begin() as conn:
        conn.exec_driver_sql(f"UPDATE omnibench_schema SET version = {version}")
    for create in (True, False):
        with pytest.raises(HistoryError, match="is not a schema version"):
            History(url, create=create)


def test_reading_never_writes(results, tmp_path, monkeypatch):
    """`omnibench history` opens the file read-only: the database file never changes (no migration; SQLite may
    add its WAL index files beside it where the folder is writable), and on read-only media (here: os.access says
    nothing is writable) it is opened immutable: nothing at all is created."""
    path = _recorded_db(results, tmp_path, runs=1)
    data, mtime = path.read_bytes(), path.stat().st_mtime_ns
    with History(f"sqlite:///{path}", create=False) as h:
        assert [r.run_id for r in h.query("MAE")] == [1]
    assert path.read_bytes() == data and path.stat().st_mtime_ns == mtime
    import benchmark.history as history

    for extra in path.parent.glob("h.sqlite-*"):
        extra.unlink()
    before = {p.name: p.stat().st_mtime_ns for p in path.parent.iterdir()}

    monkeypatch.setattr(history.os, "access", lambda *a, **k: False)
    with History(f"sqlite:///{path}", create=False) as h:  # immutable=1: no lock, no -shm
        assert h.count_runs() == 1
        with pytest.raises(HistoryError, match="reading only"):
            h.record(Results.read(results["good"]), b"x")
    assert {p.name: p.stat().st_mtime_ns for p in path.parent.iterdir()} == before
    empty = tmp_path / "empty.sqlite"
    import sqlite3

    sqlite3.connect(empty).close()
    with pytest.raises(HistoryError, match="no omnibench_schema table"):
        History(f"sqlite:///{empty}", create=False)


@pytest.mark.skipif(os.geteuid() == 0, reason="root writes into read-only folders anyway")
def test_history_on_a_read_only_folder(results, tmp_path):
    path = _recorded_db(results, tmp_path, runs=1)
    path.chmod(0o444)
    path.parent.chmod(0o555)
    try:
        with History(f"sqlite:///{path}", create=False) as h:
            assert h.count_runs() == 1
    finally:
        path.parent.chmod(0o755)


def test_recording_the_same_results_twice_warns(results, tmp_path, caplog):
    db = f"sqlite:///{tmp_path / 'h.sqlite'}"
    record_results(results["good"], db)
    with caplog.at_level("WARNING", logger="benchmark.history"):
        run_id, _ = record_results(results["good"], db)
    assert run_id == 2
    assert "already recorded as run(s) 1" in caplog.text and "recorded again as run 2" in caplog.text


def test_control_characters_in_tags(results, tmp_path, capsys):
    from benchmark.history import format_history

    db = f"sqlite:///{tmp_path / 'h.sqlite'}"
    with pytest.raises(HistoryError, match="--tag"):
        record_results(results["good"], db, tag="night\x1b[2J\nly")
    record_results(results["good"], db, tag="nightly")
    with History(db) as h, h.engine.begin() as conn:  # a tag written by an older omnibench
        conn.exec_driver_sql("UPDATE runs SET tag = 'a\x1b[31m\nb'")
    with History(db, create=False) as h:
        table = format_history(h.query("MAE"))
    assert "\x1b" not in table and len(table.splitlines()) == 3 and "\\x1b" in table


def test_opening_tries_again_while_sqlite_answers_locked_at_once(tmp_path):
    """Some lock conflicts of processes opening one new database return "database is locked" without waiting
    for the busy timeout: opening tries the step again (seen once in CI as a failed test_concurrent_writers);
    any other error propagates at once."""
    import sqlite3

    with History(f"sqlite:///{tmp_path / 'h.sqlite'}") as h:
        calls = []

        def flaky():
            calls.append(1)
            if len(calls) < 3:
                raise sqlite3.OperationalError("database is locked")

        h._when_unlocked(flaky)
        assert len(calls) == 3

        def broken():
            calls.append(1)
            raise sqlite3.OperationalError("no such table: runs")

        calls.clear()
        with pytest.raises(sqlite3.OperationalError, match="no such table"):
            h._when_unlocked(broken)
        assert len(calls) == 1
