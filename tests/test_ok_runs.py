"""A run of plain oks taken at once (drivers/ok_runs.py) is the same as the oks fed to
receive_line one by one: the same bytes go out at the same moments, the same events come out,
and the protocol ends in the same state, through plain streaming, lost lines and resends,
slow commands, temperature polls, commands of the user's and a cancel. On the way, the
deadline's shortcut for plain streaming (Deadlines.next_deadline) agrees with the deadline
worked out in full at every step. Scripted firmware (tests/marlin_model.py), no threads, no
sleeps."""
from __future__ import annotations

import pytest

from drivers.marlin import MarlinProtocol
from drivers.marlin_events import Confirmed
from drivers.reply_wait import reply_bytes_certain
from marlin_model import FirmwareModel
from test_marlin_protocol import connected
from test_reply_wait import plain_job, run_firmware, session_turn


def state(proto: MarlinProtocol) -> tuple:
    live, numbers = proto.liveness, proto.numbers
    return (proto.state, vars(proto.stats), numbers.next, numbers.cursor, numbers.confirmed,
            [sent.number for sent in proto.window], proto.window.bytes, live.last_progress,
            live.ok_gap, live.probes_unanswered, live.stall_pass, live.stale_probe_bytes,
            proto.acks.stray, proto.resends.oks_owed, proto.resends.target,
            proto._job and proto._job.last_confirmed)


def run(lines: list[str], runs: bool, lose=frozenset(), steer=None, **options) -> dict:
    """Stream as the session does with gathering on; `runs`: a read of nothing but oks goes
    to receive_oks. Returns the trace: every write and event, with the model time."""
    proto, firmware = connected(**options), FirmwareModel(reads_while_busy=True)
    firmware.last_n = 1
    proto.start_job(lines)
    trace, tty, now, step, deadline = [], bytearray(), 1.0, 0, float("-inf")
    lose = set(lose)
    while True:
        data, events = session_turn(proto, firmware, now, deadline)
        if data:
            trace.append((now, data))
        trace += [(now, repr(event)) for event in events]
        if not proto.job_active:
            return {"trace": trace, "state": state(proto), "firmware": firmware}
        deadline = proto.next_deadline() or float("inf")
        # the shortcut for plain streaming gives what the parts give
        assert proto.next_deadline() == proto.deadlines.deadline_by_parts(proto.state)
        wanted = max(1, reply_bytes_certain(proto))
        now, step = run_firmware(firmware, tty, wanted, now, deadline, lose, step,
                                 None if steer is None else lambda n: steer(proto, n))
        data, tty = bytes(tty), bytearray()
        if runs and data and data.count(b"ok\n") * 3 == len(data):
            proto.receive_oks(data.count(b"ok\n"), now)
            trace.append((now, "run"))  # (dropped before comparing)
            continue
        *replies, rest = data.split(b"\n")
        tty += rest
        for reply in replies:
            proto.receive_line(reply.decode(), now)


def both(lines, **kwargs) -> tuple[dict, dict]:
    one_by_one, taken_as_runs = run(lines, False, **kwargs), run(lines, True, **kwargs)
    assert sum(1 for _, item in taken_as_runs["trace"] if item == "run") > 10  # the path ran
    taken_as_runs["trace"] = [t for t in taken_as_runs["trace"] if t[1] != "run"]
    return one_by_one, taken_as_runs


def user_commands(proto, step):
    if step % 400 == 0:
        proto.send_command("M117 hello")


def cancel_late(proto, step):
    if step == 1500:
        proto.cancel()


MIXED = (plain_job(60) + ["G28", "G4 P1"] + plain_job(60) + ["M400", "M109 S0"]
         + plain_job(200))


@pytest.mark.parametrize("lines, kwargs", [
    (plain_job(400), {}),
    (plain_job(300), {"lose": frozenset({41, 42, 200}), "timeout": 0.5}),
    (plain_job(300), {"lose": frozenset({2, 301}), "timeout": 0.5}),
    (MIXED, {}),
    (plain_job(600), {"poll_interval": 0.05}),  # M105 polls in flight now and then
    (plain_job(500), {"steer": user_commands}),
    (plain_job(2000), {"steer": cancel_late}),
], ids=["plain", "lost-lines", "lost-first-and-last", "slow-commands", "polls", "user",
        "cancel"])
def test_a_run_of_oks_taken_at_once_is_the_same_as_one_by_one(lines, kwargs):
    one_by_one, taken_as_runs = both(lines, **kwargs)
    assert taken_as_runs["trace"] == one_by_one["trace"]
    assert taken_as_runs["state"] == one_by_one["state"]
    firmware = taken_as_runs["firmware"]
    assert firmware.unchecked_runs == 0 and not firmware.rx_overflow
    if "steer" not in kwargs:
        assert firmware.job_commands() == lines  # every line once, in order


def test_a_run_confirms_each_line_with_its_own_event_and_the_job_ends_done():
    proto = connected()
    proto.start_job(plain_job(3))
    wire = proto.bytes_to_send(1.0)
    assert wire.count(b"\n") == 3
    proto.receive_oks(3, 1.01)
    events = proto.events()
    assert [e.line.source_index for e in events if isinstance(e, Confirmed)] == [1, 2, 3]
    assert proto._job.last_confirmed == 3 and proto.numbers.confirmed == 4
    assert b"M105" in proto.bytes_to_send(1.02)  # the fence, then done
    proto.receive_line("ok T:20.0 /0.0 B:20.0 /0.0", 1.03)
    assert any(type(e).__name__ == "JobEnded" and e.state == "done" for e in proto.events())


def test_more_oks_than_lines_in_flight_go_one_by_one_and_say_so():
    proto = connected()
    proto.start_job(plain_job(2))
    proto.bytes_to_send(1.0)
    proto.receive_oks(3, 1.01)  # one more than the two lines in flight
    messages = [e.text for e in proto.events() if type(e).__name__ == "Message"]
    assert any("nothing in flight" in text for text in messages)
    assert proto.numbers.confirmed == 3
