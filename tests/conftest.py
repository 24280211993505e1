"""Shared test helpers: paths and the rule for external codes (a missing one fails under CI=true)."""

from __future__ import annotations

import os
import shutil
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
CASES = REPO / "cases"


def in_ci() -> bool:
    return os.environ.get("CI", "").lower() in ("1", "true", "yes")


def require(condition: bool, what: str) -> None:
    """Skip when ``what`` is missing on a developer machine; fail under CI=true."""
    if condition:
        return
    if in_ci():
        pytest.fail(f"{what} is required in CI (CI=true) but missing")
    pytest.skip(f"{what} not available")


def require_openfoam() -> None:
    require(Path("/usr/share/openfoam/etc/bashrc").is_file(), "OpenFOAM (Debian package openfoam)")


def require_liggghts() -> None:
    found = any(Path(p).exists() for p in ("/usr/lib/x86_64-linux-gnu/libliggghts.so.3", "/usr/lib/libliggghts.so.3"))
    require(found or shutil.which("liggghts") is not None, "LIGGGHTS (Debian packages liggghts, libliggghts-dev)")


@pytest.fixture
def cases_dir() -> Path:
    return CASES

