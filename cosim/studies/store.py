"""The results store of studies: one SQLite row per run, each written exactly once.

Why SQLite and not a Parquet dataset: the store's job is to be correct under
retries, crashes and Ctrl-C while results trickle in one chunk at a time.
SQLite gives that with the standard library alone: a transaction per chunk
is all or nothing, ``run_id`` is the PRIMARY KEY and rows go in with
``INSERT OR IGNORE``, so a chunk that Dask delivers twice (a retry after a
lost worker) cannot duplicate a run; "which runs are missing" is one indexed
query; WAL mode lets a reader (a summary, a notebook) read while the sweep
writes. Thousands to a million small rows are well within what it does fast;
a Parquet dataset would need a file per chunk (many small files), its own
de-duplication and an extra dependency. ``ResultsStore.rows`` returns plain
dicts, and ``pandas.read_sql("SELECT * FROM runs", sqlite3.connect(path))``
reads the table directly.

The row (one per run; see :data:`COLUMNS`): ``run_id``, ``study``, ``cell``,
``params`` (JSON in the file, a dict when read), ``method``, ``seed``,
``engine``, ``build``, ``plant_guid``, ``controller_guid``, ``status`` ("ok" or
"failed"), ``message`` (the refusal for a failed run, "" otherwise), the
metrics ``rmse`` [m], ``convergence_time`` [s] (None: never settles),
``settles``, ``switches``, ``tail_switches`` (valve switchings after 3 s), ``peak`` [m]
(all None for a failed run; ``tail_switches`` also None in a row stored before it
existed), and
``wall_s`` [s] and ``worker`` (who ran it, and how long it took).
"""

from __future__ import annotations

import json
import sqlite3
import time
from pathlib import Path

from .metrics import METRIC_TYPES, METRICS

__all__ = ["ResultsStore", "COLUMNS"]

#: The columns of a run's row, in order.
COLUMNS = ("run_id", "study", "cell", "params", "method", "seed", "engine", "build",
           "plant_guid", "controller_guid", "status", "message", *METRICS, "wall_s", "worker")

#: SQLite's type of each metric's column (a bool is stored as 0 or 1).
_SQL_TYPES = {float: "REAL", int: "INTEGER", bool: "INTEGER"}
_METRIC_COLUMNS = "".join(f"    {m} {_SQL_TYPES[METRIC_TYPES[m]]},\n" for m in METRICS)

_SCHEMA = """
CREATE TABLE IF NOT EXISTS runs (
    run_id TEXT PRIMARY KEY,
    study TEXT NOT NULL,
    cell INTEGER NOT NULL,
    params TEXT NOT NULL,
    method TEXT NOT NULL,
    seed INTEGER NOT NULL,
    engine TEXT NOT NULL,
    build TEXT,
    plant_guid TEXT,
    controller_guid TEXT,
    status TEXT NOT NULL CHECK (status IN ('ok', 'failed')),
    message TEXT NOT NULL,
{metric_columns}    wall_s REAL,
    worker TEXT,
    stored_at REAL NOT NULL
);
CREATE INDEX IF NOT EXISTS runs_by_study ON runs (study, cell, method, seed);
CREATE TABLE IF NOT EXISTS studies (
    name TEXT PRIMARY KEY,
    definition TEXT NOT NULL,
    provenance TEXT NOT NULL,
    updated_at REAL NOT NULL
);
""".format(metric_columns=_METRIC_COLUMNS)


class ResultsStore:
    """A SQLite file of run rows (see the module docs).

    Parameters
    ----------
    path : path-like
        The database file; created (with its folder) if missing.
    """

    def __init__(self, path):
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._db = sqlite3.connect(self.path, timeout=30.0, isolation_level=None)
        self._db.execute("PRAGMA journal_mode=WAL")
        # NORMAL in WAL mode: a commit survives a crash of the process (not of the OS
        # before the checkpoint), at a fraction of FULL's fsyncs.
        self._db.execute("PRAGMA synchronous=NORMAL")
        self._db.executescript(_SCHEMA)
        self._add_missing_columns()

    def _add_missing_columns(self):
        """Give a file of an older schema the metric columns added since (NULL in its rows)."""
        have = {r[1] for r in self._db.execute("PRAGMA table_info(runs)")}
        for column in (c for c in METRICS if c not in have):
            self._db.execute(f"ALTER TABLE runs ADD COLUMN {column} {_TYPES[column]}")

    def close(self):
        """Close the connection (committed rows are on disk); safe to call twice."""
        if self._db is not None:
            self._db.close()
            self._db = None

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    def insert(self, rows):
        """Store rows in one transaction; a run already stored is left as it is.

        Parameters
        ----------
        rows : iterable of dict
            Rows with every key of :data:`COLUMNS`.

        Returns
        -------
        int
            How many of them were new.
        """
        now = time.time()
        values = [tuple(_encode(col, row[col]) for col in COLUMNS) + (now,) for row in rows]
        before = self._db.total_changes
        with _transaction(self._db):
            self._db.executemany(
                f"INSERT OR IGNORE INTO runs ({', '.join(COLUMNS)}, stored_at) "
                f"VALUES ({', '.join('?' * (len(COLUMNS) + 1))})", values)
        return self._db.total_changes - before

    def run_ids(self, study):
        """The ``run_id`` of every stored run of ``study``, as a set."""
        return {r[0] for r in self._db.execute("SELECT run_id FROM runs WHERE study = ?",
                                               (study,))}

    def incomplete(self, study):
        """``run_id`` of the runs of ``study`` that did not fail but lack a metric.

        Rows stored before a metric existed have None there; a sweep computes
        those runs again (:func:`cosim.studies.sweep.run_study`).
        """
        missing = " OR ".join(f"{c} IS NULL" for c in METRICS
                              if c != "convergence_time")     # None: never settles
        return {r[0] for r in self._db.execute(
            f"SELECT run_id FROM runs WHERE study = ? AND status = 'ok' AND ({missing})",
            (study,))}

    def rows(self, study, run_ids=None):
        """The stored runs of ``study`` as dicts, ordered by cell, method and seed.

        Parameters
        ----------
        study : str
        run_ids : collection of str, optional
            Only these runs (e.g. those of the study's current definition).

        Returns
        -------
        list of dict
            Keys :data:`COLUMNS`; ``params`` a dict, ``settles`` a bool, metrics
            None for failed runs.
        """
        cur = self._db.execute(f"SELECT {', '.join(COLUMNS)} FROM runs WHERE study = ? "
                               f"ORDER BY cell, method, seed", (study,))
        out = [_decode(dict(zip(COLUMNS, r))) for r in cur]
        if run_ids is not None:
            wanted = set(run_ids)
            out = [r for r in out if r["run_id"] in wanted]
        return out

    def count(self, study):
        """Number of stored runs of ``study``."""
        return self._db.execute("SELECT COUNT(*) FROM runs WHERE study = ?",
                                (study,)).fetchone()[0]

    def delete(self, run_ids):
        """Remove runs by ``run_id`` (a rerun computes them again); returns how many."""
        before = self._db.total_changes
        with _transaction(self._db):
            self._db.executemany("DELETE FROM runs WHERE run_id = ?", [(i,) for i in run_ids])
        return self._db.total_changes - before

    def relabel(self, labels):
        """Set ``cell`` and ``params`` of stored runs to a study's current definition.

        A run's ``run_id`` is its content (parameters, method, seed, FMUs), so
        an edited study finds its stored runs again under other cell indices.

        Parameters
        ----------
        labels : dict
            ``{run_id: (cell, params)}``.
        """
        with _transaction(self._db):
            self._db.executemany(
                "UPDATE runs SET cell = ?, params = ? WHERE run_id = ? "
                "AND (cell != ? OR params != ?)",
                [(cell, _params(p), rid, cell, _params(p)) for rid, (cell, p) in labels.items()])

    def record_study(self, name, definition, provenance):
        """Keep the latest definition and provenance (FMUs, versions, command) of a study."""
        with _transaction(self._db):
            self._db.execute("INSERT OR REPLACE INTO studies VALUES (?, ?, ?, ?)",
                             (name, json.dumps(definition, sort_keys=True),
                              json.dumps(provenance, sort_keys=True), time.time()))

    def study_record(self, name):
        """``(definition, provenance)`` of a study as recorded, or None."""
        row = self._db.execute("SELECT definition, provenance FROM studies WHERE name = ?",
                               (name,)).fetchone()
        return None if row is None else (json.loads(row[0]), json.loads(row[1]))

    def integrity(self):
        """SQLite's ``PRAGMA integrity_check``: ``"ok"`` for a sound file."""
        return self._db.execute("PRAGMA integrity_check").fetchone()[0]


#: SQLite types of the metric columns (for :meth:`ResultsStore._add_missing_columns`).
_TYPES = {m: "REAL" if t is float else "INTEGER" for m, t in METRIC_TYPES.items()}


class _transaction:
    """BEGIN IMMEDIATE ... COMMIT, or ROLLBACK on any exception (Ctrl-C included)."""

    def __init__(self, db):
        self.db = db

    def __enter__(self):
        self.db.execute("BEGIN IMMEDIATE")

    def __exit__(self, kind, exc, tb):
        self.db.execute("COMMIT" if kind is None else "ROLLBACK")
        return False


def _params(params):
    return json.dumps(params, sort_keys=True)


def _encode(column, value):
    if column == "params":
        return _params(value)
    if column == "settles" and value is not None:
        return int(bool(value))
    return value


def _decode(row):
    row["params"] = json.loads(row["params"])
    if row["settles"] is not None:
        row["settles"] = bool(row["settles"])
    return row
