"""Shared fixtures: the shipped example part and, where present, ../shared/models."""
from __future__ import annotations

import os
import signal
from pathlib import Path

import pytest
from hypothesis import settings as hypothesis_settings

# CI runs each property with the same derived examples every time (a red CI run replays on any
# machine, and a loaded runner cannot fail a test by wall-clock deadline); developers' runs stay
# random and keep exploring, with failures stored in .hypothesis/ and pinned with @example.
hypothesis_settings.register_profile("ci", derandomize=True, deadline=None, print_blob=True)
if os.environ.get("CI"):
    hypothesis_settings.load_profile("ci")

# A suite started as a background job (`pytest ... &` from a script, as CI runners and nohup
# do) inherits SIGINT ignored, and so would every adahost process it starts: an ignored signal
# stays ignored across exec, and Python then never raises KeyboardInterrupt. The Ctrl-C tests
# send a real SIGINT, so the suite puts Python's own handler back (a handled signal is reset to
# the default across exec, which the children's Python turns into its handler again).
if signal.getsignal(signal.SIGINT) == signal.SIG_IGN:
    signal.signal(signal.SIGINT, signal.default_int_handler)

ROOT = Path(__file__).resolve().parent.parent
EXAMPLE_STL = ROOT / "examples" / "bracket.stl"
# ADAHOST_SHARED_MODELS points a worktree or a clone elsewhere at the shared models.
SHARED_MODELS = Path(os.environ.get("ADAHOST_SHARED_MODELS", ROOT.parent / "shared" / "models"))
SHARED_STLS = sorted(SHARED_MODELS.glob("*.stl")) if SHARED_MODELS.is_dir() else []


def shared_model(name: str) -> Path:
    """Path of a shared test model, skipping the test with a reason when it is absent."""
    path = SHARED_MODELS / name
    if not path.is_file():
        pytest.skip(f"{path} not present (../shared/models is only on CI and dev machines)")
    return path


def shared_model_params():
    """Parametrize over every shared STL; one skipped case with a reason when none exist.
    Each case is `slow` (3DBenchy alone is 225k facets): the edit loop leaves them out."""
    if not SHARED_STLS:
        return [pytest.param(None, marks=pytest.mark.skip(
            reason=f"{SHARED_MODELS} not present (only on CI and dev machines)"))]
    return [pytest.param(p, id=p.stem, marks=pytest.mark.slow) for p in SHARED_STLS]


@pytest.fixture
def example_stl() -> Path:
    return EXAMPLE_STL


# The suite's long poles, each a minute or so of one worker (measured: 10-50 CPU-s each, half
# of the whole suite's CPU between them), biggest first. pytest-xdist's worksteal hands worker
# i the i-th contiguous run of the collection and lets idle workers steal from the others'
# tails: a long test collected late runs alone at the end while the other cores idle, and all
# of them at the front would queue up on the first worker. So they are dealt round-robin, each
# worker's share at the head of its run.
LONG_POLES = (
    ("test_print_integration.py::test_every_shared_model_prints", ("featuretype_mm", "design_b",
                                                                    "3DBenchy", "design_a")),
    ("test_schedule_optimal_models.py::test_at_the_paper_time", ("featuretype_mm", "3DBenchy",
                                                                  "design_b")),
    ("test_estimate.py::test_estimate_within_5_percent", ("featuretype_mm", "design_b",
                                                           "3DBenchy")),
    ("test_schedule_optimal_cli.py::test_pareto_points", ("",)),
    ("test_supports.py::test_design_b_holes", ("",)),
)


def _long_pole_rank(nodeid: str) -> int | None:
    rank = 0
    for test, models in LONG_POLES:
        for model in models:
            if test in nodeid and model in nodeid:
                return rank
            rank += 1
    return None


@pytest.hookimpl(trylast=True)  # after -m/-k deselection: the runs are cut from what is left
def pytest_collection_modifyitems(items):
    workers = max(1, int(os.environ.get("PYTEST_XDIST_WORKER_COUNT", "1")))
    ranked = sorted((r, i) for i, item in enumerate(items)
                    if (r := _long_pole_rank(item.nodeid)) is not None)
    if not ranked:
        return
    poles = [items[i] for _, i in ranked]
    taken = {i for _, i in ranked}
    rest = [item for i, item in enumerate(items) if i not in taken]
    # worksteal's first deal: worker w gets len(pending) // (workers - w) of what is left
    sizes, left = [], len(items)
    for w in range(workers):
        sizes.append(left // (workers - w))
        left -= sizes[-1]
    ordered = []
    for w, size in enumerate(sizes):
        share = poles[w::workers]
        ordered += share
        fill = max(0, size - len(share))
        ordered += rest[:fill]
        rest = rest[fill:]
    items[:] = ordered + rest


@pytest.hookimpl(tryfirst=True)
def pytest_xdist_auto_num_workers(config):
    """`-n auto` is one worker more than the cores: about a third of the suite's wall time is
    a test waiting on real time (a simulated printer at its speed-up, a browser, a daemon's
    queue), which a spare worker fills (2 cores: 6 min 12 s with 3 workers, 6 min 59 s with 2).
    PYTEST_XDIST_AUTO_NUM_WORKERS still decides when it is set."""
    if os.environ.get("PYTEST_XDIST_AUTO_NUM_WORKERS"):
        return None
    return len(os.sched_getaffinity(0)) + 1
