"""`adahost estimate`, `inspect` and `preview` end to end."""
from __future__ import annotations

import json
import subprocess
import sys

import pytest
import trimesh
from typer.testing import CliRunner

from host import cli

runner = CliRunner()


@pytest.fixture(scope="module")
def app():
    cli._register_commands()
    return cli.app


def run(app, *args) -> str:
    result = runner.invoke(app, [str(a) for a in args], catch_exceptions=False)
    assert result.exit_code == 0, result.output
    return result.output


@pytest.fixture(scope="module")
def sphere_stl(tmp_path_factory):
    path = tmp_path_factory.mktemp("parts") / "sphere.stl"
    trimesh.creation.icosphere(subdivisions=3, radius=8.0).export(path)
    return path


@pytest.fixture(scope="module")
def cube_stl(tmp_path_factory):
    path = tmp_path_factory.mktemp("parts") / "cube.stl"
    trimesh.creation.box([10, 10, 10]).export(path)
    return path


def test_estimate_stl_json_has_uniform_and_adaptive_columns(app, example_stl):
    data = json.loads(run(app, "estimate", example_stl, "--json"))
    uniform, adaptive = data["columns"]["uniform"], data["columns"]["adaptive"]
    assert adaptive["layers"] > uniform["layers"]  # the bracket's curved top gets thin layers
    for col in (uniform, adaptive):
        assert col["machine_cost_per_hour"] == pytest.approx(6795 * (1 / 5 + 1 / 8) / 2400)
        assert col["Cp"] == pytest.approx(col["Cr"] + col["Cm"])
        assert col["Ct"] == pytest.approx(col["Cp"] + col["Cl"])
        assert col["Cm"] == pytest.approx(col["machine_cost_per_hour"] * col["print_time_s"] / 3600)
        assert col["filament_g"] > 0 and col["print_time_s"] > 0


def test_estimate_table_names_every_row(app, example_stl):
    out = run(app, "estimate", example_stl, "--profile", "ultimaker2plus")
    for label in ("uniform", "adaptive", "layers", "print time", "filament (g)", "Cmh", "Cr",
                  "Cm", "Cp", "Ct"):
        assert label in out
    assert "Ultimaker 2+" in out


def test_gcode_estimate_agrees_with_the_stl_estimate_it_was_written_from(app, example_stl,
                                                                         tmp_path):
    from host.config import load_preset, load_printer
    from slicer.pipeline import slice_file, write_gcode

    printer = load_printer("generic_marlin")
    result = slice_file(example_stl, load_preset("paper"), printer.machine)
    gcode = tmp_path / "bracket.gcode"
    write_gcode(result, gcode)
    data = json.loads(run(app, "estimate", gcode, "--json"))
    col = data["columns"]["G-code"]
    # the file adds the start/end templates (homing, prime line) and rounds coordinates
    assert col["print_time_s"] == pytest.approx(result.move_times.sum(), rel=0.02)
    assert col["filament_g"] == pytest.approx(result.stats.filament_g, rel=0.05)
    assert col["layers"] == len(result.layers)


def test_inspect_sphere_thicker_layers_deviate_more(app, sphere_stl):
    thin = json.loads(run(app, "inspect", sphere_stl, "--layer-height", "0.1", "--json"))
    thick = json.loads(run(app, "inspect", sphere_stl, "--layer-height", "0.2", "--json"))
    v_thin = thin["reports"][0]["volume_mm3"]
    v_thick = thick["reports"][0]["volume_mm3"]
    assert thin["reports"][0]["label"] == "uniform"
    assert v_thick > 1.5 * v_thin
    assert thick["reports"][0]["cusp_max_mm"] > thin["reports"][0]["cusp_max_mm"]


def test_inspect_cube_has_no_feature_height_error(app, cube_stl, tmp_path):
    plot = tmp_path / "inspect.png"
    out = run(app, "inspect", cube_stl, "--plot", plot)
    assert "feature height error max" in out and "uniform" in out and "adaptive" in out
    assert plot.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    data = json.loads(run(app, "inspect", cube_stl, "--json"))
    for report in data["reports"]:
        assert report["feature_error_max_mm"] == 0.0
        assert [round(f["z"], 6) for f in report["features"]] == [0.0, 10.0]


def test_preview_writes_pngs(app, example_stl, tmp_path):
    out_png, thick_png = tmp_path / "p.png", tmp_path / "t.png"
    out = run(app, "preview", example_stl, "-o", out_png, "--layers", "0,50%,last",
              "--thickness", thick_png)
    assert "layers 0, " in out
    for p in (out_png, thick_png):
        assert p.read_bytes()[:4] == b"\x89PNG"


@pytest.mark.parametrize("args, message", [
    (["estimate", "missing.stl"], "missing.stl"),
    (["estimate", "missing.gcode"], "no such G-code file"),
    (["preview", "examples/bracket.stl", "--layers", "0,9999"], "--layers"),
])
def test_bad_input_is_one_line_and_exit_1(args, message, tmp_path):
    from conftest import ROOT

    proc = subprocess.run([sys.executable, "-m", "host.cli", *args], cwd=ROOT, text=True,
                          capture_output=True, timeout=120)
    assert proc.returncode == 1
    assert message in proc.stderr
    assert "Traceback" not in proc.stderr and len(proc.stderr.strip().splitlines()) == 1


def test_inspect_exact_adds_the_section_volume_and_it_agrees(app, sphere_stl):
    pytest.importorskip("slicer.report.staircase", reason="slicer.report.staircase (issue 3) not there yet")
    data = json.loads(run(app, "inspect", sphere_stl, "--exact", "--json"))
    for report in data["reports"]:
        # two independent measures of one volume: facets' mean gap vs sections' differences
        assert report["volume_sections_mm3"] == pytest.approx(report["volume_mm3"], rel=0.1)
