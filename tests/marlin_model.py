"""A small model of Marlin 2.x's serial input (queue.cpp) for driving the protocol in tests.

Only what the host protocol depends on: a receive buffer of N bytes that drops what does not
fit, a command queue of BUFSIZE, the line-number check before the checksum check, the
`Error:` / `Resend:` / `ok` triple with the receive buffer flushed, M110 (its N counts when the
line is read and again when M110 executes, as in Marlin), M105's `ok T:`.
Every step is explicit (deliver bytes, parse a line, execute a command) so a test or
hypothesis decides the interleaving; nothing here knows about time.

A line-number error flushes the receive buffer while the rest of the stream keeps arriving, so
the line that was half in the buffer arrives as a tail without its `N`. Marlin runs a line that
does not start with `N` unchecked (queue.cpp: `npos = (*command == 'N') ? command : nullptr`).
Marlin 1.0/1.1 refuse such a line when it has a `*` ("No Line Number with checksum", with
neither resend nor ok); Marlin 2.x dropped that branch and runs it. A tail that begins at its
command therefore runs out of order on Marlin 2 and no host can tell (the firmware says only
`ok`): `unchecked_runs` counts those, so a test can set them apart. Any other tail is an unknown
command, answered `echo:Unknown command` and `ok`.
"""
from __future__ import annotations

import re
from collections import deque
from functools import reduce
from operator import xor

TEMPERATURE_OK = "ok T:20.00 /0.00 B:20.00 /0.00 @:0 B@:0"
HOST_COMMANDS = ("M105", "M110", "M115", "M155")


class FirmwareModel:
    def __init__(self, bufsize: int = 4, rx_size: int = 128, *, advanced_ok: bool = False,
                 reads_while_busy: bool = False, refuses_starred_tails: bool = False) -> None:
        self.bufsize = bufsize
        self.refuses_starred_tails = refuses_starred_tails  # Marlin 1.x; 2.x runs them
        # Marlin 1.1/2.x read serial from idle() too (manage_inactivity), so a line never waits
        # in the receive buffer while the queue has a free slot; without this a test decides
        # when lines are parsed, as for firmware that reads only from its main loop.
        self.reads_while_busy = reads_while_busy
        self.rx_size = rx_size
        self.advanced_ok = advanced_ok
        self.wire = bytearray()  # host -> firmware, not yet in the receive buffer
        self.rx = bytearray()
        self.queue: deque[str] = deque()
        self.last_n = 0
        self.replies: deque[str] = deque()  # firmware -> host, not yet read
        self.executed: list[str] = []  # every command taken from the queue, in order
        self.rx_overflow = False
        self.halted = False
        self.unchecked_runs = 0  # un-numbered lines run as commands (undetectable, see above)
        # bytes at the head of the wire that are the tail of a line a flush cut: that line has
        # had its fault, and a second one in the same line could hide the first
        self.cut_tail = 0

    # host side
    def write(self, data: bytes) -> None:
        self.wire += data

    def lose_line(self) -> None:
        """Drop the first whole line on the wire. Not the rest of one begun in the receive
        buffer: that would join two lines, a second fault on a line that may have had one."""
        midline = self.cut_tail > 0 or (self.rx and not self.rx.endswith(b"\n"))
        start = self.wire.find(b"\n") + 1 if midline else 0
        end = self.wire.find(b"\n", start)
        if (start or not midline) and end >= 0:
            del self.wire[start:end + 1]

    def corrupt(self, position: int) -> bool:
        """Change one byte in transit (never a newline, never into one)."""
        candidates = [i for i, b in enumerate(self.wire) if b != 10]
        if not candidates:
            return False
        i = candidates[position % len(candidates)]
        if i < self.cut_tail:
            return False
        start = self.wire.rfind(b"\n", 0, i) + 1
        end = self.wire.find(b"\n", i)
        line = self.wire[start:end if end >= 0 else len(self.wire)]
        if start == 0:  # the line began arriving already: its head is in the receive buffer
            line = self.rx[self.rx.rfind(b"\n") + 1:] + line
        if b"#" in line or b"%" in line:
            return False  # two changes in one line can cancel out in an XOR checksum
        self.wire[i] = ord("#") if self.wire[i] != ord("#") else ord("%")
        return True

    # firmware side
    def deliver(self, count: int) -> None:
        """Move `count` bytes from the wire into the receive buffer, dropping what overflows."""
        chunk, self.wire = self.wire[:count], self.wire[count:]
        self.cut_tail = max(0, self.cut_tail - len(chunk))
        while chunk:
            # a firmware that reads while busy takes each line as its newline arrives
            end = chunk.find(b"\n") + 1 if self.reads_while_busy else 0
            piece, chunk = (chunk[:end], chunk[end:]) if end else (chunk, b"")
            room = self.rx_size - 1 - len(self.rx)
            if len(piece) > room:
                self.rx_overflow = True
                piece = piece[:max(room, 0)]
            self.rx += piece
            if self.reads_while_busy:
                while self.parse():
                    pass

    def parse(self) -> bool:
        """Take one line from the receive buffer into the queue (Marlin's get_serial_commands)."""
        if len(self.queue) >= self.bufsize or b"\n" not in self.rx:
            return False
        raw, _, rest = self.rx.partition(b"\n")
        self.rx = bytearray(rest)
        line = raw.decode("ascii", "replace").strip()
        if not line:
            return True
        if self.halted:
            return True
        if not line.startswith("N"):
            if line.startswith("M112"):
                self.halted = True
                self.replies.append("Error:Printer halted. kill() called!")
            elif "*" in line and self.refuses_starred_tails:
                self.replies.append(f"Error:No Line Number with checksum, Last Line: {self.last_n}")
            elif re.match(r"[GMT]\d", line):
                self.unchecked_runs += line != "M108"  # the host's own, sent un-numbered
                self.queue.append(line)
            else:
                # a line whose N was corrupted, or a cut tail: run unchecked, an unknown command
                self.replies.append(f'echo:Unknown command: "{line}"')
                self.replies.append("ok")
            return True
        m110 = "M110" in line
        npos = line.find("N", 4) if m110 else 0
        number_match = re.match(r"N(-?\d+)", line[npos:] if npos >= 0 else line)
        number = int(number_match.group(1)) if number_match else -1
        if number != self.last_n + 1 and not m110:
            return self._line_error("Line Number is not Last Line Number+1")
        star = line.rfind("*")
        if star < 0:
            return self._line_error("No Checksum with line number")
        try:
            given = int(line[star + 1:])
        except ValueError:
            given = -1
        if given != reduce(xor, line[:star].encode("ascii", "replace"), 0):
            return self._line_error("checksum mismatch")
        self.last_n = number
        command = re.sub(r"^N-?\d+\s*", "", line[:star]).strip()
        if m110:
            param = re.search(r"N(-?\d+)", command)
            self.last_n = int(param.group(1)) if param else self.last_n
        self.queue.append(command)
        return True

    def _line_error(self, message: str) -> bool:
        self.replies.append(f"Error:{message}, Last Line: {self.last_n}")
        if self.rx and not self.rx.endswith(b"\n"):  # a line half in the buffer: cut
            self.cut_tail = self.wire.find(b"\n") + 1 or len(self.wire)
        self.rx.clear()
        self.replies.append(f"Resend: {self.last_n + 1}")
        self.replies.append("ok")
        return True

    def execute(self) -> bool:
        if not self.queue or self.halted:
            return False
        command = self.queue.popleft()
        self.executed.append(command)
        if command.startswith("M110"):
            # M110.cpp: the line counter is set when M110 RUNS, after lines read behind it
            # were checked (and counted) against the old one: queue.cpp's read-ahead race
            param = re.search(r"N(-?\d+)", command)
            if param:
                self.last_n = int(param.group(1))
        if command.startswith("M115"):
            self.replies.append("FIRMWARE_NAME:Marlin 2.1.2 (model) EXTRUDER_COUNT:1")
        if command.startswith("M105"):
            self.replies.append(TEMPERATURE_OK)
        elif self.advanced_ok:
            free = self.bufsize - len(self.queue) - 1
            self.replies.append(f"ok N{self.last_n} P15 B{max(free, 0)}")
        else:
            self.replies.append("ok")
        if self.reads_while_busy:  # after its ok the freed slot takes the next waiting line
            while self.parse():
                pass
        return True

    def run_until_idle(self, proto, now: float, limit: int | None = None) -> float:
        """Pump everything both ways with no faults until nothing moves (or `limit` rounds)."""
        for _ in range(limit or 100000):
            data = proto.bytes_to_send(now)
            if data:
                self.write(data)
            moved = bool(data)
            if self.wire:
                self.deliver(len(self.wire))
                moved = True
            while self.parse():
                moved = True
            if self.execute():
                moved = True
            while self.replies:
                proto.receive_line(self.replies.popleft(), now)
                moved = True
            now += 0.001
            if not moved:
                deadline = proto.next_deadline()
                if deadline is None or not proto.job_active:
                    return now
                now = max(now, deadline)
                proto.poll(now)
        if limit:
            return now
        raise AssertionError("the exchange did not settle")

    def job_commands(self) -> list[str]:
        """What the firmware executed, without the host's own housekeeping commands."""
        return [c for c in self.executed if not c.startswith(HOST_COMMANDS)]


def numbered(data: bytes) -> list[tuple[int, str]]:
    """(number, command) of each numbered line in bytes the host wrote."""
    out = []
    for raw in data.split(b"\n"):
        match = re.match(rb"N(\d+) (.*)\*\d+$", raw)
        if match:
            out.append((int(match.group(1)), match.group(2).decode()))
    return out
