"""Both cores for the Python-level work: numbered tasks run in forked copies of this process.

Threads help only inside shapely's vectorised calls; the per-layer Python of the region and
toolpath stages (loops over islands and strokes, object creation, numpy's per-call cost) holds
the GIL, so on two threads it runs on one core. `run_tasks(fn, count)` runs fn(0) ..
fn(count - 1) in this process and in `workers.current_jobs() - 1` children made by os.fork:
a child starts with this process's memory shared copy-on-write, so the job (mesh, sections,
settings) is not copied per worker, and only each task's value travels back, pickled, through
a file. The processes take the next task number when done (a pipe holding one byte per task:
a read of one byte from a pipe is atomic), so one dear task does not leave a core idle.

Values come back in task order and do not depend on which process ran a task: with one worker
(or without os.fork) the same tasks run here one after another. A task that raised raises
here; a child that died without a value (killed, out of memory) has its tasks redone here.
Children run their tasks with one worker (no threads: a forked child has none of its parent's
threads), and end with os._exit, so they never flush the parent's buffered output or run its
exit handlers.
"""
from __future__ import annotations

import os
import pickle
import signal
import tempfile
from collections.abc import Callable

from slicer import workers

MAX_TASKS = 255  # task numbers travel as single bytes


def can_fork() -> bool:
    return hasattr(os, "fork")


def run_tasks(fn: Callable[[int], object], count: int) -> list:
    """[fn(0), ..., fn(count - 1)], shared out over this process and forked children."""
    if count > MAX_TASKS:
        raise ValueError(f"at most {MAX_TASKS} tasks, not {count}")
    children = min(workers.current_jobs(), count) - 1
    if children <= 0 or not can_fork():
        with workers.using(1):
            return [fn(k) for k in range(count)]
    workers.stop_threads()  # no pool thread may be mid-task while the memory is copied
    values: dict[int, object] = {}
    read_end, write_end = os.pipe()
    os.write(write_end, bytes(range(count)))
    os.close(write_end)  # the pipe now ends after the last task number
    spool = tempfile.mkdtemp(prefix="adahost-tasks-", dir=_spool_root())
    pids: dict[int, str] = {}
    try:
        for n in range(children):
            path = os.path.join(spool, f"{n}.pickle")
            pid = os.fork()
            if pid == 0:  # the child: never returns
                _child(fn, read_end, path)
            pids[pid] = path
        with workers.using(1):
            for k in _numbers(read_end):
                values[k] = fn(k)
        for pid, path in pids.items():
            values.update(_collect(pid, path))
        pids.clear()
    finally:
        os.close(read_end)
        for pid in pids:  # interrupted or failed here: the children go too
            _kill(pid)
        for name in os.listdir(spool):
            os.unlink(os.path.join(spool, name))
        os.rmdir(spool)
    with workers.using(1):
        for k in range(count):  # a child that died took its tasks with it
            if k not in values:
                values[k] = fn(k)
    return [_value(values[k]) for k in range(count)]


class _Raised:
    """A task's exception, carried back to the parent to be raised there."""

    def __init__(self, error: BaseException) -> None:
        self.error = error


def _value(value):
    if isinstance(value, _Raised):
        raise value.error
    return value


def _numbers(read_end: int):
    while True:
        got = os.read(read_end, 1)
        if not got:
            return
        yield got[0]


def _child(fn: Callable[[int], object], read_end: int, path: str) -> None:
    status = 0
    try:
        signal.signal(signal.SIGINT, signal.SIG_DFL)  # Ctrl-C: the parent cleans up
        workers.forget_threads()
        out: dict[int, object] = {}
        with workers.using(1):
            for k in _numbers(read_end):
                try:
                    out[k] = fn(k)
                except Exception as error:  # noqa: BLE001  (raised again in the parent)
                    out[k] = _Raised(error)
                    break
        with open(path + ".part", "wb") as fh:
            pickle.dump(out, fh, protocol=pickle.HIGHEST_PROTOCOL)
        os.replace(path + ".part", path)
    except BaseException:  # noqa: BLE001  (nothing may escape a forked child)
        status = 1
    finally:
        os._exit(status)


def _collect(pid: int, path: str) -> dict[int, object]:
    os.waitpid(pid, 0)
    try:
        with open(path, "rb") as fh:
            return pickle.load(fh)
    except (OSError, EOFError, pickle.UnpicklingError):
        return {}  # the child left nothing: its tasks are redone


def _kill(pid: int) -> None:
    try:
        os.kill(pid, signal.SIGKILL)
        os.waitpid(pid, 0)
    except (ProcessLookupError, ChildProcessError):
        pass


def _spool_root() -> str | None:
    """A RAM-backed directory where there is one: the values are read back at once."""
    shm = "/dev/shm"
    return shm if os.path.isdir(shm) and os.access(shm, os.W_OK) else None
