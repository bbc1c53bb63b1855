"""Shared fixtures: the shipped example part and, where present, ../shared/models."""
from __future__ import annotations

import os
from pathlib import Path

import pytest
from hypothesis import settings as hypothesis_settings

# CI runs each property with the same derived examples every time (a red CI run replays on any
# machine, and a loaded runner cannot fail a test by wall-clock deadline); developers' runs stay
# random and keep exploring, with failures stored in .hypothesis/ and pinned with @example.
hypothesis_settings.register_profile("ci", derandomize=True, deadline=None, print_blob=True)
if os.environ.get("CI"):
    hypothesis_settings.load_profile("ci")

ROOT = Path(__file__).resolve().parent.parent
EXAMPLE_STL = ROOT / "examples" / "bracket.stl"
# ADAHOST_SHARED_MODELS points a worktree or a clone elsewhere at the shared models.
SHARED_MODELS = Path(os.environ.get("ADAHOST_SHARED_MODELS", ROOT.parent / "shared" / "models"))
SHARED_STLS = sorted(SHARED_MODELS.glob("*.stl")) if SHARED_MODELS.is_dir() else []


def shared_model(name: str) -> Path:
    """Path of a shared test model, skipping the test with a reason when it is absent."""
    path = SHARED_MODELS / name
    if not path.is_file():
        pytest.skip(f"{path} not present (../shared/models is only on CI and dev machines)")
    return path


def shared_model_params():
    """Parametrize over every shared STL; one skipped case with a reason when none exist.
    Each case is `slow` (3DBenchy alone is 225k facets): the edit loop leaves them out."""
    if not SHARED_STLS:
        return [pytest.param(None, marks=pytest.mark.skip(
            reason=f"{SHARED_MODELS} not present (only on CI and dev machines)"))]
    return [pytest.param(p, id=p.stem, marks=pytest.mark.slow) for p in SHARED_STLS]


@pytest.fixture
def example_stl() -> Path:
    return EXAMPLE_STL
