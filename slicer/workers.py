"""Both cores for the slicer: elementwise geometry calls split across threads.

Shapely 2's vectorised functions release the GIL while GEOS works, and the region stages are
made of such calls over arrays holding every layer's geometry at once (offsets, overlays,
simplification). Only calls that read their geometries go to the threads: GEOS's prepared
geometries build their indexes lazily and are not thread-safe (libgeos issue 825), and the
arrays hold one geometry object in many places (a shared empty region, a band's layer), so
shapely.prepare and the prepared predicates (covers, contains_xy) stay on the calling thread. Cutting those arrays into one contiguous chunk per worker and joining the
results gives the same geometries in the same order as one call, so the G-code is byte for byte
the single-worker run's, and no worker holds a copy of anything (threads share the arrays).

`using(jobs)` sets the worker count for the slicing done inside it (the CLI's `--jobs`, default:
the cores); `elementwise(fn, *args)` runs one such call.
"""
from __future__ import annotations

import os
import threading
from collections.abc import Callable, Iterator
from concurrent.futures import Future, ThreadPoolExecutor
from contextlib import contextmanager
from contextvars import ContextVar, copy_context

import numpy as np
import shapely

# below this many elements a chunk costs more in hand-over than GEOS saves
MIN_CHUNK = 32
# chunks per worker: the threads take the next chunk when done, so one dear chunk (the big
# layers of a part) does not leave the other core idle
CHUNKS_PER_WORKER = 4

# shapely calls that prepare geometries or use them prepared (see the module docstring)
_PREPARED = frozenset(getattr(shapely, name) for name in (
    "prepare", "covers", "covered_by", "contains", "contains_properly", "contains_xy",
    "intersects", "intersects_xy", "within", "touches", "crosses", "overlaps", "disjoint"))

_jobs: ContextVar[int] = ContextVar("slicer_jobs", default=1)
_pool: ThreadPoolExecutor | None = None
_pool_size = 0
_pool_lock = threading.Lock()  # a stage on a background thread may ask for the pool too


def default_jobs() -> int:
    """The cores this process may run on."""
    try:
        return max(len(os.sched_getaffinity(0)), 1)
    except AttributeError:  # not on Linux
        return max(os.cpu_count() or 1, 1)


@contextmanager
def using(jobs: int | None) -> Iterator[int]:
    """Slice with `jobs` workers inside the block (None: the cores; 1: no threads)."""
    n = default_jobs() if jobs is None else int(jobs)
    if n < 1:
        raise ValueError(f"jobs must be at least 1, not {jobs}")
    token = _jobs.set(n)
    try:
        yield n
    finally:
        _jobs.reset(token)


def current_jobs() -> int:
    return _jobs.get()


def _executor(workers: int) -> ThreadPoolExecutor:
    global _pool, _pool_size
    with _pool_lock:
        if _pool is None or _pool_size < workers:
            if _pool is not None:
                _pool.shutdown(wait=False)
            _pool = ThreadPoolExecutor(max_workers=workers, thread_name_prefix="slicer")
            _pool_size = workers
        return _pool


def stop_threads() -> None:
    """End the pool's threads (before a fork: slicer/forks.py); the next call makes new ones."""
    global _pool, _pool_size
    with _pool_lock:
        if _pool is not None:
            _pool.shutdown(wait=True)
        _pool, _pool_size = None, 0


def forget_threads() -> None:
    """In a forked child: the parent's pool threads are not here, so its pool is not ours."""
    global _pool, _pool_size, _pool_lock
    _pool, _pool_size, _pool_lock = None, 0, threading.Lock()


def elementwise(fn: Callable[..., np.ndarray], *args, **kwargs) -> np.ndarray:
    """fn(*args, **kwargs) for an elementwise function of the first argument's length; array
    arguments of that length are cut into chunks, everything else is passed whole."""
    if fn in _PREPARED:
        raise TypeError(f"{fn.__name__} uses prepared geometries, which are not thread-safe")
    n = len(args[0])
    jobs = min(current_jobs(), n // MIN_CHUNK)
    if jobs <= 1:
        return fn(*args, **kwargs)
    cuts = _balanced_cuts(args, n, min(jobs * CHUNKS_PER_WORKER, n // MIN_CHUNK))

    def part(k: int) -> np.ndarray:
        lo, hi = int(cuts[k]), int(cuts[k + 1])
        return fn(*(a[lo:hi] if isinstance(a, np.ndarray) and a.ndim and len(a) == n else a
                    for a in args), **kwargs)

    results: list[np.ndarray | None] = [None] * (len(cuts) - 1)

    def store(k: int) -> None:
        results[k] = part(k)

    _share(store, len(results), jobs)
    return np.concatenate(results)


def _share(task: Callable[[int], None], count: int, jobs: int) -> None:
    """task(0) .. task(count - 1) on this thread and up to jobs - 1 pool threads, each taking
    the next number when done. Helpers still queued when the work is done (the pool busy with
    another stage's chunks) are cancelled instead of waited for."""
    numbers = iter(range(count))  # next() on it is atomic under the GIL

    def drain() -> None:
        for k in numbers:
            task(k)

    pool = _executor(jobs - 1)
    pending = [pool.submit(drain) for _ in range(min(jobs, count) - 1)]
    try:
        drain()  # this thread takes its share too
    finally:
        for future in pending:
            if not future.cancel():
                future.exception()  # waits: nothing may still write after we return
    for future in pending:
        if not future.cancelled():
            future.result()


def _balanced_cuts(args: tuple, n: int, chunks: int) -> np.ndarray:
    """Chunk bounds with about equal vertex counts in the geometry arrays among `args` (GEOS's
    work grows with them: the layers of a part differ tenfold), at least MIN_CHUNK apart."""
    weight = np.ones(n)
    for a in args:
        if isinstance(a, np.ndarray) and a.dtype == object and a.ndim == 1 and len(a) == n:
            weight += shapely.get_num_coordinates(a)
    total = np.cumsum(weight)
    cuts = np.searchsorted(total, total[-1] * np.arange(1, chunks) / chunks)
    # merge chunks shorter than MIN_CHUNK into the next one (the cuts are sorted)
    keep = [0]
    for c in cuts:
        if c - keep[-1] >= MIN_CHUNK and n - c >= MIN_CHUNK:
            keep.append(int(c))
    return np.array(keep + [n], dtype=np.int64)


def each(fn: Callable[..., None], items: list[tuple]) -> None:
    """fn(*item) for every item, the items shared out over the workers (this thread takes
    its share, each thread the next item when done); for work whose items write to places of
    their own, so the order they finish in does not matter. The first exception is raised
    once all are done."""
    if current_jobs() <= 1 or len(items) <= 1:
        for item in items:
            fn(*item)
        return
    _share(lambda k: fn(*items[k]), len(items), current_jobs())


def in_background(fn: Callable[..., object], *args) -> Future:
    """fn(*args) on a thread of its own, with this thread's worker count, while the caller goes
    on; the future holds its value or its error. Not a pool thread: fn's own elementwise calls
    wait on the pool, which a pool thread must never do. A daemon thread, so an interrupted
    slicing does not wait for it."""
    future: Future = Future()
    context = copy_context()

    def run() -> None:
        if not future.set_running_or_notify_cancel():
            return
        try:
            future.set_result(context.run(fn, *args))
        except BaseException as error:  # handed to whoever reads the result
            future.set_exception(error)

    threading.Thread(target=run, name="slicer-background", daemon=True).start()
    return future
