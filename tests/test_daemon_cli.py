"""The daemon's config file, its state directory, and the CLI client commands."""
from __future__ import annotations

import subprocess
import sys

import pytest
from daemon_helpers import (FakePrinters, RunningDaemon, assert_gates_opened, gcode_file,
                            two_printer_settings)
from typer.testing import CliRunner

from host import exitcodes
from host.cli import _register_commands, app
from host.config import CONFIG_DIR, ConfigError
from host.daemon.settings import DaemonSettings, load_daemon_settings, resolve_state_dir

_register_commands()
runner = CliRunner()


def test_no_config_gives_one_simulated_printer():
    settings = load_daemon_settings(None)
    assert [p.port.split("?")[0] for p in settings.printers] == ["sim://generic_marlin"]
    assert settings.server.host == "127.0.0.1" and settings.server.port == 5000


def test_config_file_with_two_printers(tmp_path):
    path = tmp_path / "adahost.toml"
    path.write_text('[server]\nport = 8080\nmax_upload_mb = 50\n'
                    '[[printers]]\nname = "um2"\nport = "/dev/serial/by-id/usb-UM2-if00"\n'
                    'profile = "ultimaker2plus"\n'
                    '[[printers]]\nname = "n2"\nport = "sim://raise3d_n2"\nprofile = "raise3d_n2"\n'
                    'preset = "uniform"\n')
    settings = load_daemon_settings(path)
    assert [p.name for p in settings.printers] == ["um2", "n2"]
    assert settings.default_printer == "um2" and settings.server.max_upload_bytes == 50 << 20
    assert settings.printer("n2").preset == "uniform"


@pytest.mark.parametrize("text, message", [
    ('[[printers]]\nname = "a"\nprot = "x"\nport = "y"\n', "printers.0.prot: unknown key"),
    ('[server]\nhost = "0.0.0.0"\nport = 99999\n', "server.port"),
    ('[[printers]]\nname = "Big Name"\nport = "x"\n', "lower-case"),
    ('[[printers]]\nname = "a"\nport = "x"\n[[printers]]\nname = "a"\nport = "y"\n',
     "must be unique: a"),
    ("printers = []\n", "at least one"),
    ("[server\n", "not valid TOML"),
])
def test_config_errors_name_the_file_and_the_key(tmp_path, text, message):
    path = tmp_path / "bad.toml"
    path.write_text(text)
    with pytest.raises(ConfigError) as err:
        load_daemon_settings(path)
    assert str(path) in str(err.value) and message in str(err.value)
    assert "\n" not in str(err.value)


def test_serve_with_a_bad_config_is_one_line_and_exit_1(tmp_path):
    path = tmp_path / "bad.toml"
    path.write_text('[[printers]]\nname = "a"\nport = "x"\nprofile = "no_such_printer"\n')
    result = subprocess.run([sys.executable, "-m", "host.cli", "serve", "--config", str(path),
                             "--state-dir", str(tmp_path / "s"), "--http-port", "0"],
                            capture_output=True, text=True, timeout=60)
    assert result.returncode == exitcodes.BAD_INPUT
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and "no_such_printer" in lines[0] and "printer 'a'" in lines[0]


def test_state_dir_precedence(tmp_path, monkeypatch):
    monkeypatch.setenv("STATE_DIRECTORY", str(tmp_path / "systemd"))
    assert resolve_state_dir(tmp_path / "flag") == tmp_path / "flag"
    configured = DaemonSettings.model_validate({"server": {"state_dir": str(tmp_path / "cfg")}})
    assert resolve_state_dir(None, configured) == tmp_path / "cfg"
    assert resolve_state_dir(None, DaemonSettings()) == tmp_path / "systemd"
    monkeypatch.delenv("STATE_DIRECTORY")
    monkeypatch.setenv("XDG_STATE_HOME", str(tmp_path / "xdg"))
    assert resolve_state_dir(None) == tmp_path / "xdg" / "adahost"


@pytest.fixture
def daemon(tmp_path):
    printers = FakePrinters()
    printers.setup["alpha"] = lambda s: setattr(s, "hold_at", 8)
    d = RunningDaemon(two_printer_settings(), tmp_path / "state", session_factory=printers)
    d.printers = printers
    yield d
    d.printers.latest("alpha").release.set()
    d.close()
    assert_gates_opened(printers)


def test_client_commands_against_a_running_daemon(daemon, tmp_path):
    state = ["--state-dir", str(daemon.server.state_dir)]  # URL and key found there
    part = gcode_file(tmp_path / "from-cli.gcode")
    submitted = runner.invoke(app, ["submit", str(part), "--printer", "alpha", *state])
    assert submitted.exit_code == 0, submitted.output
    assert "job 1 queued on alpha: from-cli.gcode" in submitted.output
    daemon.wait_at_gate("alpha", daemon.printers.latest("alpha"))

    status = runner.invoke(app, ["status", *state])
    assert status.exit_code == 0
    alpha_line = next(ln for ln in status.output.splitlines() if ln.startswith("alpha"))
    assert "printing" in alpha_line and "job 1 from-cli.gcode" in alpha_line
    assert "hotend 21.0/0" in alpha_line

    listed = runner.invoke(app, ["jobs", "--json", *state])
    assert listed.exit_code == 0 and '"name": "from-cli.gcode"' in listed.output

    cancelled = runner.invoke(app, ["cancel", "1", *state])
    assert cancelled.exit_code == 0 and cancelled.output.startswith("job 1:")
    assert daemon.wait_job(1, "cancelled")["state"] == "cancelled"

    refused = runner.invoke(app, ["cancel", "1", *state])
    assert refused.exit_code == exitcodes.BAD_INPUT
    assert "already cancelled (HTTP 409)" in refused.output


def test_client_with_a_wrong_key_or_no_daemon(daemon, tmp_path):
    wrong = runner.invoke(app, ["status", "--url", daemon.url, "--api-key", "nope"])
    assert wrong.exit_code == exitcodes.BAD_INPUT and "HTTP 403" in wrong.output
    gone = runner.invoke(app, ["status", "--url", "http://127.0.0.1:9", "--api-key", "k"])
    assert gone.exit_code == exitcodes.CONNECTION_LOST
    assert "cannot reach the daemon at http://127.0.0.1:9" in gone.output


def test_systemd_unit_has_what_a_print_station_needs():
    import configparser

    unit = configparser.ConfigParser(strict=False, interpolation=None)
    unit.optionxform = str
    unit.read(CONFIG_DIR / "adahost.service")
    service = unit["Service"]
    assert service["ExecStart"].split()[1] == "serve"
    assert service["Restart"] == "on-failure"
    assert service["SupplementaryGroups"] == "dialout"
    assert service["StateDirectory"] == "adahost"
    assert service["ConfigurationDirectory"] == "adahost"
    rules = (CONFIG_DIR / "99-adahost.rules").read_text().splitlines()
    active = [r for r in rules if r.strip() and not r.startswith("#")]
    assert active and all('GROUP="dialout"' in r and 'SUBSYSTEM=="tty"' in r for r in active)
