"""What MarlinProtocol sends next: lines served again after a rewind, the host's own commands,
then the job, each as long as the flow window (drivers.flow) lets it out.

A mixin of drivers.marlin.MarlinProtocol, apart because choosing and committing the next line
is a concern of its own; it works on the protocol's state (window, ring, `_cursor`,
`_next_number`, `_host_queue`, `_job`), which the protocol creates and resets.
"""
from __future__ import annotations

from drivers.flow import MAX_CMD_SIZE, PROBE_RESERVE, SentLine
from drivers.job_lines import JobLines
from drivers.marlin_parse import command_code, format_line

# Commands that may keep the firmware from answering for minutes (homing, probing, heating,
# waiting for moves) and those that wait for a person (filament change, pause for user).
LONG_COMMANDS = frozenset({"G28", "G29", "G33", "G34", "G35", "G4", "G76", "M109", "M190",
                           "M191", "M303", "M400", "M48", "M226"})
USER_WAIT_COMMANDS = frozenset({"M0", "M1", "M600", "M25", "M125"})


class Sending:
    """The next line out and its bookkeeping, for MarlinProtocol (mixed into it)."""

    def bytes_to_send(self, now: float) -> bytes | None:
        out = self._urgent
        self._urgent = []
        if self.state not in ("halted", "disconnected", "new"):
            was_empty = not len(self.window)
            while True:
                sent = self._next_line()
                if sent is None or not self._may_send(sent):
                    break
                self._commit(sent)
                out.append(sent.wire)
            if was_empty and len(self.window):
                self._last_progress = now  # the stall clock starts with the first line out
        if not out:
            return None
        data = b"".join(out)
        self.stats.bytes_sent += len(data)
        return data

    def _may_send(self, sent: SentLine) -> bool:
        if sent.number > 0 and self._confirmed < 0:
            # M110 N0 (always line 0) is not yet acknowledged. Marlin reads ahead into its
            # queue and checks each line's N as it reads, but M110 sets the last line number
            # only when it EXECUTES (queue.cpp, M110.cpp): a line read behind it would be
            # numbered against the old count and asked for again for ever. OctoPrint and
            # Printrun wait for this ok too.
            return False
        if sent.origin != "probe":
            if self.window.fits(len(sent.wire)):
                return True
            if (self._stall_pass and self._cursor < self._next_number
                    and self.window.fits_probe(len(sent.wire))):
                # after a silence, the lines held back by a rewind go past the command limit
                # (never past the receive buffer): lines in flight the firmware will never
                # answer (a copy it took for a duplicate) must not hold back the probe
                # numbered after them
                self.stats.stall_lines += 1
                return True
            return False
        # a probe served again: mind the old copies
        return self.window.fits_probe(len(sent.wire), ghosts=self._cursor < self._next_number,
                                      read=self._stale_probe_bytes)

    def _next_line(self) -> SentLine | None:
        """The line that goes out next, built but not yet committed."""
        if self._cursor < self._next_number:
            return self.ring.get(self._cursor)
        if self._host_queue:
            command, origin = self._host_queue[0]
            return self._build(command, origin)
        job = self._job
        if job is None or job.paused or job.cancelling or self.state != "printing":
            return None
        if job.pending is None:
            self._read_job_line(job)
            if job.pending is None:
                self._maybe_finish()
                return None
        command, index, markers = job.pending
        sent = self._build(command, "job", index, markers)
        if not self.window.can_ever_take(len(sent.wire)):
            # waiting for room that never comes would hang the job; stop it and say where
            self.cancel(f"line {index} of the job is {len(sent.wire)} bytes with its number "
                        f"and checksum, more than the firmware takes in one line "
                        f"({min(MAX_CMD_SIZE, self.window.rx_buffer - PROBE_RESERVE)} bytes)")
            return None
        return sent

    def _build(self, command: str, origin: str, index: int | None = None,
               markers: tuple = ()) -> SentLine:
        number = self._next_number
        cached = self._built
        if cached is not None and cached.number == number and cached.command == command \
                and cached.origin == origin:
            return cached
        code = command_code(command)
        waits = "user" if code in USER_WAIT_COMMANDS else "long" if code in LONG_COMMANDS else ""
        self._built = SentLine(number, command, format_line(number, command), origin, index,
                               markers, waits)
        return self._built

    def _commit(self, sent: SentLine) -> None:
        if self._cursor < self._next_number:
            self._cursor += 1  # a line served again from the ring
        else:
            if sent.origin == "job":
                self._job.pending = None
            else:
                self._host_queue.popleft()
            self.ring.add(sent)
            if self._moves is not None:
                self._moves.sent(sent.number, sent.command)
            self._next_number += 1
            self._cursor = self._next_number
        if sent.origin == "probe":
            self.stats.probes += 1
            self._stale_probe_bytes = 0
        self.window.add(sent)
        self.stats.lines_sent += 1

    def _read_job_line(self, job: JobLines) -> None:
        try:
            job.prepare(self._escaped)
        except OSError as exc:
            self.cancel(f"cannot read the job at line {job.read + 1}: {exc.strerror or exc}")
