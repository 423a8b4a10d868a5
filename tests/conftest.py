"""Shared test fixtures."""

from __future__ import annotations

import os
from pathlib import Path

import pytest
from hypothesis import settings

# A shared 2-core machine: never fail a property test on time (correctness is what they test).
settings.register_profile("hitme", deadline=None, print_blob=True)
settings.load_profile("hitme")

REPO = Path(__file__).resolve().parents[1]

# CI lays shared/ beside the checkout; HITME_REALDATA points elsewhere.
REALDATA = Path(os.environ.get("HITME_REALDATA", REPO.parent / "shared" / "realdata"))


@pytest.fixture(scope="session")
def realdata() -> Path:
    """The real images and footage of ../shared/realdata (never copied into the repo)."""
    if not REALDATA.is_dir():
        pytest.skip(f"real data not found at {REALDATA}")
    return REALDATA
