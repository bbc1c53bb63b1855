"""Fan-out of printer events (progress, temperatures, job states) to SSE clients.

Workers publish from their own threads; each subscriber is an asyncio queue on the server's
event loop, fed through `call_soon_threadsafe`. A client that stops reading loses its oldest
events rather than growing the daemon's memory.
"""
from __future__ import annotations

import asyncio
import json
import threading
import time
from collections.abc import AsyncIterator
from contextlib import asynccontextmanager
from typing import Any

QUEUE_LIMIT = 500


def _put_dropping_oldest(queue: asyncio.Queue, event: dict[str, Any]) -> None:
    if queue.full():
        queue.get_nowait()
    queue.put_nowait(event)


class EventHub:
    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._subscribers: set[tuple[asyncio.AbstractEventLoop, asyncio.Queue]] = set()

    def publish(self, kind: str, **data: Any) -> None:
        """Send an event to every subscriber; safe from any thread, never blocks."""
        event = {"type": kind, "time": time.time(), **data}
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

    @asynccontextmanager
    async def subscribe(self) -> AsyncIterator[asyncio.Queue]:
        entry = (asyncio.get_running_loop(), asyncio.Queue(QUEUE_LIMIT))
        with self._lock:
            self._subscribers.add(entry)
        try:
            yield entry[1]
        finally:
            with self._lock:
                self._subscribers.discard(entry)


def sse_frame(event: dict[str, Any]) -> str:
    """One server-sent event: the type as `event:`, the whole event as JSON `data:`."""
    return f"event: {event['type']}\ndata: {json.dumps(event, separators=(',', ':'))}\n\n"
