"""The whole slicer through the real stages: STL or mesh in, G-code out, checked from the text."""
import math

import numpy as np
import pytest
import shapely
import trimesh

from conftest import EXAMPLE_STL, shared_model_params
from host.config import load_preset, load_printer
from slicer import moves as mv
from slicer.errors import SliceError
from slicer.gcode_reader import read_moves
from slicer.mesh import mesh_from_trimesh
from slicer.pipeline import STAGE_WEIGHTS, slice_file, slice_mesh, write_gcode
from slicer.toolpath import bed_bounds

PRINTER = load_printer("generic_marlin")
MACHINE = PRINTER.machine
UNIFORM = load_preset("uniform")
PAPER = load_preset("paper")


def off_origin(tm: trimesh.Trimesh) -> trimesh.Trimesh:
    """Moved into the positive octant (bed placement moves it back), so these tests do not
    depend on how the mesh stage treats coordinates symmetric about the origin."""
    return tm.apply_translation(-tm.bounds[0] + 5.0)


@pytest.fixture(scope="module")
def cube():
    mesh = mesh_from_trimesh(off_origin(trimesh.creation.box(extents=(20, 20, 20))), "cube")
    result = slice_mesh(mesh, UNIFORM, MACHINE)
    return result, list(result.gcode_lines())


def comment_values(lines, key):
    return [float(line.split(":", 1)[1]) for line in lines if line.startswith(f";{key}:")]


def path_volume(result) -> float:
    """mm^3 the walls, skins and infill need: length x line width x layer thickness."""
    w = result.settings.extrusion_width
    total = 0.0
    for paths in result.layer_paths:
        length = sum(np.linalg.norm(np.diff(np.vstack([l.points, l.points[:1]]), axis=0),
                                    axis=1).sum() for l in paths.walls)
        for segs in (paths.skin, paths.infill):
            length += np.linalg.norm(segs[:, 1] - segs[:, 0], axis=1).sum()
        total += length * w * paths.layer.thickness
    return total


def extruded_volume(moves) -> float:
    de = np.diff(moves["e"], prepend=0.0)
    ext = np.isin(moves["kind"], mv.EXTRUDING_KINDS) & (moves["kind"] != mv.SKIRT)
    return de[ext].sum() * math.pi * MACHINE.filament_diameter ** 2 / 4


def assert_inside_build_volume(moves):
    x0, y0, x1, y1 = bed_bounds(MACHINE)
    assert moves["x"].min() >= x0 and moves["x"].max() <= x1
    assert moves["y"].min() >= y0 and moves["y"].max() <= y1
    assert moves["z"].min() >= 0 and moves["z"].max() <= MACHINE.max_z


def test_cube_has_100_layers_of_02_mm(cube):
    result, lines = cube
    assert result.stats.layer_count == 100
    assert sum(line.startswith(";LAYER:") for line in lines) == 100
    tops = comment_values(lines, "Z")
    assert tops == pytest.approx(np.round(0.2 * np.arange(1, 101), 3))
    assert comment_values(lines, "HEIGHT") == pytest.approx([0.2] * 100)
    assert ";LAYER_COUNT:100" in lines


def test_cube_extrusion_matches_its_paths_and_a_plausible_fill(cube):
    result, lines = cube
    need = path_volume(result)
    back, _ = read_moves(lines)  # what the G-code text really extrudes
    assert extruded_volume(back) == pytest.approx(need, rel=0.10)
    # shell 1 mm, 1 mm top and bottom skins, 10 % infill in the rest
    inner = 18.0
    expect = 20 ** 3 - inner ** 3 + 2 * inner ** 2 * 1.0 + 0.10 * inner ** 2 * (inner - 2)
    assert extruded_volume(back) == pytest.approx(expect, rel=0.20)
    assert result.stats.filament_mm3 == pytest.approx(extruded_volume(result.moves)
                                                     + _skirt_volume(result.moves), rel=1e-9)


def _skirt_volume(moves):
    de = np.diff(moves["e"], prepend=0.0)
    return de[moves["kind"] == mv.SKIRT].sum() * math.pi * MACHINE.filament_diameter ** 2 / 4


def test_cube_moves_stay_inside_the_build_volume(cube):
    result, lines = cube
    back, _ = read_moves(lines)
    assert_inside_build_volume(back[1:])  # row 0 is the reader's home position
    assert_inside_build_volume(result.moves)


def test_a_part_centred_on_the_origin_slices():
    # STLs are often modelled about the origin: corners like (10, 10, 10) and (-10, -10, 10)
    # are different vertices
    result = slice_mesh(mesh_from_trimesh(trimesh.creation.box(extents=(20, 20, 20)), "cube"),
                        UNIFORM, MACHINE)
    assert result.stats.layer_count == 100
    assert result.mesh.extents == pytest.approx([20, 20, 20])


def test_a_tube_hole_stays_empty():
    tube = trimesh.creation.annulus(r_min=5, r_max=10, height=6, sections=96)
    result = slice_mesh(mesh_from_trimesh(off_origin(tube), "tube"), UNIFORM, MACHINE)
    centre = (MACHINE.bed_x / 2, MACHINE.bed_y / 2)
    moves = result.moves
    ext = np.flatnonzero(np.isin(moves["kind"], mv.EXTRUDING_KINDS))
    ext = ext[ext > 0]
    lines = shapely.linestrings(np.stack([
        np.column_stack([moves["x"][ext - 1], moves["y"][ext - 1]]),
        np.column_stack([moves["x"][ext], moves["y"][ext]])], axis=1))
    hole = shapely.Point(centre).buffer(5.0 - 0.02, quad_segs=64)
    assert len(ext) > 100
    assert not shapely.intersects(hole, lines).any()
    # and the hole really got walls: extrusion close to its edge on every layer
    near = shapely.distance(shapely.Point(centre), lines) < 5.0 + 0.4
    assert set(moves["layer"][ext[near]]) == set(range(len(result.layers)))


def test_adaptive_bracket_heights_in_gcode_equal_the_schedule(tmp_path):
    result = slice_file(EXAMPLE_STL, PAPER, MACHINE)
    out = tmp_path / "bracket.gcode"
    count = write_gcode(result, out)
    lines = out.read_text().splitlines()
    assert count == len(lines) == len(list(result.gcode_lines()))
    heights = comment_values(lines, "HEIGHT")
    assert heights == pytest.approx([round(l.thickness, 3) for l in result.layers], abs=1e-9)
    assert comment_values(lines, "Z") == pytest.approx([round(l.top, 3) for l in result.layers])
    assert min(heights) < 0.2 - 1e-6 and min(heights) >= 0.05 - 1e-9 and max(heights) <= 0.2
    back, meta = read_moves(lines)
    assert meta.layers == len(result.layers)
    assert_inside_build_volume(back[1:])
    assert extruded_volume(back) == pytest.approx(path_volume(result), rel=0.10)
    assert not out.with_name(out.name + ".tmp").exists()


def test_progress_reports_each_stage_in_order():
    seen = []
    slice_file(EXAMPLE_STL, UNIFORM, MACHINE, progress=lambda s, f: seen.append((s, f)))
    names = [s for s, _ in seen]
    assert names == list(STAGE_WEIGHTS) + ["sliced"]
    fractions = [f for _, f in seen]
    assert fractions == sorted(fractions) and fractions[0] == 0 and fractions[-1] == 1.0


def test_failed_write_leaves_neither_half_file_nor_tmp(tmp_path):
    mesh = mesh_from_trimesh(off_origin(trimesh.creation.box(extents=(10, 10, 2))), "plate")
    bad = MACHINE.model_copy(update={"end_gcode": "M104 S{oops}\n"})
    result = slice_mesh(mesh, UNIFORM, bad)
    out = tmp_path / "plate.gcode"
    out.write_text("previous job\n")
    with pytest.raises(SliceError, match="end_gcode"):
        write_gcode(result, out)  # fails after every layer has been written
    assert out.read_text() == "previous job\n"
    assert list(tmp_path.iterdir()) == [out]
    with pytest.raises(OSError):
        write_gcode(result, tmp_path / "missing" / "plate.gcode")


def test_a_part_too_big_for_the_printer_is_a_slice_error():
    mesh = mesh_from_trimesh(off_origin(trimesh.creation.box(extents=(300, 20, 5))), "plank")
    with pytest.raises(SliceError, match="build volume"):
        slice_mesh(mesh, UNIFORM, MACHINE)


@pytest.mark.shared
@pytest.mark.parametrize("stl", shared_model_params())
def test_every_shared_model_slices(stl):
    result = slice_file(stl, PAPER, MACHINE)
    s = result.stats
    assert s.layer_count == len(result.layers) > 10
    assert s.filament_mm > 0 and s.time_s > 0
    # within float32 noise: the last top snaps to the STL's (single precision) top
    assert 0.05 - 1e-5 <= s.thickness_min <= s.thickness_max <= 0.2 + 1e-5
    assert_inside_build_volume(result.moves)
    # z never goes down, E only goes back on retractions
    assert (np.diff(result.moves["z"]) >= 0).all()  # the generic profile does not lift
    back_e = np.diff(result.moves["e"]) < -1e-9
    assert (result.moves["kind"][1:][back_e] == mv.RETRACT).all()
    top = result.mesh.bounds[1, 2]
    assert result.layers[-1].top == pytest.approx(top, abs=1e-6)
