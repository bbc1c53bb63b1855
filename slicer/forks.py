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

`run_tasks(fn, count, later=Later(make))`: a value the tasks need only part-way (the support
plan, which the region stages read only at their bridges) is made here on a thread of its own
once the children are forked, beside this process's own tasks, so it costs no core its wait;
it reaches the children pickled through a file, whose pipe is closed when it is there. A task
reads it with `later.get()`, which waits for it.
"""
from __future__ import annotations

import os
import pickle
import signal
import tempfile
import threading
from collections.abc import Callable
from contextvars import copy_context

from slicer import workers

MAX_TASKS = 255  # task numbers travel as single bytes


def can_fork() -> bool:
    return hasattr(os, "fork")


class Later:
    """A value made by `make()` beside the tasks (run_tasks' `later`); get() waits for it. Made
    once: outside run_tasks, get() makes it at once."""

    def __init__(self, make: Callable[[], object]) -> None:
        self._make = make
        self._done = False
        self._value: object = None
        self._error: BaseException | None = None
        self._thread: threading.Thread | None = None  # making it, in the parent
        self._ready = -1  # in a child: the pipe that ends when the file is there
        self._path = ""

    def get(self) -> object:
        if not self._done:
            if self._thread is not None:
                self._thread.join()
            elif self._ready >= 0:
                self._receive()
            else:
                self._run()
        if self._error is not None:
            raise self._error
        return self._value

    def _run(self) -> None:
        try:
            self._value = self._make()
        except BaseException as error:  # noqa: BLE001  (raised by get)
            self._error = error
        self._done = True

    def _start(self, write_end: int) -> None:
        """In the parent, once the children are forked: make the value on a thread (with this
        thread's worker count), then leave it for them in the file and close their pipe."""
        context = copy_context()

        def run() -> None:
            try:
                context.run(self._run)
                if self._error is None:
                    with open(self._path + ".part", "wb") as fh:
                        pickle.dump(self._value, fh, protocol=pickle.HIGHEST_PROTOCOL)
                    os.replace(self._path + ".part", self._path)
            except BaseException as error:  # noqa: BLE001  (the children find no file)
                self._error = self._error or error
            finally:
                os.close(write_end)

        self._thread = threading.Thread(target=run, name="slicer-later", daemon=True)
        self._thread.start()

    def _receive(self) -> None:
        while os.read(self._ready, 1):
            pass
        try:
            with open(self._path, "rb") as fh:
                self._value = pickle.load(fh)
        except OSError:
            self._error = RuntimeError("the value made beside the tasks did not come")
        self._done = True


def run_tasks(fn: Callable[[int], object], count: int, later: Later | None = None) -> list:
    """[fn(0), ..., fn(count - 1)], shared out over this process and forked children; `later`
    is made beside them (see the module's docstring)."""
    if count > MAX_TASKS:
        raise ValueError(f"at most {MAX_TASKS} tasks, not {count}")
    children = min(workers.current_jobs(), count) - 1
    if children <= 0 or not can_fork():
        if later is not None:
            later.get()
        with workers.using(1):
            return [fn(k) for k in range(count)]
    workers.stop_threads()  # no pool thread may be mid-task while the memory is copied
    values: dict[int, object] = {}
    read_end, write_end = os.pipe()
    os.write(write_end, bytes(range(count)))
    os.close(write_end)  # the pipe now ends after the last task number
    spool = tempfile.mkdtemp(prefix="adahost-tasks-", dir=_spool_root())
    pids: dict[int, str] = {}
    ready = os.pipe() if later is not None else None
    if later is not None:
        later._ready, later._path = ready[0], os.path.join(spool, "later.pickle")
    try:
        for n in range(children):
            path = os.path.join(spool, f"{n}.pickle")
            pid = os.fork()
            if pid == 0:  # the child: never returns
                if ready is not None:
                    os.close(ready[1])
                _child(fn, read_end, path)
            pids[pid] = path
        if later is not None:
            later._ready = -1
            later._start(ready[1])
            ready = (ready[0], -1)  # the thread closes the write end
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
        if ready is not None:
            os.close(ready[0])
            if ready[1] >= 0:  # no thread was started: it is ours to close
                os.close(ready[1])
        if later is not None and later._thread is not None:
            later._thread.join()  # nothing may write to the spool after it is gone
        for name in os.listdir(spool):
            os.unlink(os.path.join(spool, name))
        os.rmdir(spool)
    with workers.using(1):
        for k in range(count):  # a child that died took its tasks with it
            if k not in values:
                values[k] = fn(k)
    if later is not None:
        later.get()  # its own error before a child's "did not come"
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
