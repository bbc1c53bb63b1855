"""The optimal strategy on every shared model: never worse than any strategy, at the paper's
layer count and at the paper's estimated print time."""
from __future__ import annotations

from functools import lru_cache

import pytest

from conftest import shared_model_params
from schedule_checks import load_placed
from test_schedule_optimal import TOL, at_most, count_dp, error, graph_of
from slicer.schedule import build_schedule
from slicer.settings import SliceSettings

pytestmark = pytest.mark.shared
MODELS = shared_model_params()


@lru_cache(maxsize=None)
def model(path):
    return load_placed(path)


@pytest.mark.parametrize("path", MODELS)
def test_optimal_has_the_least_error_of_all_strategies_at_the_paper_count(path):
    mesh = model(path)
    paper = build_schedule(mesh, SliceSettings(strategy="paper"))
    optimal = build_schedule(mesh, SliceSettings(strategy="optimal"))
    assert len(optimal) <= len(paper)
    best = error(mesh, optimal)
    assert best <= error(mesh, paper) * (1 + TOL)
    for strategy in ("uniform", "cusp", "combined"):
        other = at_most(mesh, strategy, len(paper))
        if other is not None:  # combined is capped by the paper: it may not get that few
            assert best <= error(mesh, other) * (1 + TOL), strategy


@pytest.mark.slow
@pytest.mark.parametrize("path", MODELS)
def test_optimal_is_within_a_percent_of_the_exact_count_dp(path):
    mesh = model(path)
    graph = graph_of(mesh)  # the grid and splits alone: the exact DP's own candidates
    count = len(build_schedule(mesh, SliceSettings(strategy="paper")))
    import numpy as np

    found = graph.at_budget(np.ones(len(graph.cost)), float(count), counting=True)
    exact = count_dp(graph, {count})[count]
    assert found.count <= count
    assert exact - 1e-9 <= found.error <= exact * 1.01


@pytest.mark.slow
@pytest.mark.parametrize("path", MODELS)
def test_at_the_paper_time_optimal_is_never_worse_than_the_paper(path):
    from host.config import load_printer
    from slicer.mesh import load_stl
    from slicer.pipeline import slice_mesh

    machine = load_printer("generic_marlin").machine
    raw = load_stl(path)
    paper = slice_mesh(raw, SliceSettings(), machine)
    result = slice_mesh(raw, SliceSettings(strategy="optimal",
                                           target_time_s=paper.stats.time_s), machine)
    assert result.time_fit.met
    assert result.stats.time_s <= paper.stats.time_s * (1 + 1e-9)
    assert error(result.mesh, result.layers) <= error(paper.mesh, paper.layers) * (1 + TOL)
