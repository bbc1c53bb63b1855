"""Time the region stages (walls, skin areas, raster lines) on the shared models.

    .venv/bin/python bench/bench_regions.py [model.stl ...]

For every model (default: all of ../shared/models, missing ones skipped) and for the uniform
0.2 mm and the adaptive ("paper") schedule: the sections are cut first (slicer.contours, timed
apart, not part of the region stages), then each region stage is timed on its own. Prints
CPU seconds per stage (process time: steadier than wall time on a machine shared with other
work), the wall time of all three, milliseconds of CPU per layer, and what came out (loops, skin
and infill segments).
"""
from __future__ import annotations

import sys
import time
from pathlib import Path

import numpy as np
import shapely

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from slicer.contours import slice_sections  # noqa: E402
from slicer.mesh import load_stl, place_on_bed  # noqa: E402
from slicer.regions import RegionStages  # noqa: E402
from slicer.schedule import build_schedule  # noqa: E402
from slicer.settings import MachineSpec, SliceSettings  # noqa: E402

MODELS = ROOT.parent / "shared" / "models"
MACHINE = MachineSpec(bed_x=305, bed_y=305, max_z=305, filament_diameter=1.75,
                      hotend_max_temp=300, bed_max_temp=120)
STAGES = ("plan_walls", "plan_skin_areas", "plan_lines")


def bench(path: Path, adaptive: bool) -> dict:
    settings = SliceSettings(adaptive=adaptive)
    mesh = place_on_bed(load_stl(path), MACHINE)
    layers = build_schedule(mesh, settings)
    t = time.perf_counter()
    sections = slice_sections(mesh, np.array([layer.slice_z for layer in layers]))
    row = {"model": path.stem, "schedule": "adaptive" if adaptive else "uniform",
           "layers": len(layers), "points": int(sum(shapely.get_num_coordinates(s)
                                                    for s in sections)),
           "sections": time.perf_counter() - t}
    stages = RegionStages(sections, layers, settings)
    wall = time.perf_counter()
    for name in STAGES:
        t = time.process_time()
        getattr(stages, name)()
        row[name] = time.process_time() - t
    row["wall"] = time.perf_counter() - wall
    paths = stages.result()
    row["regions"] = sum(row[name] for name in STAGES)
    row["loops"] = sum(len(p.walls) for p in paths)
    row["skin"] = sum(len(p.skin) for p in paths)
    row["infill"] = sum(len(p.infill) for p in paths)
    return row


def main(argv: list[str]) -> None:
    paths = [Path(a) for a in argv] or sorted(MODELS.glob("*.stl"))
    if not paths:
        print(f"no models: {MODELS} is absent; pass STL paths")
        return
    head = (f"{'model':28} {'sched':8} {'layers':>6} {'points':>8} {'sect s':>7} {'walls s':>7} "
            f"{'skins s':>7} {'lines s':>7} {'cpu s':>7} {'wall s':>7} {'ms/lyr':>6} {'loops':>6} "
            f"{'skin':>7} {'infill':>6}")
    print(head)
    print("-" * len(head))
    for path in paths:
        if not path.is_file():
            print(f"{path.stem:28} skipped: {path} not found")
            continue
        for adaptive in (False, True):
            r = bench(path, adaptive)
            print(f"{r['model'][:28]:28} {r['schedule']:8} {r['layers']:6d} {r['points']:8d} "
                  f"{r['sections']:7.2f} {r['plan_walls']:7.2f} {r['plan_skin_areas']:7.2f} "
                  f"{r['plan_lines']:7.2f} {r['regions']:7.2f} {r['wall']:7.2f} "
                  f"{1000 * r['regions'] / max(r['layers'], 1):6.2f} {r['loops']:6d} "
                  f"{r['skin']:7d} {r['infill']:6d}", flush=True)


if __name__ == "__main__":
    main(sys.argv[1:])
