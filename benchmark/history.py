"""Results history: every recorded run of `omnibench` in a database, with its provenance.

    omnibench record results.json [--db URL] [--tag nightly]      # or: omnibench score ... --record
    omnibench history [--db URL] [--data sunny] [--metric MAE] [--region latitude=+60..+90 deg] [--out DIR]

The database is any SQLAlchemy URL (a team's PostgreSQL server: `postgresql+psycopg://user@host/omnibench`);
the default is an SQLite file in the user's data folder (`platformdirs.user_data_dir("omnibench")`, or the
URL in the environment variable `OMNIBENCH_DB`). SQLite runs in WAL mode with a busy timeout, and every
write is one `BEGIN IMMEDIATE` transaction, so several processes can record at once.

Reading (`History(create=False)`: `omnibench history`, the report's history section) opens an SQLite file
read-only and changes nothing in it (no migration, no WAL files), so a database on read-only media can be read;
writing migrates an older database step by step inside a transaction and refuses a newer one. A damaged SQLite
file (not a database, truncated, damaged pages: `PRAGMA quick_check`), an impossible schema version or any
database failure is a `HistoryError` naming the database, never a traceback. Recording results already in the
database warns with the runs that hold them; tags with control characters are refused, and every text the
history table prints is shown with control characters escaped.

Schema (version `SCHEMA_VERSION`, kept in the table `omnibench_schema`):

* `runs`: one row per recorded results file: when, tag, dataset name and config SHA-256, GT grid, evaluation
  grid, protocol, prediction source and kind, checkpoint SHA-256 and model config (when the predictions
  came from `omnids predict`: read from the folder's prediction.json), git commit of the project at record
  time, software versions, frames scored, the results file's SHA-256 and path;
* `run_metrics`: one row per (run, region set, label, aggregation, metric) with its value (NULL when
  undefined): the summary blocks (`legacy`, `frame_mean`, `pooled`; region set and label '') and every
  region label (`pooled` and `frame_mean`).
"""

from __future__ import annotations

import contextlib
import datetime as _dt
import json
import logging
import os
import sqlite3
import subprocess
import time
import urllib.parse
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from omnicore.errors import UserError, show
from omnicore.files import sha256_bytes

from .results import Results

log = logging.getLogger(__name__)

SCHEMA_VERSION = 1
DB_ENV = "OMNIBENCH_DB"
"""Environment variable with the default database URL (tests point it at a temporary folder)."""
SQLITE_BUSY_TIMEOUT_MS = 60_000
SUMMARY = ""
"""Region set and label of the summary rows."""
MAX_TAG_CHARS = 200
"""Longest tag (the `runs.tag` column)."""


class HistoryError(UserError, ValueError):
    """A database or query that cannot be used; the message names the URL or option."""


def default_db_url() -> str:
    """`$OMNIBENCH_DB`, else SQLite in the user's data folder."""
    env = os.environ.get(DB_ENV)
    if env:
        return env
    from platformdirs import user_data_dir

    return "sqlite:///" + str(Path(user_data_dir("omnibench", appauthor=False)) / "history.sqlite")


def printable(text: Any) -> str:
    """`text` with every control or other non-printable character escaped (`\\x1b`), for tables."""
    return "".join(c if c.isprintable() else repr(c)[1:-1] for c in str(text))


def check_tag(tag: str | None) -> str | None:
    """A tag to record: at most MAX_TAG_CHARS printable characters (control characters would break tables)."""
    if tag is None:
        return None
    if not isinstance(tag, str) or len(tag) > MAX_TAG_CHARS or not tag.isprintable():
        raise HistoryError(
            f"--tag {show(tag)}: expected at most {MAX_TAG_CHARS} printable characters (no control characters)"
        )
    return tag


def _sqlite_path(url) -> Path | None:
    if url.get_backend_name() != "sqlite":
        return None
    db = url.database
    return None if not db or db == ":memory:" else Path(db)


# ==================================================================================================
# Schema and migrations
# ==================================================================================================
def _tables(metadata):
    from sqlalchemy import Column, Float, ForeignKey, Index, Integer, String, Table, Text

    runs = Table(
        "runs",
        metadata,
        Column("id", Integer, primary_key=True, autoincrement=True),
        Column("recorded_at", String(40), nullable=False),
        Column("tag", String(200)),
        Column("dataset_name", String(500)),
        Column("dataset_config_sha256", String(64)),
        Column("gt_grid", String(100)),
        Column("eval_grid", String(100)),
        Column("protocol", String(20), nullable=False),
        Column("prediction_source", Text),
        Column("prediction_kind", String(20)),
        Column("method", String(100)),
        Column("checkpoint_sha256", String(64)),
        Column("model_config", Text),
        Column("git_commit", String(64)),
        Column("software", Text),
        Column("frames_scored", Integer),
        Column("results_sha256", String(64), nullable=False),
        Column("results_path", Text),
    )
    metrics = Table(
        "run_metrics",
        metadata,
        Column("run_id", Integer, ForeignKey("runs.id", ondelete="CASCADE"), nullable=False),
        Column("region_set", String(100), nullable=False),
        Column("label", String(200), nullable=False),
        Column("aggregation", String(20), nullable=False),
        Column("metric", String(40), nullable=False),
        Column("value", Float),
        Index("ix_run_metrics_lookup", "metric", "region_set", "label", "aggregation"),
        Index("ix_run_metrics_run", "run_id"),
    )
    version = Table("omnibench_schema", metadata, Column("version", Integer, nullable=False))
    return runs, metrics, version


def _migrate_0_to_1(conn, tables) -> None:
    """The first schema: runs and run_metrics."""
    runs, metrics, _ = tables
    runs.create(conn, checkfirst=True)
    metrics.create(conn, checkfirst=True)


MIGRATIONS = {1: _migrate_0_to_1}
"""version -> function(connection, tables) bringing a database from version - 1 to version."""


class History:
    """An open results database. Use as a context manager, or call `close()`."""

    def __init__(self, url: str | None = None, create: bool = True) -> None:
        from sqlalchemy import MetaData, create_engine, event
        from sqlalchemy.engine import make_url
        from sqlalchemy.exc import ArgumentError, NoSuchModuleError

        text = url or default_db_url()
        try:
            parsed = make_url(text)
        except ArgumentError:
            raise HistoryError(
                f"--db {text!r}: not a database URL (e.g. sqlite:///path/history.sqlite or "
                "postgresql+psycopg://user@host/db)"
            ) from None
        self.url = parsed.render_as_string(hide_password=True)
        self.read_only = not create
        path = _sqlite_path(parsed)
        if path is not None:
            if not create and not path.exists():
                raise HistoryError(f"{path}: no results database here (record a run first: omnibench record)")
            if not create and not path.is_file():
                raise HistoryError(f"{path}: not a results database (not a file)")
            if create:
                try:
                    path.parent.mkdir(parents=True, exist_ok=True)
                except OSError as exc:
                    raise HistoryError(f"--db {self.url}: cannot create {path.parent}: {exc.strerror}") from None
        kw: dict[str, Any] = {}
        if parsed.get_backend_name() == "sqlite":
            kw["connect_args"] = {"timeout": SQLITE_BUSY_TIMEOUT_MS / 1000}
            if self.read_only and path is not None:
                kw = {"creator": _read_only_sqlite(path)}
                parsed = make_url("sqlite://")
        try:
            self.engine = create_engine(parsed, **kw)
        except (NoSuchModuleError, ImportError) as exc:
            raise HistoryError(f"--db {self.url}: no driver for this database ({exc})") from None
        self.sqlite = parsed.get_backend_name() == "sqlite"
        if self.sqlite and self.read_only:

            @event.listens_for(self.engine, "connect")
            def _on_connect_ro(dbapi_conn, _record):
                dbapi_conn.isolation_level = None
                cur = dbapi_conn.cursor()
                cur.execute(f"PRAGMA busy_timeout={SQLITE_BUSY_TIMEOUT_MS}")
                cur.close()

        elif self.sqlite:

            @event.listens_for(self.engine, "connect")
            def _on_connect(dbapi_conn, _record):
                dbapi_conn.isolation_level = None  # let SQLAlchemy's BEGIN below start every transaction
                cur = dbapi_conn.cursor()
                cur.execute(f"PRAGMA busy_timeout={SQLITE_BUSY_TIMEOUT_MS}")
                cur.execute("PRAGMA journal_mode=WAL")
                cur.execute("PRAGMA foreign_keys=ON")
                cur.close()

            @event.listens_for(self.engine, "begin")
            def _on_begin(conn):
                conn.exec_driver_sql("BEGIN IMMEDIATE")  # take the write lock first: no deadlocked upgrades

        self.metadata = MetaData()
        self.tables = _tables(self.metadata)
        self.runs, self.metrics, self.version_table = self.tables
        with self._guard():
            if self.sqlite:
                self._when_unlocked(self._check_sqlite_file)
            if self.read_only:
                self._when_unlocked(self._check_version_read_only)
            else:
                self._when_unlocked(self._migrate)

    # -- lifecycle -------------------------------------------------------------------------------------
    def close(self) -> None:
        self.engine.dispose()

    def __enter__(self) -> History:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def _connect_error(self, exc) -> HistoryError:
        reason = " ".join(str(getattr(exc, "orig", None) or exc).split())[:200]
        hint = ""
        if self.sqlite and any(w in reason for w in ("not a database", "malformed", "corrupt", "disk image")):
            hint = "; the file is damaged: move it aside (a new database is created at the next record)"
        return HistoryError(f"--db {self.url}: cannot use the database: {reason}{hint}")

    @contextlib.contextmanager
    def _guard(self):
        """Every failure of the database itself (damaged file, lost server, read-only media when writing) as
        a one-line HistoryError naming it; the database is left as it was (transactions roll back)."""
        from sqlalchemy.exc import DBAPIError

        try:
            yield
        except DBAPIError as exc:
            raise self._connect_error(exc) from None
        except sqlite3.DatabaseError as exc:  # raised by the driver outside SQLAlchemy's wrapping
            raise self._connect_error(exc) from None

    def _when_unlocked(self, step: Callable[[], None]) -> None:
        """`step()`, tried again while SQLite answers "database is locked" at once (some lock conflicts of
        several processes opening a new database, such as the switch to WAL, bypass the busy timeout), for at
        most the busy timeout; any other failure, or a lock that outlasts it, propagates."""
        from sqlalchemy.exc import OperationalError

        deadline = time.monotonic() + SQLITE_BUSY_TIMEOUT_MS / 1000
        wait_s = 0.02
        while True:
            try:
                return step()
            except (OperationalError, sqlite3.OperationalError) as exc:
                if not self.sqlite or "locked" not in str(exc) or time.monotonic() + wait_s > deadline:
                    raise
            time.sleep(wait_s)
            wait_s = min(2 * wait_s, 1.0)

    def _check_sqlite_file(self) -> None:
        """PRAGMA quick_check: a truncated file or damaged pages are found when the database is opened."""
        with self.engine.connect() as conn:
            rows = [str(r[0]) for r in conn.exec_driver_sql("PRAGMA quick_check").fetchall()]
        if rows != ["ok"]:
            raise HistoryError(
                f"--db {self.url}: the database file is damaged (quick_check: {show('; '.join(rows), 160)}); "
                "move it aside (a new database is created at the next record)"
            )

    def _stored_version(self, conn) -> int | None:
        """The schema version stored in the database (None: no version table, a new database), checked."""
        from sqlalchemy import inspect, select

        if not inspect(conn).has_table("omnibench_schema"):
            return None
        rows = conn.execute(select(self.version_table.c.version)).all()
        if len(rows) > 1:
            raise HistoryError(f"--db {self.url}: table omnibench_schema holds {len(rows)} rows, expected one")
        if not rows:
            return None
        current = rows[0][0]
        if isinstance(current, bool) or not isinstance(current, int) or current < 0:
            raise HistoryError(
                f"--db {self.url}: table omnibench_schema: version {show(current)} is not a schema version "
                f"(expected an integer from 0 to {SCHEMA_VERSION}); not a database omnibench wrote"
            )
        if current > SCHEMA_VERSION:
            raise HistoryError(
                f"--db {self.url}: table omnibench_schema: version {current} is newer than "
                f"this omnibench's {SCHEMA_VERSION}; upgrade omnibench"
            )
        return current

    def _check_version_read_only(self) -> None:
        with self.engine.connect() as conn:
            current = self._stored_version(conn)
        if current != SCHEMA_VERSION:
            found = "no omnibench_schema table" if current is None else f"schema version {current}"
            raise HistoryError(
                f"--db {self.url}: {found}, expected version {SCHEMA_VERSION}; record a run into it to create or "
                "migrate it (reading never changes a database)"
            )

    def _migrate(self) -> None:
        from sqlalchemy import func, insert, select, update

        with self.engine.begin() as conn:  # a failure: _guard's one-line HistoryError, the transaction rolled back
            if conn.dialect.name == "postgresql":  # one migrating process at a time
                conn.exec_driver_sql("SELECT pg_advisory_xact_lock(727274)")
            self.version_table.create(conn, checkfirst=True)
            stored = self._stored_version(conn)
            rows = [] if stored is None else [(stored,)]
            current = stored or 0
            for v in range(current + 1, SCHEMA_VERSION + 1):
                log.info("results database %s: migrating to schema version %d", self.url, v)
                MIGRATIONS[v](conn, self.tables)
            if not rows:
                conn.execute(insert(self.version_table).values(version=SCHEMA_VERSION))
            elif current != SCHEMA_VERSION:
                conn.execute(update(self.version_table).values(version=SCHEMA_VERSION))
            conn.execute(select(func.count()).select_from(self.runs))

    def schema_version(self) -> int:
        from sqlalchemy import select

        with self._guard(), self.engine.connect() as conn:
            return int(conn.execute(select(self.version_table.c.version)).scalar_one())

    # -- writing ---------------------------------------------------------------------------------------
    def record(
        self,
        results: Results,
        results_bytes: bytes,
        results_path: str | None = None,
        tag: str | None = None,
        recorded_at: str | None = None,
    ) -> int:
        """Store one results document and its provenance in one transaction; returns the run id. Results whose
        bytes are already recorded are recorded again, with a warning naming the runs that hold them."""
        from sqlalchemy import insert, select

        if self.read_only:
            raise HistoryError(f"--db {self.url}: opened for reading only")  # a caller's bug, said plainly
        tag = check_tag(tag)
        prov = provenance(results, results_bytes)
        row = {**prov, "recorded_at": recorded_at or _now(), "tag": tag, "results_path": results_path}
        metric_rows = list(metric_rows_of(results))
        with self._guard(), self.engine.begin() as conn:
            before = [
                int(r[0])
                for r in conn.execute(
                    select(self.runs.c.id).where(self.runs.c.results_sha256 == prov["results_sha256"])
                )
            ]
            run_id = int(conn.execute(insert(self.runs).values(**row)).inserted_primary_key[0])
            if metric_rows:
                conn.execute(insert(self.metrics), [{"run_id": run_id, **m} for m in metric_rows])
        if before:
            log.warning(
                "%s: these results (SHA-256 %s...) are already recorded as run(s) %s in %s; recorded again as run %d",
                results_path or "results",
                prov["results_sha256"][:12],
                ", ".join(map(str, before)),
                self.url,
                run_id,
            )
        return run_id

    # -- reading ---------------------------------------------------------------------------------------
    def query(
        self,
        metric: str = "MAE",
        region: str | None = None,
        dataset: str | None = None,
        aggregation: str | None = None,
        tag: str | None = None,
    ) -> list[HistoryRow]:
        """One row per run (oldest first) with the value of `metric` for the summary (region None) or one
        region label ('set=label'). aggregation: 'legacy' (default for the five reference metrics of the
        summary), 'frame_mean' (default otherwise for the summary) or 'pooled' (default for regions)."""
        from sqlalchemy import and_, select

        set_name, label = SUMMARY, SUMMARY
        if region:
            set_name, sep, label = region.partition("=")
            if not sep or not set_name or not label:
                raise HistoryError(f"--region {region!r}: expected SET=LABEL, e.g. 'latitude=+60..+90 deg'")
        if aggregation is None:
            from .metrics import LEGACY_METRICS

            aggregation = "pooled" if region else ("legacy" if metric in LEGACY_METRICS else "frame_mean")
        r, m = self.runs, self.metrics
        cond = [m.c.metric == metric, m.c.region_set == set_name, m.c.label == label, m.c.aggregation == aggregation]
        stmt = (
            select(
                r.c.id,
                r.c.recorded_at,
                r.c.tag,
                r.c.dataset_name,
                r.c.protocol,
                r.c.method,
                r.c.prediction_source,
                r.c.git_commit,
                r.c.results_sha256,
                r.c.frames_scored,
                m.c.value,
            )
            .join(m, and_(m.c.run_id == r.c.id, *cond))
            .order_by(r.c.recorded_at, r.c.id)
        )
        if dataset:
            stmt = stmt.where(r.c.dataset_name == dataset)
        if tag:
            stmt = stmt.where(r.c.tag == tag)
        with self._guard(), self.engine.connect() as conn:
            return [
                HistoryRow(*row, metric=metric, region=region or "", aggregation=aggregation)
                for row in conn.execute(stmt)
            ]

    def run(self, run_id: int) -> dict[str, Any]:
        """Every stored field of one run."""
        from sqlalchemy import select

        with self._guard(), self.engine.connect() as conn:
            row = conn.execute(select(self.runs).where(self.runs.c.id == run_id)).mappings().first()
        if row is None:
            raise HistoryError(f"--db {self.url}: no run {run_id}")
        return dict(row)

    def find(self, results_sha256: str) -> list[int]:
        """Run ids of the runs that recorded exactly these results bytes."""
        from sqlalchemy import select

        with self._guard(), self.engine.connect() as conn:
            return [
                int(r[0])
                for r in conn.execute(
                    select(self.runs.c.id).where(self.runs.c.results_sha256 == results_sha256).order_by(self.runs.c.id)
                )
            ]

    def count_runs(self) -> int:
        from sqlalchemy import func, select

        with self._guard(), self.engine.connect() as conn:
            return int(conn.execute(select(func.count()).select_from(self.runs)).scalar_one())


@dataclass(frozen=True)
class HistoryRow:
    run_id: int
    recorded_at: str
    tag: str | None
    dataset: str | None
    protocol: str
    method: str | None
    prediction_source: str | None
    git_commit: str | None
    results_sha256: str
    frames: int | None
    value: float | None
    metric: str = "MAE"
    region: str = ""
    aggregation: str = "legacy"


# ==================================================================================================
# Provenance and metric rows
# ==================================================================================================
def _now() -> str:
    return _dt.datetime.now(_dt.UTC).isoformat(timespec="microseconds")


def git_commit(start: Path | None = None) -> str | None:
    """The git commit of the project's checkout (with '-dirty' when files differ), or None (no git, not a
    checkout: an installed package)."""
    here = start or Path(__file__).resolve().parents[1]
    try:
        out = subprocess.run(
            ["git", "-C", str(here), "rev-parse", "--show-toplevel", "HEAD"], capture_output=True, text=True, timeout=10
        )
        if out.returncode != 0:
            return None
        top, commit = out.stdout.split()
        if Path(top).resolve() != here.resolve():
            return None  # the package sits inside some other repository
        dirty = subprocess.run(
            ["git", "-C", str(here), "status", "--porcelain", "--untracked-files=no"],
            capture_output=True,
            text=True,
            timeout=10,
        )
        return commit + ("-dirty" if dirty.returncode == 0 and dirty.stdout.strip() else "")
    except (OSError, subprocess.SubprocessError, ValueError):
        return None


def _grid_text(g: Any) -> str | None:
    if not isinstance(g, dict):
        return None
    try:
        return f"{int(g['height'])}x{int(g['width'])}@{float(g['phi_max_deg']):g}"
    except (KeyError, TypeError, ValueError):
        return None


def _sha256_file(path: Path) -> str | None:
    """The checkpoint's SHA-256, None when it cannot be read (moved, deleted, not permitted)."""
    from omnicore.files import sha256_file

    try:
        return sha256_file(path)
    except OSError:
        return None


def prediction_record(source: str | None) -> dict[str, Any]:
    """What `omnids predict` recorded beside the predictions (prediction.json), or {}."""
    if not source or source == "memory":
        return {}
    path = Path(source) / "prediction.json"
    try:
        doc = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return {}
    return doc if isinstance(doc, dict) else {}


def provenance(results: Results, results_bytes: bytes) -> dict[str, Any]:
    """The `runs` columns of a results document (everything but time, tag and path)."""
    pred = prediction_record(results.predictions.get("source"))
    ckpt_sha = pred.get("checkpoint_sha256")
    if not ckpt_sha and isinstance(pred.get("checkpoint"), str):
        ckpt_sha = _sha256_file(Path(pred["checkpoint"]))
    model_config = pred.get("model_config")
    return {
        "dataset_name": results.dataset.get("name"),
        "dataset_config_sha256": results.dataset.get("config_sha256"),
        "gt_grid": _grid_text(results.geometry.get("gt_grid")),
        "eval_grid": _grid_text(results.geometry.get("eval_grid")),
        "protocol": results.protocol,
        "prediction_source": results.predictions.get("source"),
        "prediction_kind": results.predictions.get("kind"),
        "method": pred.get("method") if isinstance(pred.get("method"), str) else None,
        "checkpoint_sha256": ckpt_sha if isinstance(ckpt_sha, str) else None,
        "model_config": None if model_config is None else json.dumps(model_config, sort_keys=True, default=str),
        "git_commit": git_commit(),
        "software": json.dumps(results.software, sort_keys=True),
        "frames_scored": len(results.frames.get("scored", [])),
        "results_sha256": sha256_bytes(results_bytes),
    }


def metric_rows_of(results: Results):
    """(region_set, label, aggregation, metric, value) rows of a results document."""
    for block in ("legacy", "frame_mean", "pooled"):
        for k, v in (results.summary.get(block) or {}).items():
            if k != "frames" and (v is None or isinstance(v, (int, float))):
                yield {
                    "region_set": SUMMARY,
                    "label": SUMMARY,
                    "aggregation": block,
                    "metric": k,
                    "value": None if v is None else float(v),
                }
    for set_name, rs in results.regions.items():
        for lab in rs.get("labels", []):
            for agg, vals in (("pooled", lab.get("metrics") or {}), ("frame_mean", lab.get("frame_mean") or {})):
                for k, v in vals.items():
                    if v is None or isinstance(v, (int, float)):
                        yield {
                            "region_set": set_name,
                            "label": str(lab["label"]),
                            "aggregation": agg,
                            "metric": k,
                            "value": None if v is None else float(v),
                        }


def record_results(path: str | os.PathLike, db: str | None = None, tag: str | None = None) -> tuple[int, str]:
    """Read a results file and record it; returns (run id, database URL)."""
    path = Path(path)
    try:
        data = path.read_bytes()
    except OSError as exc:
        from .results import ResultsError

        raise ResultsError(f"{path}: cannot read: {exc.strerror}") from None
    try:
        doc = json.loads(data)
    except ValueError as exc:
        from .results import ResultsError

        raise ResultsError(f"{path}: not valid JSON: {exc}") from None
    res = Results.from_dict(doc, str(path))
    with History(db) as h:
        return h.record(res, data, str(path.resolve()), tag), h.url


# ==================================================================================================
# Table and trend plots
# ==================================================================================================
def format_history(rows: Sequence[HistoryRow]) -> str:
    if not rows:
        return "no recorded runs match"
    r0 = rows[0]
    where = printable(r0.region or "summary")
    lines = [
        f"{printable(r0.metric)} ({r0.aggregation}, {where}), {len(rows)} run(s), oldest first",
        f"{'run':>5}  {'recorded (UTC)':19}  {'dataset':14} {'protocol':8} {'method':8} {'tag':12} "
        f"{'commit':10} {'frames':>6} {r0.metric:>10}",
    ]
    for r in rows:
        v = "-" if r.value is None else f"{r.value:.4f}"
        lines.append(
            f"{r.run_id:>5}  {printable(r.recorded_at)[:19]:19}  {printable(r.dataset)[:14]:14} "
            f"{printable(r.protocol)[:8]:8} {printable(r.method or '-')[:8]:8} {printable(r.tag or '-')[:12]:12} "
            f"{printable(r.git_commit or '-')[:10]:10} {r.frames if r.frames is not None else '-':>6} {v:>10}"
        )
    return "\n".join(lines)


def trend_png(rows: Sequence[HistoryRow], highlight: int | None = None, width_in: float = 9.0) -> bytes:
    """A trend plot (PNG bytes) of one metric over the runs: one line per dataset and method (runs of
    different methods are never joined), run order on x, the run `highlight` marked."""
    import numpy as np
    from matplotlib.figure import Figure

    from .pages import figure_png

    fig = Figure(figsize=(width_in, 3.0), dpi=100, layout="constrained")
    ax = fig.add_subplot(1, 1, 1)
    order = {r.run_id: i for i, r in enumerate(rows)}
    for dataset, method in dict.fromkeys((str(r.dataset), str(r.method or "unknown method")) for r in rows):
        mine = [r for r in rows if (str(r.dataset), str(r.method or "unknown method")) == (dataset, method)]
        x = [order[r.run_id] for r in mine]
        y = [np.nan if r.value is None else r.value for r in mine]
        ax.plot(x, y, ".-", lw=1.2, ms=6, label=f"{dataset}, {method}")
    if highlight is not None and highlight in order:
        r = rows[order[highlight]]
        if r.value is not None:
            ax.plot([order[highlight]], [r.value], "o", ms=12, mfc="none", mec="#c00", mew=2, label=f"run {highlight}")
    ticks = list(range(len(rows)))
    step = max(1, len(ticks) // 12)
    ax.set_xticks(ticks[::step], [f"#{rows[i].run_id}" for i in ticks[::step]], fontsize=8)
    ax.set_xlabel("run (oldest first)")
    r0 = rows[0] if rows else None
    ax.set_ylabel(f"{r0.metric if r0 else ''}")
    ax.set_title(f"{r0.metric} ({r0.aggregation}, {r0.region or 'summary'})" if r0 else "no runs", fontsize=10)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8, loc="best")
    return figure_png(fig)


def write_trend_plots(
    h: History,
    out_dir: str | os.PathLike,
    metrics: Sequence[str],
    region: str | None,
    dataset: str | None,
    tag: str | None = None,
) -> list[Path]:
    """`history_<metric>.png` per metric under out_dir; returns the paths written."""
    import re

    from omnicore.files import atomic_write_bytes

    out = Path(out_dir)
    written = []
    for metric in metrics:
        rows = h.query(metric, region, dataset, tag=tag)
        if not rows:
            continue
        safe = re.sub(r"[^A-Za-z0-9_.-]+", "_", metric.replace(">", "gt"))
        p = out / f"history_{safe}.png"
        atomic_write_bytes(p, trend_png(rows))
        written.append(p)
    return written


def _read_only_sqlite(path: Path):
    """A connection factory opening `path` read-only: `mode=ro`, or `immutable=1` where the file or its folder
    cannot be written (read-only media: no lock or WAL file can be created there)."""
    quoted = urllib.parse.quote(str(path.resolve()))
    writable = os.access(path, os.W_OK) and os.access(path.parent, os.W_OK)
    uri = f"file:{quoted}?{'mode=ro' if writable else 'immutable=1'}"

    def connect():
        return sqlite3.connect(uri, uri=True, timeout=SQLITE_BUSY_TIMEOUT_MS / 1000, check_same_thread=False)

    return connect
