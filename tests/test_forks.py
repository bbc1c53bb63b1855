"""Tasks in forked processes (slicer/forks.py) and the runs of layers they slice (slicer/chunks.py)."""
from __future__ import annotations

import os
import select
import signal

import numpy as np
import pytest
import shapely
import trimesh

from host.config import load_preset, load_printer
from slicer import chunks, forks, workers
from slicer.mesh import mesh_from_trimesh
from slicer.pipeline import slice_mesh
from slicer.regions import plan_regions

pytestmark = pytest.mark.skipif(not forks.can_fork(), reason="needs os.fork")


def test_tasks_come_back_in_order():
    with workers.using(2):
        out = forks.run_tasks(lambda k: (k * k, os.getpid()), 12)
    assert [v for v, _ in out] == [k * k for k in range(12)]
    with workers.using(1):
        assert forks.run_tasks(lambda k: os.getpid(), 3) == [os.getpid()] * 3


def test_a_child_really_runs_tasks():
    parent = os.getpid()
    to_child, to_parent = os.pipe(), os.pipe()
    first: set[int] = set()

    def wait_for(fd: int) -> None:
        ready, _, _ = select.select([fd], [], [], 30)
        assert ready, "the other process ran no task within 30 s"
        os.read(fd, 1)

    def task(k: int) -> int:
        # each process's first task meets the other's: only two processes running at once
        # get past it (a timeout fails the test)
        me = os.getpid()
        if me not in first:
            first.add(me)
            mine, theirs = (to_child, to_parent) if me == parent else (to_parent, to_child)
            os.write(mine[1], b"x")
            wait_for(theirs[0])
        return me

    with workers.using(2):
        pids = forks.run_tasks(task, 8)
    for fd in (*to_child, *to_parent):
        os.close(fd)
    assert parent in pids and len(set(pids)) == 2


def test_a_task_error_is_raised_here():
    def task(k: int) -> int:
        if k == 5:
            raise ValueError("task 5")
        return k

    with workers.using(2), pytest.raises(ValueError, match="task 5"):
        forks.run_tasks(task, 8)


def test_tasks_of_a_child_that_died_are_redone_here():
    parent = os.getpid()

    def task(k: int) -> tuple[int, int]:
        if os.getpid() != parent:
            os.kill(os.getpid(), signal.SIGKILL)
        return k, os.getpid()

    with workers.using(2):
        out = forks.run_tasks(task, 6)
    assert out == [(k, parent) for k in range(6)]


def test_runs_are_cut_by_the_job_alone_and_cover_every_layer():
    sections = [shapely.box(0, 0, 1 + (i % 7), 1) for i in range(200)]
    runs = chunks.layer_runs(sections)
    assert runs[0][0] == 0 and runs[-1][1] == 200
    assert all(b == c for (_, b), (c, _) in zip(runs, runs[1:]))
    assert len(runs) == chunks.RUNS
    assert chunks.layer_runs(sections[:30]) == [(0, 30)]  # too few layers to cut


def _job(radius=12.0):
    mesh = mesh_from_trimesh(trimesh.creation.icosphere(subdivisions=3, radius=radius), "sphere")
    return mesh, load_printer("generic_marlin").machine, load_preset("uniform")


def test_a_run_with_its_reach_gets_the_skin_of_the_whole_job():
    """The run's layers are planned with the neighbours their skin bands reach into, so
    their skin and infill are those of the whole job sliced at once."""
    from slicer.contours import slice_sections
    from slicer.schedule import build_schedule
    from slicer.mesh import orient, place_on_bed

    mesh, machine, settings = _job()
    placed = place_on_bed(orient(mesh, settings.axis, settings.rotate_deg), machine)
    layers = build_schedule(placed, settings)
    sections = slice_sections(placed, np.array([layer.slice_z for layer in layers]))
    whole = plan_regions(sections, layers, settings)
    a, b = 40, 80
    [(lo, hi)] = chunks.run_reach([(a, b)], layers, settings)
    assert lo < a - 3 and hi > b + 3  # 1 mm of skin band is 5 layers of 0.2 mm
    part = plan_regions(sections[lo:hi], layers[lo:hi], settings, keep=(a - lo, b - lo),
                        first=lo)
    assert [p.index for p in part] == list(range(a, b))
    for mine, theirs in zip(part, whole[a:b]):
        assert mine.infill_angle == theirs.infill_angle
        for kind in ("skin", "infill"):
            got, want = getattr(mine, kind), getattr(theirs, kind)
            assert got.shape == want.shape
            assert np.allclose(got, want, atol=1e-6)


def test_one_worker_and_three_slice_the_same_bytes_through_the_runs():
    mesh, machine, settings = _job(radius=20.0)
    one = slice_mesh(mesh, settings, machine, jobs=1)
    three = slice_mesh(mesh, settings, machine, jobs=3)
    assert len(one.layers) >= chunks.RUNS * chunks.MIN_RUN_LAYERS  # cut into runs
    assert "".join(one.gcode_blocks()) == "".join(three.gcode_blocks())
    assert len(one.layer_paths) == len(one.layers)
    assert [p.index for p in one.layer_paths] == list(range(len(one.layers)))
