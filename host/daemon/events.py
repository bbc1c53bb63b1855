"""Fan-out of printer events (progress, temperatures, job states) to SSE clients.

Workers publish from their own threads into each subscriber's bounded deque (a client that
stops reading loses its oldest events rather than growing the daemon's memory). The event
loop is woken through `call_soon_threadsafe` only when that subscriber's reader is waiting
for an event: the SSE writer takes everything pending in one batch, and waits BATCH_S
between batches, so whatever the rate of events (a farm's printers, a chatty firmware's
terminal lines) each open stream costs at most 1/BATCH_S loop wake-ups and socket writes a
second; the first event after a quiet spell goes out at once. Past `limit` subscribers a
new one is refused.
"""
from __future__ import annotations

import asyncio
import json
import threading
import time
from collections import deque
from collections.abc import AsyncIterator, Callable
from contextlib import asynccontextmanager
from typing import Any

QUEUE_LIMIT = 500
BATCH_S = 0.25  # an event waits at most this long for the next batch of its stream


def _wake(waiter: asyncio.Future) -> None:
    if not waiter.done():
        waiter.set_result(None)


class Subscription:
    """One client's pending events; filled from any thread, read on its event loop."""

    def __init__(self, loop: asyncio.AbstractEventLoop, limit: int = QUEUE_LIMIT):
        self.loop = loop
        self._events: deque[dict[str, Any]] = deque(maxlen=limit)  # drops the oldest
        self._waiter: asyncio.Future | None = None
        self._lock = threading.Lock()

    def put(self, event: dict[str, Any]) -> None:
        """Any thread; RuntimeError when the subscriber's loop has closed."""
        with self._lock:
            self._events.append(event)
            waiter, self._waiter = self._waiter, None
        if waiter is not None:  # the reader sleeps on it: one wake-up for the whole burst
            self.loop.call_soon_threadsafe(_wake, waiter)

    async def batch(self, timeout: float) -> list[dict[str, Any]]:
        """Every pending event, oldest first, waiting up to `timeout` for one ([] if none)."""
        with self._lock:
            if not self._events:
                self._waiter = self.loop.create_future()
            waiter = self._waiter
        if waiter is not None:
            try:
                await asyncio.wait_for(waiter, timeout)
            except TimeoutError:
                pass
            finally:
                with self._lock:
                    if self._waiter is waiter:
                        self._waiter = None
        with self._lock:
            events = list(self._events)
            self._events.clear()
        return events


class HubFull(Exception):
    """As many subscribers as the hub allows are already listening."""


class EventHub:
    def __init__(self, limit: int | None = None) -> None:
        self.limit = limit
        self._lock = threading.Lock()
        self._subscribers: set[Subscription] = set()
        # plain callbacks, called on the publishing thread (they must not block): the push
        # socket and MQTT take every event this way, outside the SSE clients' limit
        self.publish_to: list[Callable[[dict[str, Any]], None]] = []

    def publish(self, kind: str, **data: Any) -> None:
        """Send an event to every subscriber; safe from any thread, never blocks."""
        event = {"type": kind, "time": time.time(), **data}
        for callback in self.publish_to:
            callback(event)
        with self._lock:
            subscribers = list(self._subscribers)
        for subscriber in subscribers:
            try:
                subscriber.put(event)
            except RuntimeError:  # that client's loop has closed
                with self._lock:
                    self._subscribers.discard(subscriber)

    @property
    def subscriber_count(self) -> int:
        with self._lock:
            return len(self._subscribers)

    def add_subscriber(self) -> tuple[Subscription, Callable[[], None]]:
        """A new subscriber and the call that removes it; HubFull past the limit."""
        entry = Subscription(asyncio.get_running_loop())
        with self._lock:
            if self.limit is not None and len(self._subscribers) >= self.limit:
                raise HubFull(f"{self.limit} event streams are open already (the limit)")
            self._subscribers.add(entry)

        def remove() -> None:
            with self._lock:
                self._subscribers.discard(entry)
        return entry, remove

    @asynccontextmanager
    async def subscribe(self) -> AsyncIterator[Subscription]:
        queue, remove = self.add_subscriber()
        try:
            yield queue
        finally:
            remove()


def sse_frame(event: dict[str, Any]) -> str:
    """One server-sent event: the type as `event:`, the whole event as JSON `data:`."""
    return f"event: {event['type']}\ndata: {json.dumps(event, separators=(',', ':'))}\n\n"
