"""Waking for several oks at once (drivers/reply_wait.py): when the rule allows it, and that a
host which looks at the replies only once that many bytes gathered (or at the protocol's
deadline) still gets every line to the firmware exactly once, in order, as fast, with fewer
looks. Scripted firmware (tests/marlin_model.py), no threads; the tty part on a real pty."""
from __future__ import annotations

import fcntl
import os
import select
import struct
import termios
import time

import pytest

from drivers.liveness import EARLY_PROBE_MIN_S
from drivers.marlin import MarlinProtocol
from drivers.reply_wait import BACKOFF_WAKES, OK_BYTES, ReplyGathering, reply_bytes_certain
from drivers.serial_link import SerialLink
from marlin_model import FirmwareModel
from test_marlin_protocol import connected

STEP_S = 0.0005  # model time per step: the link moves BYTES_PER_STEP, the firmware runs one line
BYTES_PER_STEP = 12


def plain_job(count: int) -> list[str]:
    return [f"G1 X{i % 50}.5 Y{i % 30}.25 F6000" for i in range(count)]


def first_whole_line(firmware: FirmwareModel) -> int | None:
    """The number of the line FirmwareModel.lose_line would drop now."""
    wire = firmware.wire
    midline = firmware.cut_tail > 0 or (firmware.rx and not firmware.rx.endswith(b"\n"))
    start = wire.find(b"\n") + 1 if midline else 0
    if (midline and not start) or not wire.startswith(b"N", start):
        return None
    digits = wire[start + 1:wire.find(b" ", start)]
    return int(digits) if digits.isdigit() else None


def session_turn(proto: MarlinProtocol, firmware: FirmwareModel, now: float,
                 deadline: float) -> tuple[bytes, list]:
    """One turn of the session's loop: poll once the deadline passed, write what is due to the
    firmware, take the events. (bytes written, events)"""
    if now >= deadline:
        proto.poll(now)
    data = proto.bytes_to_send(now)
    if data:
        firmware.write(data)
    return data, list(proto.events())


def run_firmware(firmware: FirmwareModel, tty: bytearray, wanted: int, now: float,
                 deadline: float, lose: set, step: int, each_step=None) -> tuple[float, int]:
    """Move the link and the firmware on, STEP_S at a time, until `wanted` reply bytes wait in
    `tty` or the deadline comes; lines numbered in `lose` vanish on the wire once (taken out
    of the set). (now, step) after it."""
    while len(tty) < wanted and now < deadline:
        step += 1
        assert step < 500_000, "the exchange did not settle"
        now += STEP_S
        if each_step is not None:
            each_step(step)
        number = first_whole_line(firmware)
        if number in lose:
            lose.discard(number)
            firmware.lose_line()
        firmware.deliver(BYTES_PER_STEP)
        while firmware.parse():
            pass
        firmware.execute()
        while firmware.replies:
            tty += firmware.replies.popleft().encode() + b"\n"
    return now, step


def stream(proto: MarlinProtocol, firmware: FirmwareModel, gather: bool, now: float = 1.0,
           lose: frozenset[int] = frozenset()) -> dict:
    """Run the job as the session does: poll once the deadline passed, send, then wait until
    the rule's bytes of replies gathered (1 without `gather`) or the deadline came, and read
    everything there. `lose`: numbers of lines lost on the wire the first time they are sent."""
    tty, lose = bytearray(), set(lose)
    looks = step = 0
    deadline = float("-inf")
    while True:
        session_turn(proto, firmware, now, deadline)
        if not proto.job_active:
            return {"looks": looks, "time": now, "stats": proto.stats}
        deadline = proto.next_deadline() or float("inf")
        wanted = max(1, reply_bytes_certain(proto)) if gather else 1
        now, step = run_firmware(firmware, tty, wanted, now, deadline, lose, step)
        looks += 1
        *lines, rest = bytes(tty).split(b"\n")
        tty = bytearray(rest)
        for line in lines:
            proto.receive_line(line.decode(), now)


def test_plain_lines_in_flight_are_woken_for_all_but_the_newest():
    proto = connected()
    proto.start_job(plain_job(20))
    data = proto.bytes_to_send(1.0)
    in_flight = len(proto.window)
    assert in_flight >= 3 and data.count(b"\n") == in_flight
    assert reply_bytes_certain(proto) == (in_flight - 1) * OK_BYTES
    for _ in range(in_flight - 2):  # nothing sent meanwhile: the window empties
        proto.receive_line("ok", 1.001)
    assert len(proto.window) == 2
    assert reply_bytes_certain(proto) == 0  # two in flight: nothing to merge


@pytest.mark.parametrize("case", ["slow line", "probe waiting", "resend", "user command",
                                  "connecting", "two lines in the job"])
def test_anything_but_plain_streaming_looks_at_every_byte(case):
    proto = connected()
    if case == "connecting":
        proto = MarlinProtocol(poll_interval=1e9, flow="conservative")
        proto.connect(0.0)
        proto.bytes_to_send(0.0)
        assert reply_bytes_certain(proto) == 0
        return
    lines = plain_job(20)
    if case == "slow line":
        lines[1] = "G28"
    if case == "two lines in the job":
        lines = lines[:2]
    proto.start_job(lines)
    proto.bytes_to_send(1.0)
    if case == "probe waiting":
        proto.outbox.probe()
    elif case == "user command":
        proto.send_command("M117 hello")
    elif case == "resend":
        proto.receive_line("Error:Line Number is not Last Line Number+1, Last Line: 2", 1.0)
        proto.receive_line("Resend: 3", 1.0)
    assert reply_bytes_certain(proto) == 0


def test_a_host_that_waits_for_the_rules_bytes_streams_every_line_once_as_fast():
    lines = plain_job(400)
    runs = {}
    for gather in (False, True):
        proto, firmware = connected(), FirmwareModel()
        firmware.last_n = 1
        proto.start_job(lines)
        runs[gather] = stream(proto, firmware, gather)
        assert firmware.job_commands() == lines
        assert not firmware.rx_overflow
        assert runs[gather]["stats"].probes == 0  # no deadline was needed to see an ok
    assert runs[True]["looks"] < 0.6 * runs[False]["looks"]
    assert runs[True]["time"] <= runs[False]["time"] * 1.01  # the link kept as busy


# job lines are numbered from 2 (the handshake had 0 and 1): the first, the second, three
# apart, two in a row (the line waited for and the one behind it: only the deadline's probe
# finds them), the last and the one before it
@pytest.mark.parametrize("lose", [{2}, {3}, {41, 42, 200}, {150, 151}, {301}, {300}])
def test_lines_lost_on_the_wire_are_sent_again_while_the_host_gathers(lose):
    lines = plain_job(300)
    runs = {}
    for gather in (False, True):
        proto, firmware = connected(timeout=0.5), FirmwareModel(reads_while_busy=True)
        firmware.last_n = 1
        proto.start_job(lines)
        runs[gather] = stream(proto, firmware, gather=gather, lose=frozenset(lose))
        assert firmware.job_commands() == lines
        assert firmware.unchecked_runs == 0 and not firmware.rx_overflow
        stats = runs[gather]["stats"]
        assert stats.resend_requests + stats.probes >= 1  # the loss was noticed
    # at worst one early probe later than the host that looks at every byte
    assert runs[True]["time"] <= runs[False]["time"] + EARLY_PROBE_MIN_S + 10 * STEP_S
    assert runs[True]["looks"] < runs[False]["looks"]


def test_each_wake_up_that_finds_every_line_answered_turns_gathering_off_longer():
    proto = connected()
    proto.start_job(plain_job(400))
    gathering = ReplyGathering()
    proto.bytes_to_send(1.0)
    in_flight = len(proto.window)
    waited = gathering.bytes_to_wait(proto)
    assert waited == (in_flight - 1) * OK_BYTES
    for _ in range(in_flight - 1):  # on time: the newest line is still unanswered
        proto.receive_line("ok", 1.0)
    gathering.woke(proto, waited)
    assert gathering.late == 0
    proto.bytes_to_send(1.0)
    waited = gathering.bytes_to_wait(proto)
    for _ in range(len(proto.window)):  # late: the firmware answered all and stood idle
        proto.receive_line("ok", 1.0)
    gathering.woke(proto, waited)
    assert gathering.late == 1
    proto.bytes_to_send(1.0)
    assert [gathering.bytes_to_wait(proto) for _ in range(BACKOFF_WAKES)] == [0] * BACKOFF_WAKES
    waited = gathering.bytes_to_wait(proto)
    assert waited == (len(proto.window) - 1) * OK_BYTES
    for _ in range(len(proto.window)):  # late again: twice as long
        proto.receive_line("ok", 1.0)
    gathering.woke(proto, waited)
    proto.bytes_to_send(1.0)
    assert [gathering.bytes_to_wait(proto) for _ in range(2 * BACKOFF_WAKES)] == \
        [0] * (2 * BACKOFF_WAKES)
    waited = gathering.bytes_to_wait(proto)
    for _ in range(len(proto.window) - 1):  # on time: the next back-off one wake-up shorter
        proto.receive_line("ok", 1.0)
    gathering.woke(proto, waited)
    assert (gathering.late, gathering.backoff_wakes) == (2, 4 * BACKOFF_WAKES - 1)


def _wait_for_input(fd: int, count: int) -> None:
    """Until the tty holds `count` bytes (a pty passes writes on from a kernel worker)."""
    give_up = time.monotonic() + 10.0
    while struct.unpack("i", fcntl.ioctl(fd, termios.FIONREAD, b"\0\0\0\0"))[0] < count:
        assert time.monotonic() < give_up, f"{count} bytes never arrived on the pty"
        select.select([], [], [], 0.001)


def test_a_tty_is_readable_only_once_the_bytes_asked_for_arrived():
    master, slave = os.openpty()
    link = SerialLink(os.ttyname(slave), 250000)
    try:
        link.open()
        fd = link.fileno()
        poller = select.epoll()
        poller.register(fd, select.EPOLLIN)
        link.wake_after(6)
        assert link.gathering
        os.write(master, b"ok\n")
        _wait_for_input(fd, 3)
        assert poller.poll(0) == []  # one ok of the two waited for: not readable
        got = []
        link.receive(lambda text, at: got.append(text), 0.0)  # at a deadline: read anyway
        assert got == ["ok"]
        os.write(master, b"ok\nok\n")
        _wait_for_input(fd, 6)
        assert [f for f, _ in poller.poll(0)] == [fd]
        link.receive(lambda text, at: got.append(text), 0.0)
        assert got == ["ok", "ok", "ok"]
        os.write(master, b"o")  # a line begun: its rest may be a single byte
        _wait_for_input(fd, 1)
        link.receive(lambda text, at: got.append(text), 0.0)
        link.wake_after(6)
        assert not link.gathering
        os.write(master, b"k\n")
        _wait_for_input(fd, 2)
        assert [f for f, _ in poller.poll(0)] == [fd]
        link.receive(lambda text, at: got.append(text), 0.0)
        link.wake_after(9)
        assert termios.tcgetattr(slave)[6][termios.VMIN] == 9
        poller.close()
        link.close()
        assert termios.tcgetattr(slave)[6][termios.VMIN] == 1  # as it was for the next user
    finally:
        link.close()
        os.close(master)
        os.close(slave)
