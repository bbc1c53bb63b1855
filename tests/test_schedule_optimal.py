"""The optimal strategy: exact on its candidates (brute force), never worse than the others."""
from __future__ import annotations

from functools import lru_cache

import numpy as np
import pytest
import trimesh

from schedule_checks import placed
from slicer.report.staircase import staircase_error
from slicer.schedule import build_schedule
from slicer.schedule.build import schedule_portions
from slicer.schedule.optimal import LayerGraph
from slicer.schedule.staircase_cost import layer_costs, slope_area
from slicer.settings import SliceSettings, ToleranceRegion

TOL = 1e-9


def sphere(radius=10.0):
    return placed(trimesh.creation.icosphere(subdivisions=4, radius=radius))


def cone(radius=10.0, height=20.0):
    return placed(trimesh.creation.cone(radius=radius, height=height, sections=64))


def torus():
    return placed(trimesh.creation.torus(major_radius=10.0, minor_radius=4.0,
                                         major_sections=48, minor_sections=32))


def steps(count=8):
    """A ziggurat of boxes of odd heights with a cone on top: many flat faces, some slope."""
    parts, z = [], 0.0
    for k in range(count):
        h = 0.93 + 0.37 * k
        box = trimesh.creation.box([30 - 3 * k, 30 - 3 * k, h])
        box.apply_translation([0, 0, z + h / 2])
        parts.append(box)
        z += h
    top = trimesh.creation.cone(radius=5.0, height=6.0, sections=48)
    top.apply_translation([0, 0, z])
    parts.append(top)
    return placed(trimesh.util.concatenate(parts))


PARTS = {"sphere": sphere, "cone": cone, "torus": torus, "steps": steps}


@lru_cache(maxsize=None)
def part(name):
    return PARTS[name]()


def error(mesh, layers) -> float:
    return staircase_error(mesh, layers).total


def graph_of(mesh, settings=SliceSettings(strategy="optimal")):
    portions, probes, *_ = schedule_portions(mesh, settings)
    return LayerGraph(mesh, portions, probes)


# --- the cost is the measure ------------------------------------------------------------------

@pytest.mark.parametrize("name", ["sphere", "cone", "torus"])
def test_candidate_layer_cost_is_the_staircase_measure_layer_by_layer(name):
    mesh = part(name)
    rng = np.random.default_rng(1)
    height = float(mesh.bounds[1, 2])
    z = np.r_[0.0, np.sort(rng.uniform(0, height, 150)), height]
    layers = [type(build_schedule(mesh, SliceSettings())[0])(float(a), float(b))
              for a, b in zip(z[:-1], z[1:])]
    g = slope_area(mesh).at(z)
    cost = layer_costs(g, z, np.arange(len(z) - 1), np.arange(1, len(z)))
    measured = staircase_error(mesh, layers).per_layer
    np.testing.assert_allclose(cost, measured, rtol=1e-9, atol=1e-9 * measured.sum())


# --- exact on its candidate set ---------------------------------------------------------------

def brute_force(graph: LayerGraph) -> dict[int, float]:
    """Least error per layer count, by enumerating every path of the candidate graph."""
    out: dict[int, float] = {}
    n = len(graph.z)
    starts = graph.indptr

    def walk(node, count, cost):
        if node == n - 1:
            out[count] = min(out.get(count, np.inf), cost)
            return
        for e in range(starts[node], starts[node + 1]):
            walk(int(graph.j[e]), count + 1, cost + float(graph.cost[e]))

    walk(0, 0, 0.0)
    best, running = {}, np.inf  # at most N layers
    for count in range(min(out), max(out) + 1):
        running = min(running, out.get(count, np.inf))
        best[count] = running
    return best


def count_dp(graph: LayerGraph, counts) -> dict[int, float]:
    """Least error for at most N layers, by the exact DP over (boundary, layer count)."""
    n = len(graph.z)
    best = np.full(n, np.inf)
    best[0] = 0.0
    out, running = {}, np.inf
    for count in range(1, max(counts) + 1):
        nxt = np.full(n, np.inf)
        np.minimum.at(nxt, graph.j, best[graph.i] + graph.cost)
        best = nxt
        running = min(running, best[-1])
        if count in counts:
            out[count] = running
    return out


@pytest.mark.parametrize("mesh", [
    placed(trimesh.creation.cone(radius=0.8, height=0.7, sections=24)),
    placed(trimesh.creation.icosphere(subdivisions=3, radius=0.35)),
], ids=["cone", "sphere"])
def test_every_layer_count_matches_brute_force_on_a_tiny_part(mesh):
    graph = graph_of(mesh)
    truth = brute_force(graph)
    ones = np.ones(len(graph.cost))
    assert len(truth) >= 4
    for count, best in truth.items():
        found = graph.at_budget(ones, float(count), counting=True)
        assert found.count <= count
        assert found.error >= best - 1e-12
        assert found.error <= best * 1.01 + 1e-12, (count, found.error, best)
        # and what it reports is what the project's measure says of its layers
        assert error(mesh, graph.layers(found)) == pytest.approx(found.error, rel=1e-9,
                                                                  abs=1e-12)


@pytest.mark.parametrize("name", ["sphere", "cone", "torus", "steps"])
def test_layer_budgets_match_the_exact_count_dp(name):
    mesh = part(name)
    graph = graph_of(mesh)
    ones = np.ones(len(graph.cost))
    paper = len(build_schedule(mesh, SliceSettings(strategy="paper")))
    counts = {int(paper * f) for f in (0.8, 1.0, 1.3)}
    exact = count_dp(graph, counts)
    for count in counts:
        found = graph.at_budget(ones, float(count), counting=True)
        assert found.count <= count
        assert exact[count] - 1e-9 <= found.error <= exact[count] * 1.01, (count, found.error,
                                                                          exact[count])


# --- against the other strategies --------------------------------------------------------------

def at_most(mesh, strategy, count):
    """The strategy's schedule with at most `count` layers (cusp and combined: the smallest
    max_cusp that gets there, by bisection); None when it cannot get that few (combined is
    capped by the paper's schedule, so it can have more layers whatever max_cusp is)."""
    if strategy == "uniform":
        # the thinnest layer_height within `count` layers (flat faces add boundaries)
        height = float(mesh.bounds[1, 2]) / count * 1.0001
        while len(layers := build_schedule(mesh, SliceSettings(adaptive=False,
                                                               layer_height=height))) > count:
            height *= 1.01
        return layers
    lo, hi = 1e-3, 1.0
    best = build_schedule(mesh, SliceSettings(strategy=strategy, max_cusp=hi))
    if len(best) > count:
        return None
    for _ in range(25):
        mid = (lo * hi) ** 0.5
        layers = build_schedule(mesh, SliceSettings(strategy=strategy, max_cusp=mid))
        if len(layers) <= count:
            best, hi = layers, mid
        else:
            lo = mid
    return best


@pytest.mark.parametrize("name", ["sphere", "cone", "torus", "steps"])
def test_optimal_beats_every_strategy_at_the_paper_layer_count(name):
    mesh = part(name)
    paper = build_schedule(mesh, SliceSettings(strategy="paper"))
    optimal = build_schedule(mesh, SliceSettings(strategy="optimal"))
    assert len(optimal) <= len(paper)
    best = error(mesh, optimal)
    assert best <= error(mesh, paper) * (1 + TOL)
    for strategy in ("uniform", "cusp", "combined"):
        other = at_most(mesh, strategy, len(paper))
        if other is None:
            assert strategy == "combined"
            continue
        assert len(other) <= len(paper)
        assert best <= error(mesh, other) * (1 + TOL), strategy


def test_sphere_error_is_well_under_the_papers():
    mesh = part("sphere")
    paper = error(mesh, build_schedule(mesh, SliceSettings(strategy="paper")))
    assert error(mesh, build_schedule(mesh, SliceSettings(strategy="optimal"))) <= 0.9 * paper


# --- the rules every schedule keeps ----------------------------------------------------------

def test_flat_faces_thickness_range_and_first_layer_are_kept():
    mesh = part("steps")
    settings = SliceSettings(strategy="optimal", first_layer_height=0.3, target_layers=150)
    layers = build_schedule(mesh, settings)
    assert len(layers) <= 150
    # the first layer may be thicker than th_max (up to 75 % of the nozzle): the bed's layer
    assert layers[0].bottom == 0.0 and layers[0].top == pytest.approx(0.3)
    assert layers[0].reason == "first"
    t = np.array([layer.thickness for layer in layers[1:]])
    assert t.min() >= 0.05 - 1e-6 and t.max() <= 0.2 + 1e-6
    boundaries = np.array([0.0] + [layer.top for layer in layers])
    for report in staircase_error(mesh, layers).features:
        assert abs(report.error) < 1e-6
        assert np.min(np.abs(boundaries - report.z)) < 1e-6
    assert all(b.top == a.bottom for b, a in zip(layers, layers[1:]))


def test_tolerance_region_limits_hold_inside_it():
    mesh = part("sphere")
    region = ToleranceRegion(z_min=6.0, z_max=9.0, th_max=0.08)
    layers = build_schedule(mesh, SliceSettings(strategy="optimal", regions=(region,)))
    inside = [layer for layer in layers if layer.bottom >= 6.0 - 1e-9 and layer.top <= 9.0 + 1e-9]
    assert inside and max(layer.thickness for layer in inside) <= 0.08 + 1e-6
    assert any(abs(layer.top - 6.0) < 1e-9 for layer in layers)
    assert any(abs(layer.top - 9.0) < 1e-9 for layer in layers)
    assert max(layer.thickness for layer in layers) > 0.08  # outside, thicker layers remain


def test_region_delta_is_met_by_every_layer_thicker_than_th_min():
    from slicer.schedule.adaptive import area_deviation

    mesh = part("cone")
    region = ToleranceRegion(z_min=4.0, z_max=12.0, delta=0.02)
    # few layers: the error alone would make them thick everywhere
    layers = build_schedule(mesh, SliceSettings(strategy="optimal", regions=(region,),
                                                target_layers=110))
    inside = [layer for layer in layers if layer.bottom >= 4.0 - 1e-9 and layer.top <= 12.0 + 1e-9
              and layer.thickness >= 0.1 - 1e-6]
    from slicer.contours import section_areas

    b = np.array([layer.bottom for layer in inside])
    t = np.array([layer.top for layer in inside])
    dev = area_deviation(section_areas(mesh, b + 1e-4), section_areas(mesh, t - 1e-4))
    assert len(inside) > 5 and dev.max() <= 0.02 * (1 + 1e-6)


# --- budgets -----------------------------------------------------------------------------------

def test_more_layers_never_give_more_error():
    mesh = part("torus")
    errors = [error(mesh, build_schedule(mesh, SliceSettings(strategy="optimal",
                                                             target_layers=n)))
              for n in (120, 160, 200, 260)]
    assert all(a >= b for a, b in zip(errors, errors[1:]))
    assert errors[0] > errors[-1]


def test_cusp_target_holds_on_every_layer_with_fewer_layers_than_th_min_everywhere():
    from slicer.schedule.probe import Probes

    mesh = part("sphere")
    layers = build_schedule(mesh, SliceSettings(strategy="optimal", target_cusp=0.03))
    b = np.array([layer.bottom for layer in layers])
    t = np.array([layer.top for layer in layers])
    cusp = (t - b) * Probes(mesh)[None].max_slope(b + 1e-6, t - 1e-6)
    thick = t - b >= 0.1 - 1e-6  # thinner layers cannot be halved: kept as the paper does
    thick[0] = layers[0].reason != "first"  # the fixed first layer is the bed's, not the cusp's
    assert cusp[thick].max() <= 0.03 * (1 + 1e-6)
    assert len(layers) < 20.0 / 0.05 * 0.8


def test_error_target_is_met_with_fewer_layers_than_a_finer_budget():
    mesh = part("cone")
    settings = SliceSettings(strategy="optimal", target_error_pct=0.5)
    layers = build_schedule(mesh, settings)
    assert error(mesh, layers) <= 0.5 / 100 * mesh.volume
    fewer = build_schedule(mesh, SliceSettings(strategy="optimal", target_layers=len(layers) - 3))
    assert error(mesh, fewer) > 0.5 / 100 * mesh.volume


def test_default_preset_is_still_the_paper():
    assert SliceSettings().strategy == "paper"


# --- budgets from the command line ----------------------------------------------------------

@pytest.mark.parametrize("text, seconds", [("1h20m", 4800), ("95m", 5700), ("45s", 45),
                                           ("1:20", 4800), ("1:20:30", 4830), ("1.5h", 5400)])
def test_durations_parse(text, seconds):
    from host.slice_options import parse_duration

    assert parse_duration(text) == seconds


@pytest.mark.parametrize("text", ["", "1x", "h", "-5m", "0m", "1:75"])
def test_bad_durations_are_one_line_errors(text):
    from host.config import ConfigError
    from host.slice_options import parse_duration

    with pytest.raises(ConfigError, match="--time"):
        parse_duration(text)


def test_budget_options_imply_optimal_and_refuse_other_strategies():
    from host.config import ConfigError
    from host.slice_options import budget_sets, resolve_settings

    _, settings = resolve_settings(sets=budget_sets(layers=120, max_cusp=0.04))
    assert (settings.strategy, settings.adaptive) == ("optimal", True)
    assert (settings.target_layers, settings.target_cusp) == (120, 0.04)
    with pytest.raises(ConfigError, match="optimal strategy"):
        resolve_settings(strategy="paper", sets=budget_sets(layers=120))
    with pytest.raises(ConfigError, match="give one"):
        budget_sets(layers=120, time="1h")


def test_time_budget_is_met_by_the_full_estimate_and_beats_the_paper():
    from host.config import load_printer
    from slicer.mesh import mesh_from_trimesh
    from slicer.pipeline import slice_mesh

    machine = load_printer("generic_marlin").machine
    raw = mesh_from_trimesh(trimesh.creation.icosphere(subdivisions=3, radius=6.0))
    paper = slice_mesh(raw, SliceSettings(), machine)
    result = slice_mesh(raw, SliceSettings(strategy="optimal",
                                           target_time_s=paper.stats.time_s), machine)
    fit = result.time_fit
    assert fit.met and result.stats.time_s <= paper.stats.time_s * (1 + 1e-9)
    assert result.stats.time_s == pytest.approx(fit.estimated.total)
    assert error(result.mesh, result.layers) <= error(paper.mesh, paper.layers) * (1 + TOL)


@pytest.mark.parametrize("name", ["cone", "steps"])
def test_every_price_of_one_pass_is_the_shortest_path_that_price_alone_gives(name):
    """slicer.schedule.layer_dag solves many prices at once, segment by segment (the steps'
    flat faces cut its graph in ten); each column is the plain Bellman-Ford shortest path at
    that price, on random resources."""
    graph = graph_of(part(name))
    rng = np.random.default_rng(3)
    resource = rng.uniform(0.5, 2.0, len(graph.cost))
    prices = np.r_[0.0, np.geomspace(1e-3, 10.0, 6)]
    found = graph.solve_many(prices, resource)
    assert len(graph._dag.bounds) >= (3 if name == "cone" else 11)
    n = len(graph.z)
    for price, solution in zip(prices, found):
        weight = graph.cost + price * resource + graph._tie
        dist = np.full(n, np.inf)
        dist[0] = 0.0
        for _ in range(n):  # relax every edge until nothing changes (edges are i < j)
            nxt = dist.copy()
            np.minimum.at(nxt, graph.j, dist[graph.i] + weight)
            if np.array_equal(nxt, dist):
                break
            dist = nxt
        value = solution.error + price * solution.resource + graph._tie * solution.count
        assert value == pytest.approx(dist[-1], rel=1e-12)
        assert solution.price == price
        assert solution.nodes[0] == 0 and solution.nodes[-1] == n - 1
        assert np.all(graph.i[solution.edges] == solution.nodes[:-1])


def test_the_dag_is_cut_only_where_no_layer_spans_the_node():
    """layer_dag._cuts: a cut is a node inside no edge (i < c < j), so every path goes through
    it; the steps' graph has one at each flat face's height."""
    from slicer.schedule.layer_dag import _cuts

    graph = graph_of(part("steps"))
    n = len(graph.z)
    bounds = _cuts(n, graph.i, graph.j)
    spanned = np.zeros(n, dtype=bool)
    for a, b in zip(graph.i.tolist(), graph.j.tolist()):
        spanned[a + 1: b] = True
    assert bounds[0] == 0 and bounds[-1] == n - 1
    assert np.array_equal(bounds[1:-1], np.flatnonzero(~spanned[1: n - 1]) + 1)
    faces = [p.hi for p in graph.portions[:-1]]
    assert np.allclose(graph.z[bounds[1:-1]], faces)


def test_dp_blocks_are_maximal_runs_with_every_predecessor_before_them():
    """layer_dag._block_starts: each run's nodes have their predecessors below its first node
    (so a run is one vectorised step), runs do not cross a segment's end, and the node after a
    run in its segment has a predecessor inside it (runs are as long as can be), on random
    DAGs cut at random nodes and on a part's graph."""
    from slicer.schedule.layer_dag import _block_starts, _cuts

    rng = np.random.default_rng(11)
    sizes = rng.integers(2, 40, 300)
    cases = []
    for size in sizes:
        latest = np.array([-1] + [int(rng.integers(-1, v)) for v in range(1, size)])
        inner = np.flatnonzero(rng.random(size) < 0.15)
        inner = inner[(inner > 0) & (inner < size - 1)]
        cases.append((latest, np.concatenate(([0], inner, [size - 1]))))
    graph = graph_of(part("steps"))
    n = len(graph.z)
    latest = np.full(n, -1)
    np.maximum.at(latest, graph.j, graph.i)
    cases.append((latest, _cuts(n, graph.i, graph.j)))
    for latest, bounds in cases:
        starts = _block_starts(latest, bounds).tolist()
        stops = starts[1:] + [len(latest)]
        assert starts[0] == 1
        assert set(bounds[:-1] + 1) <= set(starts)  # every segment starts a run
        for start, stop in zip(starts, stops):
            end = bounds[np.searchsorted(bounds, start)]  # the segment's last node
            assert stop <= end + 1
            assert latest[start:stop].max() < start
            if stop <= end:
                assert latest[start: stop + 1].max() >= start


def test_passes_reusing_the_buffers_of_a_wider_pass_give_what_a_fresh_graph_gives():
    """The DP keeps its work buffers between passes and fills a narrower pass's spare
    columns: every pass after the first must still be exactly the pass alone."""
    reused = graph_of(part("cone"))
    rng = np.random.default_rng(5)
    resource = rng.uniform(0.5, 2.0, len(reused.cost))
    passes = [np.geomspace(1e-3, 10.0, 8), np.array([0.02, 0.3, 4.0]), np.array([0.7]),
              np.geomspace(1e-2, 1.0, 11)]
    for prices in passes:
        again = reused.solve_many(prices, resource)
        alone = graph_of(part("cone")).solve_many(prices, resource)
        assert len(again) == len(prices)
        for a, b in zip(again, alone):
            assert (a.error, a.resource, a.count, a.price) == (b.error, b.resource, b.count,
                                                                b.price)
            assert np.array_equal(a.edges, b.edges)


def test_the_hull_bound_is_below_every_path_within_a_time_budget():
    """LayerGraph.hull_bound (the Lagrangian bound bench_optimal_frontier reports) is at most
    the least error of any path within the budget, found here by enumerating every path of a
    tiny part; the time-budget search's own answer fits and is at least that least error."""
    graph = graph_of(placed(trimesh.creation.cone(radius=0.8, height=0.7, sections=24)))
    rng = np.random.default_rng(5)
    seconds = rng.uniform(1.0, 3.0, len(graph.cost))
    paths = []  # (error, seconds) of every path

    def walk(node, cost, spent):
        if node == len(graph.z) - 1:
            paths.append((cost, spent))
            return
        for e in range(graph.indptr[node], graph.indptr[node + 1]):
            walk(int(graph.j[e]), cost + float(graph.cost[e]), spent + float(seconds[e]))

    walk(0, 0.0, 0.0)
    errors, spent = np.array(paths).T
    assert len(paths) >= 20
    for budget in np.quantile(spent, [0.1, 0.3, 0.5, 0.8]):
        best = errors[spent <= budget].min()
        assert graph.hull_bound(seconds, budget) <= best + 1e-12
        found = graph.at_budget(seconds, budget)
        assert found.resource <= budget * (1 + 1e-9)
        assert found.error >= best - 1e-12


@pytest.mark.parametrize("name", ["sphere", "cone", "torus", "steps"])
def test_the_count_price_estimate_puts_the_first_pass_about_the_count(name):
    """slicer.schedule.count_price: the first pass's prices, 0.91-1.03 of the estimate, hold
    the paper's layer count between them (a price there gives at least as many layers, the
    other end at most as many), so the search usually ends after that pass."""
    from slicer.schedule.adaptive import paper_layers
    from slicer.schedule.count_price import count_price

    mesh = part(name)
    portions, probes, *_ = schedule_portions(mesh, SliceSettings(strategy="optimal"))
    reference = paper_layers(portions, probes)
    graph = LayerGraph(mesh, portions, probes, reference)
    near = count_price(graph.z, graph._g, graph._node_owner, portions, len(reference))
    assert near is not None and near > 0
    low, high = graph.solve_many([0.91 * near, 1.03 * near], np.ones(len(graph.cost)))
    assert low.count >= len(reference) >= high.count


def test_candidates_of_many_portions_at_once_are_the_portion_by_portion_floats():
    """slicer.schedule.candidates builds every portion's candidates in one go when there are
    many (the steps: 10 portions, one a fixed first layer); the heights, owners and ends are
    bit for bit those of the portion-by-portion loop, with and without extra heights."""
    from slicer.schedule.adaptive import paper_layers
    from slicer.schedule.candidates import FEW, _candidates_each, candidates

    mesh = part("steps")
    portions, probes, *_ = schedule_portions(mesh, SliceSettings(strategy="optimal"))
    assert len(portions) > FEW and any(p.fixed for p in portions)
    rng = np.random.default_rng(2)
    top = portions[-1].hi
    for extra in ([layer.top for layer in paper_layers(portions, probes)], [],
                  list(rng.uniform(0.0, top, 40)) + [p.lo for p in portions]):
        whole = candidates(portions, extra)
        each = _candidates_each(portions, np.sort(np.asarray(extra, dtype=float)))
        for a, b in zip(whole, each):
            assert a.dtype == b.dtype and a.tobytes() == b.tobytes()
