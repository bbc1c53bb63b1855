"""The parts MarlinProtocol is made of, each on its own: numbering and the sent ring, the
outbox, the liveness clocks, the ok ledger and what a stall calls for."""
from __future__ import annotations

import pytest

from drivers.acks import Acks
from drivers.flush_tails import FlushTails
from drivers.flow import FlowWindow
from drivers.liveness import Liveness
from drivers.marlin_deadlines import Deadlines, Stall
from drivers.marlin_events import State, Stats
from drivers.marlin_sending import Sender
from drivers.outbox import Outbox
from drivers.resend import Decision, ResendPolicy
from drivers.sent_lines import LineNumbers, Origin, Wait, waits_for


def test_numbers_serve_a_rewind_with_the_same_bytes_then_go_on():
    numbers = LineNumbers(ring_size=8)
    sent = []
    for command in ("M110 N0", "G28", "G1 X1", "G1 X2"):
        line = numbers.build(command, Origin.JOB)
        assert numbers.build(command, Origin.JOB) is line  # built once, however often asked
        assert numbers.commit(line) is True
        sent.append(line)
    assert [s.number for s in sent] == [0, 1, 2, 3] and numbers.next == 4
    body = b"N2 G1 X1"
    checksum = 0
    for byte in body:
        checksum ^= byte
    assert sent[2].wire == body + b"*%d\n" % checksum
    numbers.rewind(2)
    assert numbers.rewound and numbers.held_back() is sent[2]
    assert numbers.commit(sent[2]) is False and numbers.held_back() is sent[3]
    assert numbers.commit(sent[3]) is False and not numbers.rewound
    assert numbers.build("G1 X3", Origin.JOB).number == 4


def test_numbers_keep_only_the_ring_and_count_confirmation_up():
    numbers = LineNumbers(ring_size=4)
    for i in range(10):
        numbers.commit(numbers.build(f"G1 X{i}", Origin.JOB))
    assert [n for n in range(10) if numbers.kept(n)] == [6, 7, 8, 9]
    numbers.confirm(7)
    numbers.confirm(5)  # an older line confirmed late never moves the count back
    assert numbers.confirmed == 7
    numbers.recount(6)
    assert numbers.confirmed == 5
    numbers.reset()
    assert (numbers.next, numbers.cursor, numbers.confirmed) == (0, 0, -1)
    assert not numbers.kept(9)


@pytest.mark.parametrize("command, wait", [("G28", Wait.LONG), ("M109 S200", Wait.LONG),
                                           ("M600", Wait.USER), ("G1 X1", Wait.QUICK),
                                           ("M0", Wait.USER), ("G4 P100", Wait.LONG)])
def test_each_command_is_classed_by_how_long_it_may_keep_the_firmware_silent(command, wait):
    assert waits_for(command) is wait


def test_outbox_probe_goes_first_once_and_absorbs_a_queued_poll():
    box = Outbox()
    box.add("M105", Origin.POLL)
    box.add("M117 hi", Origin.USER)
    box.probe()
    box.probe()
    assert list(box) == [("M105", Origin.PROBE), ("M117 hi", Origin.USER)]
    assert box.query_waiting() and box.holds(frozenset({Origin.USER}))
    box.pop_first()
    assert not box.query_waiting()


def test_outbox_restart_keeps_only_the_users_commands_behind_the_handshake():
    box = Outbox()
    box.add("M104 S0", Origin.SAFETY)
    box.add("M117 keep", Origin.USER)
    box.add("M105", Origin.POLL)
    box.restart(("M110 N0", "M115"))
    assert list(box) == [("M110 N0", Origin.HANDSHAKE), ("M115", Origin.HANDSHAKE),
                         ("M117 keep", Origin.USER)]


def test_outbox_urgent_bytes_come_out_once_m112_first():
    box = Outbox()
    box.urgent(b"M108\n")
    box.urgent(b"M112\n", first=True)
    assert box.take_urgent() == [b"M112\n", b"M108\n"]
    assert box.take_urgent() == []


def test_liveness_deadline_depends_on_what_is_in_flight():
    live = Liveness(timeout=5.0, long_timeout=600.0, poll_interval=2.0)
    live.heard(100.0)
    assert live.stall_deadline(False, Wait.USER, False, 0.0) is None
    assert live.stall_deadline(True, Wait.QUICK, False, 0.0) == 102.0
    assert live.stall_deadline(False, Wait.LONG, False, 0.0) == 700.0
    assert live.stall_deadline(False, Wait.QUICK, False, 3.0) == 108.0  # no pace known yet
    for _ in range(50):
        live.paced(0.01)
    assert live.ok_gap == pytest.approx(0.01)
    early = live.stall_deadline(False, Wait.QUICK, False, 0.0)
    assert early == pytest.approx(100.0 + 10 * 0.01)  # ten mean gaps overdue: ask
    assert live.stall_deadline(False, Wait.QUICK, True, 0.0) == 105.0  # already asking
    assert live.only_overdue(early, 0.0) and not live.only_overdue(105.0, 0.0)


def test_liveness_gives_up_after_the_last_probe_and_polls_slower_with_autoreport():
    live = Liveness(timeout=2.0, max_probes=3, poll_interval=2.0)
    assert [live.probe_unanswered() for _ in range(3)] == [False, False, True]
    assert live.silence_s() == 8.0
    live.answered()
    assert live.probes_unanswered == 0
    live.last_temp, live.last_poll = 10.0, 11.0
    assert live.next_poll() == 13.0
    live.autoreport = True
    assert live.next_poll() == 17.0


def window_with(*commands_and_origins) -> tuple[FlowWindow, LineNumbers]:
    window, numbers = FlowWindow(8, 256), LineNumbers()
    for command, origin in commands_and_origins:
        line = numbers.build(command, origin)
        numbers.commit(line)
        window.add(line)
    return window, numbers


def test_acks_a_plain_ok_retires_the_oldest_unless_owed_elsewhere():
    window, _ = window_with(("G1 X1", Origin.JOB), ("G1 X2", Origin.JOB))
    resends = ResendPolicy()
    acks = Acks(window, resends, FlushTails())
    acks.owe()
    assert acks.retire(False) == ()  # the unchecked command's ok
    resends.on_request_line()
    assert acks.retire(False) == ()  # the ok after a resend request
    assert [s.command for s in acks.retire(False)] == ["G1 X1"]
    assert len(window) == 1


def test_acks_ok_t_retires_through_the_oldest_m105_and_never_the_fence_on_a_plain_ok():
    window, _ = window_with(("G1 X1", Origin.JOB), ("M105", Origin.POLL), ("G1 X2", Origin.JOB))
    acks = Acks(window, ResendPolicy(), FlushTails())
    assert [s.command for s in acks.retire(True)] == ["G1 X1", "M105"]
    assert acks.retire(True) == () and "no M105 in flight" in acks.take_note()
    fenced, _ = window_with(("M105", Origin.FENCE))
    acks = Acks(fenced, ResendPolicy(), FlushTails())
    assert acks.retire(False) == () and "not its answer" in acks.take_note()
    assert not acks.take_extra()  # with no rewind since the last proof, it proves nothing
    assert len(fenced) == 1


def test_acks_an_extra_plain_ok_after_a_rewind_is_counted_never_a_garbled_answer():
    tails = FlushTails()
    tails.unproven_from = 2  # a rewind to line 2, its M105 not yet answered
    window, _ = window_with(("M105", Origin.POLL), ("G1 X2", Origin.JOB))
    acks = Acks(window, ResendPolicy(), tails)
    garbled = acks.retire(False, plain=False)  # "ok T#..": taken for the M105's answer
    assert [s.command for s in garbled] == ["M105"] and not acks.take_extra()
    window, _ = window_with(("M105", Origin.POLL), ("G1 X2", Origin.JOB))
    acks = Acks(window, ResendPolicy(), tails)
    assert acks.retire(False) == () and acks.take_extra()  # exactly "ok": not the M105's
    assert [s.command for s in window] == ["M105", "G1 X2"]  # nothing retired
    tails.doubt()  # once the host's own count was found off, it proves nothing
    assert [s.command for s in acks.retire(False)] == ["M105"] and not acks.take_extra()


def deadlines_for(window: FlowWindow, numbers: LineNumbers, live: Liveness,
                  outbox: Outbox) -> Deadlines:
    stats, resends = Stats(), ResendPolicy()
    sender = Sender(window, numbers, outbox, live, stats)
    return Deadlines(window, numbers, outbox, live, resends, sender, stats)


def test_a_stall_with_only_our_m105s_in_flight_settles_them_instead_of_probing_for_ever():
    window, numbers = window_with(("M105", Origin.FENCE))
    live, outbox = Liveness(timeout=5.0), Outbox()
    deadlines = deadlines_for(window, numbers, live, outbox)
    assert deadlines.stall_deadline(State.PRINTING) == 5.0
    assert deadlines.on_stall(5.0, False, None) is Stall.SETTLED
    assert len(window) == 0 and window.ghost_bytes > 0 and not outbox.query_waiting()
    assert deadlines.stall_deadline(State.PRINTING) is None  # nothing owed any more


def test_a_stall_with_job_lines_in_flight_probes_then_gives_up():
    window, numbers = window_with(("G1 X1", Origin.JOB))
    live, outbox = Liveness(timeout=5.0, max_probes=2), Outbox()
    deadlines = deadlines_for(window, numbers, live, outbox)
    assert deadlines.on_stall(5.0, False, None) is Stall.PROBED
    assert outbox.first() == ("M105", Origin.PROBE)
    probe = numbers.build("M105", Origin.PROBE)
    numbers.commit(probe)
    window.add(probe)
    outbox.pop_first()
    assert deadlines.on_stall(10.0, False, None) is Stall.PROBED
    assert deadlines.on_stall(15.0, False, None) is Stall.GIVE_UP
    assert deadlines.on_stall(20.0, True, None) is Stall.RECONNECT


def test_resend_decisions_are_typed():
    policy = ResendPolicy()
    assert policy.decide(9, confirmed=3, next_number=6, kept=True, horizon=12) \
        is Decision.NEVER_SENT
    assert policy.decide(5, confirmed=3, next_number=6, kept=True, horizon=12) \
        is Decision.REWIND
