"""The STL read in a forked process while the command line is parsed (slicer/preload.py)."""
from __future__ import annotations

import os

import numpy as np
import pytest
import trimesh

import slicer.mesh
from host.cli import _slice_part
from slicer import preload
from slicer.mesh import load_stl

pytestmark = pytest.mark.skipif(not hasattr(os, "fork"), reason="needs os.fork")


@pytest.fixture
def part(tmp_path, monkeypatch):
    path = tmp_path / "ball.stl"
    trimesh.creation.icosphere(subdivisions=3, radius=10).export(path)
    monkeypatch.setattr(preload, "MIN_BYTES", 0)
    yield path
    preload.discard()


def _gone(pid: int) -> bool:
    try:
        os.waitpid(pid, os.WNOHANG)
    except ChildProcessError:
        return True
    return False


def test_the_child_loads_the_mesh(part, monkeypatch):
    assert preload.start(str(part))
    pid = preload._pending["pid"]

    def not_here(path):
        raise AssertionError("the parent read the file itself")

    # patched after the fork: only this process's load_stl refuses
    monkeypatch.setattr(slicer.mesh, "load_stl", not_here)
    mesh = preload.take(part)
    expected = load_stl(part)
    assert mesh is not None and _gone(pid)
    for name in ("vertices", "faces", "known_edges"):
        got, want = getattr(mesh, name), getattr(expected, name)
        assert got.dtype == want.dtype and np.array_equal(got, want)
        assert got.flags.writeable
    assert (mesh.name, mesh.source_format, mesh.repairs) == (
        expected.name, expected.source_format, expected.repairs)
    assert preload.take(part) is None  # given once


def test_another_or_changed_file_is_not_taken(part, tmp_path):
    assert preload.start(str(part))
    pid = preload._pending["pid"]
    other = tmp_path / "other.stl"
    other.write_bytes(part.read_bytes())
    assert preload.take(other) is None and _gone(pid)
    assert preload.start(str(part))
    pid = preload._pending["pid"]
    part.write_bytes(part.read_bytes() + b"\0" * 50)  # changed after the preload began
    assert preload.take(part) is None and _gone(pid)


def test_a_broken_file_is_left_to_the_parent(tmp_path, monkeypatch):
    monkeypatch.setattr(preload, "MIN_BYTES", 0)
    broken = tmp_path / "broken.stl"
    broken.write_bytes(b"solid x\nfacet normal 0 0 1\nouter loop\nvertex 0 0 0\nendsolid\n")
    assert preload.start(str(broken))
    pid = preload._pending["pid"]
    assert preload.take(broken) is None and _gone(pid)


def test_a_preload_nobody_takes_is_ended(part):
    assert preload.start(str(part))
    pid = preload._pending["pid"]
    assert not preload.start(str(part))  # one at a time
    preload.discard()
    assert _gone(pid) and preload._pending is None


def test_small_files_and_missing_files_are_not_preloaded(tmp_path):
    small = tmp_path / "small.stl"
    trimesh.creation.box().export(small)
    assert not preload.start(str(small))
    assert not preload.start(str(tmp_path / "missing.stl"))
    assert not preload.start(str(tmp_path))
    assert preload._pending is None


@pytest.mark.parametrize("args, part", [
    (["part.stl", "-o", "x.gcode"], "part.stl"),
    (["-o", "x.gcode", "--profile", "p", "part.stl"], "part.stl"),
    (["--adaptive", "--json", "part.stl", "--jobs", "2"], "part.stl"),
    (["--layer-height=0.2", "--uniform", "part.stl"], "part.stl"),
    (["--set", "a=1", "--", "-odd.stl"], "-odd.stl"),
    (["--profile", "p"], None),
    ([], None),
])
def test_the_part_argument_is_found_before_parsing(args, part):
    assert _slice_part(args) == part
