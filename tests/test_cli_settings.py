"""`adahost settings` and the part commands' one-line refusals of what the printer cannot do."""
import json
import sys

import pytest
import trimesh

from host import cli, exitcodes
from slicer.settings import SliceSettings


def run(monkeypatch, capsys, *args):
    monkeypatch.delenv("ADAHOST_DEBUG", raising=False)
    monkeypatch.setattr(sys, "argv", ["adahost", *map(str, args)])
    with pytest.raises(SystemExit) as stop:
        cli.main()
    out, err = capsys.readouterr()
    return (0 if stop.value.code is None else stop.value.code), out, err


def test_settings_lists_every_key_with_value_unit_range_and_meaning(monkeypatch, capsys):
    code, out, err = run(monkeypatch, capsys, "settings")
    assert code == 0 and err == ""
    for key in SliceSettings.model_fields:
        assert key in out
    for text in ("infill_density", "fraction", "sparse infill density", "x | y | z",
                 "hotend_max_temp", "260"):
        assert text in out


def test_settings_json_follows_preset_profile_and_set(monkeypatch, capsys):
    code, out, _ = run(monkeypatch, capsys, "settings", "--json", "--profile", "ultimaker2plus",
                       "--preset", "uniform", "--set", "infill_density=20%")
    assert code == 0
    data = json.loads(out)
    rows = {row["key"]: row for row in data["settings"]}
    assert set(rows) == set(SliceSettings.model_fields)
    assert all(row["meaning"] for row in rows.values())  # every key says what it is
    assert rows["infill_density"]["value"] == pytest.approx(0.2)
    assert rows["infill_density"]["range"] == ">= 0, <= 1"
    assert rows["adaptive"]["value"] is False  # the uniform preset
    assert rows["seam"]["range"] == "aligned | rear | nearest"
    machine = {row["key"]: row for row in data["machine"]}
    assert data["printer"] == "ultimaker2plus" and machine["filament_diameter"]["value"] == 2.85


def test_a_set_typo_is_one_line_with_the_nearest_key(monkeypatch, capsys):
    code, out, err = run(monkeypatch, capsys, "settings", "--set", "brim_widht=3")
    assert code == exitcodes.BAD_INPUT and out == ""
    assert err.count("\n") == 1 and "did you mean brim_width?" in err


@pytest.fixture
def cube_stl(tmp_path):
    path = tmp_path / "cube.stl"
    trimesh.creation.box([10, 10, 2]).export(path)
    return path


@pytest.mark.parametrize("command", ["slice", "estimate"])
@pytest.mark.parametrize("option, message", [
    ("hotend_temp=300", "hotend_temp 300 C is above the printer's hotend_max_temp 260 C"),
    ("bed_temp=130", "bed_temp 130 C is above the printer's bed_max_temp 110 C"),
    ("first_layer_height=0.31", "first_layer_height 0.31 mm is above 75% of the 0.4 mm "
                                "nozzle (0.3 mm)")])
def test_part_commands_refuse_limits_with_one_line(monkeypatch, capsys, cube_stl, command,
                                                   option, message):
    code, out, err = run(monkeypatch, capsys, command, cube_stl, "--set", option)
    assert code == exitcodes.BAD_INPUT and err.count("\n") == 1 and message in err
    assert not cube_stl.with_suffix(".gcode").exists()


def test_a_part_larger_than_the_bed_is_refused(monkeypatch, capsys, tmp_path):
    path = tmp_path / "wide.stl"
    trimesh.creation.box([230, 10, 2]).export(path)
    code, _, err = run(monkeypatch, capsys, "slice", path)
    assert code == exitcodes.BAD_INPUT and err.count("\n") == 1
    assert "230.0 x 10.0 x 2.0 mm, larger than the build volume 220 x 220 x 250 mm" in err


def test_a_brim_past_the_bed_is_refused(monkeypatch, capsys, tmp_path):
    path = tmp_path / "edge.stl"
    trimesh.creation.box([216, 20, 2]).export(path)
    code, _, err = run(monkeypatch, capsys, "slice", path, "--set", "adhesion=brim",
                       "--set", "brim_width=5")
    assert code == exitcodes.BAD_INPUT and err.count("\n") == 1
    assert "the toolpath reaches x = -2.60 mm, below the build volume's 0 mm" in err
