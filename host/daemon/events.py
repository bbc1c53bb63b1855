"""Fan-out of printer events (progress, temperatures, job states) to SSE clients.

Workers publish from their own threads; each subscriber is an asyncio queue on the server's
event loop, fed through `call_soon_threadsafe`. A client that stops reading loses its oldest
events rather than growing the daemon's memory, and past `limit` subscribers a new one is
refused (each costs a queue and a loop wake-up per event).
"""
from __future__ import annotations

import asyncio
import json
import threading
import time
from collections.abc import AsyncIterator, Callable
from contextlib import asynccontextmanager
from typing import Any

QUEUE_LIMIT = 500


def _put_dropping_oldest(queue: asyncio.Queue, event: dict[str, Any]) -> None:
    if queue.full():
        queue.get_nowait()
    queue.put_nowait(event)


class HubFull(Exception):
    """As many subscribers as the hub allows are already listening."""


class EventHub:
    def __init__(self, limit: int | None = None) -> None:
        self.limit = limit
        self._lock = threading.Lock()
        self._subscribers: set[tuple[asyncio.AbstractEventLoop, asyncio.Queue]] = set()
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
        for loop, queue in subscribers:
            try:
                loop.call_soon_threadsafe(_put_dropping_oldest, queue, event)
            except RuntimeError:  # that client's loop has closed
                with self._lock:
                    self._subscribers.discard((loop, queue))

    @property
    def subscriber_count(self) -> int:
        with self._lock:
            return len(self._subscribers)

    def add_subscriber(self) -> tuple[asyncio.Queue, Callable[[], None]]:
        """A new subscriber's queue and the call that removes it; HubFull past the limit."""
        entry = (asyncio.get_running_loop(), asyncio.Queue(QUEUE_LIMIT))
        with self._lock:
            if self.limit is not None and len(self._subscribers) >= self.limit:
                raise HubFull(f"{self.limit} event streams are open already (the limit)")
            self._subscribers.add(entry)

        def remove() -> None:
            with self._lock:
                self._subscribers.discard(entry)
        return entry[1], remove

    @asynccontextmanager
    async def subscribe(self) -> AsyncIterator[asyncio.Queue]:
        queue, remove = self.add_subscriber()
        try:
            yield queue
        finally:
            remove()


def sse_frame(event: dict[str, Any]) -> str:
    """One server-sent event: the type as `event:`, the whole event as JSON `data:`."""
    return f"event: {event['type']}\ndata: {json.dumps(event, separators=(',', ':'))}\n\n"
