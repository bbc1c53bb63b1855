"""The schedule on every shared model, checked by code independent of the scheduler."""
from __future__ import annotations

from functools import lru_cache

import numpy as np
import pytest

from conftest import shared_model_params
from schedule_checks import flat_face_heights, load_placed, reference_section_areas
from slicer.schedule import plan_schedule
from slicer.settings import SliceSettings

pytestmark = pytest.mark.shared
MODELS = shared_model_params()
EPS = 1e-4  # the scheduler's documented section heights: 0.1 µm inside each layer


@lru_cache(maxsize=None)
def model(path):
    return load_placed(path)


@lru_cache(maxsize=None)
def plan(path, strategy):
    return plan_schedule(model(path), SliceSettings(strategy=strategy))


def cusps(mesh, layers) -> np.ndarray:
    """Per layer, thickness x steepest |n_z| of the sloped facets crossing it (brute force)."""
    tri = mesh.triangles
    zmin, zmax = tri[:, :, 2].min(axis=1), tri[:, :, 2].max(axis=1)
    n = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    length = np.linalg.norm(n, axis=1)
    nz = np.divide(np.abs(n[:, 2]), length, out=np.zeros_like(length), where=length > 0)
    sloped = zmax - zmin > 1e-6
    order = np.argsort(zmin)
    out = []
    for layer in layers:
        cand = order[: np.searchsorted(zmin[order], layer.top - 1e-6)]
        cand = cand[(zmax[cand] > layer.bottom + 1e-6) & sloped[cand]]
        out.append(layer.thickness * (nz[cand].max() if len(cand) else 0.0))
    return np.array(out)


@pytest.mark.parametrize("path", MODELS)
def test_paper_layers_pass_both_criteria_or_sit_at_th_min(path):
    settings = SliceSettings(strategy="paper")
    mesh, layers = model(path), plan(path, "paper").layers
    b = np.array([layer.bottom for layer in layers])
    t = np.array([layer.top for layer in layers])
    s_lo = reference_section_areas(mesh, b + EPS)
    s_hi = reference_section_areas(mesh, t - EPS)
    scale = max(np.abs(s_lo).max(), 1.0)
    with np.errstate(divide="ignore", invalid="ignore"):
        dev = np.where(s_hi > 1e-9 * scale, np.abs(s_lo - s_hi) / s_hi,
                       np.where(s_lo > 1e-9 * scale, np.inf, 0.0))
    cusp = cusps(mesh, layers)
    passes = (dev <= settings.delta * (1 + 1e-6)) & (cusp <= settings.cusp_range[1] * (1 + 1e-6))
    thickness = t - b
    at_min = thickness <= settings.th_min + 1e-6
    # a portion's length is rarely a whole number of th_min: one layer per portion may be the
    # unsplittable th_min + leftover; never more than one per portion between flat faces
    odd = ~passes & ~at_min
    assert (thickness[odd] < 2 * settings.th_min).all()
    assert odd.sum() <= len(flat_face_heights(mesh.triangles)) + 1
    assert (passes | at_min).mean() > 0.97
    reasons = np.array([layer.reason for layer in layers])
    assert set(reasons[~passes]) <= {"min", "feature"}


@pytest.mark.parametrize("strategy", ["paper", "cusp", "combined", "uniform"])
@pytest.mark.parametrize("path", MODELS)
def test_every_horizontal_face_lies_on_a_boundary(path, strategy):
    mesh, result = model(path), plan(path, strategy)
    layers = result.layers
    boundaries = np.array([layers[0].bottom] + [layer.top for layer in layers])
    merged = {round(m.z, 6) for m in result.merges}
    for z in flat_face_heights(mesh.triangles):
        gap = np.abs(boundaries - z).min()
        if round(z, 6) in merged:
            assert gap < 0.05  # merged into a boundary closer than th_min, and reported
        else:
            assert gap < 1e-3 * 1e-3, f"flat face at z={z} is {gap:.2e} mm off a boundary"


@pytest.mark.parametrize("strategy", ["paper", "cusp", "combined", "uniform"])
@pytest.mark.parametrize("path", MODELS)
def test_schedule_is_contiguous_and_within_the_thickness_range(path, strategy):
    mesh, layers = model(path), plan(path, strategy).layers
    assert layers[0].bottom == pytest.approx(0.0, abs=1e-12)
    assert layers[-1].top == float(mesh.bounds[1, 2])
    assert all(a.top == b.bottom for a, b in zip(layers, layers[1:]))
    t = np.array([layer.thickness for layer in layers])
    assert t.min() >= 0.05 - 1e-6 and t.max() <= 0.2 + 1e-9  # 1 µm: float32 STL heights
