"""`adahost settings`: every slice setting with its value, unit, range and meaning.

The values are the preset's (and, with --set, the overrides'); the printer profile's keys follow
in a table of their own (they come from the profile file, not from --set). `--json` prints one
object for scripts.
"""
from __future__ import annotations

import json
from typing import Annotated

import typer

from host.slice_options import (DEFAULT_PRESET, DEFAULT_PROFILE, PresetOpt, ProfileOpt,
                                SetOpt)


def register(app: typer.Typer) -> None:
    app.command("settings", help="List every slice setting (--set KEY=VALUE) with its value, "
                "unit, range and meaning, and the printer profile's keys.")(settings_command)


def settings_command(
    profile: ProfileOpt = DEFAULT_PROFILE,
    preset: PresetOpt = DEFAULT_PRESET,
    set_: SetOpt = None,
    as_json: Annotated[bool, typer.Option("--json", help="Print one JSON object for scripts "
                                          "instead of the tables.")] = False,
) -> None:
    from host.settings_catalog import MACHINE_KEYS, SLICE_KEYS, describe
    from host.slice_options import resolve_settings

    printer, settings = resolve_settings(profile, preset, sets=set_)
    slice_rows = describe(settings, SLICE_KEYS)
    machine_rows = describe(printer.machine, MACHINE_KEYS)
    if as_json:
        print(json.dumps({"preset": preset, "printer": printer.id, "settings": slice_rows,
                          "machine": machine_rows}))
        return
    _print_table(f"slice settings ({preset}; --set KEY=VALUE)", slice_rows)
    _print_table(f"printer {printer.id} (from its profile)", machine_rows)


def _text(value) -> str:
    if value is None:
        return "unset"
    if isinstance(value, str) and "\n" in value:
        return f"{value.strip().count(chr(10)) + 1} lines"
    if isinstance(value, list):
        return ", ".join(_text(v) for v in value) if value else "none"
    return f"{value:g}" if isinstance(value, float) else str(value)


def _print_table(title: str, rows: list[dict]) -> None:
    from rich.console import Console
    from rich.table import Table

    table = Table(title=title)
    for name, style in (("key", "bold"), ("value", ""), ("unit", ""), ("range", ""),
                        ("meaning", "")):
        table.add_column(name, style=style, overflow="fold", no_wrap=name == "key")
    for row in rows:
        table.add_row(row["key"], _text(row["value"]), row["unit"], row["range"],
                      row["meaning"])
    console = Console()
    console.width = max(console.width, 130)  # piped output is 80 wide; meanings are a line
    console.print(table)
