"""Printer profiles and slicing presets: TOML files validated by pydantic.

A profile or preset is named (`ultimaker2plus`, `paper`) or given as a path. Unknown keys are
errors that name the file and the key, so a typo is caught before a print, not during one.
"""
from __future__ import annotations

import tomllib
from pathlib import Path
from typing import Any, Literal, Optional

from pydantic import BaseModel, ConfigDict, Field, ValidationError

from slicer.settings import MachineSpec, SliceSettings, ToleranceRegion

CONFIG_DIR = Path(__file__).resolve().parent.parent / "config"
DEFAULT_PRINTER = "generic_marlin"
DEFAULT_PRESET = "paper"


class ConfigError(ValueError):
    """A configuration file or override is wrong; the message is one line for the user."""


class SerialSpec(BaseModel):
    """What the host needs to talk to the printer's firmware."""

    model_config = ConfigDict(extra="forbid", frozen=True)
    baud: int = Field(gt=0)
    firmware: Literal["marlin2", "um2", "raise3d"] = "marlin2"
    command_buffer: int = Field(4, ge=1, le=64)  # Marlin BUFSIZE
    rx_buffer: int = Field(128, ge=16)  # bytes the board's serial buffer holds
    # How many lines may be in flight (drivers/flow.py); None: the firmware's default rule
    flow: Optional[Literal["conservative", "queue", "ring"]] = None


class GcodeScripts(BaseModel):
    """[scripts]: what the daemon sends on cancel, pause and resume (like OctoPrint's GCODE
    scripts); None is the safe default of host/daemon/scripts.py. Lines may use {lift_z},
    {park_x}, {park_y} and, on resume, {x}, {y}, {z} (where the pause found the head)."""

    model_config = ConfigDict(extra="forbid", frozen=True)
    cancel_gcode: Optional[list[str]] = None
    pause_gcode: Optional[list[str]] = None
    resume_gcode: Optional[list[str]] = None


class PrinterProfile(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)
    id: str
    name: str
    machine: MachineSpec
    serial: SerialSpec
    scripts: GcodeScripts = GcodeScripts()


def _resolve(kind: str, name_or_path: str | Path) -> Path:
    path = Path(name_or_path)
    if path.suffix == ".toml" or path.exists():
        if not path.is_file():
            raise ConfigError(f"{kind} file {path} does not exist")
        return path
    candidate = CONFIG_DIR / kind / f"{name_or_path}.toml"
    if not candidate.is_file():
        known = ", ".join(available(kind)) or "none"
        raise ConfigError(f"unknown {kind[:-1]} '{name_or_path}' (known: {known})")
    return candidate


def available(kind: str) -> list[str]:
    """Names of the shipped `printers` or `presets`."""
    return sorted(p.stem for p in (CONFIG_DIR / kind).glob("*.toml"))


def _read_toml(path: Path) -> dict[str, Any]:
    try:
        with path.open("rb") as fh:
            return tomllib.load(fh)
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{path}: not valid TOML: {exc}") from None
    except OSError as exc:
        raise ConfigError(f"{path}: cannot read: {exc.strerror}") from None


def describe_validation(source: str, exc: ValidationError) -> str:
    """One line naming the source, the key and what is wrong with it."""
    parts = []
    for err in exc.errors():
        msg = "unknown key" if err["type"] == "extra_forbidden" else err["msg"]
        if err["type"] == "value_error":
            msg = msg.removeprefix("Value error, ")
        if err["loc"]:
            parts.append(".".join(str(p) for p in err["loc"]) + f": {msg}")
        else:  # a check across keys names them itself
            parts.append(msg)
    return f"{source}: " + "; ".join(parts)


def load_printer(name_or_path: str | Path = DEFAULT_PRINTER) -> PrinterProfile:
    path = _resolve("printers", name_or_path)
    data = _read_toml(path)
    data.setdefault("id", path.stem)
    try:
        return PrinterProfile.model_validate(data)
    except ValidationError as exc:
        raise ConfigError(describe_validation(str(path), exc)) from None


def load_preset(name_or_path: str | Path = DEFAULT_PRESET) -> SliceSettings:
    path = _resolve("presets", name_or_path)
    data = _read_toml(path)
    try:
        return SliceSettings.model_validate(data)
    except ValidationError as exc:
        raise ConfigError(describe_validation(str(path), exc)) from None


def _parse_value(text: str) -> Any:
    """A value as TOML reads it (numbers, booleans, arrays, strings); bare words are strings."""
    try:
        return tomllib.loads(f"v = {text}")["v"]
    except tomllib.TOMLDecodeError:
        return text


def _suggestion(key: str) -> str:
    """' (did you mean X?)' for the slice setting nearest to a mistyped key, or ''."""
    import difflib

    near = difflib.get_close_matches(key, list(SliceSettings.model_fields), n=1, cutoff=0.6)
    return f" (did you mean {near[0]}?)" if near else ""


def parse_region(spec: str) -> ToleranceRegion:
    """`z=20:35,delta=0.02[,max_cusp=..][,th_min=..][,th_max=..][,box=x0:y0:x1:y1]`."""
    fields: dict[str, Any] = {}
    for item in filter(None, (s.strip() for s in spec.split(","))):
        key, sep, value = item.partition("=")
        if not sep:
            raise ConfigError(f"region '{spec}': '{item}' is not key=value")
        key = key.strip()
        if key == "z":
            lo, _, hi = value.partition(":")
            try:
                fields["z_min"], fields["z_max"] = float(lo), float(hi)
            except ValueError:
                raise ConfigError(f"region '{spec}': z wants LOW:HIGH in mm") from None
        elif key == "box":
            try:
                fields["xy_box"] = tuple(float(v) for v in value.split(":"))
            except ValueError:
                raise ConfigError(f"region '{spec}': box wants x0:y0:x1:y1 in mm") from None
        else:
            fields[key] = _parse_value(value)
    if "z_min" not in fields:
        raise ConfigError(f"region '{spec}': needs z=LOW:HIGH")
    try:
        return ToleranceRegion.model_validate(fields)
    except ValidationError as exc:
        raise ConfigError(describe_validation(f"region '{spec}'", exc)) from None


def apply_overrides(settings: SliceSettings, assignments: list[str] | None = None,
                    **explicit: Any) -> SliceSettings:
    """A copy of `settings` with `key=value` assignments and explicit keyword values applied.

    Keyword values that are None are left alone, so CLI options default to "not given".
    """
    changes: dict[str, Any] = {}
    for item in assignments or ():
        key, sep, value = item.partition("=")
        if not sep or not key.strip():
            raise ConfigError(f"--set '{item}': expected key=value")
        key = key.strip()
        if key not in SliceSettings.model_fields:
            raise ConfigError(f"--set {key}: unknown key{_suggestion(key)} "
                              "(adahost settings lists them all)")
        changes[key] = _parse_value(value.strip())
    changes.update({k: v for k, v in explicit.items() if v is not None})
    if not changes:
        return settings
    data = settings.model_dump()
    data.update(changes)
    try:
        return SliceSettings.model_validate(data)
    except ValidationError as exc:
        raise ConfigError(describe_validation("settings", exc)) from None
