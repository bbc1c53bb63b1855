"""`adahost serve` runs the print-station daemon; `status`, `jobs`, `submit`, `cancel`, `clear` talk to
a running one over its HTTP API (stdlib urllib: no client library needed on the Pi).

The client finds the daemon from --url / $ADAHOST_URL, else the endpoint file the daemon writes
in its state directory, else http://127.0.0.1:5000; the key from --api-key / $ADAHOST_API_KEY,
else the state directory's api_key file (readable by the daemon's user).
"""
from __future__ import annotations

import json
import os
import time
from pathlib import Path
from typing import Any

import typer

from host.errors import BadInput, DaemonUnreachable, FileError

StateDir = typer.Option(None, "--state-dir", envvar="ADAHOST_STATE_DIR",
                        help="Daemon state directory (default: $STATE_DIRECTORY or "
                             "~/.local/state/adahost).")
Url = typer.Option(None, "--url", envvar="ADAHOST_URL", help="Daemon URL.")
ApiKey = typer.Option(None, "--api-key", envvar="ADAHOST_API_KEY", help="Daemon API key.")
AsJson = typer.Option(False, "--json", help="Print the daemon's JSON answer.")


def serve(config: Path = typer.Option(None, "--config", "-c", exists=False,
                                      help="Daemon TOML (printers, server); none: one "
                                           "simulated printer."),
          host: str = typer.Option(None, "--host", help="Address to listen on (default "
                                                        "127.0.0.1; 0.0.0.0 for the LAN)."),
          http_port: int = typer.Option(None, "--http-port", help="HTTP port (default 5000)."),
          state_dir: Path = StateDir,
          log_level: str = typer.Option("info", "--log-level")) -> None:
    """Run the print-station daemon: printers, job queue, HTTP API (OctoPrint-compatible)."""
    from host.daemon.server import DaemonServer, configure_logging
    from host.daemon.settings import load_daemon_settings, resolve_state_dir

    if config is None:
        default = Path("/etc/adahost/adahost.toml")
        configured = os.environ.get("CONFIGURATION_DIRECTORY")  # systemd
        candidate = Path(configured) / "adahost.toml" if configured else default
        config = candidate if candidate.is_file() else None
    settings = load_daemon_settings(config)
    directory = resolve_state_dir(state_dir, settings)
    configure_logging(log_level)
    server = DaemonServer(settings, directory, host=host, port=http_port,
                          log_level="warning" if log_level == "info" else log_level)
    server.serve_forever()


# ---- the client ---------------------------------------------------------------------------

class _Client:
    def __init__(self, url: str | None, api_key: str | None, state_dir: Path | None):
        from host.daemon.settings import resolve_state_dir

        directory = resolve_state_dir(state_dir)
        if url is None:
            endpoint = directory / "endpoint.json"
            try:
                url = json.loads(endpoint.read_text())["url"]
            except (OSError, ValueError, KeyError):
                url = "http://127.0.0.1:5000"
        if api_key is None:
            try:
                api_key = (directory / "api_key").read_text().strip()
            except OSError:
                raise BadInput(f"no API key: give --api-key or $ADAHOST_API_KEY (or run as the "
                            f"daemon's user; {directory / 'api_key'} is not readable)") from None
        self.url, self.key = url.rstrip("/"), api_key

    def call(self, method: str, path: str, body: bytes | None = None,
             params: dict[str, Any] | None = None, content_type: str = "application/json"
             ) -> Any:
        import urllib.error
        import urllib.parse
        import urllib.request

        query = "?" + urllib.parse.urlencode(params, doseq=True) if params else ""
        request = urllib.request.Request(f"{self.url}{path}{query}", data=body, method=method,
                                         headers={"X-Api-Key": self.key,
                                                  "Content-Type": content_type})
        try:
            with urllib.request.urlopen(request, timeout=60) as response:
                data = response.read()
        except urllib.error.HTTPError as exc:
            try:
                message = json.loads(exc.read())["error"]
            except (ValueError, KeyError, TypeError):
                message = exc.reason
            raise BadInput(f"the daemon refused: {message} (HTTP {exc.code})") from None
        except (urllib.error.URLError, OSError) as exc:
            reason = getattr(exc, "reason", exc)
            raise DaemonUnreachable(f"cannot reach the daemon at {self.url}: {reason}") from None
        return json.loads(data) if data else None


def _percent(job: dict | None) -> str:
    if not job or job.get("progress") is None:
        return ""
    return f"{100 * job['progress']:.1f}%"


def _temps(t: dict | None) -> str:
    if not t:
        return "no temperatures yet"
    bed = f"  bed {t['bed']:.1f}/{t['bed_target']:.0f}" if t.get("bed") is not None else ""
    return f"hotend {t['hotend']:.1f}/{t['hotend_target']:.0f}{bed}"


def status(url: str = Url, api_key: str = ApiKey, state_dir: Path = StateDir,
           as_json: bool = AsJson) -> None:
    """Each printer of a running daemon: state, job, temperatures."""
    printers = _Client(url, api_key, state_dir).call("GET", "/api/v1/printers")
    if as_json:
        print(json.dumps(printers, indent=2))
        return
    for p in printers:
        job = p.get("job")
        doing = f"  job {job['id']} {job['name']} {_percent(job)}" if job else ""
        error = f"  ({p['error']})" if p.get("error") else ""
        queued = f"  {p['queued']} queued" if p.get("queued") else ""
        print(f"{p['name']:<12} {p['state']:<10} {_temps(p.get('temperature'))}"
              f"{doing}{queued}{error}")


def jobs(printer: str = typer.Option(None, "--printer", "-p"),
         state: str = typer.Option(None, "--state", help="e.g. queued,printing"),
         limit: int = typer.Option(20, "--limit"),
         url: str = Url, api_key: str = ApiKey, state_dir: Path = StateDir,
         as_json: bool = AsJson) -> None:
    """Jobs of a running daemon, newest first."""
    params = {k: v for k, v in {"printer": printer, "state": state, "limit": limit}.items()
              if v is not None}
    listed = _Client(url, api_key, state_dir).call("GET", "/api/v1/jobs", params=params)
    if as_json:
        print(json.dumps(listed, indent=2))
        return
    for j in listed:
        created = time.strftime("%Y-%m-%d %H:%M", time.localtime(j["created"]))
        reason = f"  {j['reason']}" if j.get("reason") else ""
        print(f"{j['id']:>5}  {created}  {j['printer']:<10} {j['state']:<11} "
              f"{_percent(j):>6}  {j['name']}{reason}")


def submit(part: Path = typer.Argument(..., help="An STL (sliced by the daemon) or G-code."),
           printer: str = typer.Option(None, "--printer", "-p",
                                       help="Printer name (default: the first configured)."),
           preset: str = typer.Option(None, "--preset", help="Slicing preset for an STL."),
           assignments: list[str] = typer.Option(None, "--set", help="key=value override."),
           url: str = Url, api_key: str = ApiKey, state_dir: Path = StateDir,
           as_json: bool = AsJson) -> None:
    """Queue a part on a running daemon."""
    from host.files import check_submittable

    check_submittable(part)
    try:
        data = part.read_bytes()
    except OSError as exc:
        raise FileError(f"{part}: {exc.strerror}") from None
    params: dict[str, Any] = {"filename": part.name}
    if printer:
        params["printer"] = printer
    if preset:
        params["preset"] = preset
    if assignments:
        params["set"] = assignments
    job = _Client(url, api_key, state_dir).call("POST", "/api/v1/jobs", body=data,
                                                params=params,
                                                content_type="application/octet-stream")
    if as_json:
        print(json.dumps(job, indent=2))
    else:
        print(f"job {job['id']} queued on {job['printer']}: {job['name']}")


def cancel(job_id: int = typer.Argument(..., help="The job's number (see `adahost jobs`)."),
           url: str = Url, api_key: str = ApiKey, state_dir: Path = StateDir) -> None:
    """Cancel a queued or running job on a running daemon."""
    job = _Client(url, api_key, state_dir).call("POST", f"/api/v1/jobs/{job_id}/cancel")
    if job["state"] == "cancelled":
        print(f"job {job['id']}: cancelled")
    else:  # the printer is being stopped safely; the job turns cancelled when it has
        print(f"job {job['id']}: cancelling (was {job['state']})")


def clear(printer: str = typer.Argument(..., help="The printer whose bed is now empty."),
          url: str = Url, api_key: str = ApiKey, state_dir: Path = StateDir) -> None:
    """Say the part is off a printer's bed, so its next queued job may start."""
    answer = _Client(url, api_key, state_dir).call("POST", f"/api/v1/printers/{printer}/clear")
    print(f"{answer['printer']}: bed cleared; the next queued job may start")


def register(app: typer.Typer) -> None:
    app.command("serve")(serve)
    app.command("status")(status)
    app.command("jobs")(jobs)
    app.command("submit")(submit)
    app.command("cancel")(cancel)
    app.command("clear")(clear)
