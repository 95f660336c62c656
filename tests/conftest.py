"""Shared test fixtures. The CMU mocap is read from ../shared/data/cmu; its absence is a failure."""
from __future__ import annotations

from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
CMU = REPO.parent / "shared" / "data" / "cmu"


@pytest.fixture(scope="session")
def cmu() -> Path:
    if not (CMU / "06_02.bvh").is_file():
        pytest.fail(f"CMU mocap not found at {CMU}: the tests need ../shared/data/cmu beside the repo")
    return CMU
