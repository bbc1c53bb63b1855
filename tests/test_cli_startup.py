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


def test_main_called_again_in_one_process_registers_each_command_once(monkeypatch, capsys):
    """typer appends on every registration and builds every registered command per call: the
    in-process CLI tests once grew the app by 15 commands per main() (0.03 s more each)."""
    import pytest

    from host import cli

    monkeypatch.setattr(sys, "argv", ["adahost", "--help"])
    counts = []
    for _ in range(3):
        with pytest.raises(SystemExit):
            cli.main()
        counts.append(len(cli.app.registered_commands))
    names = [c.name or c.callback.__name__ for c in cli.app.registered_commands]
    assert counts[0] == counts[-1] and len(names) == len(set(names))
    assert "slice" in capsys.readouterr().out


def test_each_commands_home_is_the_module_that_registers_it():
    """main() registers only the invoked command's module (COMMAND_HOMES): every command
    must be listed there under the module that defines it."""
    from host import cli

    cli._register_commands()
    homes = {c.name or c.callback.__name__: c.callback.__module__
             for c in cli.app.registered_commands}
    assert homes == {name: f"host.{module}" for name, module in cli.COMMAND_HOMES.items()}


def test_a_command_run_alone_registers_only_its_module():
    probe = ("import sys; sys.argv = ['adahost', 'slice', '--help']; import host.cli\n"
             "try:\n    host.cli.main()\nexcept SystemExit:\n    pass\n"
             "print('MODULES', ' '.join(sorted(m for m in sys.modules if m.startswith('host.cli_'))))")
    done = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True,
                          cwd=ROOT, timeout=60, check=True)
    assert "Slice an STL" in done.stdout
    assert done.stdout.split("MODULES")[-1].split() == ["host.cli_slice"]


def test_process_defaults_keep_what_the_user_set(monkeypatch):
    """run() sets one BLAS thread and no pydantic plugin scan, unless the user said otherwise
    (an empty PYDANTIC_DISABLE_PLUGINS loads the plugins)."""
    import os

    from host import cli

    monkeypatch.delenv("OPENBLAS_NUM_THREADS", raising=False)
    monkeypatch.setenv("PYDANTIC_DISABLE_PLUGINS", "")
    cli._process_defaults()
    assert os.environ["OPENBLAS_NUM_THREADS"] == "1"
    assert os.environ["PYDANTIC_DISABLE_PLUGINS"] == ""
    monkeypatch.delenv("PYDANTIC_DISABLE_PLUGINS")
    monkeypatch.setenv("OPENBLAS_NUM_THREADS", "4")
    cli._process_defaults()
    assert os.environ["OPENBLAS_NUM_THREADS"] == "4"
    assert os.environ["PYDANTIC_DISABLE_PLUGINS"] == "__all__"
