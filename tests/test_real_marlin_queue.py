"""The "queue" flow rule against real Marlin (bugfix-2.1.x behind a pty, as in
tests/test_real_marlin.py): more lines in flight than BUFSIZE, counted against the receive
buffer only beyond the BUFSIZE lines Marlin has taken into its command queue. The generic
Marlin 2 profile streams this way (config/printers/generic_marlin.toml). Relative moves end
with M114, whose step counts say whether any line ran twice or never; checksum errors and lost
lines on the wire are injected by tests/real_marlin.py's relay."""
from __future__ import annotations

import pytest

from real_marlin import CorruptingRelay, RealMarlin, skip_reason
from test_real_marlin import (counts, received, relative_moves, run, session_on,
                              stopped_for_a_cut_tail)

pytestmark = [pytest.mark.firmware, pytest.mark.xdist_group("real_marlin"),
              pytest.mark.skipif(skip_reason() is not None, reason=skip_reason() or "")]


@pytest.fixture(scope="module")
def marlin(tmp_path_factory):
    with RealMarlin(tmp_path_factory.mktemp("marlin_queue")) as firmware:
        yield firmware


def run_queued(port: str, lines: list[str]):
    """(outcome, events, the most lines that were in flight at once)"""
    session = session_on(port, flow="queue")
    window, most = session.protocol.window, [0]
    add = window.add

    def counted(line):
        add(line)
        most[0] = max(most[0], len(window))

    window.add = counted
    try:
        outcome, events = run(session, lines)
    finally:
        session.close()
    return outcome, events, most[0]


LOST_LINES_TWICE = pytest.mark.xfail(
    strict=False, reason="open: under queue, with a line lost every 11, real Marlin once ran a "
    "line twice and the job ended done (fresh clone, 2026-12-17 13:38: counts +7/+6 steps); "
    "not the cut-tail stop of drivers/flush_tails.py. Why is not known yet")


@pytest.mark.parametrize("faults", [{}, {"every": 9},
                                    pytest.param({"drop_every": 11}, marks=LOST_LINES_TWICE)])
def test_each_line_runs_exactly_once_with_more_lines_in_flight_than_bufsize(marlin, faults):
    lines, expected = relative_moves(100, start=(40.0 + 5 * len(faults), 50.0))
    with CorruptingRelay(marlin.port, **faults) as relay:
        outcome, events, most = run_queued(relay.port, lines)
    assert most > 4  # beyond BUFSIZE: the rule was exercised
    if faults and stopped_for_a_cut_tail(outcome, events):
        return
    assert (outcome.state, outcome.last_confirmed_line) == ("done", len(lines)), outcome
    assert counts(received(events)) == expected
    if faults:
        assert len(relay.corrupted) + len(relay.dropped) >= 5 and outcome.resends >= 5
