"""FeedPlanner: the path's feed-independent plan worked out once, then re-timed for other
feed rates (the minimum layer time's passes). It must give exactly the numbers of a fresh
estimate of the same moves, for both junction models, with stops and dropped rows."""
from __future__ import annotations

import numpy as np
import pytest

from slicer import moves as M
from slicer.estimate import FeedPlanner, plan_moves
from slicer.settings import MachineSpec


def _machine(junction_deviation: float) -> MachineSpec:
    return MachineSpec(bed_x=220, bed_y=220, max_z=250, filament_diameter=1.75,
                       hotend_max_temp=260, bed_max_temp=110,
                       junction_deviation=junction_deviation)


def _job(n: int = 3000, seed: int = 0) -> np.ndarray:
    """A wandering path with short curve-like segments, Z steps, retract-only rows and
    repeated points (rows the planner drops)."""
    rng = np.random.default_rng(seed)
    step = rng.normal(scale=rng.choice([0.2, 3.0, 20.0], size=(n, 1)), size=(n, 2))
    xy = 100 + np.cumsum(step, axis=0)
    moves = M.empty(n)
    moves["x"], moves["y"] = xy.T
    moves["z"] = 0.2 * (np.arange(n) // 400 + 1)
    e = np.cumsum(np.where(rng.random(n) < 0.8, np.hypot(*step.T) * 0.033, 0.0))
    retract = rng.random(n) < 0.03
    moves["x"][retract], moves["y"][retract] = np.roll(xy, 1, axis=0)[retract].T
    e[retract] -= 0.8
    moves["e"] = e
    repeat = rng.random(n) < 0.02
    repeat[0] = False
    for field in ("x", "y", "z", "e"):
        moves[field][repeat] = moves[field][np.flatnonzero(repeat) - 1]
    moves["f"] = rng.choice([30.0, 60.0, 150.0], size=n)
    moves["kind"] = M.WALL_OUTER
    return moves


@pytest.mark.parametrize("junction_deviation", [0.013, 0.0])
def test_replanned_feeds_time_exactly_as_a_fresh_estimate(junction_deviation):
    machine = _machine(junction_deviation)
    moves = _job()
    stops = np.zeros(len(moves), bool)
    stops[[5, 700, 701, 2500]] = True
    planner = FeedPlanner(moves, machine, stops=stops)
    rng = np.random.default_rng(1)
    for scale in (1.0, 0.5, rng.uniform(0.2, 1.0, len(moves))):
        slowed = moves.copy()
        slowed["f"] = moves["f"] * scale
        want = plan_moves(slowed, machine, stops=stops)
        got = planner.plan(slowed["f"])
        for name in ("length", "nominal", "accel", "entry", "exit", "times"):
            assert np.array_equal(getattr(got, name), getattr(want, name)), name
        assert np.array_equal(planner.times(slowed["f"]), want.times)
    assert want.total > 0


def test_an_empty_path_plans_to_nothing():
    planner = FeedPlanner(M.empty(0), _machine(0.013))
    assert len(planner.times(np.zeros(0))) == 0
