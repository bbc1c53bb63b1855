"""The part as an indexed, closed, outward-wound triangle mesh; reading, orienting, placing.

Paper 4.1: read the STL (ASCII or binary), check it is a closed surface with a known inside
(slicer.meshrepair), choose the build axis among the part's axes with a rotation about it,
then put it on the bed.

The format is told by size, not by the first word: a binary STL is exactly 84 + 50 * n bytes
where n is the count at byte 80, and its free-form header may well begin with "solid". Anything
else that begins with "solid" is read as ASCII. Both readers are vectorised (np.frombuffer on
the binary records, one token split for ASCII); every problem is a one-line MeshError naming
the file.
"""
from __future__ import annotations

import weakref
from dataclasses import dataclass, field
from functools import cached_property
from pathlib import Path
from typing import TYPE_CHECKING, Callable, TypeVar

import numpy as np

from slicer.errors import MeshError, SliceError
from slicer.meshrepair import column_bounds, edge_ids, repair, signed_volume

if TYPE_CHECKING:
    import trimesh

    from slicer.settings import MachineSpec  # annotations only: a preload needs no pydantic

HEADER_BYTES = 84
RECORD = np.dtype([("normal", "<f4", (3,)), ("vertices", "<f4", (3, 3)), ("attr", "<u2")])
# a header count above this (a 5 GB file) is not a truncated STL but some other file's bytes
MAX_FACETS = 100_000_000
# the cyclic permutation that brings each part axis to +Z (a proper rotation: windings stay outward)
_AXIS_TO_Z = {"x": (1, 2, 0), "y": (2, 0, 1), "z": (0, 1, 2)}


@dataclass(frozen=True, eq=False)
class Mesh:
    vertices: np.ndarray  # (V, 3) float64, merged (shared vertices), mm
    faces: np.ndarray  # (F, 3) int64 indices, consistently wound, outward normals
    name: str  # file stem
    source_format: str  # "ascii" | "binary" | "generated"
    repairs: tuple[str, ...] = ()  # one short phrase per repair done
    # (F, 3) edge ids when already known (the repair computes them); else found on first use
    known_edges: np.ndarray | None = field(default=None, repr=False)

    @cached_property
    def triangles(self) -> np.ndarray:
        """(F, 3, 3) corner coordinates."""
        return self.vertices[self.faces]

    @cached_property
    def normals(self) -> np.ndarray:
        """(F, 3) unit outward normals from the winding (zero for zero-area facets)."""
        t = self.triangles
        n = np.cross(t[:, 1] - t[:, 0], t[:, 2] - t[:, 0])
        length = np.linalg.norm(n, axis=1, keepdims=True)
        return np.divide(n, length, out=np.zeros_like(n), where=length > 0)

    @cached_property
    def bounds(self) -> np.ndarray:
        """(2, 3): min corner, max corner."""
        return np.array(column_bounds(self.vertices))

    @property
    def extents(self) -> np.ndarray:
        return self.bounds[1] - self.bounds[0]

    @property
    def facet_count(self) -> int:
        return len(self.faces)

    @cached_property
    def volume(self) -> float:
        """mm^3, positive for the outward winding every Mesh has."""
        return signed_volume(self.vertices, self.faces)

    @cached_property
    def face_edges(self) -> np.ndarray:
        """(F, 3) id of the unique undirected edge from corner k to corner k+1 of each facet.

        The contour stage names crossing points by these ids, so chaining never compares floats.
        """
        if self.known_edges is not None:
            return self.known_edges
        return edge_ids(self.faces, len(self.vertices))

    def to_trimesh(self) -> "trimesh.Trimesh":
        import trimesh

        return trimesh.Trimesh(self.vertices.copy(), self.faces.copy(), process=False)

    def moved(self, vertices: np.ndarray) -> "Mesh":
        """The same surface with its vertices moved by a proper rigid motion."""
        return Mesh(vertices, self.faces, self.name, self.source_format, self.repairs,
                    self.known_edges)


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
    tokens = data.lower().split()  # keywords in any case; 1E-3 and INF still parse
    regular = _regular_ascii(tokens)
    return regular if regular is not None else _any_ascii(path, tokens)


# a facet as nearly every exporter writes it: 21 tokens, keywords at these offsets
_FACET_TOKENS = 21
_KEYWORDS_AT = {0: b"facet", 1: b"normal", 5: b"outer", 6: b"loop", 7: b"vertex", 11: b"vertex",
                15: b"vertex", 19: b"endloop", 20: b"endfacet"}
_NUMBERS_AT = (8, 9, 10, 12, 13, 14, 16, 17, 18)


def _regular_ascii(tokens: list[bytes]) -> np.ndarray | None:
    """The fast path: facets in the one usual layout, read by strided slices of the token list;
    None when the file is laid out otherwise or holds a bad number (the general path says
    what is wrong)."""
    try:
        first = tokens.index(b"facet")
        last = len(tokens) - 1 - tokens[::-1].index(b"endfacet")
    except ValueError:
        return None
    body = tokens[first:last + 1]
    n, rest = divmod(len(body), _FACET_TOKENS)
    if rest or b"endsolid" not in tokens[last + 1:]:
        return None
    if any(body[k::_FACET_TOKENS].count(word) != n for k, word in _KEYWORDS_AT.items()):
        return None
    try:
        columns = [np.fromiter(map(float, body[k::_FACET_TOKENS]), np.float64, n)
                   for k in _NUMBERS_AT]
    except ValueError:
        return None
    return np.column_stack(columns).reshape(-1, 3, 3)


def _any_ascii(path: Path, tokens: list[bytes]) -> np.ndarray:
    """Vertices are the three tokens after each `vertex`; the structure is checked by counts."""
    tokens = np.array(tokens)
    is_vertex = tokens == b"vertex"
    n_vertex = int(is_vertex.sum())
    n_facet = int((tokens == b"facet").sum())
    n_endfacet = int((tokens == b"endfacet").sum())
    if n_facet == 0 and n_vertex == 0:
        raise MeshError(f"{path}: ASCII STL with no facets")
    if n_endfacet != n_facet or n_vertex != 3 * n_facet:
        raise MeshError(f"{path}: malformed or truncated ASCII STL: {n_facet} 'facet', "
                        f"{n_endfacet} 'endfacet' and {n_vertex} 'vertex' keywords "
                        "(each facet needs exactly 3 vertices)")
    where = np.flatnonzero(is_vertex)
    if not (tokens[where[-1] + 1:] == b"endsolid").any():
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


def load_stl(path: str | Path) -> Mesh:
    """Read, check and repair an STL; MeshError("<file>: <problem>") on bad input."""
    path = Path(path)
    triangles, fmt = read_stl(path)
    fixed = repair(str(path), triangles)
    return Mesh(fixed.vertices, fixed.faces, path.stem, fmt, fixed.repairs, fixed.edges)


def mesh_from_triangles(triangles: np.ndarray, name: str = "generated") -> Mesh:
    """A Mesh from an (F, 3, 3) triangle soup, checked and repaired like a file."""
    fixed = repair(name, np.asarray(triangles, dtype=np.float64))
    return Mesh(fixed.vertices, fixed.faces, name, "generated", fixed.repairs, fixed.edges)


def mesh_from_trimesh(tm: "trimesh.Trimesh", name: str = "generated") -> Mesh:
    """For tests and examples: any trimesh, checked and repaired like a file."""
    return mesh_from_triangles(np.asarray(tm.triangles, dtype=np.float64), name)


def orient(mesh: Mesh, axis: str = "z", rotate_deg: float = 0.0) -> Mesh:
    """Paper 4.1: the part's `axis` becomes the build (+Z) axis, then a turn about it (CCW
    seen from above). With "-x", "-y" or "-z" the axis points down instead: the part turned
    over ("-z": upside down)."""
    flipped = axis.startswith("-")
    base = axis[1:] if flipped else axis
    if base not in _AXIS_TO_Z:
        raise SliceError(f"axis '{axis}': expected x, y, z, -x, -y or -z")
    vertices = mesh.vertices[:, _AXIS_TO_Z[base]]
    if flipped:
        # half a turn about X (y and z both negated): a rotation, so never a mirror image
        vertices = vertices * np.array([1.0, -1.0, -1.0])
    if rotate_deg % 360.0:
        c, s = np.cos(np.radians(rotate_deg)), np.sin(np.radians(rotate_deg))
        x, y = vertices[:, 0], vertices[:, 1]
        vertices = np.column_stack([c * x - s * y, s * x + c * y, vertices[:, 2]])
    elif axis == "z":
        return mesh
    return mesh.moved(np.ascontiguousarray(vertices))


def place_on_bed(mesh: Mesh, machine: MachineSpec) -> Mesh:
    """Lowest point at z = 0, XY centred on the bed; SliceError when it does not fit."""
    size = mesh.extents
    room = np.array([machine.bed_x, machine.bed_y, machine.max_z])
    if (size > room + 1e-9).any():
        raise SliceError(
            f"part {mesh.name} is {size[0]:.1f} x {size[1]:.1f} x {size[2]:.1f} mm, larger than "
            f"the build volume {room[0]:g} x {room[1]:g} x {room[2]:g} mm "
            "(try another --axis or --rotate, or scale the part)")
    centre = np.zeros(2) if machine.origin_at_center else 0.5 * room[:2]
    lo, hi = mesh.bounds
    shift = np.array([*(centre - 0.5 * (lo[:2] + hi[:2])), -lo[2]])
    return mesh.moved(mesh.vertices + shift)


Built = TypeVar("Built")


def per_mesh(build: Callable[["Mesh"], Built]) -> Callable[["Mesh"], Built]:
    """`build(mesh)` done once per mesh and kept while the mesh lives (the stages that share
    a per-mesh table, the schedule and the slicer, then build it once)."""
    cache: "weakref.WeakKeyDictionary[Mesh, Built]" = weakref.WeakKeyDictionary()

    def get(mesh: "Mesh") -> Built:
        value = cache.get(mesh)
        if value is None:
            value = cache[mesh] = build(mesh)
        return value
    return get
