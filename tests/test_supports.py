"""Support, bridges and overhangs, checked from the G-code alone (tests/support_checks.py).

On each layer a part line whose centre lies more than h * tan(55 deg) past the footprint of the
layer below (plus 0.05 mm for the outlines' simplification) must stand on support material at
most two layers below or be a bridge line. Layer 1 is left out: with a one-layer
z gap nothing can stand under it but the bed.
"""
from __future__ import annotations

import math

import numpy as np
import pytest
import shapely
import trimesh

from slicer import moves as mv
from slicer.mesh import load_stl, mesh_from_trimesh
from slicer.pipeline import slice_mesh, write_gcode
from slicer.settings import MachineSpec, SliceSettings
from conftest import shared_model, shared_model_params
from support_checks import min_support_gap, read_layers, unsupported_hangs
from support_parts import bridge_part, holed_block, t_part

MACHINE = MachineSpec(bed_x=220, bed_y=220, max_z=250, filament_diameter=1.75,
                      hotend_max_temp=260, bed_max_temp=110, retract_length=1.0)
W = 0.4
TOLERANCE = 0.05  # mm: loops are simplified to 0.01 mm, support outlines to 0.02 mm


def sliced(mesh, tmp_path, **changes):
    settings = SliceSettings(**changes)
    result = slice_mesh(mesh, settings, MACHINE)
    path = tmp_path / f"{mesh.name}.gcode"
    write_gcode(result, path)
    return result, read_layers(path, W)


def hangs(layers):
    return [h for h in unsupported_hangs(layers, 55.0, max_gap_layers=1, tolerance=TOLERANCE)
            if h.layer > 1]


def unheld(layers) -> float:
    """mm of part line left hanging."""
    return sum(h.length for h in hangs(layers))


def held(layers) -> bool:
    """Hardly anything hangs: a sphere's second and third 0.05 mm layers keep ~2 mm of skin
    ends between their support's lines, of ~5 m of line, so the bound is 1 in 2000 of the part's
    line length, not zero."""
    total = sum(float(np.linalg.norm(lay.segments[:, 1] - lay.segments[:, 0], axis=1).sum())
                for lay in layers if len(lay.segments))
    return unheld(layers) < 5e-4 * total


def kinds_of(result):
    return set(np.unique(result.moves["kind"]).tolist())


def sphere():
    return mesh_from_trimesh(trimesh.creation.icosphere(subdivisions=4, radius=15), "sphere")


@pytest.mark.parametrize("adaptive", [True, False], ids=["adaptive", "uniform"])
def test_sphere_stands_on_support(tmp_path, adaptive):
    result, layers = sliced(sphere(), tmp_path, support="buildplate", adaptive=adaptive)
    assert {mv.SUPPORT, mv.SUPPORT_INTERFACE} <= kinds_of(result)
    assert held(layers)
    assert min_support_gap(layers, W) >= 0.3 - 0.05  # removable: air beside it everywhere


def test_sphere_without_support_hangs(tmp_path):
    """The check can fail: the same sphere without support has lines over air (near the bed,
    where each layer steps out by more than half a line past the slope allowance)."""
    _, layers = sliced(sphere(), tmp_path, support="off", adaptive=False)
    assert unheld(layers) > 10.0


def test_tee_arms_need_and_get_support(tmp_path):
    result, layers = sliced(t_part(), tmp_path, support="buildplate")
    assert held(layers)
    assert min_support_gap(layers, W) >= 0.3 - 0.05
    bare, bare_layers = sliced(t_part(), tmp_path, support="off")
    assert unheld(bare_layers) > 50.0  # the arms hang over air
    assert mv.OVERHANG in kinds_of(bare)  # and their outer walls slow down
    over = bare.moves[bare.moves["kind"] == mv.OVERHANG]
    assert np.all(over["f"] <= SliceSettings().overhang_speed + 1e-9)


def test_ten_mm_bridge_prints_across_the_span(tmp_path):
    result, layers = sliced(bridge_part(span=10.0), tmp_path, support="off")
    assert held(layers)
    bridge = [lay for lay in layers if (lay.kinds == mv.BRIDGE).any()]
    assert len(bridge) == 1  # the deck's first layer, and only it
    segs = bridge[0].segments[bridge[0].kinds == mv.BRIDGE]
    d = segs[:, 1] - segs[:, 0]
    long = np.hypot(d[:, 0], d[:, 1]) > 5.0
    # the skin lines run from pillar to pillar (along x), not along the gap
    assert long.any() and np.all(np.abs(d[long, 1]) < 1e-6 + 0.01 * np.abs(d[long, 0]))
    rows = result.moves[result.moves["kind"] == mv.BRIDGE]
    assert np.allclose(rows["f"], SliceSettings().bridge_speed)


def test_ten_mm_bridge_with_support_stands_on_it(tmp_path):
    result, layers = sliced(bridge_part(span=10.0), tmp_path, support="buildplate")
    assert mv.SUPPORT_INTERFACE in kinds_of(result)
    assert mv.BRIDGE not in kinds_of(result)  # supported air is no bridge
    assert held(layers)


def test_support_in_a_horizontal_hole(tmp_path):
    block = holed_block(radius=6.0)
    result, layers = sliced(block, tmp_path, support="buildplate")
    assert held(layers)
    hole = shapely.box(-5, -100, 5, 100)  # the hole's middle in x, any y (part centred on bed)
    centre = np.array([110.0, 110.0])
    in_hole = [lay for lay in layers if not lay.support.is_empty and 9 < lay.z < 21
               and shapely.intersects(shapely.affinity.translate(hole, *centre), lay.support)]
    assert in_hole
    without, _ = sliced(block, tmp_path, support="buildplate", support_in_holes=False)
    assert mv.SUPPORT not in kinds_of(without)  # the hole's floor is part: nothing reaches the bed


def test_everywhere_support_stands_on_the_part_with_a_gap(tmp_path):
    result, layers = sliced(holed_block(radius=6.0), tmp_path, support="everywhere",
                            adaptive=False)
    assert held(layers)
    # the support stands on the hole's floor one empty layer above it
    floor = 15.0 - 6.0
    sup_z = result.moves["z"][np.isin(result.moves["kind"], mv.SUPPORT_KINDS)]
    assert sup_z.min() > floor + 0.2 - 1e-6


def test_support_follows_the_part_layers(tmp_path):
    result, _ = sliced(sphere(), tmp_path, support="buildplate", adaptive=True)
    tops = np.array([layer.top for layer in result.layers])
    sup = result.moves[np.isin(result.moves["kind"], mv.SUPPORT_KINDS)]
    assert len(sup)
    assert np.isin(np.round(sup["z"], 6), np.round(tops, 6)).all()
    assert len(np.unique(np.round(np.diff(tops), 4))) > 1  # adaptive: mixed thicknesses


def test_no_overhang_no_change(tmp_path):
    """A part that needs none prints byte for byte the same with support on as with it off."""
    box = mesh_from_trimesh(trimesh.creation.box([20, 20, 10]), "box")
    texts = []
    for mode in ("off", "buildplate", "everywhere"):
        result = slice_mesh(box, SliceSettings(support=mode), MACHINE)
        texts.append("".join(result.gcode_blocks()))
    assert texts[0] == texts[1] == texts[2]
    assert ";TYPE:SUPPORT" not in texts[0]


def test_support_volume_is_counted(tmp_path):
    result, _ = sliced(t_part(), tmp_path, support="buildplate")
    bare = slice_mesh(t_part(), SliceSettings(support="off"), MACHINE)
    volume = result.supports.volume_mm3(result.layers, W)
    # each arm hides 12 x 15 x 10 mm of air under it; 15 % body plus the interface
    assert 0.1 * 3600 < volume < 0.6 * 3600
    assert result.stats.filament_mm3 > bare.stats.filament_mm3 + 0.5 * volume
    assert result.stats.time_s > bare.stats.time_s


@pytest.mark.shared
@pytest.mark.slow
def test_design_b_holes(tmp_path):
    mesh = load_stl(shared_model("design_b.stl"))
    result, layers = sliced(mesh, tmp_path, support="buildplate")
    assert held(layers)
    assert min_support_gap(layers, W) >= 0.3 - 0.05
    sup = result.moves[np.isin(result.moves["kind"], mv.SUPPORT_KINDS)]
    # Design B's horizontal holes: R10 at z 8-28, the slot at 38-50, R6 and the slot at 59-71
    for lo, hi in ((8.0, 28.0), (38.0, 50.0), (59.0, 71.0)):
        assert ((sup["z"] > lo) & (sup["z"] < hi)).any(), (lo, hi)
    assert math.isclose(float(sup["z"].min()), result.layers[0].top) or sup["z"].min() > 8.0


def test_orient_auto_lays_the_tee_flat():
    from slicer.orient import choose_orientation

    choice = choose_orientation(t_part(), SliceSettings(support="buildplate"), MACHINE)
    upright = [c for c in choice.candidates if c.axis == "z"]
    assert choice.chosen.support_mm3 < 1.0 < min(c.support_mm3 for c in upright)
    assert choice.chosen.axis in ("y", "-y")  # the profile's plane on the bed: nothing hangs
    tied = [c for c in choice.candidates if c.support_mm3 < 1.0]
    # flat either way up (y, -y) or upside down (-z, the bar on the bed), each turned twice
    assert {c.axis for c in tied} == {"y", "-y", "-z"} and len(tied) == 6
    assert all(c.print_s is not None for c in tied)  # time broke the tie
    assert choice.chosen.print_s == min(c.print_s for c in tied)
    assert f"axis {choice.chosen.axis}," in choice.describe()


@pytest.mark.shared
@pytest.mark.slow
@pytest.mark.parametrize("path", shared_model_params())
@pytest.mark.parametrize("adaptive", [True, False], ids=["adaptive", "uniform"])
def test_flats_stay_on_boundaries_with_support(path, adaptive):
    """Support changes no layer: the schedule is the one slicing without support makes (whose
    flat faces the schedule tests keep on boundaries), flat faces that schedule puts on a
    boundary stay there, and support rows are printed at the layers' tops."""
    from schedule_checks import flat_face_heights
    from slicer.schedule import plan_schedule

    settings = SliceSettings(support="buildplate", adaptive=adaptive)
    result = slice_mesh(load_stl(path), settings, MachineSpec(
        bed_x=300, bed_y=300, max_z=300, filament_diameter=1.75, hotend_max_temp=260,
        bed_max_temp=110))
    plain = plan_schedule(result.mesh, settings.model_copy(update={"support": "off"}))
    assert [(a.bottom, a.top) for a in plain.layers] == [(a.bottom, a.top)
                                                         for a in result.layers]
    bounds = np.array([0.0] + [layer.top for layer in result.layers])
    # adaptive and uniform schedules put every flat on a boundary (or merge it into one):
    # flat facets of non-zero area, found without the scheduler's code (a degenerate sliver
    # lying flat is no face); a merged one lies closer than th_min to its boundary
    merged = {round(m.z, 6) for m in plain.merges}
    for z in flat_face_heights(result.mesh.triangles):
        gap = np.abs(bounds - z).min()
        assert gap < (settings.th_min if round(z, 6) in merged else 1e-6), z
    sup = result.moves[np.isin(result.moves["kind"], mv.SUPPORT_KINDS)]
    assert np.isin(np.round(sup["z"], 6), np.round(bounds, 6)).all()
