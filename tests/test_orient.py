"""Build orientation: the six directions of slicer.mesh.orient (upside down too) and
`--orient auto` on slice, print, estimate, inspect, preview and layers.

The part is a mushroom (a 4 mm stem 6 mm high under a 14 mm cap 2 mm thick, turned about Z):
upright its cap hangs 5 mm past the stem, on its side the stem sticks out 5 mm over the bed, and
only upside down (cap on the bed) does nothing hang, so "-z" is the one right answer.
"""
from __future__ import annotations

import json
import re

import numpy as np
import pytest
import trimesh

from conftest import EXAMPLE_STL
from host import exitcodes
from host.config import load_printer
from slicer.errors import SliceError
from slicer.mesh import mesh_from_trimesh, orient
from slicer.settings import SliceSettings
from test_cli_print import small_gcode
from test_cli_slice import run

MACHINE = load_printer("generic_marlin").machine
PROFILE = [[0, 0], [2, 0], [2, 6], [7, 6], [7, 8], [0, 8]]  # (radius, z), turned about Z


def mushroom_trimesh() -> trimesh.Trimesh:
    return trimesh.creation.revolve(np.array(PROFILE, float), sections=32)


@pytest.fixture
def mushroom_stl(tmp_path):
    path = tmp_path / "mushroom.stl"
    mushroom_trimesh().export(path)
    return path


def test_minus_z_turns_the_part_upside_down_without_mirroring():
    mesh = mesh_from_trimesh(mushroom_trimesh(), "mushroom")
    over = orient(mesh, "-z")
    assert over.volume == pytest.approx(mesh.volume)  # outward normals: a rotation, no mirror
    assert over.volume > 0
    cap = mesh.vertices[:, 2] > 7.5  # the cap's top, the highest vertices upright
    assert over.vertices[cap, 2].max() == pytest.approx(over.bounds[0, 2])  # now the lowest
    assert over.extents == pytest.approx(mesh.extents)


@pytest.mark.parametrize("axis, down", [("-x", 0), ("-y", 1)])
def test_minus_x_and_minus_y_point_that_axis_down(axis, down):
    box = trimesh.creation.box([10, 20, 30])
    wedge = mesh_from_trimesh(trimesh.creation.cone(radius=2, height=10, sections=16)
                              .apply_transform(trimesh.transformations.rotation_matrix(
                                  np.pi / 2, [0, 1, 0] if down == 0 else [-1, 0, 0])))
    turned = orient(wedge, axis)
    apex = turned.vertices[np.argmax(wedge.vertices[:, down])]  # the tip, on +x or +y
    assert apex[2] == pytest.approx(turned.bounds[0, 2])  # at the bottom
    assert turned.volume == pytest.approx(wedge.volume) and turned.volume > 0
    sized = orient(mesh_from_trimesh(box), axis)
    assert sized.extents[2] == pytest.approx(10 if down == 0 else 20)


def test_an_unknown_axis_names_all_six():
    with pytest.raises(SliceError, match=r"expected x, y, z, -x, -y or -z"):
        orient(mesh_from_trimesh(mushroom_trimesh()), "+w")
    assert SliceSettings(axis="-z").axis == "-z"


def test_orient_auto_turns_the_mushroom_upside_down():
    from slicer.orient import choose_orientation

    choice = choose_orientation(mesh_from_trimesh(mushroom_trimesh(), "mushroom"),
                                SliceSettings(support="buildplate"), MACHINE)
    assert len(choice.candidates) == 12  # six directions, two turns each
    by_axis = {}
    for c in choice.candidates:
        by_axis.setdefault(c.axis, []).append(c.support_mm3)
    assert max(by_axis["-z"]) < 1.0
    assert min(min(v) for axis, v in by_axis.items() if axis != "-z") > 50.0
    assert choice.chosen.axis == "-z"
    assert choice.describe().startswith("orientation: axis -z, rotate ")


def test_slice_with_axis_minus_z_prints_the_cap_first(monkeypatch, capsys, mushroom_stl,
                                                      tmp_path):
    from slicer.gcode_reader import read_moves

    out = tmp_path / "over.gcode"
    code, _, stderr = run(monkeypatch, capsys, "slice", mushroom_stl, "--uniform", "--axis",
                          "-z", "-o", out)
    assert code == exitcodes.OK, stderr
    moves, _ = read_moves(out)
    first = moves[(moves["layer"] == 0) & (moves["kind"] == 1)]  # the first layer's outer wall
    assert np.ptp(first["x"]) > 13  # the 14 mm cap on the bed, not the 4 mm stem


@pytest.mark.parametrize("command", ["layers", "estimate", "inspect",
                                     pytest.param("preview", marks=pytest.mark.slow)])
def test_part_commands_take_orient_auto(monkeypatch, capsys, mushroom_stl, tmp_path, command):
    extra = {"layers": ["--json"], "estimate": ["--support", "buildplate", "--json"],
             "inspect": [], "preview": ["-o", tmp_path / "preview.png", "--layers", "0"]}
    code, stdout, stderr = run(monkeypatch, capsys, command, mushroom_stl, "--orient", "auto",
                               *extra[command])
    assert code == exitcodes.OK, stderr
    if "--json" in extra[command]:
        out = json.loads(stdout)
        assert out["orientation"]["axis"] == "-z"
        assert "orientation: axis -z" in out["orientation"]["chosen_because"]
        if command == "estimate":
            assert out["columns"]["adaptive"]["support_g"] < 0.01  # nothing hangs upside down
    else:
        assert "orientation: axis -z" in stdout
    if command == "preview":
        assert (tmp_path / "preview.png").stat().st_size > 0


@pytest.mark.slow
def test_print_orient_auto_says_the_choice_and_prints_it(monkeypatch, capsys, mushroom_stl,
                                                         tmp_path):
    kept = tmp_path / "printed.gcode"
    code, stdout, stderr = run(monkeypatch, capsys, "print", mushroom_stl, "--orient", "auto",
                               "--uniform", "--port", "sim://generic_marlin?speedup=2000",
                               "-o", kept)
    assert code == exitcodes.OK, stderr
    assert "adahost: orientation: axis -z" in stderr and "done:" in stdout
    turn = re.search(r"orientation: axis -z, rotate (\S+) deg", stderr).group(1)
    sliced = tmp_path / "sliced.gcode"
    code, _, _ = run(monkeypatch, capsys, "slice", mushroom_stl, "--axis=-z", "--rotate", turn,
                     "--uniform", "-o", sliced)
    assert code == 0 and kept.read_text() == sliced.read_text()


@pytest.mark.parametrize("command", ["print", "estimate", "preview", "layers", "slice"])
def test_orient_other_than_auto_or_on_gcode_is_one_line(monkeypatch, capsys, tmp_path, command):
    port = ["--port", "sim://generic_marlin?speedup=2000"] if command == "print" else []
    code, _, stderr = run(monkeypatch, capsys, command, EXAMPLE_STL, "--orient", "best", *port)
    assert code == exitcodes.BAD_INPUT
    assert stderr.strip().splitlines()[-1].endswith("--orient 'best': expected auto (or "
                                                    "--axis/--rotate)")
    if command in ("print", "estimate", "preview"):
        gcode = small_gcode(tmp_path / "job.gcode")
        code, _, stderr = run(monkeypatch, capsys, command, gcode, "--orient", "auto", *port)
        assert code == exitcodes.BAD_INPUT
        assert "is G-code, printed as it was sliced" in stderr and "Traceback" not in stderr
