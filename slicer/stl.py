"""Reading STL files into a triangle array, as the paper's section 4.1 does.

The format is told by size, not by the first word: a binary STL is exactly 84 + 50 * n bytes
where n is the count at byte 80, and its free-form header may well begin with "solid". Anything
else that begins with "solid" is read as ASCII. Both readers are vectorised (np.frombuffer on
the binary records, one token split for ASCII); every problem is a one-line MeshError naming
the file.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from slicer.errors import MeshError

HEADER_BYTES = 84
RECORD = np.dtype([("normal", "<f4", (3,)), ("vertices", "<f4", (3, 3)), ("attr", "<u2")])
assert RECORD.itemsize == 50
# a header count above this (a 5 GB file) is not a truncated STL but some other file's bytes
MAX_FACETS = 100_000_000


def read_stl(path: str | Path) -> tuple[np.ndarray, str]:
    """The (F, 3, 3) float64 triangles of an STL file and its format ("ascii" | "binary").

    Checks the file is an STL and its coordinates are finite; repair is the mesh stage's job.
    """
    path = Path(path)
    data = _read_bytes(path)
    if not data:
        raise MeshError(f"{path}: empty file (0 bytes)")
    if len(data) >= HEADER_BYTES:
        count = int(np.frombuffer(data, "<u4", 1, 80)[0])
        if len(data) == HEADER_BYTES + RECORD.itemsize * count:
            return _finite(path, _binary_triangles(path, data, count)), "binary"
    if data.lstrip()[:5].lower() == b"solid":
        return _finite(path, _ascii_triangles(path, data)), "ascii"
    if len(data) < HEADER_BYTES:
        raise MeshError(f"{path}: not an STL file ({len(data)} bytes, too short for a binary "
                        "STL header and not starting with 'solid')")
    expected = HEADER_BYTES + RECORD.itemsize * count
    if len(data) < expected and count <= MAX_FACETS:
        held = (len(data) - HEADER_BYTES) // RECORD.itemsize
        raise MeshError(f"{path}: truncated binary STL: the header promises {count} facets "
                        f"({expected} bytes) but the file has {len(data)} bytes ({held} whole "
                        "facets), or it is not an STL at all")
    raise MeshError(f"{path}: not an STL file (it does not start with 'solid' and its size, "
                    f"{len(data)} bytes, does not match a binary STL of {count} facets)")


def _read_bytes(path: Path) -> bytes:
    try:
        return path.read_bytes()
    except IsADirectoryError:
        raise MeshError(f"{path}: is a directory, not an STL file") from None
    except FileNotFoundError:
        raise MeshError(f"{path}: no such file") from None
    except OSError as exc:
        raise MeshError(f"{path}: cannot read: {exc.strerror or exc}") from None


def _binary_triangles(path: Path, data: bytes, count: int) -> np.ndarray:
    if count == 0:
        raise MeshError(f"{path}: binary STL with no facets")
    records = np.frombuffer(data, RECORD, count, HEADER_BYTES)
    return records["vertices"].astype(np.float64)


def _ascii_triangles(path: Path, data: bytes) -> np.ndarray:
    """Vertices are the three tokens after each `vertex`; the structure is checked by counts."""
    tokens = np.array(data.split())
    keywords = tokens
    if not (keywords == b"vertex").any():
        keywords = np.char.lower(tokens)  # an exporter writing VERTEX in capitals
    is_vertex = keywords == b"vertex"
    n_vertex = int(is_vertex.sum())
    n_facet = int((keywords == b"facet").sum())
    n_endfacet = int((keywords == b"endfacet").sum())
    if n_facet == 0 and n_vertex == 0:
        raise MeshError(f"{path}: ASCII STL with no facets")
    if n_endfacet != n_facet or n_vertex != 3 * n_facet:
        raise MeshError(f"{path}: malformed or truncated ASCII STL: {n_facet} 'facet', "
                        f"{n_endfacet} 'endfacet' and {n_vertex} 'vertex' keywords "
                        "(each facet needs exactly 3 vertices)")
    where = np.flatnonzero(is_vertex)
    tail = np.char.lower(tokens[where[-1] + 1:]) if n_vertex else np.char.lower(tokens)
    if not (tail == b"endsolid").any():
        raise MeshError(f"{path}: truncated ASCII STL: it does not end with 'endsolid'")
    if where[-1] + 3 >= tokens.size:
        raise MeshError(f"{path}: truncated ASCII STL: the last vertex lacks coordinates")
    numbers = tokens[where[:, None] + np.arange(1, 4)]
    try:
        coords = numbers.astype(np.float64)
    except ValueError:
        bad = next(i for i, t in enumerate(numbers.ravel()) if not _is_number(t))
        raise MeshError(f"{path}: ASCII STL vertex {bad // 3 + 1} has a coordinate that is "
                        f"not a number: {numbers.ravel()[bad].decode(errors='replace')!r}"
                        ) from None
    return coords.reshape(-1, 3, 3)


def _is_number(token: bytes) -> bool:
    try:
        float(token)
    except ValueError:
        return False
    return True


def _finite(path: Path, triangles: np.ndarray) -> np.ndarray:
    bad = ~np.isfinite(triangles).all(axis=(1, 2))
    if bad.any():
        raise MeshError(f"{path}: NaN or infinite coordinates in {int(bad.sum())} of "
                        f"{len(triangles)} facets (first: facet {int(np.argmax(bad)) + 1})")
    return triangles
