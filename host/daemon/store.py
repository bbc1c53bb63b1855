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

State = Literal["queued", "slicing", "heating", "printing", "paused", "done", "failed",
                "cancelled", "interrupted"]
STATES: tuple[str, ...] = State.__args__  # type: ignore[attr-defined]
ACTIVE = frozenset({"slicing", "heating", "printing", "paused"})  # the printer is busy with it
ON_PRINTER = frozenset({"heating", "printing", "paused"})  # lines have gone to the printer
FINISHED = frozenset({"done", "failed", "cancelled", "interrupted"})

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
"""
_UPDATABLE = frozenset({"gcode_path", "state", "lines_total", "lines_confirmed", "layer",
                        "layer_count", "remaining_s", "estimated_s", "reason", "started", "finished"})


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
    state: State = "queued"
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

    @property
    def progress(self) -> float | None:
        """Fraction of the job's lines the printer confirmed, None before it is known."""
        if not self.lines_total:
            return None
        return min(1.0, self.lines_confirmed / self.lines_total)

    def as_dict(self) -> dict[str, Any]:
        return {k: getattr(self, k) for k in self.__dataclass_fields__} | {
            "progress": self.progress}


class JobStore:
    """Thread-safe access to the jobs table (one connection, one lock; writes are tiny).

    `listeners` are called with a printer's name after any change to one of its jobs (from
    the changing thread, outside the lock): the station keeps its in-memory status from them,
    so status requests never query the table.
    """

    def __init__(self, path: str | Path):
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self.listeners: list[Callable[[str], None]] = []
        self._lock = threading.Lock()
        self._db = sqlite3.connect(self.path, check_same_thread=False, isolation_level=None)
        self._db.row_factory = sqlite3.Row
        self._db.execute("PRAGMA journal_mode=WAL")  # readers never wait for the writers
        self._db.execute("PRAGMA synchronous=NORMAL")  # durable across a process crash
        self._db.executescript(_SCHEMA)

    def close(self) -> None:
        with self._lock:
            self._db.close()

    def _changed(self, printer: str) -> None:
        for listener in self.listeners:
            listener(printer)

    def _row(self, row: sqlite3.Row | None) -> Job | None:
        if row is None:
            return None
        data = dict(row)
        data["options"] = json.loads(data["options"])
        return Job(**data)

    def add(self, printer: str, name: str, source_path: str | Path, kind: str, size: int,
            options: dict[str, Any] | None = None) -> Job:
        with self._lock:
            cur = self._db.execute(
                "INSERT INTO jobs (printer, name, source_path, kind, size, options, state,"
                " created) VALUES (?, ?, ?, ?, ?, ?, 'queued', ?)",
                (printer, name, str(source_path), kind, size, json.dumps(options or {}),
                 time.time()))
            job_id = cur.lastrowid
        self._changed(printer)
        return self.get(job_id)  # type: ignore[return-value]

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
            args.extend(sorted(states))
        sql += " ORDER BY id DESC LIMIT ?"
        args.append(limit)
        with self._lock:
            return [self._row(r) for r in self._db.execute(sql, args).fetchall()]

    def count(self, printer: str, states: set[str] | frozenset[str]) -> int:
        with self._lock:
            return self._db.execute(
                f"SELECT COUNT(*) FROM jobs WHERE printer = ? AND state IN "
                f"({','.join('?' * len(states))})", (printer, *sorted(states))).fetchone()[0]

    def next_queued(self, printer: str) -> Job | None:
        with self._lock:
            return self._row(self._db.execute(
                "SELECT * FROM jobs WHERE printer = ? AND state = 'queued' ORDER BY id LIMIT 1",
                (printer,)).fetchone())

    def update(self, job_id: int, **fields: Any) -> Job:
        unknown = set(fields) - _UPDATABLE
        if unknown:
            raise ValueError(f"not updatable: {', '.join(sorted(unknown))}")
        if "state" in fields and fields["state"] not in STATES:
            raise ValueError(f"unknown job state {fields['state']!r}")
        if fields:
            cols = ", ".join(f"{k} = ?" for k in fields)
            with self._lock:
                self._db.execute(f"UPDATE jobs SET {cols} WHERE id = ?",
                                 (*fields.values(), job_id))
        job = self.get(job_id)
        if job is None:
            raise KeyError(job_id)
        self._changed(job.printer)
        return job

    def claim(self, job_id: int, from_state: str, to_state: str, **fields: Any) -> Job | None:
        """Move a job from one state to another only if it is still in `from_state`.

        The API and a worker may race (a cancel arriving as the worker picks the job up); the
        one whose UPDATE matches wins, the other gets None.
        """
        fields = {"state": to_state, **fields}
        cols = ", ".join(f"{k} = ?" for k in fields)
        with self._lock:
            cur = self._db.execute(f"UPDATE jobs SET {cols} WHERE id = ? AND state = ?",
                                   (*fields.values(), job_id, from_state))
            changed = cur.rowcount == 1
        if not changed:
            return None
        job = self.get(job_id)
        if job is not None:
            self._changed(job.printer)
        return job

    def delete(self, job_id: int) -> bool:
        job = self.get(job_id)
        with self._lock:
            deleted = self._db.execute("DELETE FROM jobs WHERE id = ?", (job_id,)).rowcount == 1
        if deleted and job is not None:
            self._changed(job.printer)
        return deleted

    def uses_source(self, source_path: str | Path) -> bool:
        """True when an unfinished job will still read this uploaded file."""
        with self._lock:
            row = self._db.execute(
                "SELECT 1 FROM jobs WHERE source_path = ? AND state NOT IN "
                "('done', 'failed', 'cancelled', 'interrupted') LIMIT 1",
                (str(source_path),)).fetchone()
        return row is not None

    def recover(self) -> list[Job]:
        """Start-up: settle the jobs a previous run left unfinished. Returns those interrupted."""
        now = time.time()
        with self._lock:
            self._db.execute("UPDATE jobs SET state = 'queued', reason = '' "
                             "WHERE state = 'slicing'")
            rows = self._db.execute(
                "SELECT id FROM jobs WHERE state IN ('heating', 'printing', 'paused')").fetchall()
            for row in rows:
                self._db.execute(
                    "UPDATE jobs SET state = 'interrupted', finished = ?, reason = "
                    "'the daemon stopped while this job was on the printer; confirmed up to "
                    "line ' || lines_confirmed || ' (not restarted: check the part)' "
                    "WHERE id = ?", (now, row["id"]))
        return [j for j in (self.get(r["id"]) for r in rows) if j is not None]
