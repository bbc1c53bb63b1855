"""The serial link: bytes/s from the baud rate, latency per direction, the board's RX buffer.

Inbound bytes leave the host at a sim time, wait `latency`, then cross the UART one byte every
10/baud s (8N1). The board keeps them in an RX ring of `rx_buffer` bytes (one slot stays free, as
in MarlinSerial); a byte that arrives while the ring is full is lost, as on a real board.
Outbound lines are serialised the same way and reach the host `latency` after their last byte.

`usb_packet` > 0 models a board with native USB (CDC, as most 32-bit boards and the Linux build
behind a pty): a host write arrives in packets of that many bytes, each one whole, so the
firmware finds several lines in its ring at once and reads them ahead into its queue.
"""
from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass


@dataclass
class _Segment:
    start: float  # arrival time of byte 0 minus one byte time
    data: bytes
    pos: int = 0  # bytes already delivered (to the ring or dropped)


class InboundLink:
    def __init__(self, baud: int, latency: float, rx_buffer: int, eol: bytes = b"\r\n",
                 usb_packet: int = 0):
        self.byte_time = 10.0 / baud
        self.usb_packet = usb_packet
        self.latency = latency
        self.capacity = max(1, rx_buffer - 1)
        self.eol = eol
        self.segments: deque[_Segment] = deque()
        self.uart_free = 0.0
        self.ring = bytearray()
        self.dropped = 0
        self.received = 0

    def send(self, data: bytes, at: float) -> list[float]:
        """Schedule bytes written by the host at `at`; returns each byte's arrival time."""
        if not data:
            return []
        start = max(at + self.latency, self.uart_free)
        self.segments.append(_Segment(start, bytes(data)))
        self.uart_free = start + len(data) * self.byte_time
        return [start + self._whole(i + 1, len(data)) * self.byte_time
                for i in range(len(data))]

    def _whole(self, count: int, size: int) -> int:
        """Bytes of a segment delivered once `count` have crossed: whole USB packets only."""
        packet = self.usb_packet
        if packet <= 0 or count >= size or count % packet == 0:
            return count
        return min(size, (count // packet + 1) * packet)

    def deliver(self, now: float) -> None:
        """Move every byte that has arrived by `now` into the ring, dropping what does not fit."""
        while self.segments:
            seg = self.segments[0]
            # A byte due at `now` must count as arrived although `now` was computed as
            # start + n * byte_time: the slack covers the float step of times this large
            # (past 2**20 s a fixed 1e-6 byte was finer than that step and lines came up short).
            slack = 1e-6 + 8.0 * math.ulp(max(abs(now), abs(seg.start))) / self.byte_time
            arrived = min(len(seg.data), int(math.floor((now - seg.start) / self.byte_time
                                                        + slack)))
            if self.usb_packet > 0 and arrived < len(seg.data):
                arrived -= arrived % self.usb_packet  # a packet still crossing is not here
            if arrived > seg.pos:
                chunk = seg.data[seg.pos:arrived]
                room = self.capacity - len(self.ring)
                if room > 0:
                    self.ring += chunk[:room]
                self.dropped += max(0, len(chunk) - max(room, 0))
                self.received += len(chunk)
                seg.pos = arrived
            if seg.pos < len(seg.data):
                return
            self.segments.popleft()

    def pop(self) -> int | None:
        if not self.ring:
            return None
        byte = self.ring[0]
        del self.ring[0]
        return byte

    def take(self) -> bytes:
        data = bytes(self.ring)
        self.ring.clear()
        return data

    def push_back(self, data: bytes) -> None:
        self.ring[0:0] = data

    def flush(self) -> None:
        """The firmware empties its RX ring (after a line error); bytes in flight still come."""
        self.ring.clear()

    def discard_until(self, now: float) -> None:
        """Everything that arrives up to `now` is lost (the board is rebooting)."""
        self.deliver(now)
        self.ring.clear()

    def next_eol_arrival(self) -> float:
        """Arrival time of the next end-of-line byte not yet delivered, or inf."""
        for seg in self.segments:
            best = -1
            for ch in self.eol:
                i = seg.data.find(bytes([ch]), seg.pos)
                if i >= 0 and (best < 0 or i < best):
                    best = i
            if best >= 0:
                return seg.start + self._whole(best + 1, len(seg.data)) * self.byte_time
        return math.inf

    def pending(self) -> bool:
        return bool(self.segments)


class OutboundLink:
    def __init__(self, baud: int, latency: float):
        self.byte_time = 10.0 / baud
        self.latency = latency
        self.uart_free = 0.0
        self.lines: deque[tuple[float, bytes]] = deque()

    def send(self, data: bytes, at: float) -> None:
        start = max(at, self.uart_free)
        self.uart_free = start + len(data) * self.byte_time
        self.lines.append((self.uart_free + self.latency, data))

    def arrived(self, now: float) -> bytes:
        out = bytearray()
        while self.lines and self.lines[0][0] <= now:
            out += self.lines.popleft()[1]
        return bytes(out)

    def next_arrival(self) -> float:
        return self.lines[0][0] if self.lines else math.inf

    def clear(self) -> None:
        """Nothing in flight reaches the host (nobody had the port open to hear it)."""
        self.lines.clear()
