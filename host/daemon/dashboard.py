"""The browser dashboard: static files from the package, served without the API key.

The page itself holds no data (it asks the API for everything, with the key the user signs
in with), so `/` and `/ui/...` are open like OctoPrint's login page; every API call behind
them still needs the key. The files are plain HTML, CSS and JavaScript with no build step
and nothing fetched from the internet: a station has none.
"""
from __future__ import annotations

from pathlib import Path

import hmac

from fastapi import FastAPI
from starlette.requests import Request
from starlette.responses import FileResponse, JSONResponse, RedirectResponse
from starlette.staticfiles import StaticFiles

from host.daemon.auth import is_trusted, presented_key
from host.daemon.layer_view import LayerCache
from host.daemon.terminal import Terminal

STATIC_DIR = Path(__file__).resolve().parent / "static"
NO_CACHE = {"Cache-Control": "no-cache"}  # revalidated (ETag): an upgrade shows at once


class _Static(StaticFiles):
    def file_response(self, *args, **kwargs):
        response = super().file_response(*args, **kwargs)
        response.headers.update(NO_CACHE)
        return response


async def _index(request: Request):
    return FileResponse(STATIC_DIR / "index.html", headers=NO_CACHE)


async def _favicon(request: Request):
    return RedirectResponse("/ui/icon.svg")


def _session_check(api_key: str, trusted_networks):
    async def session(request: Request) -> JSONResponse:
        """Whether this browser may use the API: always 200, so checking a key typed at the
        sign-in costs the page no failed request (a console error) when it is wrong."""
        host = request.client.host if request.client else None
        trusted = is_trusted(host, trusted_networks)
        given = presented_key(request)
        key = ("missing" if given is None else
               "valid" if hmac.compare_digest(given.encode(), api_key.encode()) else "wrong")
        return JSONResponse({"signed_in": trusted or key == "valid", "trusted": trusted,
                             "key": key}, headers={"Cache-Control": "no-store"})
    return session


def install(app: FastAPI, api_key: str, trusted_networks=()) -> None:
    """Add the page, its files and the state the dashboard's API routes share."""
    station = app.state.station
    app.state.terminal = Terminal(station.workers, station.hub)
    station.services.append(app.state.terminal)  # its pending batch is dropped at the stop
    app.state.layer_cache = LayerCache()
    # plain Starlette routes and a mount: FastAPI's app-wide key dependency does not apply
    app.add_route("/", _index, methods=["GET"], include_in_schema=False)
    app.add_route("/ui-session", _session_check(api_key, tuple(trusted_networks)),
                  methods=["GET"], include_in_schema=False)
    app.add_route("/favicon.ico", _favicon, methods=["GET"], include_in_schema=False)
    app.mount("/ui", _Static(directory=STATIC_DIR, check_dir=False), name="ui")
