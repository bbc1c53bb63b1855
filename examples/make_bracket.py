#!/usr/bin/env python3
"""Make examples/bracket.stl: a small L-bracket with a through hole and a curved face.

The part gives adaptive slicing something to do: a flat base (feature heights at 0 and 6 mm),
a horizontal hole through the upright (its section area changes fast near the top and bottom
of the hole), a rounded top (a cylinder lying along X) and a vertical bolt hole in the base.
50 x 30 x 26 mm, a few minutes to print on the simulated printer at its speed-up.

Needs manifold3d (pip install 'adahost[examples]'). Usage: python3 examples/make_bracket.py [OUT]
"""
import sys
from pathlib import Path

import manifold3d as m3
import numpy as np
import trimesh

SEGMENTS = 96


def box(x0, x1, y0, y1, z0, z1):
    return m3.Manifold.cube([x1 - x0, y1 - y0, z1 - z0]).translate([x0, y0, z0])


def cylinder_x(r, y, z, x0, x1):
    return m3.Manifold.cylinder(x1 - x0, r, r, SEGMENTS).rotate([0, 90, 0]).translate([x0, y, z])


def cylinder_y(r, x, z, y0, y1):
    return m3.Manifold.cylinder(y1 - y0, r, r, SEGMENTS).rotate([-90, 0, 0]).translate([x, y0, z])


def cylinder_z(r, x, y, z0, z1):
    return m3.Manifold.cylinder(z1 - z0, r, r, SEGMENTS).translate([x, y, z0])


def bracket() -> m3.Manifold:
    base = box(-25, 25, -15, 15, 0, 6)
    upright = box(-25, 25, -15, -7, 0, 22) + cylinder_x(4.0, -11, 22, -25, 25)  # rounded top
    part = base + upright
    part = part - cylinder_y(4.5, 0, 14, -16, -6)  # horizontal hole through the upright
    part = part - cylinder_z(3.0, 12, 5, -1, 7)  # vertical bolt hole in the base
    part = part - cylinder_z(3.0, -12, 5, -1, 7)
    return part


def main() -> None:
    out = Path(sys.argv[1]) if len(sys.argv) > 1 else Path(__file__).with_name("bracket.stl")
    mesh = bracket().to_mesh()
    verts = np.asarray(mesh.vert_properties)[:, :3]
    tm = trimesh.Trimesh(verts, np.asarray(mesh.tri_verts), process=True)
    tm.apply_translation(-np.array([*tm.bounds.mean(axis=0)[:2], tm.bounds[0, 2]]))
    tm.export(out)
    print(f"{out}: {len(tm.faces)} triangles, extents {np.round(tm.extents, 2).tolist()} mm, "
          f"volume {tm.volume:.0f} mm^3, watertight {tm.is_watertight}")


if __name__ == "__main__":
    main()
