"""Every command that takes a part, given every broken STL, a missing file or a directory:
one line and exit 1. Output that cannot be written (a full disk, a full device): exit 6, one
line, and no G-code file left that looks complete."""
import os
import resource
import signal
import subprocess
import sys

import pytest

from conftest import EXAMPLE_STL, ROOT
from host import exitcodes
from test_cli_slice import BROKEN, run

# the commands that read a part, with the arguments each needs besides it
PART_COMMANDS = {
    "print": ["--port", "sim://generic_marlin"],
    "layers": [],
    "estimate": [],
    "inspect": [],
    "preview": ["-o", "{tmp}/preview.png"],
    "submit": ["--url", "http://127.0.0.1:9", "--api-key", "unused"],  # refused before sending
}


def command_args(command, tmp_path):
    return [a.replace("{tmp}", str(tmp_path)) for a in PART_COMMANDS[command]]


def assert_one_error_line(code, stdout, stderr, expected_code=exitcodes.BAD_INPUT):
    # the two notes `print` gives before any error: the profile, and heating while slicing
    lines = [line for line in stderr.splitlines()
             if "printer profile" not in line and not line.startswith("adahost: heating to ")]
    assert code == expected_code, stderr
    assert len(lines) == 1 and lines[0].startswith("adahost: error: "), stderr
    assert "Traceback" not in stderr and "internal error" not in stderr and stdout == ""
    return lines[0]


@pytest.mark.slow  # every broken STL x every command; test_cli_slice keeps each STL in the loop
@pytest.mark.parametrize("command", PART_COMMANDS)
@pytest.mark.parametrize("stl", BROKEN, ids=[p.name for p in BROKEN])
def test_every_broken_stl_is_one_line_for_every_command(monkeypatch, capsys, tmp_path, command,
                                                        stl):
    code, stdout, stderr = run(monkeypatch, capsys, command, stl,
                               *command_args(command, tmp_path))
    line = assert_one_error_line(code, stdout, stderr)
    assert stl.name in line
    assert list(tmp_path.iterdir()) == []  # no preview, no G-code


@pytest.mark.parametrize("command", ["slice", *PART_COMMANDS])
def test_missing_file_and_directory(monkeypatch, capsys, tmp_path, command):
    args = command_args(command, tmp_path) if command != "slice" else []
    for part, says in ((tmp_path / "gone.stl", "gone.stl: no such file"),
                       (tmp_path, "is a directory")):
        code, stdout, stderr = run(monkeypatch, capsys, command, part, *args)
        assert says in assert_one_error_line(code, stdout, stderr)


def test_slice_to_a_directory_is_refused_before_slicing(monkeypatch, capsys, tmp_path):
    monkeypatch.setattr("slicer.pipeline.slice_file", lambda *a, **k: pytest.fail("sliced"))
    code, stdout, stderr = run(monkeypatch, capsys, "slice", EXAMPLE_STL, "-o", tmp_path)
    assert "is a directory; give a file name" in assert_one_error_line(code, stdout, stderr)


def test_slice_to_dev_full_is_an_io_error_and_the_device_stays(monkeypatch, capsys):
    if not os.path.exists("/dev/full"):
        pytest.skip("no /dev/full on this system")
    code, stdout, stderr = run(monkeypatch, capsys, "slice", EXAMPLE_STL, "--uniform",
                               "-o", "/dev/full")
    line = assert_one_error_line(code, stdout, stderr, exitcodes.IO_ERROR)
    assert line == ("adahost: error: /dev/full: cannot write the G-code: No space left on "
                    "device")
    assert os.path.exists("/dev/full") and not os.path.isfile("/dev/full")  # still a device
    assert not os.path.exists("/dev/full.tmp")


def _assert_nothing_half_written(folder, stderr, code):
    line = assert_one_error_line(code, "", stderr, exitcodes.IO_ERROR)
    assert "cannot write the G-code" in line and "no G-code file was left" in line
    assert [p.name for p in folder.iterdir()] == []


def test_a_file_size_limit_mid_write_leaves_no_gcode(tmp_path):
    """RLIMIT_FSIZE stops the write part-way, as a full disk does, without needing root."""
    out = tmp_path / "part.gcode"

    def limit():
        signal.signal(signal.SIGXFSZ, signal.SIG_IGN)  # EFBIG instead of a killed process
        resource.setrlimit(resource.RLIMIT_FSIZE, (64 * 1024, 64 * 1024))

    done = subprocess.run([sys.executable, "-m", "host.cli", "slice", str(EXAMPLE_STL),
                           "--uniform", "-o", str(out)], capture_output=True, text=True,
                          timeout=120, cwd=ROOT, preexec_fn=limit)
    assert "File too large" in done.stderr
    _assert_nothing_half_written(tmp_path, done.stderr, done.returncode)


@pytest.fixture
def tiny_tmpfs(tmp_path):
    """A 64 kB file system (root only: mount -t tmpfs)."""
    folder = tmp_path / "tiny"
    folder.mkdir()
    if os.geteuid() != 0:
        pytest.skip("mounting a tiny tmpfs needs root (the RLIMIT_FSIZE test covers the path)")
    mounted = subprocess.run(["mount", "-t", "tmpfs", "-o", "size=64k", "tmpfs", str(folder)],
                             capture_output=True, text=True)
    if mounted.returncode:
        pytest.skip(f"cannot mount a tmpfs here: {mounted.stderr.strip()}")
    try:
        yield folder
    finally:
        subprocess.run(["umount", str(folder)], check=True)


def test_a_full_file_system_leaves_no_gcode(monkeypatch, capsys, tiny_tmpfs):
    code, _, stderr = run(monkeypatch, capsys, "slice", EXAMPLE_STL, "--uniform",
                          "-o", tiny_tmpfs / "part.gcode")
    assert "No space left on device" in stderr
    _assert_nothing_half_written(tiny_tmpfs, stderr, code)


def test_print_with_a_full_temp_dir_leaves_nothing_and_says_how_to_avoid_it(
        monkeypatch, capsys, tiny_tmpfs):
    monkeypatch.setenv("TMPDIR", str(tiny_tmpfs))
    monkeypatch.setattr("tempfile.tempdir", None)  # read TMPDIR again
    code, _, stderr = run(monkeypatch, capsys, "print", EXAMPLE_STL, "--uniform",
                          "--port", "sim://generic_marlin")
    assert "--gcode-out PATH puts the G-code elsewhere" in stderr
    _assert_nothing_half_written(tiny_tmpfs, stderr, code)


@pytest.mark.parametrize("args, says", [
    (["--rotate", "nan"], "--rotate nan: expected an angle in degrees"),
    (["--set", "rotate_deg=inf"], "--rotate inf: expected an angle in degrees"),
    (["--layer-height", "0.001"], "layer_height 0.001 mm: below 0.01 mm"),
    (["--set", "th_min=0.001"], "th_min 0.001 mm: below 0.01 mm"),
    (["--region", "z=1:2,th_min=0.005"], "region z=1:2 th_min 0.005 mm: below 0.01 mm"),
])
def test_option_values_that_cannot_mean_a_print(monkeypatch, capsys, tmp_path, args, says):
    """Refused at once: nan turned every section empty, 0.001 mm sliced for an hour."""
    monkeypatch.setattr("slicer.pipeline.slice_file", lambda *a, **k: pytest.fail("sliced"))
    for command in ("slice", "layers"):
        code, stdout, stderr = run(monkeypatch, capsys, command, EXAMPLE_STL, *args)
        assert assert_one_error_line(code, stdout, stderr).startswith(f"adahost: error: {says}")


@pytest.mark.parametrize("plot, code, says", [
    ("{tmp}", exitcodes.BAD_INPUT, "is a directory; give a file name"),
    ("{tmp}/no/such/x.png", exitcodes.IO_ERROR, "the folder {tmp}/no/such does not exist"),
    ("{tmp}/x.txt", exitcodes.BAD_INPUT, "cannot draw a '.txt' file"),
    ("/dev/null", exitcodes.BAD_INPUT, "--plot /dev/null: not a regular file"),
])
def test_layers_plot_path_refused_before_any_work(monkeypatch, capsys, tmp_path, plot, code,
                                                  says):
    plot, says = (s.replace("{tmp}", str(tmp_path)) for s in (plot, says))
    monkeypatch.setattr("slicer.schedule.build.plan_schedule", lambda *a, **k: pytest.fail("planned"))
    got, stdout, stderr = run(monkeypatch, capsys, "layers", EXAMPLE_STL, "--plot", plot)
    assert says in assert_one_error_line(got, stdout, stderr, code)
    assert list(tmp_path.iterdir()) == []


def test_layers_plot_without_a_suffix_is_a_png_and_says_so(monkeypatch, capsys, tmp_path):
    code, stdout, _ = run(monkeypatch, capsys, "layers", EXAMPLE_STL, "--plot", tmp_path / "fig")
    assert code == 0 and f"plot: {tmp_path / 'fig.png'}" in stdout
    assert (tmp_path / "fig.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


@pytest.mark.parametrize("make, says", [
    (lambda d: (d / "notes.txt").write_text("keep"), "exists and is not a symlink"),
    (lambda d: None, "does not exist"),
])
def test_simulate_link_never_replaces_a_file(monkeypatch, capsys, tmp_path, make, says):
    make(tmp_path)
    link = tmp_path / "notes.txt" if "symlink" in says else tmp_path / "gone" / "link"
    code, stdout, stderr = run(monkeypatch, capsys, "simulate", "--link", link)
    assert says in assert_one_error_line(code, stdout, stderr)
    if "symlink" in says:
        assert link.read_text() == "keep"
