"""A job's toolpaths layer by layer, as compact JSON for the dashboard's 2D layer view.

The job's G-code is read once with slicer.gcode_reader (the same modal parser the estimator
uses, so any slicer's file works) and kept for the last few jobs asked about as float32 XY,
kind and layer columns - about 13 bytes a move. A layer is answered as polylines of one kind
each, coordinates rounded to 0.01 mm and flattened ([x0, y0, x1, y1, ...]), so a busy layer
is tens of kilobytes, not a row of objects per move. The parse runs in a child process (a
Python loop over every line: seconds of GIL for a big job on a Pi, which the printers'
streams must not wait behind), handing back the columns as an .npz file.
"""
from __future__ import annotations

import os
import subprocess
import sys
import tempfile
import threading
from collections import OrderedDict
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from host.daemon.errors import BadRequest, NotFound

CACHED_JOBS = 2
PARSE_TIMEOUT_S = 300.0
_FIELDS = ("x", "y", "z", "kind", "starts", "ends", "layer_numbers")
_KIND_NAMES = ("travel", "wall-outer", "wall-inner", "infill", "skin", "skirt")


@dataclass(frozen=True)
class LayerMoves:
    x: np.ndarray  # float32, end point of each move
    y: np.ndarray
    z: np.ndarray
    kind: np.ndarray  # uint8, slicer.moves kinds
    starts: np.ndarray  # row index where each layer (0..count-1) begins
    ends: np.ndarray
    layer_numbers: np.ndarray  # the `;LAYER:n` number of each of those layers

    @property
    def count(self) -> int:
        return len(self.starts)


def read_layers(gcode: Path) -> LayerMoves:
    from slicer.gcode_reader import read_moves

    moves, _ = read_moves(gcode)
    layer = moves["layer"]
    printed = np.flatnonzero(layer >= 0)
    if len(printed) == 0:
        empty = np.zeros(0, dtype=np.int64)
        return LayerMoves(moves["x"].astype(np.float32), moves["y"].astype(np.float32),
                          moves["z"].astype(np.float32), moves["kind"], empty, empty, empty)
    # a layer's rows are contiguous in the file; boundaries where the number changes
    lp = layer[printed]
    cut = np.flatnonzero(np.diff(lp) != 0) + 1
    first = np.concatenate(([0], cut))
    last = np.concatenate((cut, [len(lp)]))
    return LayerMoves(moves["x"].astype(np.float32), moves["y"].astype(np.float32),
                      moves["z"].astype(np.float32), moves["kind"].copy(),
                      printed[first], printed[last - 1] + 1, lp[first].astype(np.int64))


def layer_paths(moves: LayerMoves, index: int) -> dict[str, Any]:
    """Layer `index` (0-based position in the file) as polylines grouped by kind."""
    if not 0 <= index < moves.count:
        raise NotFound(f"no layer {index} (the job has {moves.count})")
    a, b = int(moves.starts[index]), int(moves.ends[index])
    kind = moves.kind[a:b]
    # move i runs from row i-1 to row i; a polyline is a run of moves of one extruding kind
    change = np.flatnonzero(np.concatenate(([True], kind[1:] != kind[:-1])))
    run_ends = np.concatenate((change[1:], [len(kind)]))
    x = np.round(moves.x.astype(np.float64), 2)
    y = np.round(moves.y.astype(np.float64), 2)
    paths = []
    for s, e in zip(change, run_ends):
        if not 1 <= kind[s] <= 5:
            continue
        rows = np.arange(max(a + s - 1, 0), a + e)
        flat = np.empty(2 * len(rows))
        flat[0::2], flat[1::2] = x[rows], y[rows]
        paths.append([int(kind[s]), flat.tolist()])
    z = float(moves.z[b - 1]) if b > a else 0.0
    return {"index": index, "layer": int(moves.layer_numbers[index]), "count": moves.count,
            "z": round(z, 3), "kinds": _KIND_NAMES, "paths": paths}


def layer_summary(moves: LayerMoves) -> dict[str, Any]:
    """The layer count and each layer's number and top Z, for the slider."""
    z = [round(float(moves.z[e - 1]), 3) for e in moves.ends]
    finite = np.isfinite(moves.x) & np.isfinite(moves.y) & (moves.kind >= 1) & (moves.kind <= 5)
    bounds = ([float(moves.x[finite].min()), float(moves.y[finite].min()),
               float(moves.x[finite].max()), float(moves.y[finite].max())]
              if finite.any() else [0.0, 0.0, 1.0, 1.0])
    return {"count": moves.count, "layers": moves.layer_numbers.tolist(), "z": z,
            "bounds": [round(v, 2) for v in bounds]}


def read_layers_in_subprocess(gcode: Path) -> LayerMoves:
    with tempfile.TemporaryDirectory(prefix="adahost-layers-") as tmp:
        out = Path(tmp) / "layers.npz"
        proc = subprocess.run([sys.executable, "-m", "host.daemon.layer_view", str(gcode),
                               str(out)], capture_output=True, text=True,
                              timeout=PARSE_TIMEOUT_S)
        if proc.returncode != 0:
            lines = [ln for ln in proc.stderr.strip().splitlines() if ln.strip()]
            raise BadRequest(f"cannot read the job's G-code: "
                             f"{lines[-1] if lines else proc.returncode}")
        with np.load(out) as data:
            return LayerMoves(*(data[f] for f in _FIELDS))


def _main(argv: list[str]) -> int:
    gcode, out = argv
    os.nice(10)  # the printers' streams come first
    try:
        moves = read_layers(Path(gcode))
    except Exception as exc:  # one line for the API's answer
        text = str(exc).strip().splitlines()
        print(text[0] if text else type(exc).__name__, file=sys.stderr)
        return 1
    np.savez(out, **{f: getattr(moves, f) for f in _FIELDS})
    return 0


class LayerCache:
    """The parsed moves of the last few jobs' G-code, keyed by path and modification time."""

    def __init__(self, size: int = CACHED_JOBS):
        self.size = size
        self._entries: OrderedDict[tuple[str, float], LayerMoves] = OrderedDict()
        self._lock = threading.Lock()

    def get(self, gcode: Path) -> LayerMoves:
        try:
            key = (str(gcode), gcode.stat().st_mtime)
        except OSError:
            raise NotFound(f"the job's G-code ({gcode.name}) is gone") from None
        with self._lock:
            if key in self._entries:
                self._entries.move_to_end(key)
                return self._entries[key]
        moves = read_layers_in_subprocess(gcode)  # outside the lock: blocks no other job
        with self._lock:
            self._entries[key] = moves
            while len(self._entries) > self.size:
                self._entries.popitem(last=False)
        return moves


if __name__ == "__main__":
    raise SystemExit(_main(sys.argv[1:]))
