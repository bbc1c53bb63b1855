"""The part read and repaired in a forked process while the command line is still being parsed.

An `adahost slice` process spends its first few hundred ms importing typer and pydantic and
building its settings, on one core, before it reads the STL; a large part's read and repair
(merged vertices, edge ids, winding and volume checks: ~0.25 s for 3DBenchy's 225k facets)
then runs on that same core. `start(path)` forks before any of those imports: the child
imports numpy, loads the mesh (slicer.mesh.load_stl) and sends it back pickled through a pipe,
while the parent goes on parsing on the other core. `take(path)` then gives the mesh to the
load stage, or None (the stage reads the file itself) when nothing was started for that file,
the file changed since, or the child failed: a broken STL is read and refused in the parent,
so its error is said exactly as without the preload.

Only this module's own stdlib imports are paid before the fork. A child nobody takes is killed
(`discard`); one whose parent died gets EPIPE on its write and ends, so nothing is left.
"""
from __future__ import annotations

import os
import pickle
import signal
import struct

MIN_BYTES = 1 << 20  # smaller files load in a few ms: not worth a process
_PIPE_BYTES = 1 << 20  # a bigger pipe buffer: fewer wake-ups while the mesh is sent

_pending: dict | None = None  # {"key", "pid", "fd"} of the child started for a file


def _key(path: str) -> tuple | None:
    try:
        st = os.stat(path)
    except OSError:
        return None
    return (os.path.realpath(path), st.st_dev, st.st_ino, st.st_size, st.st_mtime_ns)


def start(path: str) -> bool:
    """Fork a child that loads `path` (a regular file of at least MIN_BYTES); True if
    started. At most one preload runs at a time."""
    global _pending
    if _pending is not None or not hasattr(os, "fork"):
        return False
    key = _key(path)
    if key is None or key[3] < MIN_BYTES or not os.path.isfile(path):
        return False
    read_end, write_end = os.pipe()
    pid = os.fork()
    if pid == 0:  # the child: never returns
        os.close(read_end)
        _child(path, write_end)
    os.close(write_end)
    _pending = {"key": key, "pid": pid, "fd": read_end}
    return True


def _child(path: str, write_end: int) -> None:
    status = 0
    try:
        signal.signal(signal.SIGINT, signal.SIG_DFL)  # Ctrl-C: the parent says what happened
        try:
            import fcntl

            fcntl.fcntl(write_end, fcntl.F_SETPIPE_SZ, _PIPE_BYTES)
        except (ImportError, AttributeError, OSError):
            pass
        from slicer.mesh import load_stl

        # the arrays travel out of band (pickle protocol 5) and are read straight into
        # buffers the parent's arrays then use: no copy of the mesh beyond the pipe's
        arrays: list[pickle.PickleBuffer] = []
        head = pickle.dumps(load_stl(path), protocol=5, buffer_callback=arrays.append)
        parts = [head] + [a.raw() for a in arrays]
        sizes = struct.pack(f"<{len(parts) + 1}Q", len(parts), *(len(p) for p in parts))
        for part in [sizes, *parts]:
            data = memoryview(part)
            while data:
                data = data[os.write(write_end, data):]
    except BaseException:  # noqa: BLE001  (the parent reads the file itself)
        status = 1
    finally:
        os._exit(status)


def take(path) -> object | None:
    """The Mesh of `path` loaded by the preload, or None (load it here)."""
    global _pending
    pending, _pending = _pending, None
    if pending is None:
        return None
    if _key(str(path)) != pending["key"]:
        _end(pending, kill=True)
        return None
    try:
        with open(pending["fd"], "rb", buffering=0, closefd=False) as pipe:
            count = struct.unpack("<Q", _read(pipe, 8))[0]
            sizes = struct.unpack(f"<{count}Q", _read(pipe, 8 * count))
            parts = [_read(pipe, size) for size in sizes]
    except (OSError, ValueError, struct.error):
        parts = None
    except BaseException:  # interrupted while waiting: the child goes too
        _end(pending, kill=True)
        raise
    failed = _end(pending, kill=parts is None)
    if failed or parts is None:
        return None
    try:
        return pickle.loads(parts[0], buffers=parts[1:])
    except Exception:  # noqa: BLE001  (a damaged stream: read the file here)
        return None


def _read(pipe, size: int) -> bytearray:
    """Exactly `size` bytes; ValueError when the stream ends first."""
    buffer = bytearray(size)
    view, done = memoryview(buffer), 0
    while done < size:
        got = pipe.readinto(view[done:])
        if not got:
            raise ValueError("the preload ended early")
        done += got
    return buffer


def discard() -> None:
    """End a preload nobody took (a bad option, --help, an error before the load)."""
    global _pending
    pending, _pending = _pending, None
    if pending is not None:
        _end(pending, kill=True)


def _end(pending: dict, kill: bool) -> bool:
    """Close the pipe and reap the child (killed first if `kill`); True if it failed."""
    os.close(pending["fd"])
    if kill:
        try:
            os.kill(pending["pid"], signal.SIGKILL)
        except ProcessLookupError:
            pass
    try:
        _, status = os.waitpid(pending["pid"], 0)
    except ChildProcessError:
        return True
    return status != 0
