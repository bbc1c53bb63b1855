"""Running the station under uvicorn: in the foreground (`adahost serve`) or in a thread
(the end-to-end tests and the benchmark, which need a real server on a loopback port).
"""
from __future__ import annotations

import json
import logging
import socket
import threading
import time
from pathlib import Path

import uvicorn

from host.daemon.app import create_app
from host.daemon.auth import load_or_create_key
from host.daemon.settings import DaemonSettings
from host.daemon.station import Station
from host.daemon.worker import SessionFactory, Slicer

log = logging.getLogger("adahost.daemon")
ENDPOINT_FILE = "endpoint.json"  # where `adahost status` finds a running daemon


class DaemonServer:
    def __init__(self, settings: DaemonSettings, state_dir: Path, host: str | None = None,
                 port: int | None = None, session_factory: SessionFactory | None = None,
                 slicer: Slicer | None = None, log_level: str = "warning"):
        self.state_dir = state_dir
        self.host = host or settings.server.host
        self.port = settings.server.port if port is None else port
        self.api_key = load_or_create_key(state_dir)
        self.station = Station(settings, state_dir, session_factory, slicer)
        if settings.mqtt is not None:
            from host.daemon.mqtt import MqttPublisher

            self.station.services.append(MqttPublisher(self.station, settings.mqtt))
        self.app = create_app(self.station, self.api_key, settings.server.max_upload_bytes)
        self._config = uvicorn.Config(self.app, log_level=log_level, lifespan="off",
                                      timeout_graceful_shutdown=2, access_log=False,
                                      # push frames are small and frequent: compressing
                                      # each one for each client costs the streams CPU
                                      ws_per_message_deflate=False)
        self._server = uvicorn.Server(self._config)
        self._socket: socket.socket | None = None
        self._thread: threading.Thread | None = None

    @property
    def url(self) -> str:
        host = f"[{self.host}]" if ":" in self.host else self.host
        return f"http://{host}:{self.port}"

    def _bind(self) -> socket.socket:
        family = socket.AF_INET6 if ":" in self.host else socket.AF_INET
        sock = socket.socket(family, socket.SOCK_STREAM)
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            sock.bind((self.host, self.port))
        except OSError as exc:
            sock.close()
            raise OSError(exc.errno, f"cannot listen on {self.host}:{self.port}: "
                                     f"{exc.strerror}") from None
        self.port = sock.getsockname()[1]  # the real one when 0 asked for any free port
        # listening before endpoint.json names the port: a client that reads it while uvicorn
        # is still starting waits in the backlog instead of being refused
        sock.listen(self._config.backlog)
        return sock

    def _write_endpoint(self) -> None:
        (self.state_dir / ENDPOINT_FILE).write_text(json.dumps({"url": self.url}) + "\n")

    def serve_forever(self) -> None:
        """Foreground: until SIGINT/SIGTERM. Jobs on a printer are stopped safely first."""
        self._socket = self._bind()
        self._write_endpoint()
        names = ", ".join(f"{p.name} ({p.port})" for p in self.station.settings.printers)
        log.info("serving %s at %s; state in %s; API key in %s", names, self.url,
                 self.state_dir, self.state_dir / "api_key")
        self.station.start()
        try:
            self._server.run(sockets=[self._socket])
        finally:
            self.station.stop()
            (self.state_dir / ENDPOINT_FILE).unlink(missing_ok=True)

    def start(self, timeout: float = 20.0) -> str:
        """Background: returns the URL once uvicorn accepts connections."""
        self._socket = self._bind()
        self._write_endpoint()
        self.station.start()
        self._thread = threading.Thread(target=self._server.run,
                                        kwargs={"sockets": [self._socket]},
                                        name="uvicorn", daemon=True)
        self._thread.start()
        deadline = time.monotonic() + timeout
        while not self._server.started:
            if not self._thread.is_alive() or time.monotonic() > deadline:
                raise RuntimeError("the HTTP server did not start")
            time.sleep(0.01)  # polling uvicorn's own readiness flag
        return self.url

    def stop(self) -> None:
        self._server.should_exit = True
        if self._thread is not None:
            self._thread.join(10)
        self.station.stop()
        if self._socket is not None:
            self._socket.close()
        (self.state_dir / ENDPOINT_FILE).unlink(missing_ok=True)


def configure_logging(level: str = "info") -> None:
    logging.basicConfig(level=level.upper(), format="%(asctime)s %(name)s: %(message)s")
