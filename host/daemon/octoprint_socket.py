"""The push socket's transports, as an ASGI layer in front of the app: a raw websocket, SockJS
over a websocket, and SockJS's xhr_streaming and long polling (what a browser's SockJS
client falls back to, in that order).

It sits outside FastAPI's routing because a socket carries no API key (the client
authenticates inside it with the passive login's session) and SockJS's framing is not
JSON-in-JSON-out. Everything that is not a push path goes on to the app unchanged.
"""
from __future__ import annotations

import asyncio
import json
import logging
import time
from typing import Any

from starlette.responses import JSONResponse, Response
from starlette.websockets import WebSocket, WebSocketDisconnect

from host.daemon.octoprint_push import (PushClient, PushHub, match_push_path, sockjs_info,
                                        sockjs_route)

log = logging.getLogger("adahost.push")
HEARTBEAT_S = 25.0  # SockJS's own interval: proxies keep an idle socket open
POLL_S = 20.0  # a long poll answers "h" after this long without frames
POLL_SESSION_S = 30.0  # a polling session no one polls for this long is closed
STREAM_BYTES = 128 * 1024  # SockJS's limit for one xhr_streaming response


class PushSockets:
    def __init__(self, app, push: PushHub):
        self.app, self.push = app, push
        self._polling: dict[str, tuple[PushClient, list[float]]] = {}

    async def __call__(self, scope, receive, send):
        if scope["type"] not in ("http", "websocket"):
            return await self.app(scope, receive, send)
        found = match_push_path(scope["path"])
        if found is None:
            return await self.app(scope, receive, send)
        printer, rest = found
        if printer is not None and printer not in self.push.station.workers:
            return await self._refuse(scope, receive, send, 404, f"no printer named '{printer}'")
        printer = printer or self.push.station.settings.default_printer
        if scope["type"] == "websocket":
            if rest == "websocket":
                return await self._websocket(scope, receive, send, printer, sockjs=False)
            route = sockjs_route(rest)
            if route is not None and route[1] == "websocket":
                return await self._websocket(scope, receive, send, printer, sockjs=True)
            return await self._refuse(scope, receive, send, 404, "no such push transport")
        if rest in ("info", "info/"):
            return await JSONResponse(sockjs_info(), headers={
                "Cache-Control": "no-store"})(scope, receive, send)
        route = sockjs_route(rest)
        if route is None or scope["method"] not in ("POST", "OPTIONS"):
            return await self._refuse(scope, receive, send, 404, "no such push transport")
        session_id, transport = route
        if transport == "xhr":
            return await self._poll(scope, receive, send, printer, session_id)
        if transport == "xhr_send":
            return await self._poll_send(scope, receive, send, session_id)
        return await self._stream(scope, receive, send, printer, session_id)

    async def _refuse(self, scope, receive, send, status: int, message: str) -> None:
        log.info("refused push %s %s: %s", scope["type"], scope["path"], message)
        if scope["type"] == "websocket":
            await WebSocket(scope, receive, send).close(code=1008, reason=message[:120])
            return
        await JSONResponse({"error": message}, status_code=status)(scope, receive, send)

    # ---- websockets -----------------------------------------------------------------------

    async def _websocket(self, scope, receive, send, printer: str, sockjs: bool) -> None:
        ws = WebSocket(scope, receive, send)
        client = self.push.open(printer, sockjs)
        if client is None:
            log.info("refused push socket for %s: %d open already (the limit)", printer,
                     self.push.limit)
            await ws.close(code=1013, reason="too many push clients")
            return
        try:
            await ws.accept()
            if sockjs:
                await ws.send_text("o")
            writer = asyncio.create_task(self._write(ws, client))
            try:
                while True:
                    text = await ws.receive_text()
                    for message in _decode(text, sockjs):
                        self.push.receive(client, message)
            finally:
                writer.cancel()
        except (WebSocketDisconnect, RuntimeError):
            pass  # the client went; nothing to tell it
        finally:
            self.push.close(client)

    async def _write(self, ws: WebSocket, client: PushClient) -> None:
        try:
            while True:
                try:
                    text = await asyncio.wait_for(client.frames.get(), HEARTBEAT_S)
                except TimeoutError:
                    if client.sockjs:
                        await ws.send_text("h")
                    continue
                if client.sockjs:
                    batch = [text]
                    while not client.frames.empty():
                        batch.append(client.frames.get_nowait())
                    await ws.send_text("a[" + ",".join(batch) + "]")
                else:
                    await ws.send_text(text)
        except (WebSocketDisconnect, RuntimeError, asyncio.CancelledError):
            return
        except Exception:  # a socket that broke mid-send: the reader notices and cleans up
            return

    # ---- SockJS long polling --------------------------------------------------------------

    def _expire_polls(self) -> None:
        now = time.monotonic()
        for sid, (client, seen) in list(self._polling.items()):
            if now - seen[0] > POLL_SESSION_S:
                self._polling.pop(sid, None)
                self.push.close(client)

    async def _poll(self, scope, receive, send, printer: str, session_id: str) -> None:
        self._expire_polls()
        entry = self._polling.get(session_id)
        if entry is None:
            client = self.push.open(printer, sockjs=True)
            if client is None:
                return await _text('c[2010,"too many push clients"]\n')(scope, receive, send)
            self._polling[session_id] = (client, [time.monotonic()])
            return await _text("o\n")(scope, receive, send)
        client, seen = entry
        seen[0] = time.monotonic()
        try:
            first = await asyncio.wait_for(client.frames.get(), POLL_S)
        except TimeoutError:
            return await _text("h\n")(scope, receive, send)
        batch = [first]
        while not client.frames.empty():
            batch.append(client.frames.get_nowait())
        seen[0] = time.monotonic()
        await _text("a[" + ",".join(batch) + "]\n")(scope, receive, send)

    async def _stream(self, scope, receive, send, printer: str, session_id: str) -> None:
        """SockJS xhr_streaming: one long response of frames, ended after STREAM_BYTES so a
        browser does not keep it all in memory (the client then opens the next one)."""
        entry = self._polling.get(session_id)
        fresh = entry is None
        if fresh:
            client = self.push.open(printer, sockjs=True)
            if client is None:
                return await _text('c[2010,"too many push clients"]\n')(scope, receive, send)
            entry = self._polling[session_id] = (client, [time.monotonic()])
        client, seen = entry
        await send({"type": "http.response.start", "status": 200, "headers": [
            (b"content-type", b"application/javascript; charset=UTF-8"),
            (b"cache-control", b"no-store")]})
        # the prelude makes browsers hand over the response as it arrives
        await send({"type": "http.response.body", "body": b"h" * 2048 + b"\n",
                    "more_body": True})
        if fresh:
            await send({"type": "http.response.body", "body": b"o\n", "more_body": True})
        sent = 0
        gone = asyncio.create_task(_disconnected(receive))
        try:
            while sent < STREAM_BYTES and not gone.done():
                seen[0] = time.monotonic()
                getter = asyncio.create_task(client.frames.get())
                done, _ = await asyncio.wait({getter, gone}, timeout=HEARTBEAT_S,
                                             return_when=asyncio.FIRST_COMPLETED)
                if getter not in done:
                    getter.cancel()
                    if gone.done():
                        break
                    body = b"h\n"
                else:
                    batch = [getter.result()]
                    while not client.frames.empty():
                        batch.append(client.frames.get_nowait())
                    body = ("a[" + ",".join(batch) + "]\n").encode()
                await send({"type": "http.response.body", "body": body, "more_body": True})
                sent += len(body)
            if not gone.done():
                await send({"type": "http.response.body", "body": b"", "more_body": False})
        except OSError:
            pass  # the browser went mid-write; the session expires like a polling one
        finally:
            gone.cancel()
            seen[0] = time.monotonic()

    async def _poll_send(self, scope, receive, send, session_id: str) -> None:
        entry = self._polling.get(session_id)
        if entry is None:
            return await _text("no such session", 404)(scope, receive, send)
        body = b""
        while True:
            message = await receive()
            body += message.get("body", b"")
            if not message.get("more_body"):
                break
        try:
            messages = list(_decode(body.decode("utf-8"), sockjs=True))
        except (UnicodeDecodeError, ValueError):
            return await _text("broken JSON encoding.", 500)(scope, receive, send)
        entry[1][0] = time.monotonic()
        for message in messages:
            self.push.receive(entry[0], message)
        await Response(status_code=204)(scope, receive, send)


async def _disconnected(receive) -> None:
    while (await receive())["type"] != "http.disconnect":
        pass


def _text(body: str, status: int = 200) -> Response:
    return Response(body, status_code=status, media_type="application/javascript",
                    headers={"Cache-Control": "no-store"})


def _decode(text: str, sockjs: bool) -> list[Any]:
    """The messages of one frame: SockJS sends a JSON array of JSON strings."""
    try:
        data = json.loads(text)
    except ValueError:
        return []
    if not sockjs:
        return [data]
    items = data if isinstance(data, list) else [data]
    out = []
    for item in items:
        if isinstance(item, str):
            try:
                out.append(json.loads(item))
            except ValueError:
                continue
        else:
            out.append(item)
    return out
