"""`adahost slice` through host/cli.py main(): files, summary, JSON, one-line errors."""
import json
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from conftest import EXAMPLE_STL, ROOT
from host import cli, exitcodes

BROKEN = sorted((ROOT / "tests" / "data" / "broken").glob("*.stl"))


def run(monkeypatch, capsys, *args):
    """main() in-process, as the console script runs it: (exit code, stdout, stderr)."""
    monkeypatch.delenv("ADAHOST_DEBUG", raising=False)
    monkeypatch.setattr(sys, "argv", ["adahost", *map(str, args)])
    with pytest.raises(SystemExit) as stop:
        cli.main()
    out, err = capsys.readouterr()
    code = stop.value.code
    return (0 if code is None else code), out, err


@pytest.fixture
def bracket(tmp_path):
    path = tmp_path / "bracket.stl"
    shutil.copy(EXAMPLE_STL, path)
    return path


def test_slice_writes_the_file_and_prints_a_summary(monkeypatch, capsys, bracket, tmp_path):
    out = tmp_path / "out" / "part.gcode"
    out.parent.mkdir()
    code, stdout, stderr = run(monkeypatch, capsys, "slice", bracket, "-o", out, "--uniform")
    assert code == exitcodes.OK and stderr == ""
    text = out.read_text()
    assert text.startswith(";FLAVOR:Marlin") and text.count(";LAYER:") == 130
    for word in ("layers", "130", "print time", "filament", str(out)):
        assert word in stdout


def test_an_ordinary_stl_reports_no_repairs(monkeypatch, capsys, bracket):
    """Every STL repeats its vertices; merging them is reading, not a repair to report."""
    code, stdout, _ = run(monkeypatch, capsys, "slice", bracket, "--uniform")
    assert code == 0 and "repaired" not in stdout and "merged" not in stdout
    _, stdout, _ = run(monkeypatch, capsys, "slice", bracket, "--uniform", "--json")
    assert json.loads(stdout)["repairs"] == []


def test_a_real_repair_is_reported(monkeypatch, capsys, tmp_path):
    import trimesh

    box = trimesh.creation.box((10, 10, 10))
    faces = box.faces.copy()
    faces[0] = faces[0][::-1]  # one facet wound the wrong way
    path = tmp_path / "flipped.stl"
    trimesh.Trimesh(box.vertices, faces, process=False).export(path)
    code, stdout, _ = run(monkeypatch, capsys, "slice", path, "--uniform", "--json")
    assert code == 0
    repairs = json.loads(stdout)["repairs"]
    assert len(repairs) == 1 and "winding" in repairs[0]


def test_json_is_one_object_and_output_defaults_next_to_the_stl(monkeypatch, capsys, bracket):
    code, stdout, _ = run(monkeypatch, capsys, "slice", bracket, "--json",
                          "--set", "infill_density=0.2", "--layer-height", "0.25")
    assert code == 0
    summary = json.loads(stdout)
    out = bracket.with_suffix(".gcode")
    assert summary["output"] == str(out) and out.is_file()
    assert summary["schedule"] == "uniform"  # --layer-height alone means uniform layers
    assert summary["thickness_max_mm"] == pytest.approx(0.25)
    assert summary["layers"] == out.read_text().count(";LAYER:")
    assert summary["gcode_lines"] == len(out.read_text().splitlines())
    assert summary["filament_g"] > 0 and summary["time_s"] > 0


def test_adaptive_strategy_and_region_reach_the_schedule(monkeypatch, capsys, bracket):
    _, stdout, _ = run(monkeypatch, capsys, "slice", bracket, "--json", "--uniform")
    uniform = json.loads(stdout)
    _, stdout, _ = run(monkeypatch, capsys, "slice", bracket, "--json", "--strategy", "cusp",
                       "--region", "z=10:15,th_max=0.05")
    adaptive = json.loads(stdout)
    assert adaptive["schedule"] == "cusp"
    assert adaptive["thickness_min_mm"] == pytest.approx(0.05)
    assert adaptive["layers"] > uniform["layers"]


@pytest.mark.parametrize("stl", BROKEN, ids=[p.name for p in BROKEN])
def test_broken_input_gives_one_line_and_exit_1(monkeypatch, capsys, stl, tmp_path):
    code, stdout, stderr = run(monkeypatch, capsys, "slice", stl, "-o", tmp_path / "x.gcode")
    assert code == exitcodes.BAD_INPUT
    lines = stderr.splitlines()
    assert len(lines) == 1 and lines[0].startswith("adahost: error: ")
    assert "Traceback" not in stderr and stdout == ""
    assert not (tmp_path / "x.gcode").exists()


def test_broken_corpus_is_there():
    assert len(BROKEN) >= 10


@pytest.mark.parametrize("args, says", [
    (["--layer-height", "-1"], "layer_height"),
    (["--set", "nonsense=1"], "nonsense"),
    (["--set", "novalue"], "key=value"),
    (["--profile", "nope"], "nope"),
    (["--preset", "missing.toml"], "missing.toml"),
    (["--axis", "w"], "axis"),
    (["--strategy", "fast"], "--strategy"),
    (["--region", "delta=0.02"], "z=LOW:HIGH"),
    (["--region", "z=30:20"], "empty"),
])
def test_wrong_option_value_gives_one_line(monkeypatch, capsys, bracket, args, says):
    code, _, stderr = run(monkeypatch, capsys, "slice", bracket, *args)
    assert code == exitcodes.BAD_INPUT
    lines = stderr.splitlines()
    assert len(lines) == 1 and says in lines[0] and "Traceback" not in stderr
    assert not bracket.with_suffix(".gcode").exists()


def test_unwritable_output_is_an_io_error(monkeypatch, capsys, bracket, tmp_path):
    code, _, stderr = run(monkeypatch, capsys, "slice", bracket, "--uniform",
                          "-o", tmp_path / "no" / "such" / "dir.gcode")
    assert code == exitcodes.IO_ERROR and len(stderr.splitlines()) == 1


def test_the_console_script_itself(tmp_path):
    exe = Path(sys.executable).with_name("adahost")
    if not exe.exists():
        pytest.skip(f"{exe} not installed (pip install -e .)")
    bad = ROOT / "tests" / "data" / "broken" / "not_an_stl.stl"
    done = subprocess.run([exe, "slice", bad, "-o", tmp_path / "x.gcode"], capture_output=True,
                          text=True, timeout=120)
    assert done.returncode == 1 and len(done.stderr.splitlines()) == 1
    assert "not_an_stl.stl" in done.stderr


def test_resolve_settings_precedence():
    from host.slice_options import resolve_settings

    _, s = resolve_settings(layer_height=0.1)
    assert (s.adaptive, s.layer_height) == (False, 0.1)  # --layer-height alone: uniform
    _, s = resolve_settings(layer_height=0.1, sets=["adaptive=true"])
    assert s.adaptive  # what --set says explicitly is not overridden by an implication
    _, s = resolve_settings(preset="uniform", strategy="combined")
    assert (s.adaptive, s.strategy) == (True, "combined")
    _, s = resolve_settings(sets=["infill_density=0.3"], axis="X", rotate=45)
    assert (s.infill_density, s.axis, s.rotate_deg) == (0.3, "x", 45)
    profile, s = resolve_settings(profile="ultimaker2plus", regions=["z=1:2,delta=0.01"])
    assert profile.machine.filament_diameter == 2.85
    assert s.regions[0].z_min == 1 and s.regions[0].delta == 0.01


def test_slice_run_as_a_program_ends_quickly_with_its_output_whole(tmp_path, bracket):
    """`python -m host.cli slice` skips the interpreter's teardown (host.cli.run): the
    summary on stdout, the G-code file and the exit codes must all be there as before."""
    out = tmp_path / "part.gcode"
    done = subprocess.run([sys.executable, "-m", "host.cli", "slice", bracket, "--uniform",
                           "-o", out, "--json"], capture_output=True, text=True, cwd=ROOT,
                          timeout=120)
    assert done.returncode == 0, done.stderr
    summary = json.loads(done.stdout)
    text = out.read_text()
    assert text.count("\n") == summary["gcode_lines"] and text.endswith("\n")
    assert ";LAYER:0" in text and "M73 P100 R0" in text
    bad = ROOT / "tests" / "data" / "broken" / "not_an_stl.stl"
    done = subprocess.run([sys.executable, "-m", "host.cli", "slice", bad, "-o",
                           tmp_path / "x.gcode"], capture_output=True, text=True, cwd=ROOT,
                          timeout=120)
    assert done.returncode == exitcodes.BAD_INPUT and len(done.stderr.splitlines()) == 1
    assert "not_an_stl.stl" in done.stderr and not (tmp_path / "x.gcode").exists()
