"""The job record: one SQLite table, written by the printer workers and read by the API.

Every state change is committed before the printer is told anything, so a daemon that dies at
any moment comes back knowing each job's state. `recover()` runs at start-up: a job that was
heating, printing or paused is marked interrupted with the last line the printer confirmed
(it is never restarted on its own: the part on the bed is half done); a job that was slicing
had sent nothing to the printer and simply goes back in the queue.
"""
from __future__ import annotations

import json
import sqlite3
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

from host.daemon.jobstate import (ACTIVE, FINISHED, ON_PRINTER, STATES, TRANSITIONS,
                                  IllegalTransition, JobState)

__all__ = ["ACTIVE", "FINISHED", "ON_PRINTER", "STATES", "ANY_PRINTER", "Job", "JobState",
           "JobStore", "IllegalTransition"]
ANY_PRINTER = "*"  # a job for whichever printer with its profile is free first

_SCHEMA = """
CREATE TABLE IF NOT EXISTS jobs (
    id INTEGER PRIMARY KEY AUTOINCREMENT,
    printer TEXT NOT NULL,
    name TEXT NOT NULL,
    source_path TEXT NOT NULL,
    kind TEXT NOT NULL CHECK (kind IN ('stl', 'gcode')),
    size INTEGER NOT NULL DEFAULT 0,
    options TEXT NOT NULL DEFAULT '{}',
    gcode_path TEXT,
    state TEXT NOT NULL,
    lines_total INTEGER,
    lines_confirmed INTEGER NOT NULL DEFAULT 0,
    layer INTEGER,
    layer_count INTEGER,
    remaining_s REAL,
    estimated_s REAL,
    reason TEXT NOT NULL DEFAULT '',
    created REAL NOT NULL,
    started REAL,
    finished REAL
);
CREATE INDEX IF NOT EXISTS jobs_by_printer_state ON jobs (printer, state, id);
CREATE TABLE IF NOT EXISTS beds (
    printer TEXT PRIMARY KEY,
    clear INTEGER NOT NULL,
    job INTEGER,
    since REAL NOT NULL
);
"""
_COLUMNS_ADDED = {"profile": "TEXT", "rank": "REAL", "warnings": "TEXT"}  # columns newer than the first schema: added on open
_UPDATABLE = frozenset({"gcode_path", "lines_total", "lines_confirmed", "layer",
                        "layer_count", "remaining_s", "estimated_s", "reason", "started",
                        "finished", "printer", "warnings"})
QUEUE_ORDER = "COALESCE(rank, id), id"  # a reordered queue keeps its keys; new jobs go last


@dataclass(frozen=True)
class Job:
    id: int
    printer: str
    name: str  # the file name the user gave
    source_path: str
    kind: Literal["stl", "gcode"]
    size: int
    options: dict[str, Any] = field(default_factory=dict)  # preset, overrides
    gcode_path: str | None = None
    state: JobState = JobState.QUEUED
    lines_total: int | None = None
    lines_confirmed: int = 0
    layer: int | None = None
    layer_count: int | None = None
    remaining_s: float | None = None
    estimated_s: float | None = None  # the slicer's estimate of the whole job
    reason: str = ""
    created: float = 0.0
    started: float | None = None
    finished: float | None = None
    profile: str | None = None  # for ANY_PRINTER jobs: the profile the printer must have
    rank: float | None = None  # place in its printer's queue when reordered (else its id)
    # what the firmware warned about (drivers.firmware_warnings.WarningTally.summary()):
    # [{"text", "line", "command", "count"}], the first of each kind
    warnings: list[dict[str, Any]] = field(default_factory=list)

    @property
    def progress(self) -> float | None:
        """Fraction of the job's lines the printer confirmed, None before it is known."""
        if not self.lines_total:
            return None
        return min(1.0, self.lines_confirmed / self.lines_total)

    def as_dict(self) -> dict[str, Any]:
        return {k: getattr(self, k) for k in self.__dataclass_fields__} | {
            "state": str(self.state), "progress": self.progress}


class JobStore:
    """Thread-safe access to the jobs table (one connection, one lock; writes are tiny).

    `listeners` are called with the new row after any change to a job (from the changing
    thread, outside the lock): the station keeps its in-memory status from them, so neither
    status requests nor the writes themselves query the table again. A state change goes
    through `move`, which applies TRANSITIONS; `update` writes everything but the state.
    """

    def __init__(self, path: str | Path):
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self.listeners: list[Callable[[Job], None]] = []
        self.deleted_listeners: list[Callable[[Job], None]] = []
        self._lock = threading.Lock()
        self._db = sqlite3.connect(self.path, check_same_thread=False, isolation_level=None)
        self._db.row_factory = sqlite3.Row
        self._db.execute("PRAGMA journal_mode=WAL")  # readers never wait for the writers
        self._db.execute("PRAGMA synchronous=NORMAL")  # durable across a process crash
        self._db.executescript(_SCHEMA)
        have = {r["name"] for r in self._db.execute("PRAGMA table_info(jobs)")}
        for column, kind in _COLUMNS_ADDED.items():
            if column not in have:
                self._db.execute(f"ALTER TABLE jobs ADD COLUMN {column} {kind}")

    def close(self) -> None:
        with self._lock:
            self._db.close()

    def _changed(self, job: Job) -> None:
        for listener in self.listeners:
            listener(job)

    def _row(self, row: sqlite3.Row | None) -> Job | None:
        if row is None:
            return None
        data = dict(row)
        data["options"] = json.loads(data["options"])
        data["warnings"] = json.loads(data["warnings"] or "[]")
        data["state"] = JobState(data["state"])
        return Job(**data)

    def add(self, printer: str, name: str, source_path: str | Path, kind: str, size: int,
            options: dict[str, Any] | None = None, profile: str | None = None) -> Job:
        with self._lock:
            row = self._db.execute(
                "INSERT INTO jobs (printer, name, source_path, kind, size, options, state,"
                " created, profile) VALUES (?, ?, ?, ?, ?, ?, 'queued', ?, ?) RETURNING *",
                (printer, name, str(source_path), kind, size, json.dumps(options or {}),
                 time.time(), profile)).fetchone()
        job = self._row(row)
        assert job is not None
        self._changed(job)
        return job

    def get(self, job_id: int) -> Job | None:
        with self._lock:
            return self._row(self._db.execute("SELECT * FROM jobs WHERE id = ?",
                                              (job_id,)).fetchone())

    def list(self, printer: str | None = None, states: set[str] | frozenset[str] | None = None,
             limit: int = 100) -> list[Job]:
        """Newest first."""
        sql, args = "SELECT * FROM jobs WHERE 1=1", []
        if printer is not None:
            sql += " AND printer = ?"
            args.append(printer)
        if states:
            sql += f" AND state IN ({','.join('?' * len(states))})"
            args.extend(sorted(str(s) for s in states))
        sql += " ORDER BY id DESC LIMIT ?"
        args.append(limit)
        with self._lock:
            return [self._row(r) for r in self._db.execute(sql, args).fetchall()]

    def count(self, printer: str, states: set[str] | frozenset[str]) -> int:
        with self._lock:
            return self._db.execute(
                f"SELECT COUNT(*) FROM jobs WHERE printer = ? AND state IN "
                f"({','.join('?' * len(states))})",
                (printer, *sorted(str(s) for s in states))).fetchone()[0]

    def next_queued(self, printer: str, profile: str | None = None) -> Job | None:
        """The oldest job queued on this printer, or for any printer with `profile`."""
        with self._lock:
            return self._row(self._db.execute(
                "SELECT * FROM jobs WHERE state = 'queued' AND (printer = ? OR (printer = ?"
                " AND profile = ?)) ORDER BY " + QUEUE_ORDER + " LIMIT 1",
                (printer, ANY_PRINTER, profile)).fetchone())

    def update(self, job_id: int, **fields: Any) -> Job:
        """Write a job's fields other than its state (progress, paths, totals)."""
        unknown = set(fields) - _UPDATABLE
        if unknown:
            raise ValueError(f"not updatable: {', '.join(sorted(unknown))}"
                             + (" (a state changes through move())" if "state" in unknown
                                else ""))
        if "warnings" in fields:
            fields["warnings"] = json.dumps(fields["warnings"])
        with self._lock:
            if fields:
                cols = ", ".join(f"{k} = ?" for k in fields)
                row = self._db.execute(f"UPDATE jobs SET {cols} WHERE id = ? RETURNING *",
                                       (*fields.values(), job_id)).fetchone()
            else:
                row = self._db.execute("SELECT * FROM jobs WHERE id = ?", (job_id,)).fetchone()
        job = self._row(row)
        if job is None:
            raise KeyError(job_id)
        self._changed(job)
        return job

    def move(self, job_id: int, to: JobState | str, expect: Any = None,
             **fields: Any) -> Job | None:
        """Change a job's state as TRANSITIONS allows, with other fields in the same write.

        `expect` (a state or a set of them) is what the caller believes the job is in: when
        the job has moved on meanwhile (a cancel racing the worker that takes the job) the
        change is not made and None is returned. A change TRANSITIONS does not allow raises
        IllegalTransition. Returns the new row.
        """
        to = JobState(to)
        unknown = set(fields) - _UPDATABLE
        if unknown:
            raise ValueError(f"not updatable: {', '.join(sorted(unknown))}")
        if expect is not None:
            expected = {JobState(expect)} if isinstance(expect, str) else {
                JobState(e) for e in expect}
        else:
            expected = None
        fields = {"state": str(to), **fields}
        cols = ", ".join(f"{k} = ?" for k in fields)
        with self._lock:
            row = self._db.execute("SELECT state FROM jobs WHERE id = ?", (job_id,)).fetchone()
            if row is None:
                return None
            current = JobState(row["state"])
            if expected is not None and current not in expected:
                return None
            if to not in TRANSITIONS[current]:
                raise IllegalTransition(job_id, current, to)
            row = self._db.execute(
                f"UPDATE jobs SET {cols} WHERE id = ? AND state = ? RETURNING *",
                (*fields.values(), job_id, str(current))).fetchone()
        job = self._row(row)
        if job is not None:
            self._changed(job)
        return job

    def claim(self, job_id: int, from_state: str, to_state: str, **fields: Any) -> Job | None:
        """move() from exactly `from_state`: None when the job is no longer in it."""
        return self.move(job_id, to_state, expect=from_state, **fields)

    def queue(self, printer: str) -> list[Job]:
        """A printer's own queued jobs in the order they will print."""
        with self._lock:
            return [self._row(r) for r in self._db.execute(
                f"SELECT * FROM jobs WHERE printer = ? AND state = 'queued' ORDER BY "
                f"{QUEUE_ORDER}", (printer,)).fetchall()]

    def reorder(self, printer: str, job_ids: list[int]) -> bool:
        """Give the printer's queued jobs the order `job_ids` (every one of them, once) by
        handing out their existing sort keys, so later submissions still queue last. False
        when the queue changed meanwhile (a job started or was added)."""
        with self._lock:
            rows = self._db.execute(
                "SELECT id, COALESCE(rank, id) AS key FROM jobs WHERE printer = ? AND "
                f"state = 'queued' ORDER BY {QUEUE_ORDER}", (printer,)).fetchall()
            if sorted(r["id"] for r in rows) != sorted(job_ids):
                return False
            changed = [self._db.execute("UPDATE jobs SET rank = ? WHERE id = ? RETURNING *",
                                        (r["key"], job_id)).fetchone()
                       for job_id, r in zip(job_ids, rows)]
        for row in changed:
            self._changed(self._row(row))
        return True

    def reassign(self, job_id: int, printer: str) -> Job | None:
        """Put a queued job in another printer's queue (in submission order there); None when
        it is no longer queued."""
        with self._lock:
            row = self._db.execute(
                "UPDATE jobs SET printer = ?, rank = NULL WHERE id = ? AND state = 'queued' "
                "RETURNING *", (printer, job_id)).fetchone()
        job = self._row(row)
        if job is not None:
            self._changed(job)
        return job

    def delete(self, job_id: int) -> bool:
        with self._lock:
            row = self._db.execute("DELETE FROM jobs WHERE id = ? RETURNING *",
                                   (job_id,)).fetchone()
        job = self._row(row)
        if job is not None:
            for listener in self.deleted_listeners:
                listener(job)
        return job is not None

    def uses_source(self, source_path: str | Path, finished_too: bool = False) -> bool:
        """True when an unfinished job will still read this uploaded file (or, with
        `finished_too`, when any job in the history was made from it)."""
        unfinished = "" if finished_too else (
            " AND state NOT IN ('done', 'failed', 'cancelled', 'interrupted')")
        with self._lock:
            row = self._db.execute(
                f"SELECT 1 FROM jobs WHERE source_path = ?{unfinished} LIMIT 1",
                (str(source_path),)).fetchone()
        return row is not None

    # ---- the bed: what a farm must know before it starts the next job ---------------------

    def bed_clear(self, printer: str) -> bool:
        """True unless a job ended on this printer and nobody has cleared the bed since."""
        with self._lock:
            row = self._db.execute("SELECT clear FROM beds WHERE printer = ?",
                                   (printer,)).fetchone()
        return True if row is None else bool(row["clear"])

    def set_bed(self, printer: str, clear: bool, job: int | None = None) -> None:
        with self._lock:
            self._db.execute(
                "INSERT INTO beds (printer, clear, job, since) VALUES (?, ?, ?, ?) ON CONFLICT"
                " (printer) DO UPDATE SET clear = excluded.clear, job = excluded.job,"
                " since = excluded.since", (printer, int(clear), job, time.time()))

    def recover(self) -> list[Job]:
        """Start-up: settle the jobs a previous run left unfinished. Returns those interrupted.

        Every state a job can be in on the printer may end as interrupted, and slicing may go
        back to queued (TRANSITIONS), so this is the table's own rule applied in bulk."""
        now = time.time()
        on_printer = sorted(str(s) for s in ON_PRINTER)
        with self._lock:
            self._db.execute("UPDATE jobs SET state = 'queued', reason = '' "
                             "WHERE state = 'slicing'")
            rows = self._db.execute(
                f"UPDATE jobs SET state = 'interrupted', finished = ?, reason = "
                "'the daemon stopped while this job was on the printer; confirmed up to "
                "line ' || lines_confirmed || ' (not restarted: check the part)' "
                f"WHERE state IN ({','.join('?' * len(on_printer))}) RETURNING *",
                (now, *on_printer)).fetchall()
        return sorted((j for j in map(self._row, rows) if j is not None), key=lambda j: j.id)
