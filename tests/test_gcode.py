"""The G-code writer: numbers, changed axes only, header, per-layer comments, templates."""
import types

import numpy as np
import pytest
from hypothesis import given, settings as hsettings, strategies as st

from slicer import moves as mv
from slicer.errors import SliceError
from slicer.gcode import format_moves, gcode_blocks, gcode_lines
from slicer.gcode_reader import read_moves
from slicer.jobstats import job_stats, naive_move_times
from slicer.layers import Layer
from slicer.settings import MachineSpec, SliceSettings

MACHINE = MachineSpec(bed_x=220, bed_y=220, max_z=250, filament_diameter=1.75,
                      hotend_max_temp=260, bed_max_temp=100,
                      start_gcode="M140 S{bed_temp}\nM104 S{hotend_temp}\nG28\nG92 E0\n",
                      end_gcode="M104 S0\nG1 X0 Y{bed_y:.1f}\nM84\n")
SETTINGS = SliceSettings(hotend_temp=205, bed_temp=60, fan_percent=50)


def rows(**cols):
    n = max(len(np.atleast_1d(v)) for v in cols.values())
    r = mv.empty(n)
    r["f"] = 60
    r["kind"] = mv.WALL_INNER
    for k, v in cols.items():
        r[k] = v
    return r


def three_layer_job():
    layers = [Layer(0.0, 0.3), Layer(0.3, 0.4), Layer(0.4, 0.45)]
    chunks = []
    e = 0.0
    for i, layer in enumerate(layers):
        xs = np.array([10, 20, 20, 10, 10], float) + i
        ys = np.array([10, 10, 20, 20, 10], float)
        de = np.r_[0, np.full(4, 0.3)]
        es = e + np.cumsum(de)
        e = es[-1]
        kinds = np.r_[mv.TRAVEL, np.full(4, mv.WALL_OUTER)]
        chunk = rows(x=xs, y=ys, z=layer.top, e=es, kind=kinds)
        chunk["layer"] = i
        chunks.append(chunk)
    moves = np.concatenate(chunks)
    starts = np.array([0, 5, 10, 15])
    return moves, starts, layers


@hsettings(max_examples=60, deadline=None)
@given(st.lists(st.tuples(st.floats(-999, 999), st.floats(-999, 999), st.floats(0, 300),
                          st.floats(0, 99999), st.floats(0.5, 300)), min_size=1, max_size=40))
def test_numbers_read_back_as_written(values):
    x, y, z, e, f = (np.array(c) for c in zip(*values))
    r = rows(x=x, y=y, z=z, e=e, f=f)
    back, _ = read_moves(format_moves(r).splitlines())
    # rows that change nothing at written precision are not sent, so compare the distinct ones;
    # the reader's first row is the position before the first move (home, E 0)
    q = np.stack([np.round(x, 3), np.round(y, 3), np.round(z, 3), np.round(e, 5)], axis=1)
    q = np.vstack([np.zeros(4), q])
    keep = np.r_[True, (np.abs(np.diff(q, axis=0)) > 0).any(axis=1)]
    expect = q[keep]
    got = np.stack([back["x"], back["y"], back["z"], back["e"]], axis=1)
    assert got.shape == expect.shape
    assert np.allclose(got[:, :3], expect[:, :3], atol=1e-9)
    assert np.allclose(got[:, 3], expect[:, 3], atol=1e-9)


def test_only_changed_axes_and_feed_when_it_changes():
    r = rows(x=[1.5, 2.0, 2.0, 2.0], y=[3, 3, 4.25, 4.25], z=0.2, e=[0, 0.5, 1.0, 1.0],
             f=[120, 40, 40, 40], kind=[mv.TRAVEL, mv.WALL_OUTER, mv.WALL_OUTER, mv.TRAVEL])
    lines = [l for l in format_moves(r).splitlines() if not l.startswith(";")]
    assert lines == ["G0 F7200 X1.5 Y3 Z0.2", "G1 F2400 X2 E0.5", "G1 Y4.25 E1"]


def test_retract_rows_are_g1_with_e_only():
    r = rows(x=[5, 5, 5], y=[5, 5, 5], z=0.2, e=[2.0, 0.5, 2.0], f=[60, 35, 35],
             kind=[mv.WALL_OUTER, mv.RETRACT, mv.UNRETRACT])
    lines = [l for l in format_moves(r).splitlines() if not l.startswith(";")]
    assert lines[1:] == ["G1 F2100 E0.5", "G1 E2"]


def test_type_comment_before_each_new_kind():
    r = rows(x=[0, 1, 2, 3, 4], y=0, z=0.2, e=[0, 1, 2, 2, 3],
             kind=[mv.TRAVEL, mv.WALL_INNER, mv.WALL_OUTER, mv.TRAVEL, mv.WALL_OUTER])
    types_ = [l for l in format_moves(r).splitlines() if l.startswith(";TYPE:")]
    assert types_ == [";TYPE:WALL-INNER", ";TYPE:WALL-OUTER"]


def test_whole_job_header_layers_progress_and_templates():
    moves, starts, layers = three_layer_job()
    times = naive_move_times(moves)
    lines = gcode_lines(moves, starts, layers, SETTINGS, MACHINE,
                        {"move_times": times, "source": "cube.stl"})
    assert isinstance(lines, types.GeneratorType)
    text = list(lines)
    stats = job_stats(moves, layers, SETTINGS, MACHINE, times)
    assert text[0] == ";FLAVOR:Marlin"
    assert f";TIME:{int(np.ceil(times.sum()))}" in text
    assert ";LAYER_COUNT:3" in text and ";Layer height: 0.05-0.3" in text
    assert f";Filament used: {moves['e'][-1] / 1000:.5f}m" in text
    assert ";MINX:10" in text and ";MAXX:22" in text and ";MAXZ:0.45" in text
    assert any(l.startswith(";Filament weight: ") and l.endswith("g") for l in text)
    assert stats.filament_g == pytest.approx(moves["e"][-1] * np.pi * 1.75 ** 2 / 4 * 1.24e-3)
    # templates: compact numbers, explicit format specs honoured
    assert "M104 S205" in text and "M140 S60" in text and "G1 X0 Y220.0" in text
    assert text.index("G28") < text.index(";LAYER:0") < text.index("M84")
    # per layer: LAYER, Z, HEIGHT, then progress
    for i, layer in enumerate(layers):
        at = text.index(f";LAYER:{i}")
        assert text[at + 1] == f";Z:{layer.top:g}"
        assert text[at + 2] == f";HEIGHT:{round(layer.thickness, 3):g}"
        assert text[at + 3].startswith("M73 P")
    progress = [int(l.split()[1][1:]) for l in text if l.startswith("M73 P")]
    assert progress == sorted(progress) and progress[0] == 0 and progress[-1] == 100
    assert text.index("M106 S128") > text.index(";LAYER:1")
    assert "M107" in text[text.index(";LAYER:2"):]
    # what the reader sees is what was planned
    back, meta = read_moves(text)
    assert meta.layers == 3
    assert back["e"].max() == pytest.approx(moves["e"][-1], abs=1e-5)


def test_blocks_and_lines_are_the_same_text():
    moves, starts, layers = three_layer_job()
    blocks = "".join(gcode_blocks(moves, starts, layers, SETTINGS, MACHINE))
    assert blocks.endswith("\n")
    assert blocks.splitlines() == list(gcode_lines(moves, starts, layers, SETTINGS, MACHINE))


def test_unknown_template_placeholder_is_one_line_error():
    moves, starts, layers = three_layer_job()
    bad = MACHINE.model_copy(update={"start_gcode": "M104 S{nozzle_temp}\n"})
    with pytest.raises(SliceError, match=r"start_gcode: unknown placeholder \{nozzle_temp\}"):
        list(gcode_lines(moves, starts, layers, SETTINGS, bad))


def test_layer_starts_must_match_layers():
    moves, starts, layers = three_layer_job()
    with pytest.raises(ValueError, match="layer starts"):
        list(gcode_lines(moves, starts[:-1], layers, SETTINGS, MACHINE))


def test_batching_layers_does_not_change_the_text(monkeypatch):
    import slicer.gcode as gcode

    moves, starts, layers = three_layer_job()
    whole = list(gcode_lines(moves, starts, layers, SETTINGS, MACHINE))
    monkeypatch.setattr(gcode, "BATCH_ROWS", 3)  # smaller than a layer: one layer a batch
    assert list(gcode_lines(moves, starts, layers, SETTINGS, MACHINE)) == whole
    monkeypatch.setattr(gcode, "BATCH_ROWS", 7)  # layers 0-1 together, then layer 2
    assert list(gcode_lines(moves, starts, layers, SETTINGS, MACHINE)) == whole
    # every layer's extrusion is announced, even when it continues the same kind
    assert sum(line == ";TYPE:WALL-OUTER" for line in whole) == 3
