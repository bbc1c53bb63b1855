"""Flow control: the window of numbered lines the firmware holds and has not acknowledged yet.

Marlin drops bytes beyond its receive buffer (no flow control on USB serial), so the host keeps
every byte that may sit in that buffer under its size. Which lines may sit there depends on how
the firmware reads (the `rule`):

- "queue" (Marlin 1.1 and 2.x): `get_serial_commands()` moves lines from the RX ring into the
  command queue while the queue (BUFSIZE commands, the executing one included, freed after its
  `ok`) has a slot, and it is called from `idle()` too (`manage_inactivity()`), so it keeps
  reading while a command waits for the planner, a heater or M400. A line stays in the ring
  only while the queue is full: the oldest BUFSIZE lines in flight are in the queue (or done),
  and only the bytes of the lines after them must fit the ring.
- "ring" (the UM2's Marlin 1.0): it reads only from its main loop, never while a command
  blocks, and acknowledges moves as it queues them; any line not yet acknowledged may still
  be in the ring, so all of them must fit it (and no command limit is needed).
- "conservative": both limits at once, BUFSIZE lines and all their bytes in the ring; for
  firmware whose reading we do not know.

Each `ok` retires the oldest line in flight (the firmware works through its queue in order);
a resend request drops the lines from the requested one on, since the firmware threw them away.
"""
from __future__ import annotations

from collections import deque
from itertools import islice

from drivers.sent_lines import QUERIES, SentLine, Wait

PROBE_RESERVE = 16  # bytes of `N123456 M105*123\n`
# Marlin's MAX_CMD_SIZE (Marlin 1.0 to 2.x): a longer line is cut by the firmware, so its
# checksum is lost and the line is asked for again and again
MAX_CMD_SIZE = 96
RULES = ("queue", "ring", "conservative")
# The rule each firmware gets unless told otherwise; any other firmware: conservative. drivers/sim
# now reads serial while a command blocks for marlin2/raise3d, and "queue" loses no byte there
# (tests/test_sim_flow_queue.py); Marlin 2 stays conservative by default only because, under
# line faults with more than BUFSIZE lines in flight, the resend handling rewinds to lines the
# firmware already holds and cascades (each cycle waiting out a probe).
FIRMWARE_RULES = {"um2": "ring"}


class FlowWindow:
    """Lines sent and not yet acknowledged, oldest first, with their byte count."""

    def __init__(self, command_buffer: int, rx_buffer: int, rule: str = "conservative") -> None:
        if command_buffer < 1 or rx_buffer < 16:
            raise ValueError("command_buffer must be >= 1 and rx_buffer >= 16 bytes")
        if rule not in RULES:
            raise ValueError(f"flow rule must be one of {', '.join(RULES)}, not {rule!r}")
        self.rule = rule
        self.command_buffer = command_buffer
        self.rx_buffer = rx_buffer
        self._lines: deque[SentLine] = deque()
        self.bytes = 0
        # how many lines in flight are slow commands, and the host's own M105s: kept as lines
        # come and go, so the questions asked twice per line are answered without a scan
        self._slow = 0
        self._queries = 0
        # Bytes of lines the firmware threw away whose copies may still be on the wire or in
        # its receive buffer; they are known gone once the line resent after them is confirmed.
        self.ghost_bytes = 0

    def __len__(self) -> int:
        return len(self._lines)

    def __iter__(self):
        return iter(self._lines)

    def queued(self) -> int:
        """How many of the oldest lines in flight are out of the receive buffer for sure."""
        return self.command_buffer if self.rule == "queue" else 0

    def ring_bytes(self) -> int:
        """Bytes of the lines in flight that may still sit in the receive buffer (or be on
        their way to it)."""
        queued = self.queued()
        if len(self._lines) <= queued:
            return 0
        if not queued:
            return self.bytes
        return self.bytes - sum(len(line.wire) for line in islice(self._lines, queued))

    def _ring_cost(self, wire_length: int) -> int:
        """Ring bytes with one more line of that length sent."""
        extra = wire_length if len(self._lines) >= self.queued() else 0
        return self.ring_bytes() + extra

    def fits(self, wire_length: int) -> bool:
        """Whether a line of that many bytes may go out now without overrunning a buffer.

        Room for one probe (`PROBE_RESERVE` bytes) is always kept free, so the host can ask
        "are you there?" even when an ok was lost with the window full. A ring buffer of N
        bytes holds N - 1, hence the strict comparison. A line longer than the whole buffer
        goes out alone, when nothing else is in flight.
        """
        if not self._lines:
            return True
        if self.rule == "conservative":  # (every byte in flight counts: no call to ask)
            return len(self._lines) < self.command_buffer and (
                self.bytes + wire_length + self.ghost_bytes + PROBE_RESERVE < self.rx_buffer)
        return self._ring_cost(wire_length) + self.ghost_bytes + PROBE_RESERVE < self.rx_buffer

    def can_ever_take(self, wire_length: int) -> bool:
        """Whether a line this long (newline included) could ever be sent and read whole."""
        return wire_length - 1 < MAX_CMD_SIZE and wire_length + PROBE_RESERVE < self.rx_buffer

    def fits_probe(self, wire_length: int, ghosts: bool = False, read: int = 0) -> bool:
        """A probe goes beyond the command buffer (the firmware takes lines into its receive
        buffer while its queue is full) but never beyond the receive buffer; the copies of
        dropped lines count when the probe itself is served again, and `read` bytes in flight
        are known to have left the receive buffer."""
        if not self._lines:
            return True  # as fits(): with nothing in flight, waiting would wait forever
        ghost = self.ghost_bytes if ghosts else 0
        return self._ring_cost(wire_length) + ghost - read < self.rx_buffer

    def _count(self, line: SentLine, step: int) -> None:
        if line.waits is not Wait.QUICK:
            self._slow += step
        if line.origin in QUERIES:
            self._queries += step

    def add(self, line: SentLine) -> None:
        self._lines.append(line)
        self.bytes += len(line.wire)
        if line.waits is not Wait.QUICK or line.origin in QUERIES:
            self._count(line, 1)

    def oldest(self) -> SentLine | None:
        return self._lines[0] if self._lines else None

    def retire_oldest(self) -> SentLine | None:
        if not self._lines:
            return None
        line = self._lines.popleft()
        self.bytes -= len(line.wire)
        if self._slow or self._queries:
            self._count(line, -1)
        return line

    def retire_run(self, count: int) -> list[SentLine]:
        """Retire the `count` oldest lines, none of them slow or a query (drivers.ok_runs)."""
        lines = self._lines
        run = [lines.popleft() for _ in range(count)]
        self.bytes -= sum(len(line.wire) for line in run)
        return run

    def retire_through(self, number: int) -> list[SentLine]:
        """Retire every line up to and including `number` (a reply proved they were done)."""
        done = []
        while self._lines and self._lines[0].number <= number:
            done.append(self.retire_oldest())
        return done

    def drop_from(self, number: int) -> list[SentLine]:
        """Forget the lines numbered `number` and later: the firmware discarded them."""
        dropped = []
        while self._lines and self._lines[-1].number >= number:
            line = self._lines.pop()
            self.bytes -= len(line.wire)
            self.ghost_bytes += len(line.wire)
            self._count(line, -1)
            dropped.append(line)
        dropped.reverse()
        return dropped

    def remove(self, predicate) -> list[SentLine]:
        """Take out the lines in flight that match, wherever they are (they were settled)."""
        taken = [line for line in self._lines if predicate(line)]
        if taken:
            self._lines = deque(line for line in self._lines if not predicate(line))
            self.bytes -= sum(len(line.wire) for line in taken)
            for line in taken:
                self._count(line, -1)
        return taken

    def clear(self) -> None:
        self._lines.clear()
        self.bytes = self.ghost_bytes = 0
        self._slow = self._queries = 0

    def find(self, predicate) -> SentLine | None:
        return next((line for line in self._lines if predicate(line)), None)

    def waits(self) -> set[Wait]:
        """The kinds of slow command in flight, which lengthen the timeout."""
        return {line.waits for line in self._lines if line.waits is not Wait.QUICK}

    # These run twice per line: the counts answer them without a scan of the window.

    def slowest_wait(self) -> Wait:
        """The slowest kind of command in flight."""
        kind = Wait.QUICK
        if not self._slow:
            return kind
        for line in self._lines:
            if line.waits is Wait.USER:
                return Wait.USER
            if line.waits is not Wait.QUICK:
                kind = line.waits
        return kind

    def query_in_flight(self) -> bool:
        """An M105 of the host's own (poll, probe, fence) is in flight."""
        return self._queries > 0

    def has_slow_or_query(self) -> bool:
        """A slow command or an M105 of the host's own is in flight."""
        return bool(self._slow or self._queries)

    def only_queries_in_flight(self) -> bool:
        return self._queries == len(self._lines)
