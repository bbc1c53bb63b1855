"""Slicing on every core: the same G-code from any number of workers, and the work really split."""
from __future__ import annotations

import hashlib
import threading

import numpy as np
import pytest
import shapely
import trimesh

from host.config import load_preset, load_printer
from slicer import workers
from slicer.mesh import mesh_from_trimesh
from slicer.pipeline import slice_file, slice_mesh


def digest(result) -> str:
    return hashlib.sha256("".join(result.gcode_blocks()).encode()).hexdigest()


def test_elementwise_splits_the_array_across_threads_and_keeps_the_order():
    geoms = shapely.points(np.arange(300.0), np.zeros(300))
    calls: list[tuple[int, int]] = []
    # the first two chunks wait for each other: they can only meet on two threads
    both_threads = threading.Barrier(2, timeout=30)

    def buffer(g, d):
        calls.append((threading.get_ident(), len(g)))
        if len(calls) <= 2:
            both_threads.wait()
        return shapely.buffer(g, d)

    with workers.using(3):
        out = workers.elementwise(buffer, geoms, 0.5)
    sizes = [n for _, n in calls]
    assert sum(sizes) == 300 and len(sizes) >= 3 and min(sizes) >= workers.MIN_CHUNK
    assert len({t for t, _ in calls}) >= 2  # the threads take the chunks in turn
    assert np.array_equal(shapely.centroid(out), shapely.centroid(shapely.buffer(geoms, 0.5)))


def test_chunks_hold_about_equal_vertex_counts():
    # a few big polygons then many small ones: cut by count, one chunk would get all the work
    big = shapely.buffer(shapely.points(np.zeros(160), np.zeros(160)), 10, quad_segs=64)
    small = shapely.box(np.zeros(480), 0, 1, 1)
    geoms = np.concatenate([big, small])
    cuts = workers._balanced_cuts((geoms,), len(geoms), 4)
    assert cuts[0] == 0 and cuts[-1] == len(geoms) and (np.diff(cuts) >= workers.MIN_CHUNK).all()
    weight = shapely.get_num_coordinates(geoms) + 1
    per_chunk = np.add.reduceat(weight, cuts[:-1])
    assert per_chunk.max() < 0.35 * weight.sum()  # by count the first would hold 0.93
    with workers.using(2):
        out = workers.elementwise(shapely.buffer, geoms, 0.5)
    assert shapely.equals_exact(out, shapely.buffer(geoms, 0.5), tolerance=0).all()


def test_one_job_or_a_small_array_stays_on_the_calling_thread():
    seen: set[int] = set()

    def is_valid(g):
        seen.add(threading.get_ident())
        return shapely.is_valid(g)

    with workers.using(1):
        workers.elementwise(is_valid, shapely.points(np.arange(500.0), np.zeros(500)))
    with workers.using(4):
        workers.elementwise(is_valid, shapely.points(np.arange(10.0), np.zeros(10)))
    assert seen == {threading.get_ident()}


def test_jobs_must_be_positive():
    with pytest.raises(ValueError):
        with workers.using(0):
            pass


@pytest.mark.parametrize("preset", ["uniform", "paper"])
def test_the_example_part_slices_to_the_same_bytes_on_one_and_two_workers(example_stl, preset):
    machine = load_printer("generic_marlin").machine
    one = slice_file(example_stl, load_preset(preset), machine, jobs=1)
    two = slice_file(example_stl, load_preset(preset), machine, jobs=2)
    assert len(one.layers) > 2 * workers.MIN_CHUNK  # enough layers for the split to happen
    assert digest(one) == digest(two)


def test_a_sphere_slices_to_the_same_bytes_on_one_and_three_workers():
    mesh = mesh_from_trimesh(trimesh.creation.icosphere(subdivisions=4, radius=12.0), "sphere")
    machine = load_printer("generic_marlin").machine
    settings = load_preset("paper")
    assert digest(slice_mesh(mesh, settings, machine, jobs=1)) == \
        digest(slice_mesh(mesh, settings, machine, jobs=3))


def test_prepared_geometry_calls_are_refused_by_the_threads():
    """GEOS prepared geometries build their indexes lazily and are not thread-safe; the region
    arrays hold one geometry object in many places, so such calls stay on one thread."""
    geoms = shapely.points(np.arange(300.0), np.zeros(300))
    for fn in (shapely.prepare, shapely.covers, shapely.contains_xy):
        with pytest.raises(TypeError):
            workers.elementwise(fn, geoms, geoms)


def test_each_runs_every_item_on_several_threads_and_raises_the_first_error():
    done: dict[int, int] = {}
    gate = threading.Barrier(2, timeout=10)  # two items must run at once to pass it

    def work(i: int) -> None:
        if i < 2:
            gate.wait()
        done[i] = threading.get_ident()

    with workers.using(2):
        workers.each(work, [(i,) for i in range(5)])
    assert sorted(done) == [0, 1, 2, 3, 4] and len(set(done.values())) == 2

    def fail(i: int) -> None:
        if i == 3:
            raise RuntimeError("item 3")

    with workers.using(2), pytest.raises(RuntimeError, match="item 3"):
        workers.each(fail, [(i,) for i in range(5)])


def test_sections_are_the_same_cut_into_one_run_of_planes_or_several():
    from slicer.contours import slice_sections

    mesh = mesh_from_trimesh(trimesh.creation.icosphere(subdivisions=4, radius=12.0), "sphere")
    zs = np.arange(0.1, 24.0, 0.2) - 12.0
    with workers.using(1):
        one = slice_sections(mesh, zs)
    with workers.using(3):
        three = slice_sections(mesh, zs)
    assert any(not s.is_empty for s in one)
    assert all(shapely.equals_exact(a, b, tolerance=0.0) for a, b in zip(one, three))


def test_in_background_runs_on_another_thread_with_the_callers_worker_count_and_hands_back_errors():
    seen: list[tuple[int, int]] = []

    def job(x):
        seen.append((threading.get_ident(), workers.current_jobs()))
        if x < 0:
            raise ValueError("negative")
        return 2 * x

    with workers.using(3):
        assert workers.in_background(job, 21).result(timeout=30) == 42
        failed = workers.in_background(job, -1)
        with pytest.raises(ValueError, match="negative"):
            failed.result(timeout=30)
    assert [jobs for _, jobs in seen] == [3, 3]  # the context's count, not the default 1
    assert threading.get_ident() not in {t for t, _ in seen}


def test_a_supported_sphere_slices_to_the_same_bytes_with_its_supports_planned_beside_the_regions():
    # two workers plan the support on a thread of their own while the regions are made
    mesh = mesh_from_trimesh(trimesh.creation.icosphere(subdivisions=3, radius=8), "sphere")
    settings = load_preset("paper").model_copy(update={"support": "buildplate"})
    machine = load_printer("raise3d_n2").machine
    one = slice_mesh(mesh, settings, machine, jobs=1)
    two = slice_mesh(mesh, settings, machine, jobs=2)
    assert sum(len(b) for b in two.supports.body) > 0
    assert digest(one) == digest(two)
