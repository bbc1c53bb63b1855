"""The daemon's configuration: a TOML file validated by pydantic, and where state lives.

A key nobody reads is an error naming the file and the key, so a typo in a printer's port is
caught at start-up. No file at all gives one simulated printer, so a new user can try the
daemon before plugging anything in.
"""
from __future__ import annotations

import os
import re
import tomllib
from pathlib import Path

from pydantic import (BaseModel, ConfigDict, Field, IPvAnyNetwork, ValidationError, field_validator,
                      model_validator)

from host.config import ConfigError, describe_validation

DEFAULT_HTTP_PORT = 5000
DEFAULT_SIM_PORT = "sim://generic_marlin?speedup=20"
_NAME = re.compile(r"^[a-z0-9][a-z0-9_-]{0,31}$")


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


class ServerSettings(_Strict):
    host: str = "127.0.0.1"  # loopback unless the owner opens it up
    port: int = Field(DEFAULT_HTTP_PORT, ge=0, le=65535)
    max_upload_mb: float = Field(256.0, gt=0)
    max_event_clients: int = Field(16, ge=1)  # open /api/v1/events streams; more get 503
    max_push_clients: int = Field(64, ge=1)  # open OctoPrint push sockets; more are closed
    owner: str | None = None  # the user name OctoPrint clients see; None: the system user
    state_dir: Path | None = None  # None: --state-dir, $STATE_DIRECTORY, ~/.local/state/adahost
    # clients here need no API key (e.g. "127.0.0.0/8" for a kiosk browser on the Pi); none by
    # default, since a LAN is rarely as private as its owner thinks
    trusted_networks: tuple[IPvAnyNetwork, ...] = ()

    @property
    def max_upload_bytes(self) -> int:
        return int(self.max_upload_mb * 1024 * 1024)


class MqttSettings(_Strict):
    """[mqtt]: publish to a broker in the layout of OctoPrint's MQTT plugin (see daemon.mqtt)."""

    host: str = "127.0.0.1"
    port: int = Field(1883, ge=1, le=65535)
    username: str | None = None
    password: str | None = None
    client_id: str | None = None
    base_topic: str = "octoPrint/{printer}/"  # "{printer}": each printer its own tree
    discovery: bool = True  # Home Assistant discovery messages
    discovery_prefix: str = "homeassistant"
    keepalive_s: int = Field(60, ge=5)
    reconnect_max_s: int = Field(60, ge=1)  # back-off ceiling while the broker is away


class PrinterSettings(_Strict):
    """One printer the daemon owns."""

    name: str
    port: str  # /dev/serial/by-id/... (survives replugging) or sim://<profile>?...
    profile: str = "generic_marlin"  # printer profile name or path
    preset: str = "paper"  # slicing preset for STL jobs that do not name one
    connect_timeout_s: float = Field(10.0, gt=0)
    reconnect_interval_s: float = Field(5.0, gt=0)
    # after a job ends the next one waits until someone says the bed is clear (API, CLI
    # `adahost clear`); a cancelled, failed or interrupted job always waits
    require_bed_clear: bool = True
    # every line to and from the printer, with the time, in <state>/printers/NAME/serial.log
    # (rotated); the API switches it too (PUT /api/v1/printers/NAME/serial-log)
    serial_log: bool = False

    @field_validator("name")
    @classmethod
    def _valid_name(cls, value: str) -> str:
        if not _NAME.match(value):
            raise ValueError(f"printer name '{value}' must be lower-case letters, digits, - or _"
                             " (at most 32)")
        return value


class DaemonSettings(_Strict):
    server: ServerSettings = ServerSettings()
    mqtt: MqttSettings | None = None  # no [mqtt] section: no broker
    printers: tuple[PrinterSettings, ...] = Field(
        default_factory=lambda: (PrinterSettings(name="sim", port=DEFAULT_SIM_PORT),))

    @model_validator(mode="after")
    def _unique_printers(self) -> "DaemonSettings":
        if not self.printers:
            raise ValueError("at least one [[printers]] entry is needed")
        names = [p.name for p in self.printers]
        dupes = sorted({n for n in names if names.count(n) > 1})
        if dupes:
            raise ValueError(f"printer names must be unique: {', '.join(dupes)}")
        return self

    def printer(self, name: str) -> PrinterSettings:
        for p in self.printers:
            if p.name == name:
                return p
        raise KeyError(name)

    @property
    def default_printer(self) -> str:
        return self.printers[0].name


def load_daemon_settings(path: str | Path | None = None) -> DaemonSettings:
    """The settings in `path`; defaults (one simulated printer) when `path` is None."""
    if path is None:
        return DaemonSettings()
    path = Path(path)
    try:
        with path.open("rb") as fh:
            data = tomllib.load(fh)
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{path}: not valid TOML: {exc}") from None
    except OSError as exc:
        raise ConfigError(f"{path}: cannot read: {exc.strerror}") from None
    try:
        return DaemonSettings.model_validate(data)
    except ValidationError as exc:
        raise ConfigError(describe_validation(str(path), exc)) from None


def resolve_state_dir(explicit: str | Path | None, settings: DaemonSettings | None = None) -> Path:
    """--state-dir, else the config's, else systemd's $STATE_DIRECTORY, else ~/.local/state."""
    if explicit is not None:
        return Path(explicit)
    if settings is not None and settings.server.state_dir is not None:
        return settings.server.state_dir
    systemd = os.environ.get("STATE_DIRECTORY")
    if systemd:
        return Path(systemd.split(":")[0])  # systemd lists one path per StateDirectory= entry
    base = os.environ.get("XDG_STATE_HOME") or str(Path.home() / ".local" / "state")
    return Path(base) / "adahost"
