#!/usr/bin/env python3
"""Time the mesh and contour stages on every shared model (missing ones are skipped).

Prints, per model: load (read + repair), intersection + chaining, polygon building, the
section_areas pass the adaptive schedule makes, and peak traced memory; all at 0.2 mm layers
(slices at mid-layer). Usage: .venv/bin/python bench/bench_contours.py [--layer 0.2] [STL ...]
"""
from __future__ import annotations

import argparse
import sys
import time
import tracemalloc
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from slicer.contours import polygons_by_plane, section_areas, slice_sections  # noqa: E402
from slicer.intersect import FacetTable, PlaneSpans, segments, sorted_heights  # noqa: E402
from slicer.contours import chain  # noqa: E402
from slicer.mesh import load_stl  # noqa: E402

MODELS = ROOT.parent / "shared" / "models"
REPEATS = 3


def best_of(fn, repeats=REPEATS):
    """(best wall time in s, last result); CPU seconds of that run go to CPU[fn name]."""
    best, result = float("inf"), None
    for _ in range(repeats):
        start, cpu = time.perf_counter(), time.process_time()
        result = fn()
        wall = time.perf_counter() - start
        if wall < best:
            best, CPU[-1] = wall, time.process_time() - cpu
    return best, result


CPU = [0.0]  # CPU seconds of the last best_of's best run (wall time suffers on a shared box)


def peak_mib(fn) -> float:
    tracemalloc.start()
    fn()
    _, peak = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    return peak / 2**20


def bench(path: Path, layer: float) -> dict:
    t_load, mesh = best_of(lambda: load_stl(path))
    cpu_load = CPU[-1]
    lo, hi = mesh.bounds[:, 2]
    zs = np.arange(lo + layer / 2, hi, layer)
    t_table, _ = best_of(lambda: FacetTable(mesh))  # once per mesh, cached after
    zs_sorted, _ = sorted_heights(zs)
    spans = PlaneSpans(mesh, zs_sorted)
    n_edges = int(mesh.face_edges.max()) + 1

    t_chain, loops = best_of(lambda: chain(segments(mesh, spans, 0, len(zs)), n_edges))
    t_poly, _ = best_of(lambda: polygons_by_plane(loops, 0, len(zs)))
    t_sections, _ = best_of(lambda: slice_sections(mesh, zs))
    cpu_sections = CPU[-1]
    fine = np.arange(lo + 0.005, hi, 0.01)  # what an adaptive schedule probes
    t_areas, _ = best_of(lambda: section_areas(mesh, fine))
    return {
        "model": path.stem, "facets": mesh.facet_count, "layers": len(zs),
        "segments": len(loops.points), "load": t_load, "table": t_table, "chain": t_chain, "polygons": t_poly,
        "sections": t_sections, "cpu_load": cpu_load, "cpu_sections": cpu_sections,
        "areas@0.01": t_areas, "areas_planes": len(fine),
        "peak_load_MiB": peak_mib(lambda: load_stl(path)),
        "peak_sections_MiB": peak_mib(lambda: slice_sections(mesh, zs)),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("models", nargs="*", type=Path)
    parser.add_argument("--layer", type=float, default=0.2)
    args = parser.parse_args()
    paths = args.models or (sorted(MODELS.glob("*.stl")) if MODELS.is_dir() else [])
    if not paths:
        print(f"no models: {MODELS} is absent and none were given")
        return
    head = (f"{'model':28} {'facets':>7} {'layers':>6} {'points':>7} {'load s':>7} {'table':>6} "
            f"{'chain s':>7} {'poly s':>7} {'sect s':>7} {'areas s':>8} {'MiB ld':>7} "
            f"{'MiB sec':>7} {'cpu ld+sec':>10}")
    print(head)
    for path in paths:
        if not path.is_file():
            print(f"{path.stem:28} (missing, skipped)")
            continue
        r = bench(path, args.layer)
        print(f"{r['model'][:28]:28} {r['facets']:7d} {r['layers']:6d} {r['segments']:7d} "
              f"{r['load']:7.3f} {r['table']:6.3f} {r['chain']:7.3f} {r['polygons']:7.3f} {r['sections']:7.3f} "
              f"{r['areas@0.01']:8.3f} {r['peak_load_MiB']:7.1f} {r['peak_sections_MiB']:7.1f} "
              f"{r['cpu_load'] + r['cpu_sections']:10.3f}")
    print(f"(wall s, best of {REPEATS}; table = per-mesh facet table, built on first use; sect = intersection + chaining + polygons at {args.layer} mm,"
          " chain and poly its parts; areas = section_areas at 0.01 mm steps;\n cpu ld+sec = CPU s"
          " of load + sections; CuraEngine: ~2 s for 3DBenchy to G-code)")


if __name__ == "__main__":
    main()
