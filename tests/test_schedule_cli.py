"""`adahost layers` through host/cli.py main(): summary, JSON, Figure 10, one-line errors."""
import json
import sys

import pytest

from conftest import EXAMPLE_STL
from host import cli, exitcodes


def run(monkeypatch, capsys, *args):
    """main() in-process, as the console script runs it: (exit code, stdout, stderr)."""
    monkeypatch.delenv("ADAHOST_DEBUG", raising=False)
    monkeypatch.setattr(sys, "argv", ["adahost", *map(str, args)])
    with pytest.raises(SystemExit) as stop:
        cli.main()
    out, err = capsys.readouterr()
    code = stop.value.code
    return (0 if code is None else code), out, err


def test_layers_json_counts_add_up(monkeypatch, capsys):
    code, out, err = run(monkeypatch, capsys, "layers", EXAMPLE_STL, "--json", "--all")
    assert code == exitcodes.OK and err == ""
    summary = json.loads(out)
    layers = summary["layers"]
    assert summary["strategy"] == "paper"  # the default preset is the paper's
    assert sum(summary["reasons"].values()) == len(layers) > summary["uniform_layers"] == 130
    assert layers[0][0] == 0.0 and layers[-1][1] == pytest.approx(summary["height"])
    assert all(a[1] == b[0] for a, b in zip(layers, layers[1:]))
    assert 0.05 - 1e-6 <= summary["min"] <= summary["mean"] <= summary["max"] <= 0.2 + 1e-9


def test_layers_uniform_and_strategy_options(monkeypatch, capsys):
    code, out, _ = run(monkeypatch, capsys, "layers", EXAMPLE_STL, "--uniform", "--json")
    assert code == 0 and json.loads(out)["layers"] == 130
    code, out, _ = run(monkeypatch, capsys, "layers", EXAMPLE_STL, "--strategy", "cusp",
                       "--set", "max_cusp=0.02", "--json")
    summary = json.loads(out)
    assert code == 0 and summary["strategy"] == "cusp" and summary["reasons"].get("cusp", 0) > 0


def test_layers_text_summary_and_plot(monkeypatch, capsys, tmp_path):
    png = tmp_path / "layers.png"
    code, out, err = run(monkeypatch, capsys, "layers", EXAMPLE_STL, "--plot", png)
    assert code == 0 and err == ""
    assert "layers (paper), uniform 130" in out and "reasons:" in out and "plot:" in out
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and png.stat().st_size > 10_000


def test_region_option_changes_the_schedule_inside_it(monkeypatch, capsys):
    _, plain, _ = run(monkeypatch, capsys, "layers", EXAMPLE_STL, "--json", "--all")
    code, tight, _ = run(monkeypatch, capsys, "layers", EXAMPLE_STL, "--json", "--all",
                         "--region", "z=8:12,th_max=0.1")
    assert code == 0
    inside = [l for l in json.loads(tight)["layers"] if 8 <= (l[0] + l[1]) / 2 <= 12]
    assert inside and all(l[1] - l[0] <= 0.1 + 1e-9 and l[2] == "region" for l in inside)
    assert len(json.loads(tight)["layers"]) > len(json.loads(plain)["layers"])


@pytest.mark.parametrize("args, words", [
    (["--region", "z=2:4,th_min=0.5"], "leave no thickness"),
    (["--region", "z=4:2"], "region"),
    (["--strategy", "fancy"], "--strategy"),
])
def test_bad_options_give_one_line_and_bad_input_exit(monkeypatch, capsys, args, words):
    code, out, err = run(monkeypatch, capsys, "layers", EXAMPLE_STL, *args)
    assert code == exitcodes.BAD_INPUT and out == ""
    assert err.count("\n") == 1 and words in err


def test_missing_file_is_one_line(monkeypatch, capsys, tmp_path):
    code, _, err = run(monkeypatch, capsys, "layers", tmp_path / "none.stl")
    assert code != 0 and err.count("\n") == 1 and "none.stl" in err
