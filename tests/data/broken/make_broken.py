#!/usr/bin/env python3
"""Make the broken-input corpus: one tiny STL per way a file can be unusable.

Each file is named by its problem; tests/test_broken_inputs.py checks each gets its one-line
MeshError, and the `adahost slice` tests check each gets a non-zero exit. Run from anywhere:
python3 tests/data/broken/make_broken.py [OUT_DIR]  (default: this folder).
"""
from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent

# a unit box as 12 outward-wound triangles
BOX_CORNERS = np.array([[x, y, z] for x in (0, 1) for y in (0, 1) for z in (0, 1)], float)
BOX_FACES = np.array([[0, 1, 3], [0, 3, 2], [4, 6, 7], [4, 7, 5], [0, 4, 5], [0, 5, 1],
                      [2, 3, 7], [2, 7, 6], [0, 2, 6], [0, 6, 4], [1, 5, 7], [1, 7, 3]])
BOX = BOX_CORNERS[BOX_FACES]


def binary_stl(triangles: np.ndarray, header: bytes = b"adahost broken corpus") -> bytes:
    records = np.zeros(len(triangles), dtype=[("n", "<f4", 3), ("v", "<f4", (3, 3)),
                                              ("a", "<u2")])
    records["v"] = triangles
    count = np.array([len(triangles)], "<u4").tobytes()
    return header.ljust(80, b" ") + count + records.tobytes()


def ascii_stl(triangles: np.ndarray, name: str = "part") -> str:
    lines = [f"solid {name}"]
    for tri in triangles:
        lines += ["  facet normal 0 0 0", "    outer loop"]
        lines += [f"      vertex {x} {y} {z}" for x, y, z in tri]
        lines += ["    endloop", "  endfacet"]
    return "\n".join(lines + [f"endsolid {name}", ""])


def corpus() -> dict[str, bytes | None]:
    """File name -> content; None is a directory."""
    nan_box = BOX.copy()
    nan_box[3, 1, 2] = np.nan
    inverted_copy = (BOX + [3.0, 0.0, 0.0])[:, ::-1]
    collapsed = BOX.copy()
    collapsed[:, 1] = collapsed[:, 0]
    good_ascii = ascii_stl(BOX, "box")
    return {
        "empty.stl": b"",
        "too_short.stl": b"\x00\x01\x02 not much",
        "not_an_stl.stl": b"PK\x03\x04 this is a zip archive, not a mesh " * 4,
        "truncated_binary.stl": binary_stl(BOX)[:84 + 50 * 7 + 20],
        "binary_no_facets.stl": binary_stl(BOX[:0]),
        "ascii_no_facets.stl": b"solid nothing\nendsolid nothing\n",
        "truncated_ascii.stl": good_ascii[: good_ascii.index("endfacet", 800) - 30].encode(),
        "ascii_bad_number.stl": good_ascii.replace("vertex 1.0 1.0 1.0", "vertex 1.0 one 1.0",
                                                   1).encode(),
        "nan_coordinates.stl": binary_stl(nan_box),
        "inf_coordinates.stl": good_ascii.replace("vertex 0.0 0.0 1.0", "vertex 0.0 0.0 inf",
                                                  1).encode(),
        "flat.stl": binary_stl(BOX[[0, 1]]),  # the bottom square alone: no thickness
        "open_surface.stl": binary_stl(BOX[2:-2]),  # two sides missing: a hole no fill can close
        "degenerate_facets.stl": binary_stl(collapsed),  # every facet collapsed to an edge
        "zero_volume.stl": binary_stl(np.concatenate([BOX, inverted_copy])),
        "directory.stl": None,
    }


def main(out: Path = HERE) -> None:
    for name, content in corpus().items():
        target = out / name
        if content is None:
            target.mkdir(exist_ok=True)
            (target / ".gitkeep").write_bytes(b"")
        else:
            target.write_bytes(content)


if __name__ == "__main__":
    main(Path(sys.argv[1]) if len(sys.argv) > 1 else HERE)
