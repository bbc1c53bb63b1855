"""Shared fixtures: the shipped example part and, where present, ../shared/models."""
from __future__ import annotations

from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
EXAMPLE_STL = ROOT / "examples" / "bracket.stl"
SHARED_MODELS = ROOT.parent / "shared" / "models"
SHARED_STLS = sorted(SHARED_MODELS.glob("*.stl")) if SHARED_MODELS.is_dir() else []


def shared_model(name: str) -> Path:
    """Path of a shared test model, skipping the test with a reason when it is absent."""
    path = SHARED_MODELS / name
    if not path.is_file():
        pytest.skip(f"{path} not present (../shared/models is only on CI and dev machines)")
    return path


def shared_model_params():
    """Parametrize over every shared STL; one skipped case with a reason when none exist."""
    if not SHARED_STLS:
        return [pytest.param(None, marks=pytest.mark.skip(
            reason=f"{SHARED_MODELS} not present (only on CI and dev machines)"))]
    return [pytest.param(p, id=p.stem) for p in SHARED_STLS]


@pytest.fixture
def example_stl() -> Path:
    return EXAMPLE_STL
