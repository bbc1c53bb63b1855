"""Cooling: the fan off on the first layer then on, bridge fan, and the minimum layer time that
slows small layers (checked on the move array and the G-code text)."""
from __future__ import annotations

import numpy as np
import pytest
import trimesh

from host.config import load_printer
from slicer import moves as mv
from slicer.cooling import layer_seconds, layer_fan, slow_short_layers
from slicer.mesh import Mesh
from slicer.pipeline import slice_mesh
from slicer.settings import SliceSettings

MACHINE = load_printer("generic_marlin").machine


def box(x, y, z) -> Mesh:
    part = trimesh.creation.box([x, y, z])
    return Mesh(np.asarray(part.vertices, float), np.asarray(part.faces, np.int64), name="box",
                source_format="generated")


def layer_texts(result):
    text = "\n".join(result.gcode_lines())
    return text.split(";LAYER:")[1:]


def test_fan_is_off_for_the_first_layer_then_at_the_preset_speed():
    result = slice_mesh(box(20, 20, 2), SliceSettings(fan_percent=60), MACHINE)
    layers = layer_texts(result)
    assert "M106" not in layers[0]
    assert "M106 S153\n" in layers[1]  # 60 % of 255
    assert all("M106" not in t for t in layers[2:])  # said once, stays on
    two = slice_mesh(box(20, 20, 2), SliceSettings(fan_off_layers=2), MACHINE)
    assert [("M106 S255" in t) for t in layer_texts(two)[:3]] == [False, False, True]
    assert list(layer_fan(SliceSettings(fan_off_layers=0), 2)) == [255, 255]


def test_first_layer_temperatures_then_the_printing_ones():
    settings = SliceSettings(first_layer_hotend_temp=215, first_layer_bed_temp=65)
    result = slice_mesh(box(20, 20, 2), settings, MACHINE)
    text = "\n".join(result.gcode_lines())
    start = text.split(";LAYER:0")[0]
    assert "M109 S215" in start and "M190 S65" in start
    second = layer_texts(result)[1]
    assert "M104 S200" in second and "M140 S60" in second


def test_a_small_layer_slows_down_to_the_minimum_layer_time():
    small = box(4, 4, 2)
    fast = slice_mesh(small, SliceSettings(min_layer_time=0), MACHINE)
    slow = slice_mesh(small, SliceSettings(min_layer_time=8, min_print_speed=5), MACHINE)
    t_fast = layer_seconds(fast.move_times, fast.layer_starts)
    t_slow = layer_seconds(slow.move_times, slow.layer_starts)
    assert t_fast.max() < 8
    assert t_slow.min() == pytest.approx(8, rel=0.05)  # every layer is small here
    walls = slow.moves["kind"] == mv.WALL_OUTER
    assert slow.moves["f"][walls].max() < fast.moves["f"][fast.moves["kind"] == mv.WALL_OUTER].max()
    travel = slow.moves["kind"] == mv.TRAVEL
    assert slow.moves["f"][travel].max() == SliceSettings().travel_speed  # travels keep speed


def test_the_slow_down_stops_at_the_minimum_speed_and_leaves_big_layers_alone():
    moves = mv.empty(4)
    moves["kind"] = [mv.TRAVEL, mv.WALL_OUTER, mv.TRAVEL, mv.INFILL]
    moves["f"] = [120, 60, 120, 60]
    starts = np.array([0, 2, 4])
    times = np.array([0.1, 0.4, 0.1, 20.0])  # layer 0 takes 0.5 s, layer 1 20.1 s
    slowed, factor = slow_short_layers(moves, starts, times, SliceSettings(min_layer_time=5,
                                                                           min_print_speed=10))
    assert factor[1] == 1 and slowed["f"][3] == 60
    assert factor[0] == pytest.approx(0.4 / 4.9)
    assert slowed["f"][1] == 10  # 60 x 0.08 would be 4.9 mm/s: held at the minimum
    assert slowed["f"][0] == 120


def test_bridge_lines_get_the_bridge_fan_and_the_fan_comes_back():
    from slicer.gcode import _with_bridge_fan

    piece = ";TYPE:WALL-OUTER\nG1 X1 E1\n;TYPE:BRIDGE\nG1 X2 E2\n;TYPE:SKIN\nG1 X3 E3\n"
    out = _with_bridge_fan(piece, 255, 128).splitlines()
    assert out == [";TYPE:WALL-OUTER", "G1 X1 E1", ";TYPE:BRIDGE", "M106 S255", "G1 X2 E2",
                   ";TYPE:SKIN", "M106 S128", "G1 X3 E3"]
    ends = _with_bridge_fan(";TYPE:BRIDGE\nG1 X2 E2\n", 255, 0)
    assert ends == ";TYPE:BRIDGE\nM106 S255\nG1 X2 E2\nM107\n"


def fan_at_each_extrusion(text: str) -> list[tuple[str, int]]:
    """(;TYPE, fan S value) for every extruding G1 of the G-code, following M106/M107."""
    fan, kind, out = 0, None, []
    for line in text.splitlines():
        if line.startswith(";TYPE:"):
            kind = line[6:]
        elif line.startswith("M106"):
            fan = int(line.split("S")[1])
        elif line.startswith("M107"):
            fan = 0
        elif line.startswith("G1") and " E" in line and kind is not None:
            out.append((kind, fan))
    return out


def test_bridge_lines_print_at_the_bridge_fan_from_the_gcode():
    from support_parts import bridge_part

    settings = SliceSettings(support="off", fan_percent=40, bridge_fan_percent=100)
    result = slice_mesh(bridge_part(span=10.0), settings, MACHINE)
    text = "\n".join(result.gcode_lines())
    first_layer, rest = text.split(";LAYER:1\n", 1)
    rest = rest.split("M73 P100")[0]  # the end template retracts with the fan off
    printed = fan_at_each_extrusion(rest)
    bridge = [fan for kind, fan in printed if kind == "BRIDGE"]
    others = [fan for kind, fan in printed if kind != "BRIDGE"]
    assert len(bridge) >= 10  # the deck's first layer crosses the 10 mm span
    assert set(bridge) == {255}
    assert set(others) == {102}  # 40 %: the layer's fan is back after every bridge
    assert "M106" not in first_layer  # fan_off_layers = 1, no bridge there
    # the bridge fan equal to the layer's: no fan command beyond the one after layer 0
    same = slice_mesh(bridge_part(span=10.0), settings.model_copy(update={"bridge_fan_percent": 40}),
                      MACHINE)
    same_text = "\n".join(same.gcode_lines())
    assert same_text.count("M106") == 1 and ";TYPE:BRIDGE" in same_text


def test_a_layer_too_small_even_at_min_print_speed_lifts_the_head_and_waits():
    small = box(3, 3, 1)
    settings = SliceSettings(min_layer_time=10, min_print_speed=40, min_layer_time_lift=3)
    result = slice_mesh(small, settings, MACHINE)
    seconds = layer_seconds(result.move_times, result.layer_starts)
    assert seconds[:-1] == pytest.approx(10, rel=0.02)  # each waits out its minimum time
    waits = result.layer_waits
    assert (waits[:-1] > 1).all() and waits[-1] == 0  # nothing prints after the last layer
    assert result.stats.time_s == pytest.approx(result.move_times.sum())
    lines = list(result.gcode_lines())
    dwell = [i for i, line in enumerate(lines) if line.startswith("G4 P")]
    assert len(dwell) == len(result.layers) - 1
    for n, i in enumerate(dwell):
        layer = result.layers[n]
        assert lines[i - 1] == f"G0 Z{layer.top + 3:.3f}".rstrip("0").rstrip(".")
        assert int(lines[i][4:]) == round(waits[n] * 1000)
        # back down: the next layer's first move states its own Z, at its own feed rate
        after = next(line for line in lines[i + 1:] if line.startswith(("G0", "G1")))
        assert f" Z{result.layers[n + 1].top:g}" in after or \
            f"Z{result.layers[n + 1].top:.3f}".rstrip("0").rstrip(".") in after
    # without the lift, no wait: the slow-down alone, floored at min_print_speed
    plain = slice_mesh(small, settings.model_copy(update={"min_layer_time_lift": 0}), MACHINE)
    assert not any(line.startswith("G4") for line in plain.gcode_lines())
    assert layer_seconds(plain.move_times, plain.layer_starts).max() < 10 * 0.9
    assert not plain.layer_waits.any()
