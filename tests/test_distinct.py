"""slicer.distinct.sorted_distinct gives np.unique's values for integer arrays, and an
`adahost slice` never imports numpy.ma (np.unique's plain path would)."""
import subprocess
import sys

import numpy as np

from conftest import ROOT
from slicer.distinct import sorted_distinct


def test_the_values_of_np_unique_for_integer_arrays():
    rng = np.random.default_rng(7)
    for values in (rng.integers(-5, 300, 1000), np.sort(rng.integers(0, 3, 50)),
                   rng.integers(0, 10, (4, 6)), np.array([7]), np.zeros(0, dtype=np.int64),
                   np.array([3, 3, 3], dtype=np.int32)):
        got = sorted_distinct(values)
        assert got.dtype == np.asarray(values).dtype
        assert np.array_equal(got, np.unique(values))


def test_a_slice_does_not_import_numpy_ma(tmp_path):
    import trimesh

    stl = tmp_path / "cube.stl"
    trimesh.creation.box((4, 4, 2)).export(stl)
    probe = ("import sys; from host import cli\n"
             f"sys.argv = ['adahost', 'slice', {str(stl)!r}, '-o', {str(tmp_path / 'c.gcode')!r},"
             " '--json']\n"
             "try:\n    cli.main()\nexcept SystemExit as exc:\n    assert not exc.code, exc.code\n"
             "print('NUMPY_MA', 'numpy.ma' in sys.modules)")
    done = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True,
                          cwd=ROOT, timeout=120)
    assert done.returncode == 0, done.stderr
    assert '"layers": ' in done.stdout and (tmp_path / "c.gcode").stat().st_size > 0
    assert done.stdout.split("NUMPY_MA")[-1].split() == ["False"]
