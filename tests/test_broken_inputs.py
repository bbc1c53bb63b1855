"""Every file of the broken-input corpus gets its own one-line MeshError naming the file."""
from __future__ import annotations

import importlib.util
from pathlib import Path

import pytest

from slicer.errors import MeshError
from slicer.mesh import load_stl

BROKEN = Path(__file__).resolve().parent / "data" / "broken"

# file -> words its message must contain (the problem, as the user should read it)
EXPECTED = {
    "empty.stl": "empty file",
    "too_short.stl": "not an STL file",
    "not_an_stl.stl": "not an STL file",
    "truncated_binary.stl": "truncated binary STL",
    "binary_no_facets.stl": "no facets",
    "ascii_no_facets.stl": "no facets",
    "truncated_ascii.stl": "truncated ASCII STL",
    "ascii_bad_number.stl": "not a number",
    "nan_coordinates.stl": "NaN or infinite",
    "inf_coordinates.stl": "NaN or infinite",
    "flat.stl": "flat part",
    "open_surface.stl": "not closed",
    "degenerate_facets.stl": "no facets with area",
    "zero_volume.stl": "encloses no volume",
    "directory.stl": "is a directory",
}


def _make_broken():
    spec = importlib.util.spec_from_file_location("make_broken", BROKEN / "make_broken.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_corpus_has_every_kind_and_nothing_unexpected():
    present = {p.name for p in BROKEN.glob("*.stl")}
    assert present == set(EXPECTED)
    assert len(EXPECTED) >= 10


def test_corpus_files_are_what_the_script_makes(tmp_path):
    _make_broken().main(tmp_path)
    for name in EXPECTED:
        made, committed = tmp_path / name, BROKEN / name
        if made.is_dir():
            assert committed.is_dir(), name
        else:
            assert made.read_bytes() == committed.read_bytes(), name


@pytest.mark.parametrize("name", sorted(EXPECTED))
def test_broken_file_gets_its_one_line_error(name):
    path = BROKEN / name
    with pytest.raises(MeshError) as caught:
        load_stl(path)
    message = str(caught.value)
    assert EXPECTED[name].lower() in message.lower()
    assert message.startswith(f"{path}: ")
    assert "\n" not in message


def test_missing_file_is_named(tmp_path):
    with pytest.raises(MeshError, match="no such file"):
        load_stl(tmp_path / "nowhere.stl")


def test_unreadable_file_says_why(tmp_path, monkeypatch):
    path = tmp_path / "locked.stl"
    path.write_bytes(b"solid x\nendsolid x\n")

    def refuse(self):
        raise PermissionError(13, "Permission denied", str(self))

    monkeypatch.setattr(Path, "read_bytes", refuse)
    with pytest.raises(MeshError, match="cannot read: Permission denied"):
        load_stl(path)


def test_binary_with_trailing_bytes_is_not_taken_for_an_stl(tmp_path):
    corpus = _make_broken()
    path = tmp_path / "padded.stl"
    path.write_bytes(corpus.binary_stl(corpus.BOX) + b"\0" * 7)
    with pytest.raises(MeshError, match="not an STL file"):
        load_stl(path)
