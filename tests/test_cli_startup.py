"""`adahost --help` stays instant: registering every command imports typer and the standard
library only; numpy, pydantic (via host.config), pyserial and the rest wait for a command."""
import subprocess
import sys

from conftest import ROOT

HEAVY = ("numpy", "pydantic", "serial", "trimesh", "shapely", "scipy", "matplotlib", "rich",
         "httpx", "fastapi", "uvicorn", "host.config", "slicer", "drivers")


def test_registering_every_command_imports_nothing_heavy():
    probe = ("import sys, host.cli; host.cli._register_commands(); "
             "print(' '.join(sorted(sys.modules)))")
    done = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True,
                          cwd=ROOT, timeout=60, check=True)
    loaded = set(done.stdout.split())
    assert {"host.cli_slice", "host.cli_print", "host.cli_daemon"} <= loaded  # really registered
    heavy = sorted(m for m in loaded if m.split(".")[0] in HEAVY or m in HEAVY)
    assert heavy == []


def test_help_lists_every_command():
    done = subprocess.run([sys.executable, "-m", "host.cli", "--help"], capture_output=True,
                          text=True, cwd=ROOT, timeout=60)
    assert done.returncode == 0
    for command in ("slice", "layers", "print", "ports", "simulate", "estimate", "inspect",
                    "preview", "serve", "status", "jobs", "submit", "cancel"):
        assert f"  {command} " in done.stdout
