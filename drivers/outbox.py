"""The host's own commands waiting to go out, and the few bytes that must go before anything.

Commands (the handshake, the user's, polls, probes, the fence, the safe stop after a cancel)
are numbered like job lines and go out between them, first come first served, except a probe,
which goes first: with an ok lost and the window full, only a probe can make the firmware
speak. Urgent bytes (M112, M108) are unnumbered and go out ahead of every numbered line.
"""
from __future__ import annotations

from collections import deque
from collections.abc import Iterable

from drivers.sent_lines import QUERIES, Origin


class Outbox:
    def __init__(self) -> None:
        self._queue: deque[tuple[str, Origin]] = deque()
        self._urgent: list[bytes] = []

    def __bool__(self) -> bool:
        return bool(self._queue)

    def __iter__(self):
        return iter(self._queue)

    # ---------------------------------------------------------------- numbered commands

    def add(self, command: str, origin: Origin) -> None:
        self._queue.append((command, origin))

    def add_all(self, commands: Iterable[str], origin: Origin) -> None:
        self._queue.extend((command, origin) for command in commands)

    def first(self) -> tuple[str, Origin] | None:
        return self._queue[0] if self._queue else None

    def pop_first(self) -> None:
        self._queue.popleft()

    def restart(self, handshake: Iterable[str]) -> None:
        """A new handshake: only the user's commands survive, after it."""
        kept = [entry for entry in self._queue if entry[1] is Origin.USER]
        self._queue = deque((command, Origin.HANDSHAKE) for command in handshake)
        self._queue.extend(kept)

    def clear(self) -> None:
        self._queue.clear()

    def holds(self, origins: frozenset[Origin]) -> bool:
        for _, origin in self._queue:
            if origin in origins:
                return True
        return False

    def query_waiting(self) -> bool:
        """An M105 of the host's own (poll, probe or fence) waits to go out."""
        return self.holds(QUERIES)

    def probe(self) -> None:
        """A numbered M105 to go first, once.

        A queued poll is the same M105, but as a poll it waits for room in the window, and
        with an ok lost the window never frees: it becomes the probe, which goes first and
        may pass the command limit."""
        queue = self._queue
        if queue and queue[0][1] is Origin.PROBE:
            return
        self._queue = deque(entry for entry in queue
                            if entry[1] is not Origin.POLL and entry[1] is not Origin.PROBE)
        self._queue.appendleft(("M105", Origin.PROBE))

    # ---------------------------------------------------------------- unnumbered, urgent

    def urgent(self, data: bytes, first: bool = False) -> None:
        if first:
            self._urgent.insert(0, data)
        else:
            self._urgent.append(data)

    def take_urgent(self) -> list[bytes]:
        urgent, self._urgent = self._urgent, []
        return urgent

    def drop_urgent(self) -> None:
        self._urgent.clear()
