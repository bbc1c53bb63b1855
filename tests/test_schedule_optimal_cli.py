"""`adahost layers` with the optimal strategy's budgets, and --pareto."""
import json

import pytest

from conftest import EXAMPLE_STL
from host import exitcodes
from test_schedule_cli import run


def test_layers_budget_gives_at_most_that_many_layers(monkeypatch, capsys):
    code, out, _ = run(monkeypatch, capsys, "layers", EXAMPLE_STL, "--json")
    paper = json.loads(out)
    count = paper["layers"] - 5
    code, out, err = run(monkeypatch, capsys, "layers", EXAMPLE_STL, "--layers", count,
                         "--json", "--all")
    assert code == exitcodes.OK and err == ""
    summary = json.loads(out)
    layers = summary["layers"]  # with --all: every layer
    assert summary["strategy"] == "optimal" and len(layers) == count
    assert layers[-1][1] == pytest.approx(paper["height"])
    assert all(a[1] == b[0] for a, b in zip(layers, layers[1:]))


def test_a_layer_budget_below_the_parts_minimum_says_so(monkeypatch, capsys):
    code, out, err = run(monkeypatch, capsys, "layers", EXAMPLE_STL, "--layers", 3, "--json")
    assert code == exitcodes.OK
    count = json.loads(out)["layers"]
    assert count > 3
    assert f"--layers 3: the part needs at least {count} layers" in err
    assert len(err.strip().splitlines()) == 1


def test_print_takes_the_budget_options(monkeypatch, capsys):
    """`print` slices with the same budgets as slice; a bad one stops it before any port."""
    for args, message in ((["--layers", "0"], "--layers 0"), (["--time", "soon"], "--time")):
        code, out, err = run(monkeypatch, capsys, "print", EXAMPLE_STL, "--port",
                             "sim://generic_marlin", *args)
        assert code == exitcodes.BAD_INPUT and message in err, err
        assert len(err.strip().splitlines()) == 1


@pytest.mark.parametrize("args, message", [
    (["--time", "soon"], "--time 'soon'"),
    (["--strategy", "cusp", "--layers", "90"], "budgets of the optimal strategy"),
    (["--layers", "90", "--max-error", "0.1"], "give one"),
    (["--max-cusp", "-1"], "--max-cusp"),
])
def test_bad_budgets_are_one_line_errors(monkeypatch, capsys, args, message):
    code, out, err = run(monkeypatch, capsys, "layers", EXAMPLE_STL, *args)
    assert code == exitcodes.BAD_INPUT and out == ""
    assert message in err and len(err.strip().splitlines()) == 1


@pytest.mark.slow
def test_pareto_points_and_the_time_budget(monkeypatch, capsys, tmp_path):
    png = tmp_path / "curve.png"
    code, out, err = run(monkeypatch, capsys, "layers", EXAMPLE_STL, "--time", "36m",
                         "--pareto", png, "--json")
    assert code == exitcodes.OK, err
    summary = json.loads(out)
    fit = summary["time_budget"]
    assert fit["met"] and fit["estimated_s"] <= 36 * 60
    data = summary["pareto"]
    names = [p["name"] for p in data["points"]]
    assert names == ["uniform 0.1", "uniform 0.15", "uniform 0.2", "paper", "cusp", "combined"]
    assert png.stat().st_size > 10_000 and png.read_bytes()[:4] == b"\x89PNG"
    curve = data["optimal"]
    assert len(curve) >= 5
    # the hull: more time never buys more error
    assert all(a["error_mm3"] >= b["error_mm3"] - 1e-9 for a, b in zip(curve, curve[1:]))
    paper = next(p for p in data["points"] if p["name"] == "paper")
    assert data["chosen"]["time_s"] <= 36 * 60
    assert data["chosen"]["error_mm3"] <= paper["error_mm3"] * (1 + 1e-9) or \
        paper["time_s"] > 36 * 60
