"""The paper's Figure 10: layer thickness against Z, conventional beside adaptive.

Three panels sharing the Z axis: the part's silhouette (its section area against Z, so the
reader sees which shape made the layers thin), the uniform schedule and the adaptive one, each
drawn as a step line of thickness with the layers' reasons as colours. Built on a bare
matplotlib Figure with the Agg canvas: no pyplot state, no display needed.
"""
from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np

from slicer.layers import Layer

REASON_COLOURS = {
    "uniform": "#4c72b0", "first": "#8172b2", "area": "#dd8452", "cusp": "#55a868",
    "feature": "#937860", "region": "#c44e52", "top": "#64b5cd", "min": "#000000",
}


def _steps(layers: Sequence[Layer]) -> tuple[np.ndarray, np.ndarray]:
    z = np.array([[layer.bottom, layer.top] for layer in layers]).ravel()
    t = np.repeat([layer.thickness for layer in layers], 2)
    return t, z


def _schedule_panel(ax, layers: Sequence[Layer], title: str) -> None:
    t, z = _steps(layers)
    ax.plot(t, z, color="#444444", linewidth=0.8)
    reasons = np.array([layer.reason for layer in layers])
    mids = np.array([layer.slice_z for layer in layers])
    thick = np.array([layer.thickness for layer in layers])
    for reason in dict.fromkeys(reasons):
        sel = reasons == reason
        ax.scatter(thick[sel], mids[sel], s=4, color=REASON_COLOURS.get(reason, "grey"),
                   label=f"{reason} ({int(sel.sum())})", zorder=3)
    ax.set_title(f"{title}: {len(layers)} layers", fontsize=9)
    ax.set_xlabel("layer thickness (mm)")
    ax.set_xlim(0, max(0.22, float(thick.max()) * 1.1))
    ax.grid(alpha=0.3)
    ax.legend(fontsize=6, loc="upper right", markerscale=2)


def figure_10(uniform: Sequence[Layer], adaptive: Sequence[Layer], z: np.ndarray,
              areas: np.ndarray, title: str = "", adaptive_label: str = "adaptive"):
    """The figure: silhouette, uniform and adaptive panels."""
    from matplotlib.figure import Figure

    fig = Figure(figsize=(10, 6), layout="constrained")
    silhouette, left, right = fig.subplots(1, 3, sharey=True,
                                           gridspec_kw={"width_ratios": [1, 1.4, 1.4]})
    silhouette.fill_betweenx(z, 0, areas, color="#bbbbbb")
    silhouette.set_xlabel("section area (mm²)")
    silhouette.set_ylabel("Z (mm)")
    silhouette.set_title("part", fontsize=9)
    silhouette.set_ylim(0, max(layer.top for layer in adaptive))
    _schedule_panel(left, uniform, "conventional")
    _schedule_panel(right, adaptive, adaptive_label)
    if title:
        fig.suptitle(title, fontsize=10)
    return fig


def save_figure_10(path: str | Path, uniform: Sequence[Layer], adaptive: Sequence[Layer],
                   z: np.ndarray, areas: np.ndarray, title: str = "",
                   adaptive_label: str = "adaptive") -> Path:
    """Draw Figure 10 to a PNG (or any format matplotlib knows from the suffix)."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg

    fig = figure_10(uniform, adaptive, z, areas, title, adaptive_label)
    FigureCanvasAgg(fig)
    path = Path(path)
    fig.savefig(path, dpi=150)
    return path
