"""PNG previews with matplotlib (Agg, no display): chosen layers' toolpaths from the move array
and the predicted accuracy of `adahost inspect`. The layer thickness figure (the paper's Figure
10) is slicer.report.layer_plot's.

Toolpaths are drawn as one LineCollection per kind, so a layer of 100k moves is one draw call
per colour, not one per move.
"""
from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np

from slicer import moves as mv
from slicer.layers import Layer

KIND_STYLE = {  # kind: (label, colour, line width, line style)
    mv.WALL_OUTER: ("outer wall", "#d62728", 1.0, "-"),
    mv.WALL_INNER: ("inner wall", "#ff7f0e", 0.8, "-"),
    mv.SKIN: ("skin", "#2ca02c", 0.6, "-"),
    mv.INFILL: ("infill", "#1f77b4", 0.6, "-"),
    mv.SKIRT: ("skirt", "#9467bd", 0.8, "-"),
    mv.TRAVEL: ("travel", "#7f7f7f", 0.4, ":"),
}


def _pyplot():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def layer_segments(moves: np.ndarray, layer: int) -> dict[int, np.ndarray]:
    """(K, 2, 2) XY segments per kind ending in `layer` (E-only rows have no segment)."""
    if len(moves) < 2:
        return {}
    start = np.column_stack([moves["x"][:-1], moves["y"][:-1]])
    end = np.column_stack([moves["x"][1:], moves["y"][1:]])
    rows = moves[1:]
    pick = (rows["layer"] == layer) & np.any(start != end, axis=1)
    kinds = rows["kind"][pick]
    segs = np.stack([start[pick], end[pick]], axis=1)
    return {int(k): segs[kinds == k] for k in np.unique(kinds)}


def plot_toolpaths(moves: np.ndarray, layers: Sequence[int], path: str | Path,
                   heights: Mapping[int, float] | None = None, title: str | None = None,
                   travel: bool = True) -> Path:
    """One panel per chosen layer index, walls / skin / infill / skirt / travel in their colours."""
    from matplotlib.collections import LineCollection
    from matplotlib.lines import Line2D

    plt = _pyplot()
    chosen = list(layers)
    if not chosen:
        raise ValueError("no layers chosen to preview")
    cols = min(len(chosen), 3)
    rows = math.ceil(len(chosen) / cols)
    fig, axes = plt.subplots(rows, cols, figsize=(4.2 * cols, 4.2 * rows), squeeze=False)
    printed = np.isin(moves["kind"], mv.EXTRUDING_KINDS)
    if printed.any():
        x0, x1 = moves["x"][printed].min(), moves["x"][printed].max()
        y0, y1 = moves["y"][printed].min(), moves["y"][printed].max()
        pad = 0.05 * max(x1 - x0, y1 - y0, 1.0)
    used = set()
    for ax, layer in zip(axes.flat, chosen):
        for kind, segs in layer_segments(moves, layer).items():
            if kind not in KIND_STYLE or (kind == mv.TRAVEL and not travel):
                continue
            _, colour, width, style = KIND_STYLE[kind]
            ax.add_collection(LineCollection(segs, colors=colour, linewidths=width,
                                             linestyles=style))
            used.add(kind)
        if printed.any():
            ax.set_xlim(x0 - pad, x1 + pad)
            ax.set_ylim(y0 - pad, y1 + pad)
        ax.set_aspect("equal")
        z = heights.get(layer) if heights else None
        ax.set_title(f"layer {layer}" + (f"  z = {z:.2f} mm" if z is not None else ""),
                     fontsize=9)
        ax.tick_params(labelsize=7)
    for ax in list(axes.flat)[len(chosen):]:
        ax.axis("off")
    handles = [Line2D([], [], color=KIND_STYLE[k][1], linestyle=KIND_STYLE[k][3],
                      label=KIND_STYLE[k][0]) for k in KIND_STYLE if k in used]
    if handles:
        fig.legend(handles=handles, loc="lower center", ncol=len(handles), fontsize=8)
    if title:
        fig.suptitle(title, fontsize=10)
    fig.tight_layout(rect=(0, 0.05 if handles else 0, 1, 0.96 if title else 1))
    return _save(fig, path)


def _thickness_axes(ax, schedules: Mapping[str, Sequence[Layer]]) -> None:
    for label, layers in schedules.items():
        z = np.array([[layer.bottom, layer.top] for layer in layers]).ravel()
        t = np.repeat([layer.thickness for layer in layers], 2)
        ax.plot(z, t, label=f"{label} ({len(layers)} layers)", linewidth=1)
    ax.set_xlabel("Z (mm)")
    ax.set_ylabel("layer thickness (mm)")
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3)


def plot_accuracy(reports: Sequence, path: str | Path, title: str | None = None) -> Path:
    """`inspect`'s plot: staircase volume per mm of height and the cusp height against Z, the
    feature-height errors, and the thickness of each schedule."""
    plt = _pyplot()
    fig, (vol, cusp, thick) = plt.subplots(3, 1, figsize=(8, 9), sharex=True)
    for r in reports:
        edges = r.bin_edges
        vol.stairs(r.bin_volume_per_mm, edges, label=f"{r.label}: {r.volume_per_mm:.3f} mm³/mm")
        line, = cusp.plot(r.layer_z, r.layer_cusp, linewidth=0.8,
                          label=f"{r.label}: max {r.cusp_max:.3f} mm")
        errs = [f for f in r.features if abs(f.error) > 1e-9]
        if errs:
            cusp.plot([f.z for f in errs], [abs(f.error) for f in errs], "v",
                      color=line.get_color(), markersize=5,
                      label=f"{r.label}: feature height error")
    for r in reports:
        for w in r.worst[:1]:
            vol.axvspan(w.z0, w.z1, alpha=0.12, color="red")
    vol.set_ylabel("staircase volume\n(mm³ per mm of Z)")
    vol.legend(fontsize=8)
    cusp.set_ylabel("cusp height / feature\nerror (mm)")
    cusp.legend(fontsize=8)
    _thickness_axes(thick, {r.label: _layers_of(r) for r in reports})
    for ax in (vol, cusp):
        ax.grid(alpha=0.3)
    if title:
        fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    return _save(fig, path)


def _layers_of(report) -> list[Layer]:
    half = report.layer_thickness / 2
    return [Layer(float(z - h), float(z + h)) for z, h in zip(report.layer_z, half)]


def _save(fig, path: str | Path) -> Path:
    path = Path(path)
    fig.savefig(path, dpi=110)
    _pyplot().close(fig)
    return path


def pick_layers(spec: str, count: int) -> list[int]:
    """Layer indices from `0,12,50%,last` (negative counts from the end); ValueError on junk."""
    chosen = []
    for item in filter(None, (s.strip() for s in spec.split(","))):
        try:
            if item == "last":
                i = count - 1
            elif item.endswith("%"):
                i = round(float(item[:-1]) / 100 * (count - 1))
            else:
                i = int(item)
                i = count + i if i < 0 else i
        except ValueError:
            raise ValueError(f"'{item}' is not a layer (a number, N%, or 'last')") from None
        if not 0 <= i < count:
            raise ValueError(f"layer '{item}' is outside 0..{count - 1}")
        chosen.append(i)
    if not chosen:
        raise ValueError(f"no layers in '{spec}'")
    return chosen
