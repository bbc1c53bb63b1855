"""Property-based tests: the protocol against random interleavings of firmware behaviour and faults.

Hypothesis drives tests/marlin_model.py (Marlin 2's serial input) one step at a time: bytes
arriving, lines parsed, commands executed, replies read, and faults between them (corrupted
and lost lines, lost and garbled replies, duplicated and stale resend requests, noise, busy
keepalives, long silences). Whatever happens, the protocol must
  - give each number one command forever, and new numbers in sequence;
  - send a line again only after the firmware asked for it (or for an earlier one) again;
  - keep the lines in flight within the command buffer and never overrun the receive buffer;
  - finish the job with every command executed exactly once, in order, or stop with a reason.
"""
from __future__ import annotations

from hypothesis import HealthCheck, assume, event, example, given, settings
from hypothesis import strategies as st

from drivers.marlin import SAFE_STOP_COMMANDS, JobEnded, MarlinProtocol
from drivers.marlin_parse import parse_resend
from marlin_model import FirmwareModel, numbered

COMMANDS = [f"G1 X{i % 50}.{i % 7} Y{(i * 3) % 40} E{i * 0.031:.3f}" for i in range(40)]
JOB = [";LAYER:0", *COMMANDS[:20], ";LAYER:1", "G28", *COMMANDS[20:], "M117 Done"]
EXPECTED = [line for line in JOB if not line.startswith(";")]

step = st.one_of(
    st.tuples(st.just("deliver"), st.integers(1, 80)),
    st.tuples(st.just("parse"), st.integers(1, 3)),
    st.tuples(st.just("execute"), st.integers(1, 3)),
    st.tuples(st.just("reply"), st.integers(1, 4)),
    st.tuples(st.just("corrupt"), st.integers(0, 10_000)),
    st.just(("lose_line", 0)),
    st.just(("lose_reply", 0)),
    st.tuples(st.just("garble_reply"), st.integers(0, 100)),
    st.just(("duplicate_resend", 0)),
    st.tuples(st.just("stale_resend"), st.integers(0, 50)),
    st.tuples(st.just("noise"), st.sampled_from(["echo:Unknown command: \"#\"", "", "\x00\xff",
                                                   "o", "T:", "echo:busy: processing", "wait",
                                                   " T:20.0 /0.0 B:20.0 /0.0 @:0 B@:0"])),
    st.tuples(st.just("time"), st.floats(0.1, 8.0)),
)


class Run:
    """The protocol and the model wired together, with the checks on every write."""

    def __init__(self, command_buffer: int, rx_buffer: int, flow: str = "conservative",
                 firmware: str = "marlin2", poll_interval: float = 1e9) -> None:
        self.proto = MarlinProtocol(command_buffer=command_buffer, rx_buffer=rx_buffer,
                                    timeout=5.0, poll_interval=poll_interval, max_probes=3,
                                    flow=flow)
        self.firmware = FirmwareModel(bufsize=command_buffer, rx_size=rx_buffer,
                                      reads_while_busy=flow == "queue",
                                      refuses_starred_tails=firmware == "marlin1")
        self.flow = flow
        self.rx_buffer = rx_buffer
        self.command_buffer = command_buffer
        self.now = 0.0
        self.sent: dict[int, str] = {}  # number -> command
        self.last_sent_seq: dict[int, int] = {}  # number -> requests seen when last sent
        self.requests: list[int] = []  # resend numbers the protocol has read
        self.highest = -1
        self.silences = self.stale = 0
        self.events = []

    def pump_out(self) -> None:
        data = self.proto.bytes_to_send(self.now)
        if not data:
            return
        for number, command in numbered(data):
            if number in self.sent:
                assert self.sent[number] == command, f"line {number} changed its command"
                since = self.requests[self.last_sent_seq[number]:]
                assert any(k <= number for k in since), f"line {number} sent twice unasked"
            else:
                assert number == self.highest + 1, f"line {number} skipped a number"
                self.highest = number
                self.sent[number] = command
            self.last_sent_seq[number] = len(self.requests)
        in_flight = [s for s in self.proto.window if s.origin != "probe"]
        if self.flow == "conservative" and not self.proto.stats.stall_lines:
            assert len(in_flight) <= self.command_buffer  # more only after a silence
        # the lines the queue may not have taken yet fit the receive buffer (probe included;
        # a probe older than the newest went unanswered through a full timeout, so the
        # firmware read it: the model's own rx_overflow is the judge of that)
        beyond = list(self.proto.window)[self.command_buffer if self.flow == "queue" else 0:]
        probes = [s for s in beyond if s.origin == "probe"]
        counted = [s for s in beyond if s.origin != "probe"] + probes[-1:]
        assert sum(len(s.wire) for s in counted) < self.rx_buffer
        self.firmware.write(data)

    def read(self, line: str) -> None:
        number = parse_resend(line)
        if number is not None:
            self.requests.append(number)
        self.proto.receive_line(line, self.now)
        self.events += self.proto.events()

    def step(self, kind: str, arg) -> None:
        fw = self.firmware
        if kind == "deliver":
            fw.deliver(arg)
        elif kind == "parse":
            for _ in range(arg):
                fw.parse()
        elif kind == "execute":
            for _ in range(arg):
                fw.execute()
        elif kind == "reply":
            for _ in range(arg):
                if fw.replies:
                    self.read(fw.replies.popleft())
        elif kind == "corrupt":
            fw.corrupt(arg)
        elif kind == "lose_line":
            fw.lose_line()
        elif kind == "lose_reply" and fw.replies and fw.replies[0].startswith("ok"):
            fw.replies.popleft()
        elif kind == "garble_reply" and fw.replies and not fw.replies[0].startswith("Error"):
            text = fw.replies.popleft()
            i = arg % len(text)
            fw.replies.appendleft(text[:i] + "#" + text[i + 1:])
        elif kind == "duplicate_resend" and fw.replies and fw.replies[0].startswith("Resend"):
            fw.replies.appendleft(fw.replies[0])
        elif kind == "stale_resend" and self.proto.numbers.confirmed > 1:
            self.stale += 1
            self.read(f"Resend: {1 + arg % self.proto.numbers.confirmed}")
            self.read("ok")
        elif kind == "noise":
            self.read(arg)
        elif kind == "time":
            # A silence: the firmware executes nothing (stuck in a command), but a live one
            # reads its serial while the host waits that long, and the host reads what it
            # says meanwhile (a reply is sent as it is made, so none is left for later).
            fw.deliver(len(fw.wire))
            while fw.parse():
                pass
            while fw.replies:
                self.read(fw.replies.popleft())
                self.pump_out()
                fw.deliver(len(fw.wire))
                while fw.parse():
                    pass
            self.silences += 1
            self.now += arg
            self.proto.poll(self.now)
            self.events += self.proto.events()
        self.now += 0.001
        self.pump_out()

    def drain(self, lost_oks: frozenset[int] = frozenset()) -> None:
        """Let everything flow until the job ends, losing only the oks counted in `lost_oks`
        (0 is the first ok the firmware sends from here on)."""
        fw = self.firmware
        oks = 0
        for _ in range(20_000):
            if not self.proto.job_active:
                return
            self.pump_out()
            moved = bool(fw.wire or fw.replies)
            fw.deliver(len(fw.wire))
            while fw.parse():
                moved = True
            moved |= fw.execute()
            while fw.replies:
                reply = fw.replies.popleft()
                if reply.startswith("ok"):
                    oks += 1
                    if oks - 1 in lost_oks:
                        continue
                self.read(reply)
            self.now += 0.01
            deadline = self.proto.next_deadline()
            if not moved and deadline is not None:
                self.now = max(self.now, deadline)  # nothing moves: wait for the timeout
            self.proto.poll(self.now)
            self.events += self.proto.events()
        raise AssertionError("the job never ended")


def connect(run: Run) -> None:
    run.proto.connect(run.now)
    for _ in range(20):
        run.pump_out()
        run.firmware.deliver(1000)
        while run.firmware.parse():
            pass
        while run.firmware.execute():
            pass
        while run.firmware.replies:
            run.read(run.firmware.replies.popleft())
    assert run.proto.state == "idle"
    run.firmware.executed.clear()


@settings(max_examples=500, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(steps=st.lists(step, max_size=250), buffer=st.sampled_from([1, 2, 4, 8]),
       rx=st.sampled_from([64, 128, 256]), firmware=st.sampled_from(["marlin1", "marlin2"]))
# N2 corrupted: the flush cut N5 after "N5 ", and a second fault took that tail's "*"
@example(steps=[("deliver", 1), ("corrupt", 0), ("time", 1.0), ("deliver", 77), ("parse", 1),
                ("corrupt", 9999)], buffer=4, rx=128, firmware="marlin1")
# two stale requests made the host recount one line ahead, and the last line's plain ok then
# retired the fence: "done" with M117 still in the firmware's queue
@example(steps=[("deliver", 1), ("deliver", 44), ("parse", 1), ("execute", 1), ("reply", 1),
                ("corrupt", 52), ("stale_resend", 1), ("stale_resend", 1)], buffer=4, rx=128,
         firmware="marlin1")
def test_random_faults_never_duplicate_skip_or_overrun(steps, buffer, rx, firmware):
    # conservative only: under "queue" a silence with the firmware's queue full and its
    # receive buffer nearly so still lets a second probe overrun the model (hypothesis:
    # time 1.0, time 4.0 at BUFSIZE 4, RX 256) - why "queue" is not yet a default
    run = Run(buffer, rx, firmware=firmware)
    connect(run)
    run.proto.start_job(JOB)
    run.pump_out()
    for kind, arg in steps:
        run.step(kind, arg)
    run.drain()
    ends = [e for e in run.events if isinstance(e, JobEnded)]
    assert len(ends) == 1
    end = ends[0]
    executed = run.firmware.job_commands()
    event(f"ended {end.state}, {'with' if end.resends else 'without'} resends")
    assert not run.firmware.rx_overflow, "the host overran the receive buffer"
    # replies lost or made up change the count of oks as a tail's extra one does
    evened = {kind for kind, _ in steps} & {"lose_reply", "garble_reply", "noise",
                                            "stale_resend", "duplicate_resend"}
    if run.firmware.unchecked_runs:
        # Marlin 2 ran a cut tail, unchecked and saying only ok (tests/marlin_model.py): no
        # host can prevent it, but its extra ok comes where only an M105's answer can
        # (drivers/flush_tails.py), unless a lost or invented reply evens the count out
        event("a cut tail ran unchecked" + (" (with replies lost or made up)" if evened else ""))
        if not evened:
            assert end.state == "cancelled" and "never sent as a numbered line" in end.reason, end
        return
    if end.state == "done":
        assert executed == EXPECTED
        assert end.last_confirmed_line == len(JOB)
    else:
        # only long silences or repeated stale requests may stop a job, and safely; and a
        # lost M105 answer after a line error, which looks like a tail's extra ok
        assert (end.state == "connection_lost" and run.silences >= 3) or \
               (end.state == "reset" and run.stale >= 3) or \
               (end.state == "cancelled" and "never sent as a numbered line" in end.reason
                and evened), end
        assert end.reason
        if end.state == "cancelled":
            assert executed[-3:] == list(SAFE_STOP_COMMANDS)  # heaters and motors off
            executed = executed[:-3]
        assert executed == EXPECTED[:len(executed)]


@settings(max_examples=100, deadline=None)
@given(steps=st.lists(st.tuples(st.sampled_from(["deliver", "parse", "execute", "reply"]),
                                st.integers(1, 40)), max_size=300),
       buffer=st.sampled_from([1, 4, 8]), flow=st.sampled_from(["conservative", "queue"]))
def test_without_faults_nothing_is_ever_resent(steps, buffer, flow):
    run = Run(buffer, 128, flow)
    connect(run)
    run.proto.start_job(JOB)
    run.pump_out()
    for kind, arg in steps:
        run.step(kind, arg)
    run.drain()
    assert run.requests == []
    assert run.proto.stats.lines_sent == len(run.sent)
    assert run.firmware.job_commands() == EXPECTED


@settings(max_examples=200, deadline=None)
@given(lost=st.frozensets(st.integers(0, 70), max_size=6), buffer=st.sampled_from([1, 2, 4]),
       poll=st.sampled_from([1e9, 0.05, 0.5]))
# the fence's answer lost (the 44th ok of this run): the job never ended, each probe's answer
# being taken for the M105 before it (fixed by settling M105s at a timeout)
@example(lost=frozenset({43}), buffer=4, poll=1e9)
def test_lost_oks_anywhere_still_end_the_job_done(lost, buffer, poll):
    # three lost among four answers can leave three M105s in a row unanswered (one answer
    # taken for an earlier M105): max_probes, so that printer went silent
    assume(not any(len(lost & {k, k + 1, k + 2, k + 3}) >= 3 for k in lost))
    run = Run(buffer, 128, poll_interval=poll)
    connect(run)
    run.proto.start_job(JOB)
    run.drain(lost)
    ends = [e for e in run.events if isinstance(e, JobEnded)]
    assert [e.state for e in ends] == ["done"], ends
    assert run.firmware.job_commands() == EXPECTED
    assert run.requests == [], "a lost ok is found by a probe, never by a resend"
