"""The `adahost` command. Each group of commands lives in its own `cli_*` module.

Command modules import only typer and the standard library at module level; numpy, trimesh,
shapely and pyserial are imported inside the commands so `adahost --help` stays instant.
Commands and their helpers raise (host.errors, slicer.errors, drivers.errors, OSError); this
module is the one place that turns an error into `adahost: error: ...` and an exit code.
"""
from __future__ import annotations

import os
import sys

import typer
import typer.core

from host import exitcodes

try:  # typer >= 0.29 carries its own copy of click: its usage errors are typer's
    from typer import TyperException as _UsageError
except ImportError:  # older typer raises the click package's
    from click import ClickException as _UsageError


class _Commands(typer.core.TyperGroup):
    """The command group; a command's error that is the user's or the printer's ends here as
    one line and its exit code, for the console script and for in-process callers alike."""

    def invoke(self, ctx):
        try:
            return super().invoke(ctx)
        except (typer.Exit, typer.Abort, _UsageError):
            raise
        except Exception as exc:
            if os.environ.get("ADAHOST_DEBUG"):
                raise
            code = report_error(exc)
            if code is None:
                raise  # a bug: main() says so in one line
            raise typer.Exit(code) from None


app = typer.Typer(
    name="adahost",
    help="Adaptive slicing and Marlin streaming for Raspberry Pi print stations.",
    cls=_Commands,
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
    rich_markup_mode=None,
)

COMMAND_MODULES = ("cli_slice", "cli_layers", "cli_print", "cli_simulate", "cli_estimate",
                   "cli_daemon", "cli_settings")
# the module of each command: a run of one command registers only its module, since typer
# builds every registered command's parameters on each call (~35 ms for all of them, on every
# `adahost slice`); tests/test_cli_startup.py checks this table against the modules
COMMAND_HOMES = {"slice": "cli_slice", "layers": "cli_layers", "print": "cli_print",
                 "ports": "cli_print", "simulate": "cli_simulate", "estimate": "cli_estimate",
                 "inspect": "cli_estimate", "preview": "cli_estimate", "serve": "cli_daemon",
                 "status": "cli_daemon", "jobs": "cli_daemon", "submit": "cli_daemon",
                 "cancel": "cli_daemon", "clear": "cli_daemon", "settings": "cli_settings"}


@app.callback()
def _group() -> None:
    # a group even while one command is registered (typer would make that command the
    # whole program, and `adahost slice part.stl` would read "slice" as the part)
    pass


_registered: set[str] = set()


def _register_commands(command: str | None = None) -> None:
    """Add the commands to `app`: those of `command`'s module, or every module. Each module
    once per process: typer appends on each call, and every invocation builds every
    registered command, so calling main() again in one process (the in-process CLI tests)
    grew 15 commands by 15 more each time."""
    import importlib

    home = COMMAND_HOMES.get(command) if command else None
    for name in (home,) if home else COMMAND_MODULES:
        if name in _registered:
            continue
        _registered.add(name)
        try:
            module = importlib.import_module(f"host.{name}")
        except ModuleNotFoundError as exc:
            if exc.name == f"host.{name}":
                continue  # that group of commands is not built yet
            raise
        module.register(app)


def _exit_code_for(exc: BaseException) -> int | None:
    """The exit code for an exception that is the user's or the printer's, not a bug."""
    from pydantic import ValidationError

    from drivers.errors import ConnectionLost, DriverError
    from host.config import ConfigError
    from host.errors import HostError
    from slicer.errors import SliceError

    if isinstance(exc, HostError):
        return exc.exit_code
    if isinstance(exc, (SliceError, ConfigError, ValidationError)):
        return exitcodes.BAD_INPUT
    if isinstance(exc, ConnectionLost):
        return exitcodes.CONNECTION_LOST
    if isinstance(exc, DriverError):
        return exitcodes.PRINTER_ERROR
    if isinstance(exc, OSError):
        return exitcodes.IO_ERROR
    return None


def report_error(exc: BaseException) -> int | None:
    """Say a user's or printer's error in one line on stderr; its exit code (None: a bug)."""
    code = _exit_code_for(exc)
    if code is not None:
        print(f"adahost: error: {_one_line(exc)}", file=sys.stderr)
    return code


def _one_line(exc: BaseException) -> str:
    if isinstance(exc, OSError) and exc.strerror:
        where = f"{exc.filename}: " if exc.filename else ""
        return f"{where}{exc.strerror}"
    text = str(exc).strip().splitlines()
    return text[0] if text else type(exc).__name__


def main() -> None:
    args = sys.argv[1:]
    _register_commands(args[0] if args and not args[0].startswith("-") else None)
    try:
        app()
    except KeyboardInterrupt:
        print("adahost: interrupted", file=sys.stderr)
        raise SystemExit(exitcodes.CANCELLED) from None
    except Exception as exc:  # the last line of defence: one line, never a traceback
        if os.environ.get("ADAHOST_DEBUG"):
            raise
        code = report_error(exc)
        if code is None:
            print(f"adahost: internal error: {type(exc).__name__}: {_one_line(exc)} "
                  "(set ADAHOST_DEBUG=1 for the traceback)", file=sys.stderr)
            raise SystemExit(exitcodes.INTERNAL) from None
        raise SystemExit(code) from None


# commands whose process ends without the interpreter's teardown once they are done: nothing
# of theirs is left open (`slice` closes and renames the G-code file before it returns; `print`
# has closed the port, the serial log and its temporary G-code, and its threads are daemons),
# and the finalisation (every module, array and GEOS geometry freed one by one) took ~0.2 s of
# a 3DBenchy slice's wall time after the work was done, and ~65 ms of CPU after a print
QUICK_EXIT = frozenset({"slice", "print"})


def _process_defaults() -> None:
    """Environment defaults for an adahost process, set before numpy or pydantic is imported
    (a value the user set is kept).

    OPENBLAS_NUM_THREADS=1: numpy's OpenBLAS starts a pool of one thread per core at import,
    whose threads spin before they sleep; the slicer never multiplies matrices big enough to
    share out (its parallel work is per layer, on its own --jobs threads). The pool cost
    ~35 ms of CPU and more of wall time per `adahost slice` on the 2-core test machine.
    PYDANTIC_DISABLE_PLUGINS: pydantic scans every installed distribution's entry points
    for plugins when the first model is built (~10 ms); adahost uses none. Set it to an
    empty value to have pydantic load its plugins."""
    os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
    os.environ.setdefault("PYDANTIC_DISABLE_PLUGINS", "__all__")


# `slice` options that take no value (every other option is followed by its value)
_SLICE_FLAGS = frozenset({"--adaptive", "--uniform", "--json", "--help"})


def _slice_part(args: list[str]) -> str | None:
    """The STL argument of an `adahost slice` command line, found before typer is imported
    (a wrong guess costs only the preload: slicer.preload.take checks the file)."""
    rest = iter(args)
    for token in rest:
        if token == "--":
            return next(rest, None)
        if token.startswith("-") and len(token) > 1:
            if "=" not in token and token not in _SLICE_FLAGS:
                next(rest, None)  # the option's value
            continue
        return token
    return None


def run() -> None:
    """The console script and `python -m host.cli`: main(); for a QUICK_EXIT command the
    process then ends at once (stdout and stderr flushed) with main()'s exit code.

    `slice` first forks the reading of a large STL (slicer.preload), so it runs on the other
    core while typer, pydantic and the settings load here."""
    _process_defaults()
    args = sys.argv[1:]
    if not (args and args[0] in QUICK_EXIT):
        main()
        return
    preload = None
    if args[0] == "slice":
        from slicer import preload

        part = _slice_part(args[1:])
        if part is not None:
            preload.start(part)
    try:
        main()
        code = 0
    except SystemExit as exc:
        code = exc.code
    finally:
        if preload is not None:
            preload.discard()
    if code is None:
        code = 0
    elif not isinstance(code, int):
        print(code, file=sys.stderr)
        code = 1
    for stream in (sys.stdout, sys.stderr):
        try:
            stream.flush()
        except (OSError, ValueError):  # a closed pipe: nothing more can be said on it
            pass
    os._exit(code)


if __name__ == "__main__":
    run()
